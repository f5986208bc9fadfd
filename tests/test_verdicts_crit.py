"""Issue 35, design criteria: [controller] criteria, their verdicts on design and truth, the retuned default."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from flexsat.controllers.criteria import DesignCriteria, criteria_verdicts, parse_criteria
from flexsat.controllers.margins import design_and_truth_margins

from flexsat.app.run import designed_controller, loop_criteria, run_scenario
from flexsat.app.scenario import ScenarioError, default_scenario, load_scenario, scenario_from_dict
from flexsat.cli.main import main

BEFORE = str(Path(__file__).parent / "data" / "issue35_default_before.toml")
SCENARIOS = Path(__file__).parent.parent / "scenarios"


def verdicts(scenario) -> dict:
    controller, design, model = designed_controller(scenario)
    loop = scenario.controller.loop
    margins = design_and_truth_margins(controller, design, model, loop.dt, loop.delay_steps, scenario)
    return loop_criteria(scenario, controller, design, model, margins)


def failed(v: dict) -> list[str]:
    return v.get("warnings", [])


def test_the_default_meets_every_criterion_on_design_and_truth():
    v = verdicts(default_scenario())
    assert v["passed"], failed(v)
    names = {c["criterion"] for c in v["design"]["criteria"]}
    assert names == {"closed_loop_stable", "gain_margin_db", "phase_margin_deg", "delay_margin_intervals",
                     "frequency_scale", "damping_scale"}


def test_the_pre_retune_default_fails_the_delay_and_frequency_criteria():
    """Issue 35: delay margin 0.095 s < 2 x 0.1 s; unstable for S(1,2) 4.2 % low (inside [0.9, 1.1])."""
    v = verdicts(load_scenario(BEFORE))
    assert not v["passed"]
    bad = {(c["criterion"], c["where"]) for c in v["design"]["criteria"] if not c["passed"]}
    assert ("delay_margin_intervals", "y") in bad and ("frequency_scale", "S(1,2)") in bad
    y = next(c for c in v["design"]["criteria"] if c["criterion"] == "delay_margin_intervals" and c["where"] == "y")
    assert y["value"] < 1.0 and y["bound"] == 2.0


def _closed_loop(path: Path) -> bool:
    return load_scenario(path).controller.type != "open-loop"


#: Every shipped scenario with feedback (the open loop has no criteria): issue 35 asks each to meet them.
SHIPPED = sorted(p.name for p in SCENARIOS.glob("*.toml") if _closed_loop(p))


def test_every_shipped_scenario_but_the_open_loop_is_judged():
    assert len(SHIPPED) == len(list(SCENARIOS.glob("*.toml"))) - 1 and "slew_y_open_loop.toml" not in SHIPPED


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_closed_loop_scenario_meets_the_criteria(name):
    v = verdicts(load_scenario(SCENARIOS / name))
    assert v["passed"], failed(v)
    assert v["design"]["passed"] and v["truth"]["passed"]


def test_the_default_slew_tracks_within_0p01_deg_with_residual_tip_under_0p1_mm():
    m = run_scenario(default_scenario()).metrics
    assert m.max_tracking_error_deg <= 0.01
    assert m.residual_tip_amplitude_m <= 1e-4


def test_gain_margin_is_the_smallest_either_direction_and_pm_the_smallest_over_crossings():
    """A hand-made margins dict: GM = min(increase, reduction); PM = min |pm| over gain_crossings_hz."""
    axis = {"gain_margin_db": 12.0, "gain_reduction_margin_db": 4.0, "phase_margin_deg": 50.0,
            "delay_margin_s": 0.5, "gain_crossings_hz": [{"phase_margin_deg": 50.0}, {"phase_margin_deg": -20.0}]}
    res = {"closed_loop_stable": True, "closed_loop_spectral_radius": 0.9, "axes": {"x": axis},
           "all_axes": {"delay_margin_s": 0.15}}
    robust = {"modes": [{"label": "S(1,1)", "stable_scale": [0.8, 1.2]}], "all_modes": {"stable_scale": [0.95, 1.3]},
              "damping": {"stable_scale": [0.5, 2.0]}}
    v = criteria_verdicts({"design": res, "truth": res}, robust, robust, 0.1)
    by = {(c["criterion"], c["where"]): c for c in v["design"]["criteria"]}
    assert by[("gain_margin_db", "x")]["value"] == 4.0 and not by[("gain_margin_db", "x")]["passed"]
    assert by[("phase_margin_deg", "x")]["value"] == 20.0 and not by[("phase_margin_deg", "x")]["passed"]
    assert by[("delay_margin_intervals", "x")]["value"] == pytest.approx(5.0) and by[("delay_margin_intervals",
                                                                                        "x")]["passed"]
    assert not by[("delay_margin_intervals", "all")]["passed"]
    assert by[("frequency_scale", "S(1,1)")]["passed"] and not by[("frequency_scale", "all_modes")]["passed"]
    assert v["same_model"] and not v["passed"]
    assert len(v["warnings"]) == 4  # GM, PM, all-axes DM, all modes: once (truth = design)


def test_criteria_overrides_change_the_verdict(tmp_path):
    path = tmp_path / "loose.toml"
    path.write_text(Path(BEFORE).read_text().replace(
        'type = "lqr"', 'type = "lqr"\ncriteria = { delay_margin_intervals = 0.5, frequency_scale = [0.97, 1.03] }'))
    sc = load_scenario(path)
    assert sc.controller.criteria == DesignCriteria(delay_margin_intervals=0.5, frequency_scale=(0.97, 1.03))
    v = verdicts(sc)
    assert v["passed"], failed(v)
    assert v["bounds"]["frequency_scale"] == [0.97, 1.03]


@pytest.mark.parametrize("value, key", [
    ({"gain_margin": 6}, "criteria.gain_margin"),
    ({"gain_margin_db": -1}, "criteria.gain_margin_db"),
    ({"phase_margin_deg": "30"}, "criteria.phase_margin_deg"),
    ({"frequency_scale": [1.05, 1.1]}, "criteria.frequency_scale"),
    ({"damping_scale": [0.5]}, "criteria.damping_scale"),
    ({"delay_margin_intervals": 1e9}, "criteria.delay_margin_intervals"),
])
def test_a_bad_criterion_is_refused_naming_its_key(value, key):
    with pytest.raises(ValueError, match=rf"^{key.replace('.', '[.]')} = "):
        parse_criteria(value)
    with pytest.raises(ScenarioError, match=rf"\[controller\] {key.replace('.', '[.]')}"):
        scenario_from_dict({"controller": {"type": "lqr", "criteria": value}})


def test_cli_refuses_a_bad_criterion_in_one_line(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text('[controller]\ntype = "lqr"\ncriteria = { phase_margin_deg = 200 }\n')
    assert main(["margins", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "[controller] criteria.phase_margin_deg" in err


def test_a_failed_criterion_is_a_warning_line_and_in_the_json(capsys):
    assert main(["margins", BEFORE, "--json"]) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    lines = [line.removeprefix("warning: ") for line in captured.err.splitlines() if line.startswith("warning: ")]
    crit = out["criteria"]
    assert not crit["passed"] and crit["warnings"]
    assert all(w in lines for w in crit["warnings"])
    assert any("delay margin" in w and "control intervals under 2" in w for w in crit["warnings"])
    assert main(["margins", BEFORE]) == 0
    text = capsys.readouterr().out
    assert "design criteria" in text and "FAILED" in text


def test_the_default_margins_print_no_criterion_warning(capsys):
    assert main(["margins"]) == 0
    captured = capsys.readouterr()
    assert "design criteria (bounds from [controller] criteria): PASSED" in captured.out
    assert "design criterion failed" not in captured.err
