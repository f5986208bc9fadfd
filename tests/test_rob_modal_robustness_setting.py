"""Issue 37 (slice rob): ``[output] modal_robustness`` keeps a large model's ``flexsat simulate`` fast.

The modal robustness search costs (N + 2) x ~142 eigen-solves of the closed loop (hours at 96-200 modes). "auto"
(the default) searches as before up to ``MAX_AUTO_STATES`` closed-loop states and above computes only the nominal
spectral radius, saying so; "full" searches; "none" computes nothing. A criterion that needs the skipped intervals
is "not evaluated" (never a pass), a ``warning:`` when the scenario names it.
"""

from __future__ import annotations

import json

import pytest

from flexsat.app import modal_robustness as mr
from flexsat.app.run import designed_controller, scenario_robustness
from flexsat.app.scenario import ScenarioError, default_scenario, load_scenario, scenario_from_dict, shipped_scenarios
from flexsat.cli.main import main

#: 40 modes on the default basis: 178 closed-loop states (LQG: 4 N + 18), its search 127-188 s.
BIG = """name = "big"
[model]
modes = 40
[simulation]
t_final = 10.0
[controller]
criteria = { frequency_scale = [0.95, 1.05] }
"""


def _write(tmp_path, text: str, name: str = "sc.toml"):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def _default_loop():
    sc = default_scenario()
    controller, design, truth = designed_controller(sc)
    loop = sc.controller.loop
    return controller, design, truth, loop.dt, loop.delay_steps


def _simulate(args, capsys):
    code = main(["simulate", *args])
    captured = capsys.readouterr()
    return code, captured.err.splitlines()


def test_every_shipped_scenarios_loop_is_searched_by_auto():
    """The threshold is above every shipped scenario's closed loop (and 24 modes of LQG with 10 steps of delay):
    their summaries are computed as before."""
    assert 4 * 24 + 18 + 3 + 3 * 10 <= mr.MAX_AUTO_STATES < 4 * 40 + 18
    for name, path in shipped_scenarios().items():
        sc = load_scenario(path)
        assert sc.output.modal_robustness == "auto"
        controller, design, truth = designed_controller(sc)
        if not hasattr(controller, "feedback"):
            continue
        loop = mr.ModalLoop(controller, design, truth, sc.controller.loop.dt, sc.controller.loop.delay_steps)
        assert mr.search_cost(loop)["closed_loop_states"] <= mr.MAX_AUTO_STATES, name


def test_the_default_runs_summary_robustness_is_the_full_search(tmp_path, capsys):
    out = tmp_path / "run"
    code, err = _simulate(["--t-final", "2", "--out", str(out)], capsys)
    assert code == 0 and not any(line.startswith("note:") and "modal robustness" in line for line in err)
    summary = json.loads((out / "summary.json").read_text())
    full = mr.modal_robustness(*_default_loop(), setting="full")
    assert summary["controller_design"]["robustness"] == json.loads(json.dumps(full))
    assert len(full["modes"]) == 12 and "skipped" not in full
    assert summary["controller_design"]["criteria"]["passed"] is not None


@pytest.fixture(scope="module")
def big_run(tmp_path_factory):
    """``flexsat simulate`` on 40 modes with explicit criteria: (exit code, stderr lines, summary)."""
    folder = tmp_path_factory.mktemp("big")
    path = folder / "big.toml"
    path.write_text(BIG)
    out = folder / "run"
    import contextlib
    import io

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(["simulate", str(path), "--out", str(out)])
    return code, err.getvalue().splitlines(), json.loads((out / "summary.json").read_text())


def test_a_40_mode_run_skips_the_search_with_a_note_and_the_summary_entry(big_run):
    code, err, summary = big_run
    assert code == 0
    robust = summary["controller_design"]["robustness"]
    assert "modes" not in robust and robust["nominal_stable"] is True and 0.9 < robust["nominal_spectral_radius"] < 1
    skipped = robust["skipped"]
    assert skipped["setting"] == "auto" and skipped["closed_loop_states"] == 4 * 40 + 18
    assert skipped["max_auto_states"] == mr.MAX_AUTO_STATES
    assert skipped["estimated_solves"] == 42 * 140
    assert skipped["estimated_s"] == pytest.approx(skipped["estimated_solves"] * skipped["seconds_per_solve"])
    assert 'modal_robustness = "full"' in skipped["how"] and "flexsat robustness" in skipped["how"]
    notes = [line for line in err if line.startswith("note:") and "modal robustness" in line]
    assert len(notes) == 1 and "178 states" in notes[0] and 'modal_robustness = "full"' in notes[0]


def test_a_named_criterion_the_skip_leaves_is_not_evaluated_and_warned(big_run):
    _, err, summary = big_run
    verdicts = summary["controller_design"]["criteria"]
    skipped = [v for v in verdicts["design"]["criteria"] if v["criterion"] in ("frequency_scale", "damping_scale")]
    assert {v["criterion"] for v in skipped} == {"frequency_scale", "damping_scale"}
    assert all(v["passed"] is None and v["verdict"] == "not evaluated" for v in skipped)
    assert verdicts["passed"] is None and verdicts["design"]["passed"] is None  # never a pass
    warned = [line for line in err if line.startswith("warning:") and "not evaluated" in line]
    assert len(warned) == 1 and "frequency_scale" in warned[0]  # damping_scale not named by the scenario
    assert '[output] modal_robustness = "full"' in warned[0]
    assert any("frequency_scale not evaluated" in w for w in summary["warnings"])


