"""The equations written once (flexsat.dynamics.equations) against the independent hand-written numpy
ones (tests/reference_dynamics.py), the effectors, and the disturbances inside the integrator against
analytic and independent solutions (issue #20)."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from flexsat import ControlLoop, RunOptions, SimulationOptions, Spacecraft, reduced_model, simulate, solve_global_modes
from flexsat.common.rotations import quat_from_rotvec, quat_to_matrix, quat_to_rotvec
from flexsat.dynamics.equations import Equations
from flexsat.dynamics.layout import StateLayout
from flexsat.hardware.actuators import ReactionWheels
from flexsat.hardware.disturbances import Disturbances
from flexsat.hardware.effectors import EFFECTORS
from flexsat.hardware.reaction_wheels import ReactionWheelEffector
from flexsat.sim.plants import InitialState

from .conftest import ZeroTorque
from .reference_dynamics import NonlinearDynamics, WheelDynamics, system_momentum_energy, wheel_linear_system


@pytest.fixture(scope="module")
def model4():
    return reduced_model(solve_global_modes(Spacecraft.table2(), 7, 3), 4)


@pytest.fixture(scope="module")
def rigid():
    return reduced_model(solve_global_modes(Spacecraft.table2(), 7, 3), 0)


def _random(rng, n, scale=0.3):
    q = rng.normal(size=4)
    return rng.normal(size=n) * scale, q / np.linalg.norm(q)


def test_generated_rhs_equals_the_hand_written_reference_to_1e_12(model4):
    """The one symbolic f (casadi) and the independent numpy NonlinearDynamics.rhs agree on random
    large-angle states (|phi| up to ~1 rad), inputs and attitudes."""
    rng = np.random.default_rng(7)
    ref = NonlinearDynamics.from_model(model4)
    rhs = Equations(model4).rhs()
    for _ in range(20):
        y, q = _random(rng, model4.n_states)
        u = rng.normal(size=6)
        rhs.hold(q, u)
        a, b = rhs(0.7, y), ref.rhs(0.7, y, quat_to_matrix(q), u[:3], u[3:])
        assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max()


def test_generated_rhs_with_wheels_equals_the_hand_written_reference_to_1e_12(model4):
    """With reaction wheels (viscous and Coulomb friction, wheel speeds of tens of rad/s)."""
    rng = np.random.default_rng(8)
    wheels = ReactionWheels(viscous=1e-3, coulomb=2e-3)
    ref = WheelDynamics(model4, wheels)
    rhs = Equations(model4, [ReactionWheelEffector(wheels)]).rhs()
    for _ in range(20):
        y, q = _random(rng, model4.n_states)
        z = np.concatenate([y, rng.normal(size=4) * 30.0])
        u = rng.normal(size=10) * 0.2
        rhs.hold(q, u)
        a, b = rhs(0.0, z), ref.rhs(0.0, z, quat_to_matrix(q), u[6:], u[:3], u[3:6])
        assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max()


def test_linear_part_at_rest_is_the_reduced_state_space(model4):
    """The Jacobian of f at rest is the reduced model's (A, B) (Sect. 2.1's linear model), and with free
    wheels the free-wheel system M - J A A^T (the hand-written wheel_linear_system); no constant term."""
    a, b, c = Equations(model4).linear_part()
    a_ref, b_ref, _, _ = model4.state_space_matrices()
    assert np.allclose(a, a_ref, rtol=1e-12, atol=1e-12 * np.abs(a_ref).max()) and np.allclose(b, b_ref, atol=1e-15)
    assert not c.any()
    wheels = ReactionWheels(viscous=1e-3, coulomb=2e-3)  # friction stays in the remainder
    a, b, c = Equations(model4, [ReactionWheelEffector(wheels)]).linear_part()
    a_ref, b_ref, _ = wheel_linear_system(model4, wheels)
    assert np.allclose(a, a_ref, rtol=1e-12, atol=1e-12 * np.abs(a_ref).max())
    assert np.allclose(b, b_ref, rtol=1e-12, atol=1e-12 * np.abs(b_ref).max())


def test_constant_torque_effector_is_the_constant_term_of_the_linear_part(model4):
    torque = (0.01, -0.02, 0.03)
    eq = Equations(model4, Disturbances(torque=torque).effectors(np.eye(3)))
    a, b, c = eq.linear_part()
    assert np.allclose(c, b[:, 0:3] @ np.array(torque), atol=1e-18)


def test_momentum_and_energy_equal_the_hand_written_reference(model4):
    """H = R (h + J A Omega) + r x R p and E = T + U from the symbolic definition and from numpy."""
    rng = np.random.default_rng(9)
    wheels = ReactionWheels()
    eq = Equations(model4, [ReactionWheelEffector(wheels)])
    lay = eq.layout
    states = rng.normal(size=(5, lay.size)) * 0.2
    states[:, lay.attitude] = 0.0
    quats = np.array([_random(rng, 1)[1] for _ in range(5)])
    h, e = eq.momentum_energy(states, quats)
    h_ref, e_ref = system_momentum_energy(model4, quats, states[:, lay.position], states[:, lay.velocity],
                                          states[:, lay.body_rate], states[:, lay.modal], states[:, lay.modal_rate],
                                          wheels.axes, wheels.inertia, states[:, lay.wheel_speed])
    assert np.allclose(h, h_ref, rtol=1e-13, atol=1e-15) and np.allclose(e, e_ref, rtol=1e-13)


def test_state_layout_names_and_slices(model4):
    eq = Equations(model4, [ReactionWheelEffector(ReactionWheels())])
    lay = eq.layout
    assert lay.size == model4.n_states + 4 and lay.names[lay.find("omega_y")] == "omega_y"
    assert lay.find("omega_y") == 9 + 4 + 1 and lay.wheel_speed == slice(20, 24)
    assert lay.names[lay.wheel_speed] == tuple(f"wheel_speed_{i}" for i in range(1, 5))
    assert lay.drive_angle == slice(24, 24)
    with pytest.raises(ValueError, match="omega_q"):
        lay.find("omega_q")
    assert StateLayout(0).size == 12


def test_every_registered_effector_builds_into_the_equations(model4):
    """The registry: each class by its name, and the equations accept it."""
    assert {"reaction_wheels", "constant_torque", "sinusoidal_torque", "gravity_gradient"} <= set(EFFECTORS)
    effs = [ReactionWheelEffector(ReactionWheels()),
            *Disturbances(torque=(0.0, 0.01, 0.0), sinusoid_amplitude=(0.1, 0.0, 0.0), sinusoid_frequency_hz=1.0,
                          orbit_altitude_km=700.0).effectors(np.diag([700.0, 700.0, 1400.0]))]
    assert [type(e) for e in effs] == [EFFECTORS[e.name] for e in effs]
    eq = Equations(model4, effs)
    assert eq.n_states == model4.n_states + 4 + 2 and eq.n_inputs == 10
    rhs = eq.rhs()
    rhs.hold(np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(10))
    assert np.all(np.isfinite(rhs(1.0, np.zeros(eq.n_states))))


@pytest.mark.parametrize("frequency", [5.0, 10.0])
@pytest.mark.parametrize("integrator", ["exp-rk4", "DOP853"])
def test_sinusoid_at_and_above_half_the_loop_rate_acts_as_the_analytic_rigid_body_response(rigid, frequency,
                                                                                          integrator):
    """A 0.5 N m wheel-imbalance torque about y at 5 Hz and 10 Hz with a 10 Hz loop (sampled, it is zero
    at every control instant): the rigid body, at rest about a principal axis, turns as
    omega_y = A (1 - cos W t) / (W I_y), theta_y = A (t - sin(W t) / W) / (W I_y), W = 2 pi f
    (integral of T / I), to 1e-6 of the response's peak (held at the control instants, the torque acted
    as ~1e-13 N m)."""
    amp = 0.5
    dist = Disturbances(sinusoid_amplitude=(0.0, amp, 0.0), sinusoid_frequency_hz=frequency)
    kw = {"rtol": 1e-12, "atol": 1e-15} if integrator == "DOP853" else {}
    opts = RunOptions(simulation=SimulationOptions(t_final=2.0, integrator=integrator, **kw),
                      loop=ControlLoop(rate_hz=10.0), disturbances=dist)
    res = simulate(rigid, ZeroTorque(), None, opts)
    inertia = rigid.attitude_matrices()[0][1, 1]
    w = 2 * np.pi * frequency
    rate = amp * (1 - np.cos(w * res.t)) / (w * inertia)
    angle = amp * (res.t - np.sin(w * res.t) / w) / (w * inertia)
    peak_rate = 2 * amp / (w * inertia)
    assert np.abs(res.body_rate[:, 1] - rate).max() < 1e-6 * peak_rate
    assert np.abs(res.attitude[:, 1] - angle).max() < 1e-6 * np.abs(angle).max()
    assert np.abs(res.body_rate[:, [0, 2]]).max() < 1e-9 * peak_rate


def _gg_reference(inertia, n, q0, w0, t):
    """An independent integration of Euler's equations I w' = T - w x I w, the quaternion kinematics
    q' = q * (w, 0) / 2 and the continuous gravity-gradient torque 3 n^2 c x (I c), c = R^T (-sin nt, 0,
    cos nt), at rtol 1e-12."""
    inv = np.linalg.inv(inertia)

    def f(tt, s):
        x, y, z, qw = s[:4]
        w = s[4:]
        rot = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * qw), 2 * (x * z + y * qw)],
                        [2 * (x * y + z * qw), 1 - 2 * (x * x + z * z), 2 * (y * z - x * qw)],
                        [2 * (x * z - y * qw), 2 * (y * z + x * qw), 1 - 2 * (x * x + y * y)]])
        c = rot.T @ np.array([-np.sin(n * tt), 0.0, np.cos(n * tt)])
        torque = 3 * n * n * np.cross(c, inertia @ c)
        w_dot = inv @ (torque - np.cross(w, inertia @ w))
        qv, qs = s[:3], s[3]
        q_dot = np.concatenate([0.5 * (qs * w + np.cross(qv, w)), [-0.5 * qv @ w]])
        return np.concatenate([q_dot, w_dot])

    sol = solve_ivp(f, (t[0], t[-1]), np.concatenate([q0, w0]), method="DOP853", t_eval=t, rtol=1e-12, atol=1e-15)
    q = sol.y[:4].T
    return q / np.linalg.norm(q, axis=1, keepdims=True)


@pytest.mark.slow
@pytest.mark.parametrize("integrator", ["exp-rk4", "DOP853"])
def test_gravity_gradient_3_orbits_700km_agrees_with_an_independent_integration_to_1e_6_deg(rigid, integrator):
    """Gravity gradient on a rigid spacecraft, 700 km circular orbit, 3 orbits, librating in pitch about
    the stable LVLH attitude (the panels, x, to nadir; Wertz Eq. 17-52): flexsat (the torque inside the
    integrator, at each stage's time and attitude) agrees with an independent Euler + quaternion
    integration to 1e-6 deg of attitude (held at the control instants it was 6.5e-3 deg apart)."""
    dist = Disturbances(orbit_altitude_km=700.0)
    n = dist.orbit_rate
    inertia = rigid.attitude_matrices()[0][:3, :3]
    init = InitialState(attitude_deg=(0.0, -90.0 + 2.0, 0.0), body_rate=(0.0, -n, 0.0))
    t_final = 3 * 2 * np.pi / n
    kw = {"rtol": 1e-12, "atol": 1e-15} if integrator == "DOP853" else {}
    opts = RunOptions(simulation=SimulationOptions(t_final=t_final, integrator=integrator, **kw),
                      loop=ControlLoop(rate_hz=0.2), initial=init, disturbances=dist)
    res = simulate(rigid, ZeroTorque(), None, opts)
    ref = _gg_reference(inertia, n, init.quaternion, np.array(init.body_rate), res.t)
    apart = np.rad2deg(np.linalg.norm(quat_to_rotvec(_relative(ref, res.quaternion)), axis=1))
    lvlh = quat_from_rotvec(np.outer(-n * res.t, [0.0, 1.0, 0.0]))
    pitch = np.rad2deg(quat_to_rotvec(_relative(lvlh, res.quaternion))[:, 1]) + 90.0
    assert 1.5 < np.abs(pitch).max() < 2.5  # a libration about LVLH, not a tumble
    assert apart.max() < 1e-6


def _relative(p, q):
    """p^-1 q, row by row."""
    from flexsat.common.rotations import quat_conjugate, quat_multiply

    return quat_multiply(quat_conjugate(p), q)
