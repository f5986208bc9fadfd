"""The slew simulator: conservation laws, linearisation, limits (issue: simulator)."""

import numpy as np
import pytest
from flexsat.controllers.open_loop import OpenLoop, bang_bang_profile
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from flexsat import solve_global_modes
from flexsat.common.io import write_atomic
from flexsat.model.maneuver import Slew
from flexsat.model.reduced import reduced_model
from flexsat.sim.simulator import ControlLoop, InitialState, RunOptions, SimulationOptions, simulate

from .conftest import ZeroTorque
from .reference_dynamics import NonlinearDynamics, bortz_rate


@pytest.fixture(scope="module")
def model6(table2):
    return reduced_model(solve_global_modes(table2, 7, 5), 6, damping=0.0)


def test_bortz_equation_is_the_inverse_right_jacobian():
    """Integrating phi' = J_r^-1(phi) omega(t) reproduces the finely composed rotation."""
    def omega(t):
        return np.array([0.3 * np.cos(t), 0.2, -0.4 * np.sin(2 * t)])

    sol = solve_ivp(lambda t, p: bortz_rate(p, omega(t)), (0, 2.0), np.zeros(3), rtol=1e-12, atol=1e-14)
    rot = Rotation.identity()
    h = 1e-4
    for t in np.arange(0, 2.0, h):
        rot = rot * Rotation.from_rotvec(omega(t + h / 2) * h)  # midpoint composition
    assert (rot.inv() * Rotation.from_rotvec(sol.y[:, -1])).magnitude() < 1e-7


def test_jacobian_at_rest_equals_reduced_state_space(model6):
    dyn = NonlinearDynamics.from_model(model6)
    a, b, *_ = model6.state_space_matrices()
    n = a.shape[0]
    y0 = np.zeros(n)
    eps = 1e-7
    rot = np.eye(3)
    jac = np.zeros((n, n))
    for j in range(n):
        e = np.zeros(n)
        e[j] = eps
        jac[:, j] = (dyn.rhs(0, y0 + e, rot, np.zeros(3), np.zeros(3))
                     - dyn.rhs(0, y0 - e, rot, np.zeros(3), np.zeros(3))) / (2 * eps)
    assert np.allclose(jac, a, atol=1e-6 * np.abs(a).max())
    jb = np.zeros((n, 6))
    for j in range(6):
        u = np.zeros(6)
        u[j] = 1.0
        jb[:, j] = dyn.rhs(0, y0, rot, u[:3], u[3:])
    assert np.allclose(jb, b, atol=1e-12)


def test_free_motion_conserves_inertial_angular_momentum_and_energy(model6):
    """No torque, large initial rates, zeta = 0: H and T + U are first integrals."""
    dyn = NonlinearDynamics.from_model(model6)
    init = InitialState(body_rate=(0.05, -0.08, 0.06), velocity=(0.01, 0.0, -0.02),
                        modal=(0.01, -0.02, 0.0, 0.005, 0.0, 0.0))
    slew = Slew.from_degrees([0, 1, 0], 1.0, 10.0)
    sim = SimulationOptions(t_final=20.0, method="nonlinear", integrator="DOP853", rtol=1e-12, atol=1e-14)
    res = simulate(model6, ZeroTorque(), slew,
                   RunOptions(simulation=sim, loop=ControlLoop(rate_hz=5.0, torque_limit=1.0), initial=init))
    h_all, e_all = [], []
    for k in range(res.t.size):
        y = np.concatenate([res.position[k], np.zeros(3), res.modal[k], res.velocity[k], res.body_rate[k],
                            res.modal_rate[k]])
        p, h = dyn.inertial_momenta(y, res.quaternion[k])
        h_all.append(h)
        e_all.append(dyn.energy(y))
    h_all = np.array(h_all)
    assert np.abs(h_all - h_all[0]).max() < 1e-9 * np.linalg.norm(h_all[0])
    assert np.ptp(e_all) < 1e-9 * e_all[0]
    assert np.rad2deg(np.linalg.norm(res.attitude[-1])) > 30  # a genuinely large-angle tumble