def test_default_criteria_not_evaluated_without_a_warning(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(mr, "MAX_AUTO_STATES", 60)  # the default's 66-state loop is "large"
    out = tmp_path / "run"
    code, err = _simulate(["--t-final", "2", "--out", str(out)], capsys)
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["controller_design"]["robustness"]["skipped"]["closed_loop_states"] == 66
    assert any(line.startswith("note: default: the modal robustness search is skipped") for line in err)
    assert not any("not evaluated" in line for line in err)
    assert summary["controller_design"]["criteria"]["passed"] is None


def test_full_searches_a_large_loop_and_none_skips(monkeypatch):
    loop = _default_loop()
    before = mr.modal_robustness(*loop, setting="full")
    monkeypatch.setattr(mr, "MAX_AUTO_STATES", 60)
    assert mr.modal_robustness(*loop, setting="full") == before
    auto = mr.modal_robustness(*loop, setting="auto")
    assert "modes" not in auto and auto["nominal_spectral_radius"] == pytest.approx(
        before["nominal_spectral_radius"], rel=1e-12)
    none = mr.modal_robustness(*loop, setting="none")
    assert none["skipped"]["setting"] == "none" and "modes" not in none and "nominal_spectral_radius" not in none


def test_the_scenario_key_none_and_full_reach_the_summary(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(mr, "MAX_AUTO_STATES", 60)
    for setting in ("none", "full"):
        path = _write(tmp_path, f'[output]\nmodal_robustness = "{setting}"\n[controller]\n'
                                "criteria = { damping_scale = [0.5, 2] }\n", f"{setting}.toml")
        out = tmp_path / setting
        code, err = _simulate([path, "--t-final", "2", "--out", str(out)], capsys)
        assert code == 0
        summary = json.loads((out / "summary.json").read_text())
        robust = summary["controller_design"]["robustness"]
        assert not any(line.startswith("note:") and "modal robustness" in line for line in err)
        if setting == "none":
            assert robust["skipped"]["setting"] == "none"
            assert any("damping_scale not evaluated" in line and 'modal_robustness = "none"' in line for line in err)
        else:
            assert len(robust["modes"]) == 12 and not any("not evaluated" in line for line in err)


@pytest.mark.parametrize("value", ["fast", "FULL", 1, True])
def test_bad_settings_are_refused_naming_the_key(value, tmp_path, capsys):
    allowed = "auto, full, none" if isinstance(value, str) else "expected a string"
    with pytest.raises(ScenarioError, match=rf"\[output\] modal_robustness = .*{allowed}"):
        scenario_from_dict({"output": {"modal_robustness": value}})
    shown = json.dumps(value) if not isinstance(value, bool) else str(value).lower()
    path = _write(tmp_path, f"[output]\nmodal_robustness = {shown}\n")
    code, err = _simulate([path, "--out", str(tmp_path / "x")], capsys)
    assert code == 2 and len(err) == 1 and "modal_robustness" in err[0]


def test_robustness_announces_a_large_search_and_reports_progress(monkeypatch, capsys):
    monkeypatch.setenv("FLEXSAT_CACHE", "off")  # a search made, not read
    monkeypatch.setattr(mr, "MAX_AUTO_STATES", 60)
    done, announced = [], []
    out, _ = scenario_robustness(default_scenario(), lambda k, n: done.append((k, n)), announced.append)
    assert len(out["modes"]) == 12  # the on-demand analysis searches whatever the size
    assert done == [(k, 14) for k in range(1, 15)]
    assert len(announced) == 1 and announced[0]["closed_loop_states"] == 66
    assert main(["robustness"]) == 0
    err = capsys.readouterr().err
    assert "note: default: searching the modal robustness of a 66-state closed loop: ~1960 eigen-solves" in err


def test_margins_prints_the_criteria_the_skip_leaves_as_not_evaluated(monkeypatch, capsys):
    monkeypatch.setattr(mr, "MAX_AUTO_STATES", 60)
    assert main(["margins"]) == 0
    out = capsys.readouterr().out
    assert "design criteria (bounds from [controller] criteria): NOT EVALUATED" in out
    rows = [line for line in out.splitlines() if "scale" in line and line.startswith("design")]
    assert len(rows) == 2 and all(line.endswith("(not evaluated)") for line in rows)


def test_the_default_setting_leaves_the_scenarios_dict_and_campaign_fingerprint_as_before():
    """As ``filter_on`` without filters: a scenario that does not give the key reads as before it existed."""
    assert default_scenario().to_dict()["output"] == {"pointing_tolerance_deg": 0.01, "window": None}
    full = scenario_from_dict({"output": {"modal_robustness": "full"}})
    assert full.to_dict()["output"]["modal_robustness"] == "full"
    assert full.output.modal_robustness == "full" and default_scenario().output.modal_robustness == "auto"
