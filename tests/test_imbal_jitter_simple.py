"""Issue 38, wheel imbalance: ``[actuators] static_imbalance_kg_m`` and ``dynamic_imbalance_kg_m2`` as Basilisk's
``reactionWheelStateEffector`` models them in ``JitterSimple`` (F = U_s Omega^2 w2, T = r x F + U_d Omega^2 w2,
w2 = cos(theta) w2_0 + sin(theta) w3_0, theta' = Omega; the transverse axes of simIncludeRW ``create``), checked
against the closed-form response of a free rigid hub on both integrators (the compiled exp-rk4 stepper, in the
Python and the compiled loop, and DOP853), against the momentum statement of that model, and balanced wheels
against the balanced run.

The closed form: with wheels at a constant speed (no motor torque, no friction) the equations linearized in the
imbalance are M_f nu' = Q(t) + G nu, M_f the rigid mass matrix about the hub centre less J A A^T on the omega
block (the free rotors), G nu = H x omega the spinning wheel's gyroscopic torque (H = J Omega a), Q(t) =
Re(Q^ e^{i Omega t}) with Q^ = [U_s Omega^2 c; r x U_s Omega^2 c + U_d Omega^2 c], c = w2_0 - i w3_0. From rest,
nu(t) = Re(nu^ e^{i Omega t}) + expm(A t) (-Re nu^), A = M_f^-1 G, nu^ = (i Omega - A)^-1 M_f^-1 Q^. What is left
out is second order in the imbalance (omega x M omega, the wheel speeds' change)."""

import numpy as np
import pytest
import scipy.linalg

from flexsat import ControlLoop, RunOptions, SimulationOptions, Spacecraft, reduced_model, simulate, solve_global_modes
from flexsat.common.params import ParameterError
from flexsat.common.rotations import quat_to_matrix
from flexsat.hardware.actuators import Actuators
from flexsat.hardware.reaction_wheels import ReactionWheelEffector, transverse_axes
from flexsat.sim.plants import InitialState

RPM = 2 * np.pi / 60
SPEED_RPM = 2870.0  # not a multiple of 600 rpm: the 10 Hz samples see every phase of the wheel
J = 0.05  # kg m^2
ORTHOGONAL = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
LOOPS = [("exp-rk4", "never", "python"), ("exp-rk4", "always", "compiled"), ("DOP853", "auto", "python")]
#: Of the amplitude: exp-rk4's RK4 on the forcing at h Omega <= H_FORCING = 0.5 (measured 4.1e-5, the same at
#: U_d = 1e-5: the method's), DOP853's the second-order terms left out of the closed form (4.8e-6, 4.8e-7 at 1e-5).
TOLERANCE = {"exp-rk4": 1e-4, "DOP853": 1e-5}


def _quiet():
    from flexsat.app.controller_types import CONTROLLERS

    return CONTROLLERS["open-loop"](torque_profile=((0.0, 0.001, 0.0, 0.0, 0.0),))


@pytest.fixture(scope="module")
def rigid():
    return reduced_model(solve_global_modes(Spacecraft.table2(), 7, 3), 0)


def _run(model, actuators, wheel, integrator="exp-rk4", compile="never", t_final=2.0):
    speeds = [0.0, 0.0, 0.0]
    speeds[wheel] = SPEED_RPM
    opts = RunOptions(simulation=SimulationOptions(t_final=t_final, method="nonlinear", integrator=integrator,
                                                   compile=compile),
                      loop=ControlLoop(rate_hz=10.0), actuators=actuators,
                      initial=InitialState(wheel_speed_rpm=tuple(speeds)))
    return simulate(model, _quiet(), None, opts)


def _closed_form(model, t, axis, w2_0, w3_0, u_s=0.0, u_d=0.0, r=(0.0, 0.0, 0.0)):
    """nu(t) = [V, omega] of the module docstring's linear closed form, shape (n, 6)."""
    w = SPEED_RPM * RPM
    m = model.mass.copy()
    m[3:6, 3:6] -= J * np.eye(3)  # A = I: the three orthogonal free rotors
    h = J * w * np.asarray(axis, dtype=float)
    g = np.zeros((6, 6))
    g[3:6, 3:6] = np.array([[0.0, -h[2], h[1]], [h[2], 0.0, -h[0]], [-h[1], h[0], 0.0]])  # [H]x
    c = np.asarray(w2_0, dtype=float) - 1j * np.asarray(w3_0, dtype=float)
    force = u_s * w * w * c
    q = np.concatenate([force, np.cross(r, force) + u_d * w * w * c])
    a = np.linalg.solve(m, g)
    nu = np.linalg.solve(1j * w * np.eye(6) - a, np.linalg.solve(m, q))
    particular = np.real(nu[None, :] * np.exp(1j * w * t)[:, None])
    homogeneous = np.array([scipy.linalg.expm(a * tk) @ -np.real(nu) for tk in t])
    return particular + homogeneous, nu


