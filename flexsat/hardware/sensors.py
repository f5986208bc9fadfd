"""Attitude sensors: a star tracker and a rate-integrating gyro (the ``[sensors]`` section).

Gyro (Farrenkopf's model, as Markley & Crassidis, *Fundamentals of Spacecraft Attitude
Determination and Control*, 2014, Sect. 4.7.1), sampled at each control instant (interval dt):

    omega_m = (1 + s) omega + beta + sqrt(sigma_v^2 / dt) n_v,
    beta_k+1 = beta_k + sqrt(sigma_u^2 dt) n_u,

with s the scale-factor error, beta the bias (starting at ``gyro_bias_deg_per_h``), sigma_v the
angle random walk (ARW) and sigma_u the rate random walk (RRW, the bias instability), n_v, n_u
independent standard normal vectors.

Star tracker: at ``star_tracker_rate_hz`` (at most the controller rate) it reports
q_m = q(t - delay) * exp(n_st), n_st ~ N(0, sigma_st^2 I) per body axis, the delay rounded to
whole control intervals (the MEKF compares a delayed attitude with its estimate of that time).

Misalignment: the star tracker's and the gyro's frames are the body frame rotated by the rotation
vectors phi_st and phi_g (deg in the scenario), which the flight software does not know: the
tracker reports q_m = q exp(phi_st) exp(n_st) (a constant attitude offset the estimator cannot
see) and the gyro measures R(phi_g)^T omega before its scale factor (a rate error across axes).

Everything is drawn from one ``numpy.random.Generator`` seeded with ``seed``: a run is reproducible.
Per control instant k the draws are, in order: n_v (3), n_u (3), at k = 0 the first fix's n_st (3),
and n_st (3) when the tracker samples (:func:`star_tracker_samples`), so a compiled loop can draw them
before the run (:mod:`flexsat.hardware.stages`). The formulas (:func:`gyro_output`, :func:`bias_walk`,
:func:`tracker_attitude`) are written once on an array namespace (:mod:`flexsat.hardware.arrays`).

>>> import numpy as np
>>> suite = SensorSuite(Sensors(seed=1), dt=0.1)
>>> rate = suite.gyro(np.zeros(3))
>>> bool(np.allclose(rate, suite.bias, atol=1e-4))
True
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from ..common.params import ParameterError, between, int_range, magnitude, param, validate
from ..common.rotations import exp_components, hamilton, quat_from_rotvec, quat_to_matrix
from .arrays import NUMPY

__all__ = ["Sensors", "SensorSuite", "star_tracker_period", "gyro_output", "bias_walk", "tracker_attitude",
           "star_tracker_samples"]

DEG_PER_H = math.radians(1.0) / 3600.0  # rad/s
ARW_UNIT = math.radians(1.0) / 60.0  # deg/sqrt(h) -> rad/sqrt(s)
RRW_UNIT = math.radians(1.0) / 3600.0 / 60.0  # deg/h/sqrt(h) -> rad/s^(3/2)


@dataclass(frozen=True)
class Sensors:
    """Star tracker and gyro errors: the ``[sensors]`` section.

    Parameters
    ----------
    star_tracker_noise_deg : float
        Star tracker noise, 1 sigma per axis, deg.
    star_tracker_rate_hz : float
        Star tracker update rate, Hz (at most the controller rate).
    star_tracker_delay_s : float
        Age of a star tracker attitude when it arrives, s (rounded to control intervals).
    gyro_bias_deg_per_h : tuple of float
        Initial gyro bias per body axis, deg/h.
    gyro_arw_deg_per_sqrt_h : float
        Angle random walk sigma_v, deg/sqrt(h).
    gyro_rrw_deg_per_h_per_sqrt_h : float
        Rate random walk (bias instability) sigma_u, deg/h/sqrt(h).
    gyro_scale_factor_ppm : tuple of float
        Scale-factor error per axis, parts per million.
    star_tracker_misalignment_deg, gyro_misalignment_deg : tuple of float
        Rotation vector from the body frame to the sensor's frame, deg (unknown to the software).
    seed : int
        Seed of the noise.
    tip_accelerometers : tuple of str, optional
        Tip points (names of :data:`flexsat.model.reduced.TIP_POINTS`) carrying an accelerometer: each
        reports the mean elastic acceleration normal to its panel over the last control interval,
        T_tip (eta'_k - eta'_k-1) / dt (m/s^2; the rigid-body part removed with the hub's own
        sensors, as flight software does), plus white noise of ``accelerometer_noise``. Read by the
        Kalman filter of the LQR and the MPC; they need no MEKF.
    accelerometer_noise : float
        Their noise, 1 sigma, m/s^2.
    strain_gauges : tuple of str, optional
        Strain gauges at named panel points (:data:`flexsat.model.reduced.STRAIN_POINTS`: ``root_right``,
        ``mid_right``, ``root_left``, ``mid_left``): each reports the span-wise surface strain
        -z_s d^2 w / dx^2 (-), plus white noise of ``strain_noise``.
    strain_noise : float
        Their noise, 1 sigma (strain).
    """

    star_tracker_noise_deg: float = param(0.002, "deg", "star tracker noise, 1 sigma per axis",
                                          between(0, 10, open_lo=True))
    star_tracker_rate_hz: float = param(5.0, "Hz", "star tracker update rate (a divisor of the "
                                        "controller rate)", between(1e-3, 1000))
    star_tracker_delay_s: float = param(0.0, "s", "star tracker measurement age", between(0, 60))
    gyro_bias_deg_per_h: tuple[float, float, float] = param((1.0, -0.5, 0.8), "deg/h", "initial gyro bias per axis",
                                                          magnitude(3600))
    gyro_arw_deg_per_sqrt_h: float = param(0.01, "deg/sqrt(h)", "gyro angle random walk", between(0, 10))
    gyro_rrw_deg_per_h_per_sqrt_h: float = param(0.01, "deg/h/sqrt(h)", "gyro rate random walk (bias "
                                                 "instability)", between(0, 100))
    gyro_scale_factor_ppm: tuple[float, float, float] = param((0.0, 0.0, 0.0), "ppm", "gyro scale-factor error",
                                                            magnitude(1e4))
    star_tracker_misalignment_deg: tuple[float, float, float] = param((0.0, 0.0, 0.0), "deg",
                                                                      "star tracker frame rotation vector",
                                                                      magnitude(180))
    gyro_misalignment_deg: tuple[float, float, float] = param((0.0, 0.0, 0.0), "deg", "gyro frame rotation vector",
                                                              magnitude(180))
    seed: int = param(0, "-", "noise seed", int_range(0, 2**63 - 1))
    tip_accelerometers: tuple[str, ...] | None = param(None, "", "tip points with an accelerometer (names of "
                                                       "the tip points)", lambda v: _tip_names(v))
    accelerometer_noise: float = param(1e-4, "m/s^2", "tip accelerometer noise, 1 sigma", between(0, 1e3, open_lo=True))
    strain_gauges: tuple[str, ...] | None = param(None, "", "panel points with a strain gauge (names of the strain "
                                                  "points)", lambda v: _point_names(v, "STRAIN_POINTS"))
    strain_noise: float = param(1e-7, "-", "strain gauge noise, 1 sigma", between(0, 1, open_lo=True))

    def __post_init__(self) -> None:
        validate(self)

    @property
    def accelerometer_points(self) -> tuple[int, ...]:
        """Indices of the accelerometers' tip points in :data:`flexsat.model.reduced.TIP_POINTS`."""
        from ..model.reduced import TIP_POINTS

        names = [name for name, *_ in TIP_POINTS]
        return tuple(names.index(n) for n in self.tip_accelerometers or ())

    @property
    def strain_points(self) -> tuple[int, ...]:
        """Indices of the strain gauges' points in :data:`flexsat.model.reduced.STRAIN_POINTS`."""
        from ..model.reduced import STRAIN_POINTS

        names = [name for name, *_ in STRAIN_POINTS]
        return tuple(names.index(n) for n in self.strain_gauges or ())

    @property
    def star_tracker_sigma(self) -> float:
        """sigma_st, rad."""
        return math.radians(self.star_tracker_noise_deg)

    @property
    def arw(self) -> float:
        """sigma_v, rad/sqrt(s)."""
        return self.gyro_arw_deg_per_sqrt_h * ARW_UNIT

    @property
    def rrw(self) -> float:
        """sigma_u, rad/s^(3/2)."""
        return self.gyro_rrw_deg_per_h_per_sqrt_h * RRW_UNIT


