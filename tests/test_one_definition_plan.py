"""Issue 36, "a run is planned once": the plants' clock on the run's sample grid, the rigid DOP853 cost check, the
one plan a run is built from (its reference sampled once, its modes matched once, its loop with the reason)."""

import types

import numpy as np
import pytest
import scipy.integrate
from flexsat.controllers.pd import RigidPD

from flexsat import ControlLoop, RunOptions, SimulationOptions, Slew, Spacecraft, reduced_model, simulate
from flexsat.sim.plants import DrivePlant, InitialState, NonlinearPlant
from flexsat.sim.simulator import sample_times
from flexsat.structure.modes import solve_global_modes


@pytest.fixture(scope="module")
def modes():
    return solve_global_modes(Spacecraft.table2(), 5, 3)


def _spy_solve_ivp(monkeypatch, real: bool = True) -> list:
    """Record every solve_ivp call's (t0, t1); with ``real`` False the state is held (only the clock is checked)."""
    spans, original = [], scipy.integrate.solve_ivp

    def spy(fun, span, y0, **kw):
        spans.append(tuple(span))
        if real:
            return original(fun, span, y0, **kw)
        return types.SimpleNamespace(success=True, y=np.asarray(y0, dtype=float)[:, None], message="")

    monkeypatch.setattr(scipy.integrate, "solve_ivp", spy)
    return spans


def test_dop853_run_integrates_over_the_sample_times_exactly(modes, monkeypatch):
    """Each DOP853 interval is [t_k, t_k+1] of the run's own sample grid, to the bit (it was t_0 + dt + dt + ...: 188
    of the 200 intervals of this 20 s run at 10 Hz ended up to 4e-14 s off)."""
    spans = _spy_solve_ivp(monkeypatch)
    opts = RunOptions(simulation=SimulationOptions(t_final=20.0, integrator="DOP853"), loop=ControlLoop(rate_hz=10.0))
    simulate(reduced_model(modes, 0), RigidPD(bandwidth=0.3), Slew(angle_deg=1.0, duration=10.0), opts)
    t = sample_times(opts, None, 0)
    assert spans == list(zip(t[:-1], t[1:], strict=True))


@pytest.mark.parametrize("plant", ["nonlinear", "drive"])
def test_plant_clock_has_no_drift_after_88900_intervals_at_10_hz(modes, monkeypatch, plant):
    """After 88,900 intervals at 10 Hz the clock reads 8890 s exactly (it read 8890.00000001481: 1.5e-8 s of drift
    from adding 0.1 s 88,900 times), for the still-array plant and the turning-array plant alike."""
    spans = _spy_solve_ivp(monkeypatch, real=False)
    model = reduced_model(modes, 0 if plant == "nonlinear" else 2)
    p = NonlinearPlant(model, 0.1, integrator="DOP853") if plant == "nonlinear" else DrivePlant(model, 0.1, 0.01)
    p.reset(InitialState())
    for _ in range(88_900):
        p.step(np.zeros(6))
    assert spans[-1] == (88_899 * 0.1, 8890.0) and p.t == 8890.0
    assert all(s == (k * 0.1, (k + 1) * 0.1) for k, s in enumerate(spans))


def test_rigid_dop853_run_estimated_above_an_hour_is_refused_by_name(tmp_path):
    """A rigid model (modes = 0) on DOP853 estimated above an hour: a refusal naming [simulation] integrator and the
    run's length as the cost (it failed with numpy's "zero-size array to reduction operation maximum", under
    [controller])."""
    from flexsat.app.run import run_scenario
    from flexsat.app.scenario import ScenarioError, scenario_from_dict

    scenario = scenario_from_dict({"model": {"modes": 0}, "simulation": {"integrator": "DOP853", "t_final": 300000.0}},
                                  source="rigid.toml")
    with pytest.raises(ScenarioError) as err:
        run_scenario(scenario)
    text = str(err.value)
    assert text.startswith("rigid.toml: [simulation] integrator = 'DOP853': the run's 3000000 control intervals take "
                           "about 1.4 h") and "a rigid model" in text and "shorter t_final" in text


def test_stiff_dop853_refusal_names_the_simulation_section():
    """The stiff case keeps its text, named under [simulation] (it was put under [controller])."""
    from flexsat.app.run import run_scenario
    from flexsat.app.scenario import ScenarioError, scenario_from_dict

    scenario = scenario_from_dict({"controller": {"rate_hz": 0.1},
                                   "simulation": {"integrator": "DOP853", "t_final": 2e6}}, source="stiff.toml")
    with pytest.raises(ScenarioError, match=r"^stiff.toml: \[simulation\] integrator = 'DOP853': the model is stiff "
                                            r"for an explicit integrator \(highest kept mode"):
        run_scenario(scenario)