def test_transverse_axes_follow_basilisks_sim_include_rw():
    """simIncludeRW ``create``: w2_0 = a x e_x / |a x e_x|, or a x e_y when |a x e_x| < 0.01; w3_0 = a x w2_0."""
    a = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.6, 0.0, 0.8]]).T
    w2, w3 = transverse_axes(a)
    assert np.allclose(w2[:, 0], [0, 1, 0]) and np.allclose(w3[:, 0], [-1, 0, 0])  # z x x = y, z x y = -x
    assert np.allclose(w2[:, 1], [0, 0, 1]) and np.allclose(w3[:, 1], [0, -1, 0])  # x x x = 0: x x y = z
    assert np.allclose(w2[:, 2], [0, 1, 0]) and np.allclose(w3[:, 2], np.cross(a[:, 2], [0, 1, 0]))


@pytest.mark.parametrize("integrator, compile, loop", LOOPS, ids=[f"{i}-{lp}" for i, _, lp in LOOPS])
def test_dynamic_imbalance_rate_of_a_free_rigid_hub_is_the_closed_form(rigid, integrator, compile, loop):
    """A wheel about z at 2870 rpm with U_d = 1e-4 kg m^2: the body rate is the closed form to ``TOLERANCE`` of its
    amplitude, and that amplitude is U_d Omega / I_t (I_t the free transverse inertia about the centre of mass,
    the rotor's J out) to 1e-3, Omega far above the nutation J Omega / I_t."""
    u_d = 1e-4
    act = Actuators(type="reaction_wheels", axes=ORTHOGONAL, wheel_inertia=J, max_speed_rpm=2900.0,
                    dynamic_imbalance_kg_m2=(0.0, 0.0, u_d))
    res = _run(rigid, act, 2, integrator, compile)
    assert res.loop == loop
    expected, nu = _closed_form(rigid, res.t, (0, 0, 1), (0, 1, 0), (-1, 0, 0), u_d=u_d)
    amplitude = np.abs(nu[3:6]).max()
    assert np.abs(res.body_rate - expected[:, 3:6]).max() <= TOLERANCE[integrator] * amplitude
    assert np.abs(res.body_rate).max() > 1.5 * amplitude  # the samples see the oscillation and the drift
    m = rigid.mass
    about_cm = m[3:6, 3:6] - m[3:6, :3] @ np.linalg.solve(m[:3, :3], m[:3, 3:6]) - J * np.eye(3)
    w = SPEED_RPM * RPM
    assert abs(nu[3]) == pytest.approx(u_d * w / about_cm[0, 0], rel=1e-3)
    assert abs(nu[4]) == pytest.approx(u_d * w / about_cm[1, 1], rel=1e-3)


@pytest.mark.parametrize("integrator, compile, loop", LOOPS, ids=[f"{i}-{lp}" for i, _, lp in LOOPS])
def test_static_imbalance_force_and_moment_of_a_free_rigid_hub_are_the_closed_form(rigid, integrator, compile,
                                                                                   loop):
    """A wheel about x (a x e_x = 0: the axes from a x e_y) at r = (0.4, -0.3, 0.2) m with U_s = 2e-6 kg m: the
    force U_s Omega^2 w2 on the hub and its moment r x F give the hub velocity and the body rate of the closed
    form, each to ``TOLERANCE`` of its amplitude (measured: exp-rk4 4.4e-5 and 3.2e-5, DOP853 5.2e-6 and 2.0e-6;
    the closed form leaves out the body axes' turning under the velocity, 5e-4 at U_s = 2e-4)."""
    u_s, r = 2e-6, (0.4, -0.3, 0.2)
    act = Actuators(type="reaction_wheels", axes=ORTHOGONAL, wheel_inertia=J, max_speed_rpm=2900.0,
                    static_imbalance_kg_m=(u_s, 0.0, 0.0), wheel_positions_m=(r, (0, 0, 0), (0, 0, 0)))
    res = _run(rigid, act, 0, integrator, compile)
    assert res.loop == loop
    expected, nu = _closed_form(rigid, res.t, (1, 0, 0), (0, 0, 1), (0, -1, 0), u_s=u_s, r=r)
    tol = TOLERANCE[integrator]
    assert np.abs(res.velocity - expected[:, :3]).max() <= tol * np.abs(nu[:3]).max()
    assert np.abs(res.body_rate - expected[:, 3:6]).max() <= tol * np.abs(nu[3:6]).max()
    assert np.abs(res.velocity).max() > 0.5 * np.abs(nu[:3]).max() and np.abs(nu[3:6]).max() > 1e-8


