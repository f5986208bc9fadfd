"""One feed-forward and one inertia (issue #20): T_ff = I alpha_ref + omega x (I omega + h_w) about the
centre of mass, Euler's equation with internal momentum, in every controller and every warning."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from flexsat import Slew, Spacecraft, reduced_model, solve_global_modes
from flexsat.app.controller_types import CONTROLLERS
from flexsat.hardware.actuators import RPM, ReactionWheels
from flexsat.hardware.reaction_wheels import ReactionWheelEffector
from flexsat.model.feedforward import reference_torque
from flexsat.model.interface import ControlContext
from flexsat.model.maneuver import ReferenceSample
from flexsat.sim.plants import InitialState, NonlinearPlant

# a rigid spacecraft: stiff panels, an asymmetric hub, no kept mode
RIGID = Spacecraft.table2().replace(youngs_modulus=6.89e12, hub_inertia=[100.0, 300.0, 350.0])


@pytest.fixture(scope="module")
def rigid():
    return reduced_model(solve_global_modes(RIGID, 5, 3), 0)


@pytest.fixture(scope="module")
def single_wing():
    sc = Spacecraft.table2().replace(panels="right")
    return sc, reduced_model(solve_global_modes(sc, 7, 3), 4)


def _euler_by_hand(i, alpha, w, h):
    """I alpha + omega x (I omega + h) for a diagonal I, written out component by component."""
    ix, iy, iz = np.diag(i)
    hx, hy, hz = ix * w[0] + h[0], iy * w[1] + h[1], iz * w[2] + h[2]  # total body momentum
    return np.array([ix * alpha[0] + w[1] * hz - w[2] * hy,
                     iy * alpha[1] + w[2] * hx - w[0] * hz,
                     iz * alpha[2] + w[0] * hy - w[1] * hx])


def test_inertia_com_is_the_parallel_axis_theorem(single_wing):
    """The one inertia: I_o - m (|c|^2 E - c c^T) about the single wing's centre of mass 0.66 m off the hub
    centre, which the hub-centre inertia (M[3:6, 3:6]) is not."""
    sc, model = single_wing
    c, m = sc.center_of_mass, sc.total_mass
    by_hand = sc.inertia_tensor - m * (float(c @ c) * np.eye(3) - np.outer(c, c))
    assert np.allclose(model.inertia_com, by_hand, rtol=1e-9)
    assert c[0] == pytest.approx(0.6611, abs=1e-4)
    assert model.mass[4, 4] - model.inertia_com[1, 1] == pytest.approx(m * c[0] ** 2, rel=1e-9)
    assert model.mass[4, 4] > 1.05 * model.inertia_com[1, 1]  # 793 against 718 kg m^2


def test_reference_torque_vectorized_equals_per_sample():
    rng = np.random.default_rng(1)
    a = rng.standard_normal((3, 3))
    inertia = a @ a.T + 3 * np.eye(3)
    acc, rate, h = rng.standard_normal((5, 3)), rng.standard_normal((5, 3)), rng.standard_normal((5, 3))
    many = reference_torque(inertia, acc, rate, h)
    assert many.shape == (5, 3)
    for k in range(5):
        one = reference_torque(inertia, acc[k], rate[k], h[k])
        assert np.allclose(one, many[k], rtol=1e-14, atol=1e-14)
        assert np.allclose(one, inertia @ acc[k] + np.cross(rate[k], inertia @ rate[k] + h[k]), rtol=1e-14)


def test_wheel_feedforward_is_euler_with_internal_momentum(rigid):
    """A rigid spacecraft on three orthogonal wheels spun up to (1000, -500, 2000) rpm, turning at a
    known rate: the plant reports h_w = J Omega, and each feedback controller at zero tracking error
    commands exactly I alpha + omega x (I omega + h_w), computed here by hand."""
    from flexsat.controllers.lqr import LQR
    from flexsat.controllers.pd import RigidPD

    wheels = ReactionWheels(axes=np.eye(3), inertia=0.1, max_torque=1.0)
    speed_rpm = (1000.0, -500.0, 2000.0)
    w = np.array([0.01, 0.02, -0.005])  # rad/s
    alpha = np.array([1e-3, -2e-3, 5e-4])  # rad/s^2
    plant = NonlinearPlant(rigid, 0.1, integrator="DOP853", effectors=[ReactionWheelEffector(wheels)])
    plant.reset(InitialState(body_rate=tuple(w), wheel_speed_rpm=speed_rpm))
    meas = plant.measure(0.0)
    h = 0.1 * np.array(speed_rpm) * RPM
    assert np.allclose(meas.wheel_momentum, h, rtol=1e-14)
    inertia = rigid.inertia_com
    assert np.allclose(inertia, np.diag(np.diag(inertia)), atol=1e-9)  # principal axes: the hand formula applies
    by_hand = _euler_by_hand(inertia, alpha, w, h)
    assert abs(by_hand[2] - reference_torque(inertia, alpha, w)[2]) > 0.03  # the wheels' share is not small, N m
    ref = ReferenceSample(meas.quaternion, w, alpha)
    context = ControlContext(model=rigid, dt=0.1, torque_limit=np.full(3, 10.0), maneuver=Slew(angle_deg=0.0))
    for controller in (RigidPD(), LQR(modal_feedback="truth")):
        controller.reset(context)
        torque = controller(0.0, meas, ref).torque
        assert np.allclose(torque, by_hand, rtol=1e-12, atol=1e-15), controller.name


def test_mpc_feedforward_is_euler_with_internal_momentum(rigid):
    from flexsat.controllers.mpc import MPC

    wheels = ReactionWheels(axes=np.eye(3), inertia=0.1, max_torque=1.0)
    plant = NonlinearPlant(rigid, 0.1, integrator="DOP853", effectors=[ReactionWheelEffector(wheels)])
    w = np.array([0.003, -0.002, 0.001])
    plant.reset(InitialState(body_rate=tuple(w), wheel_speed_rpm=(1500.0, 300.0, -800.0)))
    meas = plant.measure(3.0)
    slew = Slew(axis=(1.0, 1.0, 0.0), angle_deg=20.0, duration=30.0)
    mpc = MPC(horizon=10)
    mpc.reset(ControlContext(model=rigid, dt=0.1, torque_limit=np.full(3, 10.0), maneuver=slew))
    u_ff = mpc._reference(3.0, meas)[0]
    alpha = slew.at(3.0).acceleration
    assert np.allclose(u_ff[0], _euler_by_hand(rigid.inertia_com, alpha, w, meas.wheel_momentum), rtol=1e-12)


def test_every_controller_uses_the_centre_of_mass_inertia(single_wing):
    """Walk CONTROLLERS on the single wing (hub-centre inertia 793, centre-of-mass 718 kg m^2 about y):
    each one's inertia is the centre-of-mass one, and the open loop's bang-bang torque is I_com n a."""
    sc, model = single_wing
    expected = sc.inertia_about_center_of_mass
    slew = Slew(axis=(0.0, 1.0, 0.0), angle_deg=10.0, duration=60.0)
    context = ControlContext(model=model, dt=0.1, torque_limit=np.full(3, 0.5), maneuver=slew)
    seen = set()
    for name, cls in CONTROLLERS.items():
        controller = cls()
        controller.reset(context)
        if name == "open-loop":
            torque = controller.rows[0, 2:]
            accel = 0.5 / expected[1, 1]  # the y limit binds
            assert np.allclose(torque, accel * expected @ np.array([0.0, 1.0, 0.0]), rtol=1e-9), name
        else:
            inertia = controller.inertia if hasattr(controller, "inertia") else controller.dm.inertia
            assert np.allclose(inertia, expected, rtol=1e-9), name
        seen.add(name)
    assert seen == set(CONTROLLERS)


def _warnings(sc):
    from flexsat.app.run import build_model, preflight_warnings

    return preflight_warnings(sc, build_model(sc)[1])


@pytest.fixture(scope="module")
def wheel_slew():
    """60 deg about [1, 1, 0] with 20 m panels on wheels, a z limit of 0.2 N m (a small model)."""
    from flexsat import load_scenario

    sc = load_scenario("slew_x_20m_lqr")
    wheels = load_scenario("slew_y_wheels")
    sc = dataclasses.replace(sc, model=dataclasses.replace(sc.model, mt=5, nt=3, modes=4),
                             maneuver=dataclasses.replace(sc.maneuver, axis=(1.0, 1.0, 0.0), angle_deg=60.0,
                                                          duration=300.0),
                             actuators=dataclasses.replace(wheels.actuators, wheel_inertia=0.2),
                             initial=wheels.initial)
    loop = dataclasses.replace(sc.controller.loop, torque_limit=(1.0, 1.0, 0.2))
    return dataclasses.replace(sc, controller=dataclasses.replace(sc.controller, loop=loop))


def test_no_spurious_z_warning_on_wheels(wheel_slew):
    """On ideal torque the slew needs omega x I omega about z (0.38 N m, over the 0.2 N m limit); the
    wheels carry the slew's momentum (I omega + h_w = 0), so on them it needs none: no z warning.
    A slew that is too short for y is still warned about."""
    ideal = dataclasses.replace(wheel_slew, actuators=dataclasses.replace(wheel_slew.actuators, type="torque"),
                                initial=InitialState())
    assert any("about z exceeds the 0.2 N m limit" in w for w in _warnings(ideal))
    on_wheels = _warnings(wheel_slew)
    assert not any("about z" in w and "peak reference torque" in w for w in on_wheels), on_wheels
    short = dataclasses.replace(wheel_slew, maneuver=dataclasses.replace(wheel_slew.maneuver, duration=200.0))
    text = " | ".join(_warnings(short))
    assert "about y exceeds the 1 N m limit" in text and "about z exceeds" not in text


@pytest.mark.slow
def test_wheel_slew_about_1_1_0_tracks_as_on_ideal_torque():
    """The issue's case: 60 deg about [1, 1, 0] in 300 s with 20 m panels under the LQR, on four wheels
    (J = 0.2 kg m^2, +-2000 rpm bias) and on ideal torque. With the wheels' momentum in the feed-forward
    the wheel run tracks within 2x of the ideal one (measured 0.0098 against 0.0091 deg; 0.22 deg
    before, when the feed-forward added omega_ref x I omega_ref, which the wheels' momentum cancels)."""
    from flexsat import load_scenario, run_scenario

    sc = load_scenario("slew_x_20m_lqr")
    wheels = load_scenario("slew_y_wheels")
    sc = dataclasses.replace(sc, maneuver=dataclasses.replace(sc.maneuver, axis=(1.0, 1.0, 0.0), angle_deg=60.0,
                                                              duration=300.0),
                             simulation=dataclasses.replace(sc.simulation, t_final=360.0))
    ideal = run_scenario(sc)
    on_wheels = run_scenario(dataclasses.replace(sc, actuators=dataclasses.replace(wheels.actuators,
                                                                                   wheel_inertia=0.2),
                                                 initial=wheels.initial))
    assert "peak_wheel_speed_fraction" in on_wheels.metrics.extra
    a, b = ideal.metrics.max_tracking_error_deg, on_wheels.metrics.max_tracking_error_deg
    assert 0.005 < a < 0.015  # the 0.0091 deg
    assert b < 2.0 * a, (a, b)


def test_shortest_feasible_with_stored_momentum_is_the_limit(wheel_slew):
    """Wheels with a net stored momentum H_0 (one wheel 500 rpm off the bias): the reference torque
    I alpha_ref + omega_ref x R_ref^T H_0 no longer scales as 1 / T^2, and the duration the warning
    names (bisection) is where the peak meets the limit."""
    from flexsat.app.run import _peak_torque, build_model, initial_momentum, shortest_feasible

    sc = dataclasses.replace(wheel_slew, initial=InitialState(wheel_speed_rpm=(2500.0, -2000.0, 2000.0, -2000.0)),
                             maneuver=dataclasses.replace(wheel_slew.maneuver, duration=200.0))
    inertia = build_model(sc)[1].inertia_com
    total = initial_momentum(sc, inertia)
    assert np.linalg.norm(total) > 5.0  # N m s
    limit = np.array(sc.controller.loop.torque_limit)
    best = shortest_feasible(sc.maneuver, inertia, limit, total)
    at = lambda d: _peak_torque(dataclasses.replace(sc.maneuver, duration=d), inertia, total)  # noqa: E731
    assert np.all(at(best) <= limit) and not np.all(at(best * (1 - 1e-5)) <= limit)
    assert f"{best:.4g} s" in " ".join(_warnings(sc))
    scaled = shortest_feasible(sc.maneuver, inertia, limit, np.zeros(3))  # as if H_0 = 0: the 1 / T^2 formula
    assert not np.all(at(scaled) <= limit) and best > scaled  # too short with the stored momentum
