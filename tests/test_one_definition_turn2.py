"""Issue 36, turning arrays, second step: reaction wheels fly with turning arrays (the plant takes the wheel motor
torques as inputs of the same equations), and the recorded disturbance torque of a turning-array run is the one
the integrator applied (at the control instant, with the inertia of the current drive angles)."""


import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from flexsat import ControlLoop, RunOptions, SimulationOptions, Spacecraft, reduced_model, simulate, solve_global_modes
from flexsat.common.rotations import quat_to_matrix
from flexsat.hardware.actuators import Actuators
from flexsat.hardware.disturbances import Disturbances
from flexsat.model.maneuver import Slew
from flexsat.sim.plants import InitialState
from flexsat.structure.assembly import drive_block

from .conftest import ZeroTorque

ANISOTROPIC = [100.0, 60.0, 140.0]


@pytest.fixture(scope="module")
def modes():
    sc = Spacecraft.table2().replace(hub_inertia=ANISOTROPIC, drive_angle_deg=30.0)
    return solve_global_modes(sc, 5, 3)


def _options(t_final, rate_hz, actuators, disturbances=None, initial=None, rtol=1e-11, atol=1e-13):
    return RunOptions(simulation=SimulationOptions(t_final=t_final, integrator="DOP853", rtol=rtol, atol=atol),
                      loop=ControlLoop(rate_hz=rate_hz), initial=initial or InitialState(), actuators=actuators,
                      disturbances=disturbances or Disturbances())


def test_turning_arrays_on_reaction_wheels_conserve_the_total_angular_momentum_in_free_motion(modes):
    """No control torque and no disturbance, the wheels spinning (the body tumbling slowly) while the arrays turn
    at 3 deg/s for 20 s: the drive motors' and the wheels' torques are internal, so the recorded inertial angular
    momentum (the body's, the arrays' spin and the wheels') stays what it was, to 1e-12 of it (measured 7e-16),
    while the wheels and the body exchange it (they were refused together)."""
    model = reduced_model(modes, 4)
    start = InitialState(body_rate=(0.002, -0.001, 0.003), wheel_speed_rpm=(300.0, -200.0, 100.0, 50.0))
    res = simulate(model, ZeroTorque(), None, _options(20.0, 5.0, Actuators(type="reaction_wheels",
                                                                           array_drive_rate_deg_s=3.0),
                                                       initial=start))
    h = res.angular_momentum_inertial
    assert h is not None and res.wheel_speed is not None and res.drive_angle is not None
    assert np.degrees(res.drive_angle[-1] - res.drive_angle[0]) == pytest.approx(60.0, rel=1e-9)
    size = np.linalg.norm(h[0])
    drift = np.abs(h - h[0]).max()
    assert drift < 1e-12 * size, f"total momentum drifted {drift:.3g} of {size:.3g} N m s"
    assert np.abs(res.body_rate - res.body_rate[0]).max() > 1e-4  # the body's motion is not trivially still


def _apart_deg(a, b) -> float:
    """The largest rotation angle between two runs' attitudes, deg (by the rotation vector: arccos of the
    quaternions' product is blind below 1e-6 deg)."""
    return float(np.degrees(np.linalg.norm((Rotation.from_quat(a.quaternion).inv() * Rotation.from_quat(b.quaternion))
                                           .as_rotvec(), axis=1)).max())


def test_a_controlled_slew_on_wheels_with_turning_arrays_tracks_as_on_the_ideal_torque(modes):
    """A 2 deg, 60 s LQR slew about y (0.08 N m at the peak, within the wheels' 0.25 N m), the arrays turning at
    0.5 deg/s: on reaction wheels it flies the ideal torque's attitude to 1.2e-6 deg (as on still arrays), and the
    arrays' turning changes the slew as much on wheels as on the ideal torque (1.5e-4 deg, the same to 1e-5 of it);
    the wheels take the slew's momentum (19 rad/s)."""
    from flexsat.controllers.lqr import LQR

    model = reduced_model(modes, 4)
    slew = Slew.from_degrees([0, 1, 0], 2.0, 60.0)

    def run(**actuators):
        return simulate(model, LQR(), slew, _options(70.0, 5.0, Actuators(**actuators), rtol=1e-10, atol=1e-13))

    ideal, wheels = run(array_drive_rate_deg_s=0.5), run(type="reaction_wheels", array_drive_rate_deg_s=0.5)
    still_ideal, still_wheels = run(), run(type="reaction_wheels")
    assert _apart_deg(ideal, wheels) < 1e-5, f"the wheel run is {_apart_deg(ideal, wheels):.3g} deg off the ideal's"
    turning_ideal, turning_wheels = _apart_deg(still_ideal, ideal), _apart_deg(still_wheels, wheels)
    assert turning_ideal > 1e-4  # the arrays' turning shows in the slew
    assert turning_wheels == pytest.approx(turning_ideal, rel=1e-3)
    assert wheels.metrics().max_tracking_error_deg == pytest.approx(ideal.metrics().max_tracking_error_deg, rel=0.01)
    assert np.abs(wheels.wheel_speed).max() > 10.0  # rad/s: the wheels took the slew's momentum
    assert wheels.drive_angle is not None and np.all(np.isfinite(wheels.drive_torque))


