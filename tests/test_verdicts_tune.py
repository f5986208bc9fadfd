"""Issue 35, `compare` tunes its baselines under the design criteria: flexsat.app.tuning.tune_bandwidth and
`flexsat compare --tune`."""

from __future__ import annotations

import functools
import json
import tomllib
from pathlib import Path

import pytest
from flexsat.controllers.margins import design_and_truth_margins

from flexsat.app import tuning
from flexsat.app.dispersions import apply
from flexsat.app.run import designed_controller, loop_criteria
from flexsat.app.scenario import default_scenario, load_scenario, scenario_from_dict
from flexsat.app.tuning import Tuning, tune_bandwidth
from flexsat.cli.main import main

#: slew_y_pd as shipped before its retune (0.3 rad/s, no filter): what the tuner is tested on.
PD = Path(__file__).parent / "data" / "issue35_slew_y_pd_before.toml"
LOWPASS = [{"type": "lowpass", "frequency_hz": 0.12, "order": 2}]


def filtered_pd(bandwidth: float | None = None) -> dict:
    """slew_y_pd with a 0.12 Hz second-order roll-off on its measurements (meets the criteria from 0.08 to
    0.18 rad/s, not at 0.2), as a TOML dict."""
    data = tomllib.loads(PD.read_text())
    data["name"] = "slew_y_pd_lowpass"
    data["controller"]["filters"] = LOWPASS
    if bandwidth is not None:
        data["controller"]["bandwidth"] = bandwidth
    return data


def passes(scenario, bandwidth: float) -> bool:
    """The criteria at ``bandwidth`` computed here, without the tuner: designed as a run designs, margins, then
    loop_criteria (robustness included); a design refused for an unstable sampled loop fails."""
    sc = apply(scenario, {"controller.bandwidth": bandwidth})
    try:
        controller, design, model = designed_controller(sc)
    except ValueError:
        return False
    loop = sc.controller.loop
    margins = design_and_truth_margins(controller, design, model, loop.dt, loop.delay_steps, sc)
    return bool(loop_criteria(sc, controller, design, model, margins)["passed"])


def test_tuned_bandwidth_meets_the_criteria_and_the_failing_value_above_it_does_not():
    sc = scenario_from_dict(filtered_pd(), source="slew_y_pd_lowpass.toml")
    t = tune_bandwidth(sc, lo=0.15, hi=0.25, rtol=0.05)
    assert isinstance(t, Tuning) and t.parameter == "bandwidth" and t.unit == "rad/s" and t.given == 0.3
    assert 0.15 <= t.tuned < t.failed_above <= 0.25
    assert t.failed_above / t.tuned <= 1.05 + 1e-12  # bisected to rtol
    assert 0.18 <= t.tuned < 0.2  # passes at 0.18, fails at 0.2 (the brief's independent scan)
    assert t.verdicts["passed"] and t.evaluations >= 4
    assert passes(sc, t.tuned)
    assert not passes(sc, t.failed_above)
    tuned = t.scenario(sc)
    assert tuned.controller.params.bandwidth == t.tuned and tuned.controller.loop.filters == sc.controller.loop.filters
    assert t.to_dict() == {"parameter": "bandwidth", "unit": "rad/s", "given": 0.3, "tuned": t.tuned,
                           "failed_above": t.failed_above, "lo": 0.15, "hi": 0.25, "evaluations": t.evaluations}


def test_no_bandwidth_meeting_the_criteria_gives_none():
    """slew_y_pd before its retune (no filter) has a delay margin under one interval from 0.2 to 0.3 rad/s."""
    sc = load_scenario(PD)
    t = tune_bandwidth(sc, lo=0.2, hi=0.3, rtol=0.05)
    assert t.tuned is None and t.failed_above is None and t.verdicts is None
    assert t.evaluations == 3  # 0.3, 0.245, 0.2: no bisection without a passing point
    assert t.scenario(sc) is sc
    assert not passes(sc, 0.2)


def test_top_of_the_range_passing_is_the_tuning():
    sc = scenario_from_dict(filtered_pd(), source="slew_y_pd_lowpass.toml")
    t = tune_bandwidth(sc, lo=0.15, hi=0.15)
    assert t.tuned == 0.15 and t.failed_above is None and t.evaluations == 1