def test_stiff_panels_give_the_rigid_body_answer(table2):
    """E x 1e6: the attitude under a torque pulse equals I theta'' = T with the whole inertia."""
    stiff = table2.replace(youngs_modulus=6.89e16)
    model = reduced_model(solve_global_modes(stiff, 7, 5), 6, damping=0.0)
    slew = Slew.from_degrees([0, 1, 0], 10.0, 40.0)
    profile = [[0.0, 10.0, 0.0, 1.0, 0.0], [10.0, 20.0, 0.0, -1.0, 0.0]]
    res = simulate(model, OpenLoop(torque_profile=profile), slew,
                   RunOptions(simulation=SimulationOptions(t_final=30.0, method="linear"),
                              loop=ControlLoop(rate_hz=10.0, torque_limit=2.0)))  # stiff: exact ZOH
    iy = stiff.total_inertia[1]
    t = res.t
    theta = np.where(t < 10, 0.5 * t**2 / iy, 50 / iy + 10 * (t - 10) / iy - 0.5 * (t - 10) ** 2 / iy)
    theta = np.where(t > 20, 100 / iy, theta)
    assert np.allclose(res.attitude[:, 1], theta, atol=1e-6 * theta.max())
    assert np.abs(res.tip_points).max() < 1e-7  # ~mm for Table 2 panels, scaled by 1/E


def test_small_angles_nonlinear_equals_linear(model6):
    slew = Slew.from_degrees([1, 1, 0], 0.05, 20.0)
    profile = [[0.0, 5.0, 0.001, 0.002, -0.001], [5.0, 10.0, -0.001, -0.002, 0.001]]
    lin = simulate(model6, OpenLoop(torque_profile=profile), slew,
                   RunOptions(simulation=SimulationOptions(t_final=30.0, method="linear"),
                              loop=ControlLoop(rate_hz=10.0, torque_limit=1.0)))
    non = simulate(model6, OpenLoop(torque_profile=profile), slew,
                   RunOptions(simulation=SimulationOptions(t_final=30.0, method="nonlinear"),
                              loop=ControlLoop(rate_hz=10.0, torque_limit=1.0)))
    scale = np.abs(lin.attitude).max()  # ~2e-4 rad: second-order terms are ~1e-4 of the response
    assert np.abs(lin.attitude - non.attitude).max() < 1e-3 * scale
    assert np.abs(lin.tip_points - non.tip_points).max() < 1e-3 * np.abs(lin.tip_points).max()


def test_open_loop_bang_bang_slew_reaches_target_and_metrics(model6):
    slew = Slew.from_degrees([0, 1, 0], 30.0, 60.0)
    inertia = model6.mass[3:6, 3:6]
    prof = bang_bang_profile(slew, inertia, np.ones(3))
    res = simulate(model6, OpenLoop(torque_profile=prof), slew,
                   RunOptions(simulation=SimulationOptions(t_final=90.0, method="linear"),
                              loop=ControlLoop(rate_hz=10.0, torque_limit=1.0)))
    m = res.metrics(pointing_tolerance_deg=0.5)
    assert m.max_torque_nm == pytest.approx(1.0)
    assert m.final_pointing_error_deg < 0.5  # rigid-body profile, flexible plant: a small miss
    assert m.residual_tip_amplitude_m > 0
    assert m.slew_settle_time_s is not None and m.slew_settle_time_s > 50  # counted from t = 0
    assert m.settling_time_s == pytest.approx(max(0.0, m.slew_settle_time_s - 60.0))  # after the 60 s slew


def test_saturation_is_applied_and_reported(model6):
    slew = Slew.from_degrees([0, 1, 0], 5.0, 20.0)
    res = simulate(model6, OpenLoop(torque_profile=[[0.0, 2.0, 0.0, 3.0, 0.0]]), slew,
                   RunOptions(simulation=SimulationOptions(t_final=4.0, method="linear"),
                              loop=ControlLoop(rate_hz=10.0, torque_limit=1.0)))
    assert np.abs(res.torque).max() == pytest.approx(1.0)
    assert res.torque_command[:, 1].max() == pytest.approx(3.0)
    assert res.metrics().saturation_fraction == pytest.approx(0.5)