def _counting(monkeypatch) -> dict:
    """Count what a run derives: the mode matching, the reference's evaluations (by grid), the sample times, the
    check grid, the explicit cost and the RunOptions built."""
    import flexsat.app.run as run
    import flexsat.model.reduced as reduced
    import flexsat.sim.plan as plan
    import flexsat.sim.simulator as simulator
    from flexsat.model.maneuver import Slew

    calls = {"match_modes": 0, "sample_times": 0, "check_times": 0, "explicit_seconds": 0, "RunOptions": 0,
             "grids": []}

    def counted(owner, name, key, grids=False):
        original = getattr(owner, name)

        def wrapper(*args, **kwargs):
            calls[key] += 1
            if grids:
                calls["grids"].append(np.asarray(args[1]).tobytes())
            return original(*args, **kwargs)

        monkeypatch.setattr(owner, name, wrapper)

    counted(reduced, "match_modes", "match_modes")
    for owner in (simulator, run):  # and wherever it was imported by name
        for name in ("sample_times", "explicit_seconds"):
            if hasattr(owner, name):
                counted(owner, name, name)
    counted(Slew, "check_times", "check_times")
    calls["references"] = 0
    counted(Slew, "_references", "references", grids=True)
    check = simulator.RunOptions.check

    def built(self):
        calls["RunOptions"] += 1
        check(self)

    monkeypatch.setattr(simulator.RunOptions, "check", built)
    assert simulator.plan_run and plan.RunPlan  # the one place a run is planned
    return calls


def test_a_run_matches_its_modes_and_samples_its_reference_once(monkeypatch):
    """run_scenario with a [design] model and modal_feedback = 'truth' (the pre-flight's MAC check, the compiled
    stage's modal map, the controller's view, the flown truth loop): match_modes once (it ran 5 times), each grid of
    the reference evaluated once, the check grid once (2), the sample times once; scenario.options built once
    (a new RunOptions on every access)."""
    from flexsat.app.run import run_scenario
    from flexsat.app.scenario import scenario_from_dict

    scenario = scenario_from_dict({"design": {"panel_length": 9.5}, "controller": {"modal_feedback": "truth"},
                                   "simulation": {"t_final": 3.0}})
    assert scenario.options is scenario.options
    calls = _counting(monkeypatch)
    run_scenario(scenario)
    assert calls["match_modes"] == 1 and calls["sample_times"] == 1 and calls["check_times"] == 1
    assert calls["references"] == len(set(calls["grids"])) == 2  # the sample times and the check grid
    assert calls["RunOptions"] == 0


def test_flexsat_simulate_of_a_design_scenario_matches_its_modes_once(tmp_path, monkeypatch):
    """A whole `flexsat simulate` of a scenario with a [design] model and modal_feedback = 'truth': the run, its truth
    loop and its summary.json (the margins on the truth, the modal robustness) read the plan's mode matching, once
    (the summary's margins and robustness each matched again: 3)."""
    import json

    from flexsat.cli.main import main

    (tmp_path / "d.toml").write_text('name = "designed"\n[design]\npanel_length = 9.5\n[controller]\n'
                                     'modal_feedback = "truth"\n[simulation]\nt_final = 3.0\n')
    calls = _counting(monkeypatch)
    assert main(["simulate", str(tmp_path / "d.toml"), "--out", str(tmp_path / "d")]) == 0
    assert calls["match_modes"] == 1
    design = json.loads((tmp_path / "d" / "summary.json").read_text())["controller_design"]
    assert "truth" in design["margins"] and design["robustness"]["nominal_stable"]


def test_a_dop853_run_estimates_its_cost_once(monkeypatch):
    """The explicit integrator's cost: once per run (the pre-flight's slow-run warning and simulate's refusal each
    estimated it)."""
    from flexsat.app.run import run_scenario
    from flexsat.app.scenario import scenario_from_dict

    scenario = scenario_from_dict({"model": {"modes": 0}, "simulation": {"integrator": "DOP853", "t_final": 3.0}})
    calls = _counting(monkeypatch)
    out = run_scenario(scenario)
    assert calls["explicit_seconds"] == 1 and calls["sample_times"] == 1
    assert out.summary()["run"] == {"loop": "python", "reason": "integrator = 'DOP853' runs in solve_ivp",
                                    "integrator": "DOP853"}


def test_summary_and_simulate_say_why_the_python_loop_ran(tmp_path, capsys):
    """An MPC with a structural filter: summary.json's run says the Python loop ran and why, and flexsat simulate's
    line says it; the default run says compiled, with no reason."""
    import json

    from flexsat.cli.main import main

    (tmp_path / "f.toml").write_text('name = "filtered"\n[controller]\ntype = "mpc"\nfilters = [{ type = "notch", '
                                     'frequency_hz = 1.3, width_hz = 0.4, depth_db = 17.0 }]\n[simulation]\n'
                                     't_final = 2.0\nmethod = "linear"\n')
    assert main(["simulate", str(tmp_path / "f.toml"), "--out", str(tmp_path / "f")]) == 0
    reason = "the MPC with a structural filter has no compiled stage"
    run = json.loads((tmp_path / "f" / "summary.json").read_text())["run"]
    assert run == {"loop": "python", "reason": reason, "integrator": "exact"}
    assert f"filtered: mpc, 12 modes, linear on the Python loop ({reason}), 2 s in " in capsys.readouterr().out
