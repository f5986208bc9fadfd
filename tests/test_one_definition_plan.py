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