def test_a_default_end_past_the_parameters_range_is_the_given_value():
    """bandwidth <= 100 rad/s: given 80, the search runs over [8, 80], not to 160 (every design there refused:
    its sampled loop is unstable at 10 Hz)."""
    sc = apply(load_scenario(PD), {"controller.bandwidth": 80.0})
    t = tune_bandwidth(sc, rtol=0.05)
    assert (t.lo, t.hi, t.tuned) == (8.0, 80.0, None) and t.evaluations == 12


def test_types_without_a_bandwidth_are_refused():
    with pytest.raises(ValueError, match=r"\[controller\] type = 'lqr': has no bandwidth to tune"):
        tune_bandwidth(default_scenario())
    sc = load_scenario(PD)
    for kwargs, text in (({"lo": 0.0}, "lo = 0.0: must be a finite number > 0"),
                         ({"lo": 0.3, "hi": 0.2}, "hi = 0.2: must be >= lo = 0.3"),
                         ({"hi": 1000.0}, r"hi = 1000.0: \[controller\] bandwidth = 1000.0"),
                         ({"rtol": 2.0}, r"rtol = 2.0: must be in \(0, 1\]")):
        with pytest.raises(ValueError, match=text):
            tune_bandwidth(sc, **kwargs)


def test_compare_tune_prints_the_tuning_and_records_it(tmp_path, capsys):
    """The default range [given/10, 2 x given]: given 0.19 rad/s, searched over [0.019, 0.38]."""
    path = tmp_path / "pd.toml"
    text = PD.read_text().replace('name = "slew_y_pd"', 'name = "slew_y_pd_lowpass"')
    text = text.replace("bandwidth = 0.3 ", 'bandwidth = 0.19\nfilters = [{ type = "lowpass", frequency_hz = 0.12, '
                        'order = 2 }] ')
    path.write_text(text)
    assert scenario_from_dict(filtered_pd(0.19), source=str(path)) == load_scenario(path)
    out = tmp_path / "cmp"
    assert main(["compare", str(path), "slew_y_lqr", "--tune", "--t-final", "4", "--method", "linear",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    data = json.loads((out / "comparison.json").read_text())
    pd, lqr = data["runs"]
    t = pd["tuning"]
    assert (t["given"], t["lo"], t["hi"]) == (0.19, pytest.approx(0.019), pytest.approx(0.38))
    assert 0.18 <= t["tuned"] < 0.2 and t["failed_above"] / t["tuned"] <= 1.01 + 1e-12
    line = (f"tuned slew_y_pd_lowpass: bandwidth 0.19 -> {t['tuned']:.4g} rad/s, the largest meeting [controller] "
            f"criteria on design and truth ({t['evaluations']} evaluations)")
    assert line in text.splitlines()
    assert pd["criteria_passed"] is True and pd["criteria_failed"] == []
    assert lqr["tuning"] is None  # not a baseline with a bandwidth: run as given, no line
    assert text.count("tuned ") == 1
    summary = json.loads((out / "slew_y_pd_lowpass" / "summary.json").read_text())
    assert summary["scenario"]["controller"]["bandwidth"] == t["tuned"]


def test_compare_tune_warns_when_no_bandwidth_meets_the_criteria(tmp_path, capsys, monkeypatch):
    """slew_y_pd before its retune fails the criteria everywhere: searched over [0.2, 0.3] here to keep it short."""
    monkeypatch.setattr(tuning, "tune_bandwidth", functools.partial(tune_bandwidth, lo=0.2, hi=0.3, rtol=0.05))
    out = tmp_path / "cmp"
    assert main(["compare", str(PD), "--tune", "--t-final", "4", "--method", "linear", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert ("warning: slew_y_pd: no bandwidth in [0.2, 0.3] rad/s meets the [controller] criteria on design and "
            "truth (3 evaluations); it runs as given (0.3 rad/s)") in captured.err.splitlines()
    assert "tuned " not in captured.out
    row = json.loads((out / "comparison.json").read_text())["runs"][0]
    assert row["tuning"]["tuned"] is None and row["tuning"]["given"] == 0.3 and row["criteria_passed"] is False
    summary = json.loads((out / "slew_y_pd" / "summary.json").read_text())
    assert summary["scenario"]["controller"]["bandwidth"] == 0.3
