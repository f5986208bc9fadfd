"""Input-shaped reference (ZV and ZVD shapers) for the rigid PD baseline.

For a mode of frequency omega (rad/s) and damping zeta, with K = exp(-zeta pi / sqrt(1 - zeta^2))
and half damped period T/2 = pi / (omega sqrt(1 - zeta^2)), the shapers are

    ZV:  amplitudes [1, K] / (1 + K),                 times [0, T/2]
    ZVD: amplitudes [1, 2K, K^2] / (1 + K)^2,        times [0, T/2, T]

(Singer & Seering 1990). The slew reference theta(t) is convolved with the impulses, which leaves
no residual vibration of that mode in a linear plant driven by the reference.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from flexsat.interface import ControlContext
from flexsat.maneuver import ReferenceSample

from .pd import RigidPD

__all__ = ["shaper", "ShapedPD", "first_coupled_mode"]

SHAPERS = ("ZV", "ZVD")


def shaper(kind: str, omega: float, zeta: float) -> tuple[np.ndarray, np.ndarray]:
    """Impulse amplitudes (sum 1) and times (s) of a ZV or ZVD shaper."""
    if kind not in SHAPERS:
        raise ValueError(f"shaper={kind!r}: must be one of {', '.join(SHAPERS)}")
    if not (omega > 0 and 0 <= zeta < 1):
        raise ValueError(f"shaper mode: need omega > 0 rad/s and 0 <= zeta < 1, got {omega!r}, {zeta!r}")
    root = np.sqrt(1 - zeta**2)
    k = np.exp(-zeta * np.pi / root)
    half = np.pi / (omega * root)
    if kind == "ZV":
        return np.array([1.0, k]) / (1 + k), np.array([0.0, half])
    return np.array([1.0, 2 * k, k**2]) / (1 + k) ** 2, np.array([0.0, half, 2 * half])


def first_coupled_mode(context: ControlContext) -> int:
    """Index of the lowest kept mode coupled with rotation about the slew axis."""
    model = context.model
    axis = np.asarray(context.maneuver.axis)
    coupling = np.abs(axis @ model.coupling[3:6])
    if coupling.size == 0 or coupling.max() == 0:
        raise ValueError("shaped: no kept mode couples with rotation about the slew axis")
    return int(np.flatnonzero(coupling > 1e-3 * coupling.max())[0])


class ShapedPD(RigidPD):
    """The rigid PD tracking a ZV- or ZVD-shaped slew reference (shaped on the first mode coupled
    with the slew axis)."""

    name = "shaped"

    def __init__(self, shaper_kind: str = "ZVD", bandwidth: float = 1.0, damping_ratio: float = 0.7) -> None:
        super().__init__(bandwidth, damping_ratio)
        shaper(shaper_kind, 1.0, 0.0)  # validates the kind
        self.shaper_kind = shaper_kind

    def reset(self, context: ControlContext) -> None:
        super().reset(context)
        k = first_coupled_mode(context)
        self.mode = context.model.mode_labels[k]
        self.amplitudes, self.times = shaper(self.shaper_kind, float(context.model.omega[k]),
                                             float(context.model.zeta[k]))
        self.slew = context.maneuver

    def reference(self, t: float, ref: ReferenceSample) -> ReferenceSample:
        theta, rate, acc = self.slew.profile(t - self.times)
        n = np.asarray(self.slew.axis)
        a = self.amplitudes
        return ReferenceSample(Rotation.from_rotvec(n * float(a @ theta)), n * float(a @ rate),
                               n * float(a @ acc))
