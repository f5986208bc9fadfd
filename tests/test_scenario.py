"""Scenario files: every shipped scenario loads and runs; malformed ones give documented errors."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from flexsat.app.requirements import Requirements
from flexsat.app.run import run_scenario
from flexsat.app.scenario import ScenarioError, default_scenario, load_scenario, replace_section
from flexsat.cli.main import main

from .conftest import SCENARIOS

README = (Path(__file__).parent.parent / "README.md").read_text()


def test_readme_lists_every_declared_controller_key():
    from flexsat.app.controller_types import CONTROLLERS
    from flexsat.common.params import describe

    for name, cls in CONTROLLERS.items():
        assert f"| `{name}` |" in README
        missing = [d["name"] for d in describe(cls.Params) if f"`{d['name']}`" not in README]
        assert not missing, f"README omits {name} keys {missing}"


def test_every_controller_type_ships_a_scenario_the_readme_names():
    from flexsat.app.controller_types import CONTROLLERS

    types = {load_scenario(p).controller.type for p in SCENARIOS}
    assert types == set(CONTROLLERS)
    for path in SCENARIOS:
        assert path.stem in README, f"{path.name} is not mentioned in the README"


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_every_scenario_loads_and_runs(path):
    loaded = load_scenario(path)
    method = "linear" if loaded.actuators.wheels is None else "nonlinear"  # the wheels need the full model
    # 3 s: the requirements' windows (after the maneuver) would start after the run ends: left out
    loaded = dataclasses.replace(loaded, requirements=Requirements())
    scenario = replace_section(loaded, "simulation", t_final=3.0, method=method)
    run = run_scenario(scenario)
    assert run.result.t[-1] == pytest.approx(3.0)
    assert np.all(np.isfinite(run.result.attitude))
    assert run.metrics.max_torque_nm <= max(scenario.controller.loop.torque_limit) + 1e-12


def test_default_scenario_is_table2_30deg_about_y():
    sc = default_scenario()
    assert sc.spacecraft.panel.length == 8.0 and sc.maneuver.axis == (0.0, 1.0, 0.0)
    assert np.rad2deg(sc.maneuver.angle) == pytest.approx(30.0)


def _write(tmp_path, text):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("text,needles", [
    ("[maneuver]\nangel_deg = 10\n", ["bad.toml", "[maneuver] angel_deg", "did you mean 'angle_deg'"]),
    ("[spacecraft]\npanel_lenght = 4.0\n", ["[spacecraft] panel_lenght", "did you mean 'panel_length'"]),
    ("[maneuver]\nangle_deg = 'ten'\n", ["[maneuver] angle_deg", "expected a finite number"]),
    ("[maneuver]\nduration = -5\n", ["[maneuver] duration", "must be in [0.01, 1e+06]"]),
    ("[model]\nmt = 2.5\n", ["[model] mt", "integer"]),
    ("[controller]\ntype = 'pid'\n", ["[controller] type", "must be one of"]),
    ("[controller]\ntorque_limit = [1, 2]\n", ["[controller] torque_limit", "three numbers"]),
    ("[simulation]\nmethod = 'euler'\n", ["[simulation] method", "nonlinear"]),
    ("[spacecraft]\npoisson_ratio = 0.7\n", ["[spacecraft]", "poisson_ratio"]),
    ("[outputs]\n", ["outputs", "did you mean 'output'"]),
    ("[maneuver\n", ["not valid TOML"]),
])
def test_malformed_scenarios_name_file_key_and_expectation(tmp_path, text, needles):
    with pytest.raises(ScenarioError) as info:
        load_scenario(_write(tmp_path, text))
    for needle in needles:
        assert needle in str(info.value)


def test_cli_malformed_scenario_exits_2_one_line(tmp_path, capsys):
    path = _write(tmp_path, "[maneuver]\nangel_deg = 10\n")
    assert main(["simulate", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "angle_deg" in err
    assert not (tmp_path / "o").exists()


def test_cli_missing_scenario_file(tmp_path, capsys):
    assert main(["simulate", str(tmp_path / "nope.toml")]) == 2
    assert "cannot read" in capsys.readouterr().err


def test_cli_simulate_writes_summary_and_timeseries(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", "--out", str(out), "--t-final", "5", "--method", "linear"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    for key in ("final_pointing_error_deg", "max_torque_nm", "settling_time_s", "residual_tip_amplitude_m"):
        assert key in summary["metrics"]
    assert summary["scenario"]["simulation"]["t_final"] == 5.0
    ts = np.load(out / "timeseries.npz")
    n = ts["t"].size
    assert n == 51
    assert ts["attitude"].shape == (n, 3) and ts["body_rate"].shape == (n, 3) and ts["torque"].shape == (n, 3)
    assert ts["tip_deflection"].shape == (n, 2) and ts["modal"].shape == (n, 12)
    assert sorted(p.name for p in out.iterdir()) == ["summary.json", "timeseries.npz"]
    assert capsys.readouterr().out.count("\n") == 1


def test_cli_statespace_npz_and_mat(tmp_path):
    import scipy.io

    assert main(["statespace", "--modes", "4", "--out", str(tmp_path / "m.npz")]) == 0
    data = np.load(tmp_path / "m.npz")
    assert data["A"].shape == (20, 20) and list(data["input_names"])[:3] == ["T_x", "T_y", "T_z"]
    assert main(["statespace", "--modes", "4", "--out", str(tmp_path / "m.mat")]) == 0
    mat = scipy.io.loadmat(tmp_path / "m.mat")
    assert mat["A"].shape == (20, 20)
    assert main(["statespace", "--out", str(tmp_path / "m.txt")]) == 2
    assert main(["statespace", "--damping", "abc", "--out", str(tmp_path / "m.npz")]) == 2
    assert main(["statespace", "--modes", "3", "--damping", "0.1,0.2", "--out", str(tmp_path / "m.npz")]) == 2


def test_cli_compare_prints_table_and_writes_plots(tmp_path, capsys):
    paths = [str(p) for p in SCENARIOS if p.stem in ("slew_y_lqr", "slew_y_pd")]
    out = tmp_path / "cmp"
    assert main(["compare", *paths, "--t-final", "4", "--method", "linear", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "slew_y_lqr" in text and "slew_y_pd" in text and "settle (s)" in text
    data = json.loads((out / "comparison.json").read_text())
    assert [r["controller"] for r in data["runs"]] == ["lqr", "pd"]
    for name in ("attitude_error.png", "torque.png", "tip_deflection.png"):
        assert (out / name).read_bytes()[:4] == b"\x89PNG"


def test_default_simulate_is_the_shipped_lqr_slew(tmp_path, monkeypatch):
    """`flexsat simulate` with no file runs what scenarios/slew_y_lqr.toml describes, as the README says (on a
    cache of their own: the suite's shared one may hold an equal design computed elsewhere, e.g. a campaign's on
    one BLAS thread, equal to rounding only)."""
    from flexsat.app.run import _built

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    _built.cache_clear()  # and the process's models: an earlier test may have built one on one BLAS thread
    lqr = next(p for p in SCENARIOS if p.stem == "slew_y_lqr")
    args = ["--t-final", "6", "--method", "linear"]
    assert main(["simulate", *args, "--out", str(tmp_path / "a")]) == 0
    assert main(["simulate", str(lqr), *args, "--out", str(tmp_path / "b")]) == 0
    a, b = (json.loads((tmp_path / d / "summary.json").read_text()) for d in "ab")
    assert a["metrics"] == b["metrics"] and a["metrics"]["max_torque_nm"] > 0
    for section in ("spacecraft", "model", "maneuver", "controller", "simulation", "output"):
        assert a["scenario"][section] == b["scenario"][section]


def test_more_modes_than_the_truncation_is_an_error(tmp_path, capsys):
    path = _write(tmp_path, "[model]\nmodes = 500\n")
    assert main(["simulate", str(path), "--t-final", "1", "--out", str(tmp_path / "o")]) == 2
    assert "[model] modes = 500" in capsys.readouterr().err


def test_short_run_reports_no_residual_and_writes_strict_json(tmp_path):
    out = tmp_path / "o"
    assert main(["simulate", "--t-final", "2", "--method", "linear", "--out", str(out)]) == 0
    text = (out / "summary.json").read_text()
    assert "NaN" not in text
    assert json.loads(text)["metrics"]["residual_tip_amplitude_m"] is None


def test_controller_checks_are_reported_with_the_file(tmp_path):
    path = _write(tmp_path, "[controller]\ntype = 'open-loop'\ntorque_profile = [[0, 5, 0, 1, 0], [3, 6, 0, 1, 0]]\n")
    with pytest.raises(ScenarioError, match=r"bad.toml: \[controller\] torque_profile = .*: rows overlap"):
        load_scenario(path)
    path = _write(tmp_path, "[controller]\ntype = 'pd'\nhorizon = 40\n")
    with pytest.raises(ScenarioError, match=r"\[controller\] horizon = 40: unknown key .*rate_hz.*bandwidth"):
        load_scenario(path)
