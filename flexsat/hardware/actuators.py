"""Actuators: the ideal hub torque, or reaction wheels in the equations of motion (``[actuators]``).

Reaction wheels. Wheel i spins about the body-fixed unit axis a_i (the columns of A, 3 x n_w)
with speed Omega_i relative to the body and rotor inertia J about its spin axis. The hub's mass
and inertia in the reduced model include the wheels as if locked; spinning them adds

    T_w = sum_i J (Omega_i^2 / 2 + Omega_i a_i . omega)

to the kinetic energy, so the angular momentum about the hub centre becomes h = h_M + J A Omega
(h_M the rows of M nu) and each rotor's axial momentum is J (Omega_i + a_i . omega). The motor
torque tau_i on rotor i (and -tau_i a_i on the hub) and the bearing friction f_i (internal too)
give, with the Boltzmann–Hamel equations of :mod:`flexsat.dynamics.equations` (the effector of
:mod:`flexsat.hardware.reaction_wheels` writes these terms, once),

    J (Omega_i' + a_i . omega') = tau_i - f_i,
    h' + omega x h + V x p = T_ext   (h including J A Omega),

i.e. (M - J A A^T on the omega block) nu' = [F - omega x p, T_ext - omega x h - V x p
- A (tau - f), -C eta' - K eta] and Omega' = (tau - f) / J - A^T omega'. Friction is
f_i = b Omega_i + c tanh(Omega_i / 0.01 rad/s) (viscous b, Coulomb c, smoothed so the right-hand
side stays Lipschitz; the fixed-step exp-rk4 integrator resolves a zero crossing only to its
substep, to about 1e-3 of the motion against DOP853, 3e-6 without Coulomb friction: a test).
Motors, friction and bearings are internal: with no external torque the whole system's inertial
angular momentum R h + r_o x R p is constant.

The controller's hub torque command T_c is distributed to the wheels by one replaceable function,
``ReactionWheels.distribution`` (:func:`minimum_norm` by default): tau = -A_s^+ T_c (minimum norm
over the wheels that may still deliver torque), scaled down uniformly when a wheel would exceed
``max_torque``; a wheel at ``max_speed_rpm`` delivers no torque that would spin it faster (checked
at each control instant, the command then held for the interval). A controller may instead command
the motor torques itself (``ControlOutput.wheel_torque``), each clipped to ``max_torque``.

Momentum management (``wheel_speed_bias_rpm`` b): the null space of A (A N = 0, N orthonormal, n_w - 3
columns) holds wheel-speed patterns that store no body momentum. On top of the distributed torque
each wheel gets the null-space torque

    tau_n = -(J / T_b) N N' (Omega - Omega_b),   Omega_b = N N' (b s),

s the signs of the first null-space vector (the first wheel's +1; for the pyramid Omega_b = b (1, -1,
1, -1)) and T_b = ``wheel_bias_time_constant_s``, scaled down so no wheel exceeds ``max_torque``. Its
reaction on the hub, -A tau_n, is zero: the body does not move, while the wheels' null-space speeds
approach the bias (with time constant T_b), away from zero speed where Coulomb friction bites.

The distribution, the biasing and the clip of a controller's motor torques are written once on an array
namespace (:mod:`flexsat.hardware.arrays`: :func:`minimum_norm_torque`, :func:`bias_torque`), for numpy
and for the compiled loop's stage (:mod:`flexsat.hardware.stages`).

>>> import numpy as np
>>> rw = ReactionWheels()  # a four-wheel pyramid
>>> tau = rw.distribute(np.array([0.0, 0.1, 0.0]), np.zeros(4))
>>> (np.round(-rw.axes @ tau, 12) + 0.0).tolist()  # + 0.0: no signed zero
[0.0, 0.1, 0.0]
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from ..common.params import ParameterError, between, magnitude, param, validate
from .arrays import NUMPY

__all__ = ["Actuators", "transport_split", "ReactionWheels", "pyramid_axes", "ACTUATOR_TYPES", "minimum_norm",
           "null_space", "zero_crossings", "PinvTable", "minimum_norm_torque", "bias_torque", "wheel_momentum"]

#: ``[actuators] type`` names.
ACTUATOR_TYPES = ("torque", "reaction_wheels")
#: Speed scale of the smoothed Coulomb friction, rad/s.
COULOMB_SMOOTHING = 0.01
RPM = 2.0 * math.pi / 60.0


#: A transport delay within this many control intervals of a whole number of them is that number (0.3 s / 0.1 s
#: is 2.9999999999999996 in floats: three whole intervals, not two and a split one).
WHOLE_INTERVALS_TOL = 1e-9


def transport_split(delay_s: float, dt: float) -> tuple[int, float]:
    """tau = (d + f) dt: the whole control intervals d and the fraction f (0 <= f < 1) of a transport delay
    tau (``[actuators] transport_delay_s``), f snapped to 0 within ``WHOLE_INTERVALS_TOL``.

    Parameters
    ----------
    delay_s : float
        tau, s (>= 0).
    dt : float
        Control interval, s.

    >>> transport_split(0.3, 0.1), transport_split(0.25, 0.1)[0]
    ((3, 0.0), 2)
    """
    steps = float(delay_s) / float(dt)
    whole = round(steps)
    if abs(steps - whole) <= WHOLE_INTERVALS_TOL:
        return int(whole), 0.0
    return int(steps // 1), float(steps - steps // 1)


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
    wheel_speed_bias_rpm : float, optional
        Drive the wheels' null-space speeds toward this bias, rpm (see the module docstring).
    wheel_bias_time_constant_s : float
        T_b, the biasing's time constant, s.
    array_drive_rate_deg_s : float
        Solar-array drive rate beta' of both panels about the body x axis, deg/s (sun tracking: one
        turn per orbit, 360 / T_orbit, about 0.06 deg/s in low orbit); each panel starts at its
        ``[spacecraft]`` drive angle. 0: the arrays hold still. A nonzero rate adds the turning arrays'
        effector (:class:`flexsat.dynamics.drive.TurningArrays`) to the equations of motion.
    static_imbalance_kg_m : tuple of float, optional
        U_s, each wheel's static imbalance (rotor mass times its centre-of-mass offset from the spin axis), kg m,
        one per wheel (None: balanced): the force U_s Omega^2 rotating in the wheel's plane at the wheel angle
        (Basilisk's ``JitterSimple``; :mod:`flexsat.hardware.reaction_wheels`).
    dynamic_imbalance_kg_m2 : tuple of float, optional
        U_d, each wheel's dynamic imbalance (the rotor's product of inertia between its spin axis and a transverse
        axis), kg m^2, one per wheel (None: balanced): the torque U_d Omega^2 rotating in the wheel's plane.
    wheel_positions_m : tuple of (x, y, z), optional
        Each wheel's centre relative to the hub centre, body axes, m (None: every wheel at the hub centre, so the
        static imbalance's force has no moment arm): the static imbalance's torque r_i x F_i.
    transport_delay_s : float
        tau, an unmodelled transport delay the plant (the truth) applies to every command, s (>= 0, any value,
        not only whole control intervals): the command issued at t_k reaches the hub torque, or the wheels'
        motors, at t_k + tau. The controller's design does not know it (its known computation delay is
        ``[controller] delay_steps``). With tau = (d + f) dt, 0 <= f < 1, the actuators' queue holds the d
        whole intervals and the plant holds the previous interval's input over [t_k, t_k + f dt).
    """

    type: str = param("torque", "", "actuator model", choices=ACTUATOR_TYPES)
    axes: tuple[tuple[float, float, float], ...] = param(pyramid_axes(), "-", "wheel spin axes, body",
                                                        between(-1, 1, also=_axes))
    wheel_inertia: float = param(0.05, "kg m^2", "rotor inertia about its spin axis",
                                 between(1e-5, 10))
    max_torque: float = param(0.25, "N m", "motor torque limit per wheel", between(1e-5, 10))
    max_speed_rpm: float = param(6000.0, "rpm", "wheel speed limit", between(10, 1e5))
    viscous_friction: float = param(0.0, "N m s/rad", "bearing viscous friction", between(0, 1))
    coulomb_friction: float = param(0.0, "N m", "bearing Coulomb friction", between(0, 1))
    wheel_speed_bias_rpm: float | None = param(None, "rpm", "drive the null-space wheel speeds toward this bias "
                                               "(no body torque)", magnitude(1e5))
    wheel_bias_time_constant_s: float = param(60.0, "s", "time constant of the null-space biasing",
                                              between(1e-3, 1e6))
    array_drive_rate_deg_s: float = param(0.0, "deg/s", "solar-array drive rate of both panels about x",
                                          magnitude(10.0))
    transport_delay_s: float = param(0.0, "s", "unmodelled transport delay of every command, applied by the plant "
                                     "(unknown to the controller's design)", between(0, 60))
    static_imbalance_kg_m: tuple[float, ...] | None = param(None, "kg m", "static imbalance of each wheel (force "
                                                            "U_s Omega^2 in the wheel's plane), one per wheel",
                                                            between(0, 1e-2))
    dynamic_imbalance_kg_m2: tuple[float, ...] | None = param(None, "kg m^2", "dynamic imbalance of each wheel "
                                                              "(torque U_d Omega^2 in the wheel's plane), one per "
                                                              "wheel", between(0, 1e-2))
    wheel_positions_m: tuple[tuple[float, float, float], ...] | None = param(
        None, "m", "each wheel's centre from the hub centre, body axes (the static imbalance's moment arm; none: "
        "at the hub centre)", magnitude(100))

    def __post_init__(self) -> None:
        validate(self)
        for key in ("static_imbalance_kg_m", "dynamic_imbalance_kg_m2", "wheel_positions_m"):
            value = getattr(self, key)  # on the torque actuator: has no effect (the effector's inactive rule)
            if self.type == "reaction_wheels" and value is not None and len(value) != len(self.axes):
                raise ParameterError(key, value, f"need {len(self.axes)} values (one per wheel of axes)")
        if self.wheel_positions_m is not None and np.shape(self.wheel_positions_m)[1:] != (3,):
            raise ParameterError("wheel_positions_m", self.wheel_positions_m, "must be a list of [x, y, z], m")
        if self.wheel_speed_bias_rpm is not None and abs(self.wheel_speed_bias_rpm) >= self.max_speed_rpm:
            raise ParameterError("wheel_speed_bias_rpm", self.wheel_speed_bias_rpm,
                                 f"must be below max_speed_rpm ({self.max_speed_rpm:g}) in magnitude")

    @property
    def wheels(self) -> ReactionWheels | None:
        """The wheel set, or None for the ideal torque actuator."""
        if self.type != "reaction_wheels":
            return None
        axes = np.array(self.axes, dtype=float).T
        if self.wheel_speed_bias_rpm is not None and axes.shape[1] <= 3:
            raise ParameterError("wheel_speed_bias_rpm", self.wheel_speed_bias_rpm,
                                 f"needs more than three wheels (a null space); the set has {axes.shape[1]}")
        return ReactionWheels(axes, self.wheel_inertia, self.max_torque, self.max_speed_rpm * RPM,
                              self.viscous_friction, self.coulomb_friction,
                              None if self.wheel_speed_bias_rpm is None else self.wheel_speed_bias_rpm * RPM,
                              self.wheel_bias_time_constant_s, **self._imbalance(axes.shape[1]))

    def _imbalance(self, count: int) -> dict:
        """The wheel set's imbalance fields (:class:`ReactionWheels`) from the keys: none while both are zero."""
        static = np.zeros(count) if self.static_imbalance_kg_m is None else np.array(self.static_imbalance_kg_m)
        dynamic = np.zeros(count) if self.dynamic_imbalance_kg_m2 is None else np.array(self.dynamic_imbalance_kg_m2)
        if not (static.any() or dynamic.any()):
            return {}
        positions = np.zeros((3, count)) if self.wheel_positions_m is None else \
            np.array(self.wheel_positions_m, dtype=float).T
        return {"static_imbalance": static, "dynamic_imbalance": dynamic, "positions": positions}


