"""Rest-to-rest slew references.

A slew of ``angle`` about a fixed body axis n over ``duration`` T follows the quintic profile
s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5, tau = t / T, which starts and ends with zero rate and
zero acceleration: theta(t) = angle s(tau), omega = n theta', alpha = n theta''. The reference
attitude is R_ref(t) = exp(theta(t) [n]x) relative to the initial attitude.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ["Slew", "ReferenceSample"]


@dataclass(frozen=True)
class ReferenceSample:
    """The reference at one time: attitude relative to the initial one, body rate (rad/s),
    body angular acceleration (rad/s^2)."""

    attitude: Rotation
    rate: np.ndarray
    acceleration: np.ndarray


@dataclass(frozen=True)
class Slew:
    """Rest-to-rest slew.

    Parameters
    ----------
    axis : tuple of float
        Body-frame rotation axis (normalised on construction).
    angle : float
        rad.
    duration : float
        T, s (> 0).
    """

    axis: tuple[float, float, float]
    angle: float
    duration: float

    def __post_init__(self) -> None:
        axis = np.asarray(self.axis, dtype=float)
        if axis.shape != (3,) or not np.all(np.isfinite(axis)) or np.linalg.norm(axis) == 0:
            raise ValueError(f"axis={self.axis!r}: must be a non-zero 3-vector in body axes")
        if not np.isfinite(self.angle) or abs(self.angle) > np.pi:
            raise ValueError(f"angle={self.angle!r}: must be in [-pi, pi] rad ([-180, 180] deg)")
        if not np.isfinite(self.duration) or self.duration <= 0:
            raise ValueError(f"duration={self.duration!r}: must be > 0 s")
        object.__setattr__(self, "axis", tuple(float(v) for v in axis / np.linalg.norm(axis)))

    @classmethod
    def from_degrees(cls, axis, angle_deg: float, duration: float) -> Slew:
        """A slew of ``angle_deg`` degrees about ``axis`` over ``duration`` seconds."""
        return cls(tuple(axis), float(np.deg2rad(angle_deg)), float(duration))

    def profile(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """theta (rad), theta' (rad/s), theta'' (rad/s^2) at times ``t`` (s), each shape like t."""
        t = np.asarray(t, dtype=float)
        tau = np.clip(t / self.duration, 0.0, 1.0)
        inside = (t > 0) & (t < self.duration)
        s = tau**3 * (10 - 15 * tau + 6 * tau**2)
        ds = 30 * tau**2 * (1 - tau) ** 2 / self.duration
        dds = 60 * tau * (1 - tau) * (1 - 2 * tau) / self.duration**2
        return self.angle * s, self.angle * ds * inside, self.angle * dds * inside

    def at(self, t: float) -> ReferenceSample:
        theta, rate, acc = self.profile(np.array(t))
        n = np.asarray(self.axis)
        return ReferenceSample(Rotation.from_rotvec(n * float(theta)), n * float(rate), n * float(acc))

    @property
    def final_attitude(self) -> Rotation:
        return Rotation.from_rotvec(np.asarray(self.axis) * self.angle)

    def peak_acceleration(self) -> float:
        """max |theta''| = 10 sqrt(3) / 3 |angle| / T^2, rad/s^2."""
        return 10.0 * np.sqrt(3.0) / 3.0 * abs(self.angle) / self.duration**2
