"""Input-shaped reference (ZV and ZVD shapers) for the rigid PD baseline.

For a mode of frequency omega (rad/s) and damping zeta, with K = exp(-zeta pi / sqrt(1 - zeta^2))
and half damped period T/2 = pi / (omega sqrt(1 - zeta^2)), the shapers are

    ZV:  amplitudes [1, K] / (1 + K),                 times [0, T/2]
    ZVD: amplitudes [1, 2K, K^2] / (1 + K)^2,        times [0, T/2, T]

(Singer & Seering 1990). The slew reference theta(t) is convolved with the impulses, which leaves
no residual vibration of that mode in a linear plant driven by the reference.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexsat.common.params import param
from flexsat.common.rotations import quat_from_rotvec
from flexsat.model.interface import ControlContext
from flexsat.model.maneuver import ReferenceSample

from .pd import PDParams, RigidPD

__all__ = ["shaper", "ShapedPD", "ShapedParams"]

SHAPERS = ("ZV", "ZVD")


def shaper(kind: str, omega: float, zeta: float) -> tuple[np.ndarray, np.ndarray]:
    """Impulse amplitudes (sum 1) and times (s) of a ZV or ZVD shaper.

    Parameters
    ----------
    kind : {"ZV", "ZVD"}
    omega : float
        The mode's natural frequency, rad/s.
    zeta : float
        Its damping ratio, in [0, 1).
    """
    if kind not in SHAPERS:
        raise ValueError(f"shaper = {kind!r}: must be one of {', '.join(SHAPERS)}")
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
    if coupling.size == 0 or not coupling.max() > 1e-9 * np.abs(model.coupling[3:6]).max(initial=0.0):
        kept = f"none of the {model.n_modes} kept modes" if model.n_modes else "no mode is kept and none"
        raise ValueError(f"shaped: {kept} couples with rotation about the slew axis ([maneuver] axis = "
                         f"{np.round(axis, 6).tolist()}): there is nothing to shape; keep more modes ([model] modes) "
                         "or use type = 'pd'")
    return int(np.flatnonzero(coupling > 1e-3 * coupling.max())[0])


@dataclass(frozen=True)
class ShapedParams(PDParams):
    """Parameters of the shaped PD: the PD's and the shaper.

    Parameters
    ----------
    bandwidth : float
        Closed-loop natural frequency of the rigid design, rad/s.
    damping_ratio : float
        Closed-loop damping ratio of the rigid design.
    shaper : str
        "ZV" or "ZVD".
    """

    shaper: str = param("ZVD", "", "input shaper", choices=SHAPERS)


class ShapedPD(RigidPD):
    """The rigid PD tracking a ZV- or ZVD-shaped slew reference (shaped on the first mode coupled
    with the slew axis).

    Parameters
    ----------
    params : ShapedParams, optional
        Or its fields as keywords (``shaper``, ``bandwidth``, ``damping_ratio``).
    **fields
        The fields of ``ShapedParams``.
    """

    name = "shaped"
    Params = ShapedParams

    def reset(self, context: ControlContext) -> None:
        """The PD's design plus the shaper for the first mode coupled with the slew axis.

        Parameters
        ----------
        context : ControlContext
            Model, control interval, torque limit and maneuver of the run.
        """
        super().reset(context)
        k = first_coupled_mode(context)
        self.mode = context.model.mode_labels[k]
        self.amplitudes, self.times = shaper(self.params.shaper, float(context.model.omega[k]),
                                             float(context.model.zeta[k]))
        self.slew = context.maneuver

    def reference(self, t: float, ref: ReferenceSample) -> ReferenceSample:
        """The slew reference convolved with the shaper's impulses.

        Parameters
        ----------
        t : float
            s.
        ref : ReferenceSample
        """
        theta, rate, acc = self.slew.angle_profile(t - self.times)
        n = np.asarray(self.slew.axis)
        a = self.amplitudes
        return ReferenceSample(quat_from_rotvec(n * float(a @ theta)), n * float(a @ rate), n * float(a @ acc))
