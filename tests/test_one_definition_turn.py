"""Issue 36, turning arrays on the one set of equations: the disturbances of a turning-array run act inside the
integrator, at each stage's time and attitude and with the inertia of the current drive angle (they were held
over each control interval at their control-instant value, with the inertia of the starting drive angle)."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from flexsat import ControlLoop, RunOptions, SimulationOptions, Spacecraft, reduced_model, simulate, solve_global_modes
from flexsat.common.rotations import quat_to_matrix
from flexsat.hardware.actuators import Actuators
from flexsat.hardware.disturbances import Disturbances
from flexsat.sim.plants import InitialState
from flexsat.structure.assembly import drive_block

from .conftest import ZeroTorque

ANISOTROPIC = [100.0, 60.0, 140.0]


@pytest.fixture(scope="module")
def modes():
    sc = Spacecraft.table2().replace(hub_inertia=ANISOTROPIC, drive_angle_deg=30.0)
    return solve_global_modes(sc, 5, 3)


def _run(model, t_final, rate_hz, drive_deg_s, disturbances, initial=None, integrator="DOP853"):
    return simulate(model, ZeroTorque(), None, RunOptions(
        simulation=SimulationOptions(t_final=t_final, integrator=integrator, rtol=1e-11, atol=1e-13),
        loop=ControlLoop(rate_hz=rate_hz), initial=initial or InitialState(),
        actuators=Actuators(array_drive_rate_deg_s=drive_deg_s), disturbances=disturbances))


def _angle_deg(q1, q2):
    """The rotation angle between two scalar-last attitude quaternions, deg."""
    return float(np.degrees(np.linalg.norm(Rotation.from_matrix(quat_to_matrix(q1).T @ quat_to_matrix(q2))
                                           .as_rotvec())))


def test_a_10_hz_sinusoid_acts_on_a_turning_array_run_at_10_hz(modes):
    """A 0.5 N m, 10 Hz torque about y on a 10 Hz loop: sampled at the control instants it is sin(2 pi k) = 0 and
    vanished from the turning-array run. Acting inside the integrator it turns the spacecraft as on still arrays
    (its integral (1 - cos 2 pi f t) / (2 pi f) drifts the attitude by A t / (I 2 pi f), ~0.003 deg in 10 s)."""
    model = reduced_model(modes, 4)
    sine = Disturbances(sinusoid_amplitude=(0.0, 0.5, 0.0), sinusoid_frequency_hz=10.0)

    def effect(drive):
        with_it, without = (_run(model, 10.0, 10.0, drive, d) for d in (sine, Disturbances()))
        return np.array([_angle_deg(a, b) for a, b in zip(with_it.quaternion, without.quaternion, strict=True)])

    turning, still = effect(0.06), effect(0.0)
    assert still[-1] > 2e-3  # the sinusoid's drift on still arrays (the nonlinear plant's effectors)
    assert turning[-1] > 2e-3, "the 10 Hz sinusoid vanished from the turning-array run"
    assert np.abs(turning - still).max() < 0.02 * still[-1]  # the arrays turn 0.6 deg in 10 s


def _rigid_turning_reference(modes, rate, t_final, initial, orbit_rate):
    """The attitude (3x3, body to reference) at t_final of the rigid spacecraft with its arrays turning at
    ``rate`` (rad/s) under the gravity gradient, integrated here on its own: the hub and the panels' rigid mass
    matrices M(beta) = M_hub + sum_i B(beta_i) P_i B(beta_i)', the body momenta m = [p, h] = M(beta) nu +
    sum_i B P_i B' [0, 0, 0, beta', 0, 0] as states (so dM/dt is never formed), m' = [-omega x p,
    T - omega x h - V x p], R' = R [omega]x, and T = 3 n^2 c x (I(beta) c) at every evaluation with the inertia
    I(beta) about the centre of mass of M(beta) now (DOP853 at rtol 1e-12)."""
    mats = modes.matrices
    beta0 = np.array(mats.drive_angles[: len(mats.panel_rigid)])
    spin = np.zeros(6)
    spin[3] = rate

    def panels(beta):
        return [drive_block(b) @ p @ drive_block(b).T for b, p in zip(beta, mats.panel_rigid, strict=True)]

    def rhs(t, y):
        rot, m = y[:9].reshape(3, 3), y[9:]
        parts = panels(beta0 + rate * t)
        mass = mats.hub_mass + sum(parts)
        nu = np.linalg.solve(mass, m - sum(p @ spin for p in parts))
        v, w = nu[:3], nu[3:]
        inertia = mass[3:, 3:] - mass[3:, :3] @ np.linalg.solve(mass[:3, :3], mass[:3, 3:])
        c = rot.T @ np.array([-math.sin(orbit_rate * t), 0.0, math.cos(orbit_rate * t)])
        torque = 3.0 * orbit_rate**2 * np.cross(c, inertia @ c)
        wx = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
        h_rate = torque - np.cross(w, m[3:]) - np.cross(v, m[:3])
        return np.concatenate([(rot @ wx).ravel(), -np.cross(w, m[:3]), h_rate])

    m0 = sum(p @ spin for p in panels(beta0))
    y0 = np.concatenate([quat_to_matrix(initial.quaternion).ravel(), m0])
    sol = solve_ivp(rhs, (0.0, t_final), y0, method="DOP853", rtol=1e-12, atol=1e-14)
    assert sol.success
    return sol.y[:9, -1].reshape(3, 3)


@pytest.mark.parametrize("drive_deg_s", [0.0, 0.5])
def test_gravity_gradient_on_turning_rigid_arrays_matches_an_independent_integration(modes, drive_deg_s):
    """A rigid model (modes = 0: the stiff-panel limit) tumbling 300 s on a 300 km orbit from 26 deg off LVLH,
    the arrays turning 150 deg: the attitude equals the independent integration's (the torque continuous, with the
    current drive angle's inertia) to 1e-8 deg. Held per 1 s interval at its control-instant value with the
    starting angle's inertia, it was 0.38 deg off (of 4.2 deg of motion); still arrays agree to 5e-13 deg."""
    model = reduced_model(modes, 0)
    dist = Disturbances(orbit_altitude_km=300.0)
    initial = InitialState(attitude_deg=(10.0, 20.0, -15.0))
    res = _run(model, 300.0, 1.0, drive_deg_s, dist, initial)
    ref = _rigid_turning_reference(modes, math.radians(drive_deg_s), 300.0, initial, dist.orbit_rate)
    error = np.degrees(np.linalg.norm(Rotation.from_matrix(ref.T @ quat_to_matrix(res.quaternion[-1])).as_rotvec()))
    moved = _angle_deg(initial.quaternion, res.quaternion[-1])
    assert moved > 3.0
    assert error < 1e-8, f"{error:.3g} deg off the independent integration"


