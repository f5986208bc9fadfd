"""The default ``[pointing] window_s`` on a loop too slow for it: the run goes on, the windowed indices are missing
with the reason; a window the file gives is refused."""

import pytest

from flexsat.app.run import run_scenario
from flexsat.app.scenario import ScenarioError, scenario_from_dict


def _slow(pointing=None):
    data = {"controller": {"type": "pd", "rate_hz": 0.1, "bandwidth": 0.02}, "maneuver": {"angle_deg": 0.0},
            "simulation": {"t_final": 100.0, "method": "linear"}}
    if pointing:
        data["pointing"] = pointing
    return scenario_from_dict(data, "slow.toml")


def test_the_default_window_under_two_samples_leaves_rpe_and_pde_missing():
    out = run_scenario(_slow())
    metrics = out.metrics
    assert metrics.rpe_deg is None and metrics.pde_deg is None
    assert metrics.ape_deg is not None
    why = metrics.pointing.missing["rpe_deg"]
    assert "window_s = 10 s is under two of the run's sample intervals (20 s)" in why


def test_a_window_the_file_gives_under_two_samples_is_refused():
    with pytest.raises(ScenarioError, match=r"\[pointing\] window_s"):
        run_scenario(_slow({"window_s": 15.0}))
