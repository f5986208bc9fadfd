"""Rest-to-rest slew references.

A slew of ``angle`` about a fixed body axis n over ``duration`` T follows the quintic profile
s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5, tau = t / T, which starts and ends with zero rate and
zero acceleration: theta(t) = angle s(tau), omega = n theta', alpha = n theta''. The reference
attitude is R_ref(t) = exp(theta(t) [n]x) relative to the initial attitude.

>>> slew = Slew(axis=(0, 1, 0), angle_deg=30.0, duration=75.0)
>>> round(float(slew.profile(75.0)[0]), 6)  # theta at the end, rad
0.523599
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .params import ParameterError, between, param, validate
from .rotations import quat_from_rotvec

__all__ = ["Slew", "ReferenceSample"]


@dataclass(frozen=True, slots=True)
class ReferenceSample:
    """The reference at one time.

    Parameters
    ----------
    quaternion : ndarray, shape (4,)
        Reference attitude relative to the initial one (scalar-last unit quaternion).
    rate : ndarray, shape (3,)
        Body rate, rad/s.
    acceleration : ndarray, shape (3,)
        Body angular acceleration, rad/s^2.
    """

    quaternion: np.ndarray
    rate: np.ndarray
    acceleration: np.ndarray


def _angle_range(value: float) -> str | None:
    return None if -180.0 <= value <= 180.0 else "must be in [-180, 180] deg"


def _nonzero_axis(value: tuple[float, float, float]) -> str | None:
    biggest = float(np.max(np.abs(value)))  # the components are finite: scale before the norm
    return None if biggest > 0 else "must be a non-zero, finite 3-vector in body axes"


@dataclass(frozen=True)
class Slew:
    """Rest-to-rest slew: the ``[maneuver]`` section of a scenario.

    Parameters
    ----------
    axis : tuple of float
        Body-frame rotation axis (normalised on construction).
    angle_deg : float
        Slew angle, deg, in [-180, 180].
    duration : float
        T, s (> 0).
    """

    axis: tuple[float, float, float] = param((0.0, 1.0, 0.0), "-", "slew axis, body frame", _nonzero_axis)
    angle_deg: float = param(30.0, "deg", "slew angle", _angle_range)
    duration: float = param(75.0, "s", "slew (reference) duration", between(0.01, 1e6))

    def __post_init__(self) -> None:
        validate(self)
        axis = np.asarray(self.axis)
        scaled = axis / np.max(np.abs(axis))  # no overflow for huge components
        object.__setattr__(self, "axis", tuple(float(v) for v in scaled / np.linalg.norm(scaled)))

    @classmethod
    def from_degrees(cls, axis, angle_deg: float, duration: float) -> Slew:
        """A slew of ``angle_deg`` degrees about ``axis`` over ``duration`` seconds.

        Parameters
        ----------
        axis : sequence of float
            Body-frame axis.
        angle_deg : float
            deg.
        duration : float
            s.
        """
        return cls(tuple(axis), angle_deg, duration)

    @classmethod
    def from_radians(cls, axis, angle: float, duration: float) -> Slew:
        """A slew of ``angle`` radians about ``axis`` over ``duration`` seconds.

        Parameters
        ----------
        axis : sequence of float
            Body-frame axis.
        angle : float
            rad, in [-pi, pi].
        duration : float
            s.
        """
        if not np.isfinite(angle) or abs(angle) > np.pi:
            raise ParameterError("angle", angle, "must be in [-pi, pi] rad")
        return cls(tuple(axis), float(np.rad2deg(angle)), duration)

    @property
    def angle(self) -> float:
        """The slew angle, rad."""
        return float(np.deg2rad(self.angle_deg))

    def profile(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """theta (rad), theta' (rad/s), theta'' (rad/s^2) at times ``t`` (s), each shaped like t.

        Parameters
        ----------
        t : float or ndarray
            s.
        """
        t = np.asarray(t, dtype=float)
        tau = np.clip(t / self.duration, 0.0, 1.0)
        inside = (t > 0) & (t < self.duration)
        s = tau**3 * (10 - 15 * tau + 6 * tau**2)
        ds = 30 * tau**2 * (1 - tau) ** 2 / self.duration
        dds = 60 * tau * (1 - tau) * (1 - 2 * tau) / self.duration**2
        return self.angle * s, self.angle * ds * inside, self.angle * dds * inside

    def references(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The reference at many times at once: quaternions (n, 4), rates (n, 3), accelerations (n, 3).

        Parameters
        ----------
        t : ndarray, shape (n,)
            s.
        """
        theta, rate, acc = self.profile(np.atleast_1d(t))
        n = np.asarray(self.axis)
        return quat_from_rotvec(theta[:, None] * n), rate[:, None] * n, acc[:, None] * n

    def at(self, t: float) -> ReferenceSample:
        """The reference at time ``t``.

        Parameters
        ----------
        t : float
            s.
        """
        q, rate, acc = self.references(np.array([t]))
        return ReferenceSample(q[0], rate[0], acc[0])

    def required_torque(self, inertia: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Torque a rigid body of inertia I needs to follow the reference: Euler's equation
        T = I alpha_ref + omega_ref x I omega_ref, shape (n, 3), N m.

        Parameters
        ----------
        inertia : ndarray, shape (3, 3)
            kg m^2, body axes.
        t : ndarray, shape (n,)
            s.
        """
        _, rate, acc = self.references(t)
        return acc @ inertia.T + np.cross(rate, rate @ inertia.T)

    @property
    def final_quaternion(self) -> np.ndarray:
        """The target attitude (scalar-last quaternion), shape (4,)."""
        return quat_from_rotvec(np.asarray(self.axis) * self.angle)

    @property
    def final_rotvec(self) -> np.ndarray:
        """The target attitude as a rotation vector, rad, shape (3,)."""
        return np.asarray(self.axis) * self.angle

    def peak_acceleration(self) -> float:
        """max |theta''| = 10 sqrt(3) / 3 |angle| / T^2, rad/s^2."""
        return 10.0 * np.sqrt(3.0) / 3.0 * abs(self.angle) / self.duration**2