@pytest.mark.parametrize("integrator, compile", [("exp-rk4", "never"), ("DOP853", "auto")])
def test_recorded_momentum_plus_the_imbalances_own_is_conserved_to_second_order(rigid, integrator, compile):
    """JitterSimple applies the imbalance to the hub as if external ("simplified external" in Basilisk): the
    recorded momentum (hub and balanced wheels, as Basilisk's ``updateEnergyMomContributions``) is not constant,
    it swings by minus the imbalance's own momentum, p_u = U_s Omega w3 and h_u = U_d Omega w3 + r x p_u about the
    hub centre (the offset mass's and the product of inertia's: the rotor's real imbalance is internal). Their sum
    is constant to second order in the imbalance: within 1e-2 of the swing, angular and linear."""
    u_s, u_d, r = 1e-4, 1e-4, np.array([0.4, -0.3, 0.2])
    act = Actuators(type="reaction_wheels", axes=ORTHOGONAL, wheel_inertia=J, max_speed_rpm=2900.0,
                    static_imbalance_kg_m=(0.0, 0.0, u_s), dynamic_imbalance_kg_m2=(0.0, 0.0, u_d),
                    wheel_positions_m=((0, 0, 0), (0, 0, 0), tuple(r)))
    res = _run(rigid, act, 2, integrator, compile)
    w = SPEED_RPM * RPM
    theta = w * res.t  # the wheel angle: its speed changes by O(U), so the product with p_u, h_u is O(U^2)
    w3 = -np.sin(theta)[:, None] * np.array([0.0, 1.0, 0.0]) + np.cos(theta)[:, None] * np.array([-1.0, 0.0, 0.0])
    p_u, rot = u_s * w * w3, quat_to_matrix(res.quaternion)
    h_u = u_d * w * w3 + np.cross(r, p_u)
    inertial_p = np.einsum("kij,kj->ki", rot, p_u)
    own = np.einsum("kij,kj->ki", rot, h_u) + np.cross(res.position, inertial_p)
    recorded = res.angular_momentum_inertial
    swing = np.abs(recorded - recorded[0]).max()
    assert swing > 0.5 * np.abs(h_u).max()
    total = recorded + own
    assert np.abs(total - total[0]).max() <= 1e-2 * swing
    m = rigid.mass
    p = np.einsum("kij,kj->ki", rot, np.column_stack([res.velocity, res.body_rate]) @ m[:3].T)  # R (M nu)_V
    linear_swing = np.abs(p - p[0]).max()
    assert linear_swing > 0.5 * np.abs(p_u).max()
    assert np.abs(p + inertial_p - (p + inertial_p)[0]).max() <= 1e-2 * linear_swing


def test_balanced_wheels_carry_no_angles_and_run_bit_for_bit_as_without_the_keys(rigid):
    """Zeros (or none) for both imbalances: the wheel set, the effector's states, data and tag are the balanced
    ones and the run is the run without the keys, bit for bit; with an imbalance the angles follow the speeds."""
    plain = Actuators(type="reaction_wheels", axes=ORTHOGONAL, wheel_inertia=J, max_speed_rpm=2900.0)
    zeros = Actuators(type="reaction_wheels", axes=ORTHOGONAL, wheel_inertia=J, max_speed_rpm=2900.0,
                      static_imbalance_kg_m=(0.0, 0.0, 0.0), dynamic_imbalance_kg_m2=(0.0, 0.0, 0.0))
    a, b = ReactionWheelEffector(plain.wheels), ReactionWheelEffector(zeros.wheels)
    assert not zeros.wheels.imbalanced and zeros.wheels.static_imbalance is None
    assert a.state_names() == b.state_names() == ("wheel_speed_1", "wheel_speed_2", "wheel_speed_3")
    assert a.tag() == b.tag() and b.forcing_frequency() == 0.0
    assert all(np.array_equal(x, y) for x, y in zip(a.data(), b.data(), strict=True)) and len(b.data()) == 2
    one, two = _run(rigid, plain, 2, t_final=1.0), _run(rigid, zeros, 2, t_final=1.0)
    for name in ("body_rate", "velocity", "quaternion", "wheel_speed", "angular_momentum_inertial"):
        assert np.array_equal(getattr(one, name), getattr(two, name)), name
    spun = ReactionWheelEffector(Actuators(type="reaction_wheels", axes=ORTHOGONAL,
                                           dynamic_imbalance_kg_m2=(0.0, 0.0, 1e-6)).wheels)
    from flexsat.dynamics.layout import StateLayout

    lay = StateLayout(0, [spun])
    assert lay.wheel_speed == slice(12, 15) and lay.block("wheel_angle") == slice(15, 18)
    assert lay.effector(spun) == slice(12, 18) and lay.names[15] == "wheel_angle_1"
    assert spun.forcing_frequency() == pytest.approx(6000 * RPM)