def _turned_inertia(modes, beta) -> np.ndarray:
    """The whole spacecraft's inertia about its centre of mass with the panels at the drive angles ``beta`` (rad),
    kg m^2, from the hub's and the turned panels' rigid mass matrices M = M_hub + sum_i B(beta_i) P_i B(beta_i)'
    (:func:`flexsat.structure.assembly.drive_block`): J_o - S m^-1 S'."""
    mats = modes.matrices
    mass = mats.hub_mass + sum(drive_block(b) @ p @ drive_block(b).T for b, p in zip(beta, mats.panel_rigid,
                                                                                      strict=True))
    return mass[3:, 3:] - mass[3:, :3] @ np.linalg.solve(mass[:3, :3], mass[:3, 3:])


def test_the_recorded_gravity_gradient_of_a_turning_array_run_has_the_current_drive_angles_inertia(modes):
    """The gravity gradient on a flexible spacecraft tumbling 300 s from 26 deg off LVLH, the arrays turning 150 deg:
    the recorded disturbance torque at each control instant is 3 n^2 c x (I(beta) c), recomputed here from the
    recorded attitude (c = R' nadir(t)) and the recorded drive angles (the hub's and the turned panels' mass), to
    1e-12 of its peak (measured 9e-19 N m of 2.9e-3 N m). Evaluated with the inertia of the starting drive angles it
    was 4.0e-5 N m off (1.4 % of its peak)."""
    model = reduced_model(modes, 4)
    dist = Disturbances(orbit_altitude_km=300.0)
    res = simulate(model, ZeroTorque(), None, _options(300.0, 1.0, Actuators(array_drive_rate_deg_s=0.5), dist,
                                                       InitialState(attitude_deg=(10.0, 20.0, -15.0)), rtol=1e-9,
                                                       atol=1e-12))
    assert np.allclose(_turned_inertia(modes, res.drive_angle[0]), model.inertia_com, rtol=1e-12, atol=0.0)
    n = dist.orbit_rate
    expected = []
    for t, q, beta in zip(res.t, res.quaternion, res.drive_angle, strict=True):
        c = quat_to_matrix(q).T @ np.array([-math.sin(n * t), 0.0, math.cos(n * t)])
        expected.append(3.0 * n**2 * np.cross(c, _turned_inertia(modes, beta) @ c))
    expected = np.array(expected)
    peak = np.abs(expected).max()
    assert math.degrees(res.drive_angle[-1, 0] - res.drive_angle[0, 0]) == pytest.approx(150.0, rel=1e-9)
    error = np.abs(res.disturbance_torque - expected).max()
    assert error < 1e-12 * peak, f"the recorded torque is {error:.3g} N m off (peak {peak:.3g} N m)"


def test_the_external_forces_of_a_mass_changing_effector_need_the_rigid_mass(modes):
    """Forces with the turning arrays (they change the mass: the gravity gradient's inertia) refuses to build
    without the rigid mass matrix they change, naming it; with it, the drive's angles default to beta' t."""
    from flexsat.dynamics.drive import TurningArrays
    from flexsat.dynamics.equations import Forces
    from flexsat.hardware.disturbances import GravityGradient

    model = reduced_model(modes, 4)
    arrays = TurningArrays.from_model(model, math.radians(0.5))
    gg = GravityGradient(Disturbances(orbit_altitude_km=300.0).orbit_rate, model.inertia_com)
    with pytest.raises(ValueError, match="'turning_arrays' changes the mass: give the rigid mass matrix"):
        Forces([gg, arrays], model.n_modes)
    forces = Forces([gg, arrays], model.n_modes, mass=model.mass[:6, :6])
    q = np.array([0.1, -0.2, 0.05, 1.0]) / np.linalg.norm([0.1, -0.2, 0.05, 1.0])
    assert np.array_equal(forces(100.0, q)[1], forces(100.0, q, states={arrays: arrays.state_at(100.0)})[1])
    assert not np.allclose(forces(100.0, q)[1], Forces([gg], model.n_modes)(100.0, q)[1], rtol=1e-3, atol=0.0)
