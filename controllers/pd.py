"""Rigid-body PD baseline, tuned as if the spacecraft were rigid.

T = I alpha_ref - I (omega_n^2 e + 2 zeta omega_n (omega - omega_ref)), with e the attitude error
(rotation vector of R_ref^-1 R, body axes), I the whole spacecraft's inertia (kg m^2), omega_n the
closed-loop bandwidth (rad/s) and zeta its damping ratio: the textbook rigid design, blind to the
panels.
"""

from __future__ import annotations

import numpy as np

from flexsat.interface import ControlContext, ControlOutput, Measurement
from flexsat.maneuver import ReferenceSample

__all__ = ["RigidPD"]


class RigidPD:
    """Rigid PD tracking the reference (or the reference a subclass shapes)."""

    name = "pd"

    def __init__(self, bandwidth: float = 1.0, damping_ratio: float = 0.7) -> None:
        if not (np.isfinite(bandwidth) and bandwidth > 0):
            raise ValueError(f"bandwidth={bandwidth!r}: must be > 0 rad/s")
        if not (np.isfinite(damping_ratio) and damping_ratio > 0):
            raise ValueError(f"damping_ratio={damping_ratio!r}: must be > 0")
        self.bandwidth = bandwidth
        self.damping_ratio = damping_ratio

    def reset(self, context: ControlContext) -> None:
        self.inertia = context.model.mass[3:6, 3:6].copy()  # whole undeformed spacecraft

    def reference(self, t: float, ref: ReferenceSample) -> ReferenceSample:
        return ref

    def __call__(self, t: float, meas: Measurement, ref: ReferenceSample) -> ControlOutput:
        ref = self.reference(t, ref)
        e = (ref.attitude.inv() * meas.attitude).as_rotvec()
        wn, z = self.bandwidth, self.damping_ratio
        torque = self.inertia @ (ref.acceleration - wn**2 * e - 2 * z * wn * (meas.omega - ref.rate))
        return ControlOutput(torque=torque)