def star_tracker_period(rate_hz: float, loop_rate_hz: float) -> int:
    """The star tracker's period in control intervals, k = loop rate / star tracker rate, a whole
    number: the tracker reports at control instants, so it flies at loop_rate / k Hz exactly.

    Parameters
    ----------
    rate_hz : float
        Star tracker rate, Hz.
    loop_rate_hz : float
        Controller rate, Hz.

    Raises
    ------
    ParameterError
        Above the loop rate, or not a divisor of it (naming the two nearest that are).

    >>> star_tracker_period(2.0, 10.0)
    5
    """
    if rate_hz > loop_rate_hz * (1 + 1e-9):
        raise ParameterError("star_tracker_rate_hz", rate_hz, f"must be <= the controller rate ({loop_rate_hz:g} Hz)")
    period = loop_rate_hz / rate_hz
    if abs(period - round(period)) > 1e-9 * period:
        lo, hi = math.floor(period), math.ceil(period)
        raise ParameterError("star_tracker_rate_hz", rate_hz, f"must divide the controller rate: the tracker reports "
                             f"every whole number k of control intervals, at {loop_rate_hz:g}/k Hz; the nearest are "
                             f"{loop_rate_hz / hi:.4g} and {loop_rate_hz / lo:.4g} Hz")
    return int(round(period))


