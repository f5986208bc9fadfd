"""Rigid-body PD baseline, tuned as if the spacecraft were rigid.

T = I alpha_ref - I (omega_n^2 e + 2 zeta omega_n (omega - omega_ref)), with e the attitude error
(rotation vector of R_ref^-1 R, body axes), I the whole spacecraft's inertia (kg m^2), omega_n the
closed-loop bandwidth (rad/s) and zeta its damping ratio: the textbook rigid design, blind to the
panels.
"""

from __future__ import annotations

from dataclasses import dataclass

from flexsat.interface import ControlContext, ControlOutput, Measurement
from flexsat.maneuver import ReferenceSample
from flexsat.params import param, positive, validate
from flexsat.rotations import error_rotvec

from .base import Controller

__all__ = ["RigidPD", "PDParams"]


@dataclass(frozen=True)
class PDParams:
    """Parameters of the rigid PD.

    Parameters
    ----------
    bandwidth : float
        Closed-loop natural frequency omega_n of the rigid design, rad/s.
    damping_ratio : float
        Closed-loop damping ratio zeta of the rigid design.
    """

    bandwidth: float = param(0.5, "rad/s", "closed-loop bandwidth omega_n of the rigid design", positive)
    damping_ratio: float = param(0.7, "-", "closed-loop damping ratio of the rigid design", positive)

    def __post_init__(self) -> None:
        validate(self)


class RigidPD(Controller):
    """Rigid PD tracking the reference (or the reference a subclass shapes).

    Parameters
    ----------
    params : PDParams, optional
        Or its fields as keywords (``bandwidth``, ``damping_ratio``).
    **fields
        The fields of ``PDParams``.
    """

    name = "pd"
    Params = PDParams

    def reset(self, context: ControlContext) -> None:
        """Take the whole undeformed spacecraft's inertia from the model.

        Parameters
        ----------
        context : ControlContext
            Model, control interval, torque limit and maneuver of the run.
        """
        self.inertia = context.model.mass[3:6, 3:6].copy()

    def reference(self, t: float, ref: ReferenceSample) -> ReferenceSample:
        """The reference the PD tracks (the slew's; a subclass may shape it).

        Parameters
        ----------
        t : float
            s.
        ref : ReferenceSample
        """
        return ref

    def __call__(self, t: float, meas: Measurement, ref: ReferenceSample) -> ControlOutput:
        ref = self.reference(t, ref)
        e = error_rotvec(ref.quaternion, meas.quaternion)
        wn, z = self.params.bandwidth, self.params.damping_ratio
        torque = self.inertia @ (ref.acceleration - wn**2 * e - 2 * z * wn * (meas.body_rate - ref.rate))
        return ControlOutput(torque=torque)
