"""Actuators: the ideal hub torque, or reaction wheels in the equations of motion (``[actuators]``).

Reaction wheels. Wheel i spins about the body-fixed unit axis a_i (the columns of A, 3 x n_w)
with speed Omega_i relative to the body and rotor inertia J about its spin axis. The hub's mass
and inertia in the reduced model include the wheels as if locked; spinning them adds

    T_w = sum_i J (Omega_i^2 / 2 + Omega_i a_i . omega)

to the kinetic energy, so the angular momentum about the hub centre becomes h = h_M + J A Omega
(h_M the rows of M nu) and each rotor's axial momentum is J (Omega_i + a_i . omega). The motor
torque tau_i on rotor i (and -tau_i a_i on the hub) and the bearing friction f_i (internal too)
give, with the Boltzmann–Hamel equations of :mod:`flexsat.dynamics`,

    J (Omega_i' + a_i . omega') = tau_i - f_i,
    h' + omega x h + V x p = T_ext   (h including J A Omega),

i.e. (M - J A A^T on the omega block) nu' = [F - omega x p, T_ext - omega x h - V x p
- A (tau - f), -C eta' - K eta] and Omega' = (tau - f) / J - A^T omega'. Friction is
f_i = b Omega_i + c tanh(Omega_i / 0.01 rad/s) (viscous b, Coulomb c, smoothed so the right-hand
side stays Lipschitz; the fixed-step exp-rk4 integrator resolves a zero crossing only to its
substep, to about 1e-3 of the motion against DOP853, 3e-6 without Coulomb friction: a test).
Motors, friction and bearings are internal: with no external torque the whole system's inertial
angular momentum R h + r_o x R p is constant.

The controller's hub torque command T_c is distributed to the wheels by
:meth:`ReactionWheels.distribute`: tau = -A_s^+ T_c (minimum norm over the wheels that may still
deliver torque), scaled down uniformly when a wheel would exceed ``max_torque``; a wheel at
``max_speed_rpm`` delivers no torque that would spin it faster (checked at each control instant,
the command then held for the interval).

>>> import numpy as np
>>> rw = ReactionWheels()  # a four-wheel pyramid
>>> tau = rw.distribute(np.array([0.0, 0.1, 0.0]), np.zeros(4))
>>> np.round(-rw.axes @ tau, 12).tolist()
[0.0, 0.1, 0.0]
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .dynamics import bortz_rate, generalized_forces, rotate_by_rotvec
from .params import ParameterError, non_negative, param, positive, validate
from .reduced import ReducedModel

__all__ = ["Actuators", "ReactionWheels", "WheelDynamics", "pyramid_axes", "ACTUATOR_TYPES"]

#: ``[actuators] type`` names.
ACTUATOR_TYPES = ("torque", "reaction_wheels")
#: Speed scale of the smoothed Coulomb friction, rad/s.
COULOMB_SMOOTHING = 0.01
RPM = 2.0 * math.pi / 60.0


def pyramid_axes(elevation_deg: float = 54.7356) -> tuple[tuple[float, float, float], ...]:
    """Four spin axes on a pyramid about body z: a_i = (cos e cos az_i, cos e sin az_i, sin e),
    az_i = 45, 135, 225, 315 deg; the default elevation (arctan sqrt 2) gives equal authority on
    the three axes.

    Parameters
    ----------
    elevation_deg : float
        Elevation of each axis above the body x-y plane, deg.
    """
    e = math.radians(elevation_deg)
    return tuple((math.cos(e) * math.cos(math.radians(az)), math.cos(e) * math.sin(math.radians(az)), math.sin(e))
                 for az in (45.0, 135.0, 225.0, 315.0))


def _axes(value) -> str | None:
    a = np.array(value, dtype=float)
    if a.ndim != 2 or a.shape[1] != 3 or a.shape[0] < 3:
        return "must be a list of at least three [x, y, z] spin axes"
    if np.any(np.abs(np.linalg.norm(a, axis=1) - 1.0) > 1e-6):
        return "each spin axis must be a unit vector (|a| = 1)"
    if np.linalg.matrix_rank(a, tol=1e-6) < 3:
        return "the spin axes must span the three body axes"
    return None


@dataclass(frozen=True)
class Actuators:
    """How the command reaches the hub: the ``[actuators]`` section.

    Parameters
    ----------
    type : str
        "torque" (the command is applied to the hub as is) or "reaction_wheels".
    axes : tuple of (x, y, z)
        Wheel spin axes, body axes, unit vectors (default: a four-wheel pyramid, :func:`pyramid_axes`).
    wheel_inertia : float
        Rotor inertia about its spin axis, kg m^2.
    max_torque : float
        Motor torque limit of each wheel, N m.
    max_speed_rpm : float
        Wheel speed limit, rpm.
    viscous_friction : float
        Bearing viscous friction coefficient, N m s/rad.
    coulomb_friction : float
        Bearing Coulomb friction torque, N m.
    array_drive_rate_deg_s : float
        Solar-array drive rate beta' of both panels about the body x axis, deg/s (sun tracking: one
        turn per orbit, 360 / T_orbit, about 0.06 deg/s in low orbit); each panel starts at its
        ``[spacecraft]`` drive angle. 0: the arrays hold still. A nonzero rate runs the turning-array
        equations of :mod:`flexsat.drive`.
    """

    type: str = param("torque", "", "actuator model", choices=ACTUATOR_TYPES)
    axes: tuple[tuple[float, float, float], ...] = param(pyramid_axes(), "-", "wheel spin axes, body", _axes)
    wheel_inertia: float = param(0.05, "kg m^2", "rotor inertia about its spin axis", positive)
    max_torque: float = param(0.25, "N m", "motor torque limit per wheel", positive)
    max_speed_rpm: float = param(6000.0, "rpm", "wheel speed limit", positive)
    viscous_friction: float = param(0.0, "N m s/rad", "bearing viscous friction", non_negative)
    coulomb_friction: float = param(0.0, "N m", "bearing Coulomb friction", non_negative)
    array_drive_rate_deg_s: float = param(0.0, "deg/s", "solar-array drive rate of both panels about x",
                                          lambda v: None if math.isfinite(v) and abs(v) <= 10.0 else
                                          "must be a finite rate in [-10, 10] deg/s")

    def __post_init__(self) -> None:
        validate(self)

    @property
    def wheels(self) -> ReactionWheels | None:
        """The wheel set, or None for the ideal torque actuator."""
        if self.type != "reaction_wheels":
            return None
        return ReactionWheels(np.array(self.axes, dtype=float).T, self.wheel_inertia, self.max_torque,
                              self.max_speed_rpm * RPM, self.viscous_friction, self.coulomb_friction)


@dataclass(frozen=True)
class ReactionWheels:
    """A wheel set in SI units (see the module docstring).

    Parameters
    ----------
    axes : ndarray, shape (3, n_w)
        Spin axes, body axes, unit columns (A).
    inertia : float
        J, kg m^2.
    max_torque : float
        Per-wheel motor torque limit, N m.
    max_speed : float
        Per-wheel speed limit, rad/s.
    viscous, coulomb : float
        Friction b (N m s/rad) and c (N m).
    """

    axes: np.ndarray = field(default_factory=lambda: np.array(pyramid_axes()).T)
    inertia: float = 0.05
    max_torque: float = 0.25
    max_speed: float = 6000.0 * RPM
    viscous: float = 0.0
    coulomb: float = 0.0

    @property
    def count(self) -> int:
        """n_w."""
        return self.axes.shape[1]

    def authority(self) -> tuple[np.ndarray, np.ndarray]:
        """The largest torque (N m) and momentum (N m s) the set can deliver about each body axis
        with the minimum-norm distribution: max_torque / max|A^+ e_i| and J max_speed / max|A^+ e_i|.

        Returns
        -------
        torque, momentum : ndarray, shape (3,)
        """
        share = np.abs(np.linalg.pinv(self.axes)).max(axis=0)  # max_i |(A^+ e_j)_i| per axis j
        return self.max_torque / share, self.inertia * self.max_speed / share

    def friction(self, speed: np.ndarray) -> np.ndarray:
        """f = b Omega + c tanh(Omega / 0.01 rad/s), N m, per wheel.

        Parameters
        ----------
        speed : ndarray, shape (n_w,)
            rad/s, relative to the body.
        """
        return self.viscous * speed + self.coulomb * np.tanh(speed / COULOMB_SMOOTHING)

    def distribute(self, command: np.ndarray, speed: np.ndarray) -> np.ndarray:
        """Motor torques tau (N m, per wheel) whose reaction -A tau is the hub torque ``command``.

        Minimum norm over the wheels free to act (a wheel at its speed limit takes no torque that
        would spin it faster), then scaled uniformly so no wheel exceeds ``max_torque`` (the
        direction of the delivered torque is kept).

        Parameters
        ----------
        command : ndarray, shape (3,)
            Hub torque, N m, body axes.
        speed : ndarray, shape (n_w,)
            Wheel speeds, rad/s.
        """
        free = np.ones(self.count, dtype=bool)
        tau = np.zeros(self.count)
        for _ in range(self.count):
            tau[:] = 0.0
            if np.any(free):
                tau[free] = -np.linalg.pinv(self.axes[:, free]) @ command
            blocked = free & (np.abs(speed) >= self.max_speed) & (tau * speed > 0)
            if not np.any(blocked):
                break
            free &= ~blocked
        peak = float(np.max(np.abs(tau))) if tau.size else 0.0
        if peak > self.max_torque:
            tau *= self.max_torque / peak
        return tau


class WheelDynamics:
    """Right-hand side of the large-angle model with reaction wheels, for one control interval.

    State [y, Omega]: y in the layout of :class:`flexsat.dynamics.NonlinearDynamics`
    ([r_o, phi, eta, V, omega, eta']) and the wheel speeds Omega (rad/s, relative to the body).

    Parameters
    ----------
    model : ReducedModel
    wheels : ReactionWheels
    """

    def __init__(self, model: ReducedModel, wheels: ReactionWheels) -> None:
        self.n = model.n_modes
        self.wheels = wheels
        self.mass = model.mass
        free = model.mass.copy()
        free[3:6, 3:6] -= wheels.inertia * wheels.axes @ wheels.axes.T
        if np.min(np.linalg.eigvalsh(0.5 * (free + free.T))) <= 0.0:
            raise ParameterError("wheel_inertia", wheels.inertia, "too large: the hub with free wheels has no "
                                 "positive inertia left (J A A^T must stay below the hub's inertia)")
        self.free_inv = np.linalg.inv(free)
        self.stiffness = np.diag(model.stiffness)[6:].copy()
        self.damping = np.diag(model.damping_matrix)[6:].copy()

    def rhs(self, t: float, z: np.ndarray, rot_start: np.ndarray, motor: np.ndarray, torque: np.ndarray,
            force: np.ndarray) -> np.ndarray:
        """d[y, Omega]/dt with the motor torques (N m per wheel), the external torque (N m) and force
        (N, body axes) held; ``rot_start`` is R_k (3 x 3).

        Parameters
        ----------
        t : float
            s (autonomous).
        z : ndarray, shape (12 + 2 N + n_w,)
        rot_start : ndarray, shape (3, 3)
        motor : ndarray, shape (n_w,)
        torque, force : ndarray, shape (3,)
        """
        n, w = self.n, self.wheels
        y, speed = z[: 12 + 2 * n], z[12 + 2 * n :]
        nu = y[6 + n :]
        pm = self.mass[:6] @ nu
        pm[3:] += w.inertia * (w.axes @ speed)  # h = h_M + J A Omega
        net = motor - w.friction(speed)
        gen = generalized_forces(nu, pm, torque - w.axes @ net, force,
                                 -self.damping * nu[6:] - self.stiffness * y[6 : 6 + n])
        out = np.empty_like(z)
        acc = self.free_inv @ gen
        out[6 + n : 12 + 2 * n] = acc
        out[6 : 6 + n] = nu[6:]
        out[3:6] = bortz_rate(y[3:6], nu[3:6])
        out[0:3] = rot_start @ rotate_by_rotvec(y[3:6], nu[:3])
        out[12 + 2 * n :] = net / w.inertia - w.axes.T @ acc[3:6]
        return out