def bearing_friction(speed, viscous, coulomb, smoothing, tanh=np.tanh):
    """f = b Omega + c tanh(Omega / s), N m per wheel (the module docstring): the one formula, on numpy
    arrays or, with ``tanh=casadi.tanh``, on the wheel effector's symbols.

    Parameters
    ----------
    speed : ndarray or SX, shape (n_w,)
        Omega, rad/s, relative to the body.
    viscous, coulomb : float or SX
        b (N m s/rad) and c (N m).
    smoothing : float or SX
        s, rad/s.
    tanh : callable
        The hyperbolic tangent of the array kind.
    """
    return viscous * speed + coulomb * tanh(speed / smoothing)


def null_space(axes: np.ndarray) -> np.ndarray:
    """N, orthonormal columns with A N = 0, shape (n_w, n_w - rank A).

    Parameters
    ----------
    axes : ndarray, shape (3, n_w)
    """
    import scipy.linalg

    return scipy.linalg.null_space(axes)


class PinvTable:
    """A_f^+ for a set of free wheels, scattered into the free rows (zero rows for the others), shape
    (n_w, 3); indexed by the free set's mask sum_i free_i 2^i (bit i: wheel i free), computed on first use.

    Parameters
    ----------
    axes : ndarray, shape (3, n_w)
    """

    def __init__(self, axes: np.ndarray) -> None:
        self.axes = np.asarray(axes, dtype=float)
        self.count = self.axes.shape[1]
        self._known: dict[int, np.ndarray] = {}

    def __len__(self) -> int:
        return 2**self.count

    def __getitem__(self, mask: int) -> np.ndarray:
        if mask not in self._known:
            free = np.array([(mask >> i) & 1 for i in range(self.count)], dtype=bool)
            entry = np.zeros((self.count, 3))
            if np.any(free):
                entry[free] = np.linalg.pinv(self.axes[:, free])
            self._known[mask] = entry
        return self._known[mask]

    def all(self) -> list[np.ndarray]:
        """Every entry, mask 0 to 2^n_w - 1."""
        return [self[m] for m in range(len(self))]