def test_imbalance_keys_are_one_per_wheel_and_resolved_by_exp_rk4(rigid):
    """A list of the wrong length is refused naming the key; a wheel speed limit whose harmonic exp-rk4 cannot
    resolve within its substeps is refused naming max_speed_rpm and the ways out."""
    with pytest.raises(ParameterError, match=r"dynamic_imbalance_kg_m2.*need 3 values"):
        Actuators(type="reaction_wheels", axes=ORTHOGONAL, dynamic_imbalance_kg_m2=(1e-6, 0.0))
    with pytest.raises(ParameterError, match=r"wheel_positions_m.*need 4 values"):
        Actuators(type="reaction_wheels", static_imbalance_kg_m=(1e-6, 0.0, 0.0, 0.0), wheel_positions_m=((0, 0, 0),))
    act = Actuators(type="reaction_wheels", axes=ORTHOGONAL, dynamic_imbalance_kg_m2=(0.0, 0.0, 1e-6))  # 6000 rpm
    with pytest.raises(ParameterError, match=r"max_speed_rpm = 6000.*126 substeps.*more than its 64"):
        _run(rigid, act, 2, t_final=0.2)
    assert _run(rigid, act, 2, "DOP853", t_final=0.2).body_rate.shape == (3, 3)


def test_an_imbalanced_wheel_slew_runs_the_same_on_the_python_and_the_compiled_loop():
    """One definition on both loops: the LQR slew on the pyramid wheels (friction, biasing) with static and dynamic
    imbalances at an offset position, the Python loop's interpreted exp-rk4 step and the compiled closed loop
    agree to rounding (1e-10 of the peak rate), and the imbalance moves the run (against the balanced one)."""
    from flexsat.app.run import run_scenario
    from flexsat.app.scenario import scenario_from_dict

    actuators = {"type": "reaction_wheels", "max_speed_rpm": 2900.0, "coulomb_friction": 1e-3,
                 "wheel_speed_bias_rpm": 2000.0, "dynamic_imbalance_kg_m2": [1e-5, 0.0, 0.0, 2e-5],
                 "static_imbalance_kg_m": [0.0, 2e-5, 0.0, 0.0],
                 "wheel_positions_m": [[0.3, 0.3, 0.2], [0.3, -0.3, 0.2], [-0.3, -0.3, 0.2], [-0.3, 0.3, 0.2]]}
    data = {"model": {"modes": 2}, "controller": {"type": "lqr"}, "maneuver": {"angle_deg": 5.0, "duration": 10.0},
            "initial": {"wheel_speed_rpm": [2000.0, -2000.0, 2000.0, -2000.0]}, "actuators": actuators}
    runs = {}
    for compile in ("never", "always"):
        data["simulation"] = {"t_final": 12.0, "compile": compile}
        runs[compile] = run_scenario(scenario_from_dict(data)).result
    python, compiled = runs["never"], runs["always"]
    assert (python.loop, compiled.loop) == ("python", "compiled")
    peak = np.abs(python.body_rate).max()
    assert np.abs(python.body_rate - compiled.body_rate).max() <= 1e-10 * peak
    assert np.abs(python.wheel_speed - compiled.wheel_speed).max() <= 1e-10 * np.abs(python.wheel_speed).max()
    balanced = {k: v for k, v in actuators.items() if "imbalance" not in k and k != "wheel_positions_m"}
    data["actuators"], data["simulation"] = balanced, {"t_final": 12.0}
    plain = run_scenario(scenario_from_dict(data)).result
    assert np.abs(plain.body_rate - compiled.body_rate).max() > 1e-3 * peak