def gyro_output(ops, body_rate, frame, scale, bias, noise):
    """omega_m = (1 + s) R(phi_g)' omega + beta + noise (the module docstring), rad/s.

    Parameters
    ----------
    ops : namespace
        :data:`flexsat.hardware.arrays.NUMPY` or :func:`~flexsat.hardware.arrays.casadi_arrays`.
    body_rate : vector (3,)
        omega, rad/s.
    frame : matrix (3, 3)
        R(phi_g), the gyro frame.
    scale : vector (3,)
        1 + s.
    bias : vector (3,)
        beta, rad/s.
    noise : vector (3,)
        sqrt(sigma_v^2 / dt) n_v, rad/s.
    """
    return scale * ops.mtimes(ops.T(frame), body_rate) + bias + noise


def bias_walk(bias, step):
    """beta_k+1 = beta_k + sqrt(sigma_u^2 dt) n_u (``step`` the second term), rad/s.

    Parameters
    ----------
    bias, step : vector (3,)
        rad/s.
    """
    return bias + step


def tracker_attitude(ops, quaternion, offset, noise):
    """q_m = q exp(phi_st) exp(n_st): the true attitude through the misaligned tracker, with noise.

    Parameters
    ----------
    ops : namespace
    quaternion : vector (4,)
        The true attitude when the tracker looked.
    offset : vector (4,)
        exp(phi_st).
    noise : vector (3,)
        sigma_st n_st, rad.
    """
    seen = hamilton(ops.elements(quaternion), ops.elements(offset))
    return ops.vec(hamilton(seen, exp_components(ops.elements(noise), ops.scalar)))


def star_tracker_samples(k, period: int, delay: int):
    """Whether the star tracker reports at control instant k (every ``period`` instants, once its first
    attitude ``delay`` instants old has arrived): a bool, or a bool array for an array of instants.

    Parameters
    ----------
    k : int or ndarray of int
    period, delay : int
    """
    return (k % period == 0) & (k >= delay)


def _tip_names(value) -> str | None:
    return _point_names(value, "TIP_POINTS")


def _point_names(value, table: str) -> str | None:
    from ..model import reduced

    names = [name for name, *_ in getattr(reduced, table)]
    bad = [v for v in value if v not in names]
    if bad or len(set(value)) != len(value):
        return f"must be distinct names of the tip points: {', '.join(names)}"
    return None


class SensorSuite:
    """The sensors of one run: draws the gyro and star tracker outputs from the true state.

    Parameters
    ----------
    sensors : Sensors
    dt : float
        Control interval (the gyro's sample interval), s.
    """

    def __init__(self, sensors: Sensors, dt: float) -> None:
        self.period = star_tracker_period(sensors.star_tracker_rate_hz, 1.0 / dt)
        self.spec, self.dt = sensors, float(dt)
        self.rng = np.random.default_rng(sensors.seed)
        self.bias = np.array(sensors.gyro_bias_deg_per_h) * DEG_PER_H
        self.scale = 1.0 + 1e-6 * np.array(sensors.gyro_scale_factor_ppm)
        self.delay = int(round(sensors.star_tracker_delay_s / dt))
        self.history: deque[np.ndarray] = deque(maxlen=self.delay + 1)  # true attitudes, oldest first
        self.tracker_offset = quat_from_rotvec(np.deg2rad(sensors.star_tracker_misalignment_deg))
        self.gyro_frame = quat_to_matrix(quat_from_rotvec(np.deg2rad(sensors.gyro_misalignment_deg)))

    def gyro(self, body_rate: np.ndarray) -> np.ndarray:
        """The gyro output for the true body rate (rad/s), then the bias walks one interval.

        Parameters
        ----------
        body_rate : ndarray, shape (3,)
            rad/s.
        """
        spec = self.spec
        noise = spec.arw / math.sqrt(self.dt) * self.rng.standard_normal(3)
        out = gyro_output(NUMPY, np.asarray(body_rate, dtype=float), self.gyro_frame, self.scale, self.bias, noise)
        self.bias = bias_walk(self.bias, spec.rrw * math.sqrt(self.dt) * self.rng.standard_normal(3))
        return out

    def acquire(self, quaternion: np.ndarray) -> np.ndarray:
        """One star tracker attitude of the true ``quaternion`` now (the estimator's first fix).

        Parameters
        ----------
        quaternion : ndarray, shape (4,)
        """
        noise = self.spec.star_tracker_sigma * self.rng.standard_normal(3)
        return tracker_attitude(NUMPY, np.asarray(quaternion, dtype=float), self.tracker_offset, noise)

    def star_tracker(self, k: int, quaternion: np.ndarray) -> np.ndarray | None:
        """The star tracker's attitude at control instant k (None between its updates or before its
        first delayed sample arrives); ``quaternion`` is the true attitude now.

        Parameters
        ----------
        k : int
            Control instant.
        quaternion : ndarray, shape (4,)
        """
        self.history.append(np.asarray(quaternion, dtype=float).copy())
        if not star_tracker_samples(k, self.period, self.delay):
            return None
        noise = self.spec.star_tracker_sigma * self.rng.standard_normal(3)
        return tracker_attitude(NUMPY, self.history[0], self.tracker_offset, noise)