def wheel_momentum(ops, axes, inertia, speed):
    """h_w = J A Omega, N m s, body axes (the tachometers), on an array namespace (:mod:`flexsat.hardware.arrays`).

    Parameters
    ----------
    ops : namespace
    axes : matrix (3, n_w)
    inertia : scalar
        J, kg m^2.
    speed : vector (n_w,)
        rad/s.
    """
    return inertia * ops.mtimes(axes, speed)


def minimum_norm_torque(ops, table, command, speed, max_speed, max_torque, count: int):
    """The minimum-norm distribution (:func:`minimum_norm`) on an array namespace: tau = -A_f^+ T_c over the
    free wheels, a wheel at its speed limit that the torque would spin faster blocked and the rest
    redistributed (at most n_w rounds), then tau scaled by max_torque / max|tau| when that is below 1.

    Parameters
    ----------
    ops : namespace
        :data:`flexsat.hardware.arrays.NUMPY` or :func:`~flexsat.hardware.arrays.casadi_arrays`.
    table : sequence of matrix (n_w, 3)
        :class:`PinvTable` (A_f^+ per free set; or its entries as symbols).
    command : vector (3,)
        T_c, N m.
    speed : vector (n_w,)
        Omega, rad/s.
    max_speed, max_torque : scalar
        rad/s, N m.
    count : int
        n_w.
    """
    free = ops.vec([1.0] * count)
    tau = None
    for _ in range(count):
        flags = ops.elements(free)
        tau = -ops.mtimes(ops.pick(table, sum(flags[i] * 2**i for i in range(count))), command)
        blocked = free * ops.flag(ops.abs(speed) >= max_speed) * ops.flag(tau * speed > 0)
        if ops.settled(blocked):
            break
        free = free * (1.0 - blocked)
    peak = ops.vmax(ops.abs(tau))
    # both branches are evaluated (casadi builds both): the divisor is peak wherever it is taken
    return ops.where(peak > max_torque, tau * (max_torque / ops.fmax(peak, max_torque)), tau)