def test_result_saved_atomically_as_npz(model6, tmp_path):
    slew = Slew.from_degrees([0, 1, 0], 5.0, 20.0)
    res = simulate(model6, OpenLoop(torque_profile=[[0.0, 2.0, 0.0, 0.5, 0.0]]), slew,
                   RunOptions(simulation=SimulationOptions(t_final=3.0, method="linear"),
                              loop=ControlLoop(rate_hz=10.0, torque_limit=1.0)))
    path = tmp_path / "ts.npz"
    write_atomic(path, res.write_npz)
    data = np.load(path)
    assert data["t"].shape == (31,) and data["attitude"].shape == (31, 3)
    assert data["tip_deflection"].shape == (31, 2) and data["modal"].shape == (31, 6)
    assert list(tmp_path.iterdir()) == [path]


@pytest.mark.parametrize("section,kwargs,needle", [
    (ControlLoop, {"rate_hz": 0.0}, "rate_hz"), (SimulationOptions, {"t_final": -1.0}, "t_final"),
    (ControlLoop, {"torque_limit": 0.0}, "torque_limit"), (SimulationOptions, {"method": "rk4"}, "method"),
])
def test_bad_simulation_arguments(section, kwargs, needle):
    with pytest.raises(ValueError, match=needle):
        section(**kwargs)


def test_simulate_takes_sections_checked_at_the_boundary(model6):
    """simulate(model, controller, reference, options): a section of the wrong type, a flat keyword of the old
    signature and a run with no length (no reference, no t_final) are refused naming the argument."""
    slew = Slew.from_degrees([0, 1, 0], 5.0, 20.0)
    with pytest.raises(ValueError, match="options = .*: must be a RunOptions or None"):
        simulate(model6, ZeroTorque(), slew, SimulationOptions(t_final=1.0))
    with pytest.raises(ValueError, match="loop = .*: must be a ControlLoop"):
        RunOptions(loop=SimulationOptions())
    with pytest.raises(TypeError, match="rate_hz"):
        simulate(model6, ZeroTorque(), slew, rate_hz=10.0)
    with pytest.raises(ValueError, match="t_final = None: give the run length"):
        simulate(model6, ZeroTorque(), None)
    default = simulate(model6, ZeroTorque(), slew, RunOptions(simulation=SimulationOptions(method="linear")))
    assert default.t[-1] == pytest.approx(slew.duration + 60.0)  # the run length's default, as a scenario's



def test_each_combination_is_checked_once_where_the_run_options_are_built():
    """RunOptions.check is the one place sections are checked against each other: a scenario file and the
    Python API get the same refusal, word for word."""
    from flexsat.app.scenario import ScenarioError, scenario_from_dict
    from flexsat.hardware.actuators import Actuators
    from flexsat.hardware.estimator import Estimator
    from flexsat.hardware.sensors import Sensors

    cases = [
        ({"actuators": {"type": "reaction_wheels"}, "simulation": {"method": "linear"}},
         lambda: RunOptions(simulation=SimulationOptions(method="linear"),
                            actuators=Actuators(type="reaction_wheels"))),
        ({"actuators": {"type": "reaction_wheels"}, "initial": {"wheel_speed_rpm": [1, 2]}},
         lambda: RunOptions(actuators=Actuators(type="reaction_wheels"), initial=InitialState(wheel_speed_rpm=(1, 2)))),
        ({"estimator": {"type": "mekf"}, "sensors": {"star_tracker_rate_hz": 3}},
         lambda: RunOptions(estimator=Estimator(type="mekf"), sensors=Sensors(star_tracker_rate_hz=3))),
        ({"estimator": {"type": "mekf"}, "sensors": {"star_tracker_rate_hz": 0.5}, "simulation": {"t_final": 1.5}},
         lambda: RunOptions(simulation=SimulationOptions(t_final=1.5), estimator=Estimator(type="mekf"),
                            sensors=Sensors(star_tracker_rate_hz=0.5))),
    ]
    for table, build in cases:
        with pytest.raises(ScenarioError) as toml:
            scenario_from_dict(table)
        with pytest.raises(ValueError) as python:
            build()
        assert str(toml.value) == f"<built-in>: {python.value}"
