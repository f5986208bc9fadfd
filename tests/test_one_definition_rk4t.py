"""Issue 36, turning arrays on the exp-RK4 stepper: the stepper's remainder with a state-dependent mass matrix (the
rate rows f minus their linear part, dH/dt along f), so that ``integrator = "exp-rk4"`` (the default) steps turning
arrays on the exp-RK4 stepper (it ran DOP853 in solve_ivp), matching DOP853 as it does on still arrays and keeping
the inertial angular momentum in free motion to rounding."""

import numpy as np
import pytest
from flexsat.controllers.open_loop import OpenLoop, OpenLoopParams

from flexsat import RunOptions, SimulationOptions, Spacecraft, reduced_model, simulate, solve_global_modes
from flexsat.app.run import preflight_warnings
from flexsat.app.scenario import scenario_from_dict
from flexsat.hardware.actuators import Actuators
from flexsat.sim.plants import DrivePlant, InitialState, NonlinearPlant

START = InitialState(body_rate=(0.0, 0.01, 0.0), modal_rate=(0.01, -0.02, 0.01, 0.005))


@pytest.fixture(scope="module")
def model():
    sc = Spacecraft.table2().replace(hub_inertia=[100.0, 60.0, 140.0], drive_angle_deg=30.0)
    return reduced_model(solve_global_modes(sc, 5, 3), 4)


def _plant(model, integrator, rate, **kw):
    if rate is None:
        return NonlinearPlant(model, 0.1, integrator=integrator, **kw)
    return DrivePlant(model, 0.1, rate, integrator=integrator, **kw)


def _errors(model, rate):
    """(attitude-state, modal) difference of exp-RK4 from DOP853 (rtol 1e-10), relative to the series' peaks, over
    10 s of a torque reversed at 5 s (rate None: still arrays)."""
    u = np.array([0.3, -0.5, 0.2, 0.0, 0.0, 0.0])
    runs = []
    for integrator, kw in (("exp-rk4", {"compile": "never"}), ("DOP853", {"rtol": 1e-10, "atol": 1e-13})):
        plant = _plant(model, integrator, rate, **kw)
        plant.reset(START)
        if integrator == "exp-rk4":
            assert plant.stepper is not None, "exp-rk4 did not run the exp-RK4 stepper"
        states, quats = [], []
        for k in range(100):
            plant.step(u if k < 50 else -u)
            states.append(plant.z.copy())
            quats.append(plant.q.copy())
        runs.append((np.array(states), np.array(quats), plant.layout))
    (za, qa, lay), (zb, qb, _) = runs
    att = np.abs(qa - qb).max() / np.abs(qb[:, :3]).max()
    modal = np.abs(za[:, lay.modal] - zb[:, lay.modal]).max() / np.abs(zb[:, lay.modal]).max()
    return att, modal


def test_turning_arrays_on_exp_rk4_match_dop853_as_still_arrays_do(model):
    """Sun-tracking arrays (0.06 deg/s) on the exp-RK4 stepper are within the still arrays' bounds of DOP853, 1e-8
    attitude / 1e-6 modal of the peaks (measured: turning 7.5e-10 / 8.5e-8 on Lawson's RK4, which a varying mass
    matrix keeps; still arrays 6.0e-10 / 4.1e-9 on Krogstad's since issue 37, 7.3e-10 / 8.1e-8 on Lawson's before, and
    the turning arrays on Krogstad's 8.8e-10 / 2.7e-7); at 3 deg/s (30 deg in the 10 s) within 1e-6 / 1e-4
    (measured 3.5e-8 / 9.2e-6: the linear part is the starting angle's). They ran DOP853 whatever the integrator."""
    still = _errors(model, None)
    sun = _errors(model, np.radians(0.06))
    fast = _errors(model, np.radians(3.0))
    assert still[0] < 1e-8 and still[1] < 1e-6, still
    assert sun[0] < 1e-8 and sun[1] < 1e-6 and sun[0] < 2.0 * still[0], (sun, still)
    assert fast[0] < 1e-6 and fast[1] < 1e-4, fast


def test_turning_arrays_on_exp_rk4_conserve_the_inertial_angular_momentum_in_free_motion(model):
    """Free motion, the arrays turning at 5 deg/s and the modes ringing, 4 s on the default integrator (exp-rk4): the
    inertial angular momentum stays what it was to rounding (measured 9.6e-16 of it; still arrays 1.5e-15)."""
    coast = OpenLoop(OpenLoopParams(torque_profile=((0.0, 4.0, 0.0, 0.0, 0.0),)))
    res = simulate(model, coast, None, RunOptions(simulation=SimulationOptions(t_final=4.0), initial=START,
                                                  actuators=Actuators(array_drive_rate_deg_s=5.0)))
    h = res.angular_momentum_inertial
    assert np.degrees(res.drive_angle[-1, 0] - res.drive_angle[0, 0]) == pytest.approx(20.0, rel=1e-9)
    assert np.abs(h - h[0]).max() < 1e-13 * np.linalg.norm(h[0])
    plant = DrivePlant(model, 0.1, np.radians(5.0), integrator="exp-rk4", compile="never")
    assert plant.stepper is not None


def test_the_preflight_no_longer_says_turning_arrays_run_dop853(model):
    """The pre-flight no longer warns that turning arrays run DOP853 (they run the exp-rk4 stepper)."""
    scenario = scenario_from_dict({"actuators": {"array_drive_rate_deg_s": 0.06}})
    assert scenario.simulation.integrator == "exp-rk4"
    assert not [w for w in preflight_warnings(scenario, model) if "DOP853" in w or "drive terms" in w]


def _turning_run(compile, actuator):
    from flexsat.app.run import run_scenario

    scenario = scenario_from_dict({"model": {"modes": 2},
                                   "actuators": {"array_drive_rate_deg_s": 3.0, "type": actuator},
                                   "disturbances": {"orbit_altitude_km": 500.0},
                                   "simulation": {"t_final": 3.0, "compile": compile}})
    return run_scenario(scenario).result


@pytest.mark.parametrize("actuator", ["torque", "reaction_wheels"])
def test_turning_arrays_fly_the_compiled_loop_as_the_python_loop_flies_them(actuator):
    """Turning arrays (3 deg/s, under the gravity gradient) on the compiled closed loop (they took the Python loop:
    "turning arrays have no compiled stage"), recording what the Python loop records of the same exp-RK4 step: the
    drive angles, the motors' torques under the input held over [t_k, t_k+1) (the Python loop took the previous
    interval's wheel motor torques: 3.4e-2 of the peak off), the disturbance torque with the inertia of the current
    drive angles, the system's momentum and energy (measured: within 3e-15 of the peaks; the drive torque on the
    wheels 2e-11)."""
    fast, slow = _turning_run("always", actuator), _turning_run("never", actuator)
    assert fast.loop == "compiled" and not fast.loop_reason
    assert slow.loop == "python"
    for name in ("quaternion", "body_rate", "modal", "drive_angle", "drive_torque", "disturbance_torque",
                 "angular_momentum_inertial", "energy", "torque"):
        a, b = np.asarray(getattr(fast, name)), np.asarray(getattr(slow, name))
        assert a.shape == b.shape and np.abs(a - b).max() <= 1e-9 * np.abs(b).max(), name
    assert np.abs(fast.drive_torque).max() > 0.0 and np.abs(fast.disturbance_torque).max() > 0.0