def bias_torque(ops, tau, speed, null, target, gain, max_torque):
    """tau plus the null-space torque -(J / T_b) N N' (Omega - Omega_b), scaled to keep every wheel within
    ``max_torque`` (the module docstring), N m.

    Parameters
    ----------
    ops : namespace
    tau : vector (n_w,)
        The distributed torque, N m.
    speed : vector (n_w,)
        rad/s.
    null : matrix (n_w, n_w - 3)
        N.
    target : vector (n_w,)
        Omega_b, rad/s.
    gain : scalar
        J / T_b, kg m^2 / s.
    max_torque : scalar
        N m.
    """
    extra = -gain * ops.mtimes(null, ops.mtimes(ops.T(null), speed - target))
    room = max_torque - ops.abs(tau)
    need = ops.abs(extra)
    positive = need > 0
    scale = ops.vmin(ops.ewhere(positive, ops.emax(room, 0.0) / ops.ewhere(positive, need, 1.0), 1.0))
    return tau + ops.fmin(1.0, scale) * extra


def minimum_norm(wheels: ReactionWheels, command: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """The default distribution: motor torques tau (N m, per wheel) whose reaction -A tau is the hub
    torque ``command``, minimum norm over the wheels free to act (a wheel at its speed limit takes no
    torque that would spin it faster), then scaled uniformly so no wheel exceeds ``max_torque``
    (:func:`minimum_norm_torque` on numpy).

    Parameters
    ----------
    wheels : ReactionWheels
    command : ndarray, shape (3,)
        Hub torque, N m, body axes.
    speed : ndarray, shape (n_w,)
        Wheel speeds, rad/s.
    """
    return minimum_norm_torque(NUMPY, wheels.pinv_table, np.asarray(command, dtype=float),
                               np.asarray(speed, dtype=float), wheels.max_speed, wheels.max_torque, wheels.count)


def zero_crossings(speed: np.ndarray) -> list[int]:
    """The wheels whose speed passes through zero along ``speed`` (n_times, n_w), or sits at it
    (|Omega| < 1e-9 rad/s, e.g. starting from rest), 0-based.

    Parameters
    ----------
    speed : ndarray, shape (n_times, n_w)
        rad/s.
    """
    speed = np.asarray(speed)
    s = np.sign(speed)
    return [i for i in range(s.shape[1]) if np.any(s[:-1, i] * s[1:, i] < 0) or np.any(np.abs(speed[:, i]) < 1e-9)]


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
    bias_speed : float, optional
        b, rad/s: the null-space biasing's speed (None: no biasing).
    bias_time_constant : float
        T_b, s.
    distribution : callable
        ``distribution(wheels, command, speed) -> tau``: the hub torque command (N m) to motor torques
        (N m per wheel); :func:`minimum_norm` by default (replace it with ``dataclasses.replace``).
    static_imbalance, dynamic_imbalance : ndarray, shape (n_w,), optional
        U_s (kg m) and U_d (kg m^2) per wheel (None: balanced wheels;
        :mod:`flexsat.hardware.reaction_wheels`).
    positions : ndarray, shape (3, n_w), optional
        The wheels' centres from the hub centre, body axes, m (None: at the hub centre).
    """

    axes: np.ndarray = field(default_factory=lambda: np.array(pyramid_axes()).T)
    inertia: float = 0.05
    max_torque: float = 0.25
    max_speed: float = 6000.0 * RPM
    viscous: float = 0.0
    coulomb: float = 0.0
    bias_speed: float | None = None
    bias_time_constant: float = 60.0
    distribution: Callable = field(default=None)
    static_imbalance: np.ndarray | None = None
    dynamic_imbalance: np.ndarray | None = None
    positions: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.distribution is None:
            object.__setattr__(self, "distribution", minimum_norm)

    @property
    def pinv_table(self) -> PinvTable:
        """-A_f^+ of every free set (:class:`PinvTable`), made once per wheel set."""
        if "_pinv_table" not in self.__dict__:
            object.__setattr__(self, "_pinv_table", PinvTable(self.axes))
        return self.__dict__["_pinv_table"]

    @property
    def null(self) -> np.ndarray:
        """N, the null space of A (:func:`null_space`), made once per wheel set."""
        if "_null" not in self.__dict__:
            object.__setattr__(self, "_null", null_space(self.axes))
        return self.__dict__["_null"]

    @property
    def smoothing(self) -> float:
        """The speed scale of the smoothed Coulomb friction, rad/s (:data:`COULOMB_SMOOTHING`)."""
        return COULOMB_SMOOTHING

    @property
    def count(self) -> int:
        """n_w."""
        return self.axes.shape[1]

    @property
    def imbalanced(self) -> bool:
        """True when a wheel has a static or dynamic imbalance (the effector then carries the wheel angles)."""
        return any(u is not None and np.any(u) for u in (self.static_imbalance, self.dynamic_imbalance))

    @property
    def balanced(self) -> ReactionWheels:
        """The same set without the imbalance (its momentum and energy are the set's: the imbalance's are not in
        the bookkeeping, :mod:`flexsat.hardware.reaction_wheels`)."""
        if not self.imbalanced:
            return self
        return replace(self, static_imbalance=None, dynamic_imbalance=None, positions=None)

    def authority(self) -> tuple[np.ndarray, np.ndarray]:
        """The largest torque (N m) and momentum (N m s) the set can deliver about each body axis
        with the minimum-norm distribution: max_torque / max|A^+ e_i| and J max_speed / max|A^+ e_i|.

        Returns
        -------
        torque, momentum : ndarray, shape (3,)
        """
        share = np.abs(np.linalg.pinv(self.axes)).max(axis=0)  # max_i |(A^+ e_j)_i| per axis j
        return self.max_torque / share, self.inertia * self.max_speed / share

    def momentum(self, speed: np.ndarray) -> np.ndarray:
        """h_w = J A Omega, the wheels' angular momentum relative to the body, N m s, body axes.

        Parameters
        ----------
        speed : ndarray, shape (n_w,)
            rad/s, relative to the body.
        """
        return wheel_momentum(NUMPY, self.axes, self.inertia, np.asarray(speed, dtype=float))

    def friction(self, speed: np.ndarray) -> np.ndarray:
        """f = b Omega + c tanh(Omega / 0.01 rad/s), N m, per wheel.

        Parameters
        ----------
        speed : ndarray, shape (n_w,)
            rad/s, relative to the body.
        """
        return bearing_friction(speed, self.viscous, self.coulomb, self.smoothing)

    def distribute(self, command: np.ndarray, speed: np.ndarray) -> np.ndarray:
        """Motor torques tau (N m, per wheel) for the hub torque ``command``: ``distribution`` (the
        minimum norm by default, :func:`minimum_norm`) plus the null-space biasing torque.

        Parameters
        ----------
        command : ndarray, shape (3,)
            Hub torque, N m, body axes.
        speed : ndarray, shape (n_w,)
            Wheel speeds, rad/s.
        """
        return self.with_bias(self.distribution(self, command, speed), speed)

    def commanded(self, tau: np.ndarray, speed: np.ndarray) -> np.ndarray:
        """A controller's own motor torques (N m), each clipped to ``max_torque``, plus the biasing.

        Parameters
        ----------
        tau : ndarray, shape (n_w,)
        speed : ndarray, shape (n_w,)
            rad/s.
        """
        tau = np.asarray(tau, dtype=float)
        if tau.shape != (self.count,) or not np.all(np.isfinite(tau)):
            raise ValueError(f"wheel_torque {tau!r}: need {self.count} finite motor torques (N m), one per wheel")
        return self.with_bias(NUMPY.clip(tau, -self.max_torque, self.max_torque), speed)

    @property
    def bias_target(self) -> np.ndarray | None:
        """Omega_b = N N' (b s), rad/s (None without biasing)."""
        if self.bias_speed is None:
            return None
        n = self.null
        s = np.sign(n[:, 0]) * np.sign(n[0, 0] or 1.0)
        return n @ (n.T @ (self.bias_speed * s))

    def with_bias(self, tau: np.ndarray, speed: np.ndarray) -> np.ndarray:
        """tau plus the null-space torque -(J / T_b) N N' (Omega - Omega_b), scaled to keep every wheel
        within ``max_torque`` (the distributed torque first).

        Parameters
        ----------
        tau : ndarray, shape (n_w,)
        speed : ndarray, shape (n_w,)
        """
        if self.bias_speed is None:
            return tau
        return bias_torque(NUMPY, tau, np.asarray(speed, dtype=float), self.null, self.bias_target,
                           self.inertia / self.bias_time_constant, self.max_torque)