def test_the_turning_arrays_effector_is_the_numpy_hybrid_coordinate_equations(modes):
    """The TurningArrays effector in Equations (mass matrix, momenta, velocity forces, motor torque) against the numpy
    equations flexsat.dynamics.drive had (tests/reference_dynamics.DriveDynamics) on random states, the arrays
    turned away from their start angles, with a torque and a force on the hub."""
    from flexsat.dynamics.drive import TurningArrays
    from flexsat.dynamics.equations import Equations
    from flexsat.sim.plants import DrivePlant

    from .reference_dynamics import DriveDynamics

    model = reduced_model(modes, 4)
    rate = math.radians(3.0)
    arrays = TurningArrays.from_model(model, rate)
    eq = Equations(model, [arrays])
    ref = DriveDynamics.from_model(model, rate)
    rhs = eq.rhs()
    torque, force = np.array([0.1, -0.2, 0.3]), np.array([0.5, 0.0, -0.1])
    rhs.hold(np.array([0.0, 0.0, 0.0, 1.0]), np.concatenate([torque, force]))
    rng = np.random.default_rng(3)
    plant = DrivePlant(model, 0.1, rate)
    plant.reset(InitialState())
    for _ in range(5):
        turned = rng.normal(size=2)
        y = np.concatenate([rng.normal(size=12 + 2 * model.n_modes) * 0.05, turned])
        y_ref = np.concatenate([y[:-2], arrays.angles(turned)])
        expected = ref.rhs(0.0, y_ref, np.eye(3), torque, force)
        assert np.allclose(rhs(0.0, y), expected, rtol=1e-10, atol=1e-12)
        plant.z, plant.q, plant.t = y.copy(), np.array([0.0, 0.0, 0.0, 1.0]), 0.0
        assert np.allclose(plant.drive_torque(np.concatenate([torque, force])), ref.drive_torque(y_ref, expected),
                           rtol=1e-9, atol=1e-12)
        assert np.allclose(arrays.turned_mass(model, arrays.angles(turned)), ref.mass(arrays.angles(turned)),
                           rtol=0, atol=1e-12 * np.abs(model.mass).max())
