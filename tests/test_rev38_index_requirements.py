"""A requirement on a pointing index its run can never give a value is refused when the file is read (rev38 review).

Before: a campaign with ``metric = "pde_deg"`` on the shipped 135 s slew (60.1 s after it: two windows 60 s apart
need 70 s) ran every draw, printed no warning and reported 0 of N passing; now it is refused like a requirement
window that starts after the run (one line naming ``[[requirements]] NAME.metric``, exit 2, nothing written).
"""

import json

import numpy as np
import pytest

from flexsat.cli.main import main
from flexsat.sim.pointing import PointingSpec, pointing_indices, span_missing

SMALL = """
[model]
mt = 7
nt = 3
modes = 4
[maneuver]
angle_deg = 10.0
duration = 20.0
[simulation]
t_final = 40.0
method = "linear"
"""


def _req(metric: str) -> str:
    return f'[[requirements]]\nname = "idx"\nmetric = "{metric}"\nmax = 1.0\n'


@pytest.mark.parametrize("pointing, metric, words", [
    ("", "pde_deg", "need 70 s"),  # the defaults: 20.1 s after the slew, two windows 60 s apart
    ("[pointing]\nwindow_s = 30.0\ndrift_interval_s = 30.0\n", "rpe_deg", "no whole [pointing] window_s = 30 s"),
    ("[pointing]\nstart_after_s = 50.0\n", "ape_deg", "it holds no sample"),
])
def test_index_requirement_the_run_cannot_meet_is_refused_before_a_campaign(tmp_path, capsys, pointing, metric,
                                                                            words):
    path = tmp_path / "c.toml"
    path.write_text(SMALL + pointing + _req(metric) + '[dispersions]\n"model.damping" = { dist = "uniform", low = '
                    '0.002, high = 0.01 }\n')
    assert main(["campaign", str(path), "--runs", "2", "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"[[requirements]] idx.metric = '{metric}'" in err[0] and words in err[0]
    assert "could never pass" in err[0]
    assert not (tmp_path / "c").exists()


def test_index_requirement_the_run_can_meet_is_kept(tmp_path, capsys):
    """6 s windows 12 s apart fit in the 20.1 s after the slew: the drift requirement runs and has a value."""
    path = tmp_path / "s.toml"
    path.write_text(SMALL + "[pointing]\nwindow_s = 6.0\ndrift_interval_s = 12.0\n" + _req("pde_deg"))
    assert main(["simulate", str(path), "--out", str(tmp_path / "o")]) == 0
    capsys.readouterr()
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["requirements"][0]["value"] == summary["metrics"]["pde_deg"] is not None


@pytest.mark.parametrize("window, drift, after, t_end", [(10.0, 60.0, 0.0, 60.0), (10.0, 60.0, 0.0, 69.9),
                                                          (10.0, 60.0, 0.0, 70.0), (2.0, 6.0, 3.0, 12.9),
                                                          (5.0, 5.0, 30.0, 29.0), (5.0, 5.0, 0.0, 4.8)])
def test_span_missing_before_the_run_is_what_the_run_misses(window, drift, after, t_end):
    """The reasons predicted from (start, t_end, h) alone are the indices the run's time series leave empty."""
    spec = PointingSpec(window_s=window, drift_interval_s=drift, start_after_s=after)
    h = 0.1
    t = np.arange(0.0, t_end + h / 2, h)
    run = pointing_indices(t, np.ones((t.size, 3)) * 1e-6, spec, after, np.zeros((t.size, 3)))
    empty = {f"{name}_deg" for name in ("ape", "rpe", "pde", "ake") if run.boresight[name]["max"] is None}
    assert set(span_missing(spec, after, float(t[-1]), h)) == empty == set(run.missing)
