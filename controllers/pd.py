"""Rigid-body PD baseline, tuned as if the spacecraft were rigid.

T = T_ff - I (omega_n^2 e + 2 zeta omega_n (omega - omega_ref)), T_ff = I alpha_ref + omega x (I omega + h_w) the
controllers' feed-forward (:func:`flexsat.controllers.design.feedforward`), with e the attitude error (rotation
vector of R_ref^-1 R, body axes), I the whole spacecraft's inertia about its centre of mass (kg m^2), omega_n the
closed-loop bandwidth (rad/s) and zeta its damping ratio: the textbook rigid design, blind to the
panels. Its sampled loop on the flexible model is verified at design time (a rigid design can
be destabilised by a mode above the Nyquist rate).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexsat.common.params import between, param, validate
from flexsat.common.rotations import error_rotvec
from flexsat.dynamics.layout import AttitudeLayout
from flexsat.hardware.arrays import NUMPY
from flexsat.model.interface import ControlContext, ControlOutput, Measurement
from flexsat.model.maneuver import ReferenceSample

from .base import Controller
from .design import (
    DesignModel,
    Feedback,
    check_delay,
    check_sampled_loop,
    design_model,
    feedforward,
)
from .filters import series
from .laws import pd_feedback
from .margins import filtered_loop_check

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

    bandwidth: float = param(0.3, "rad/s", "closed-loop bandwidth omega_n of the rigid design",
                                 between(1e-4, 100))
    damping_ratio: float = param(0.7, "-", "closed-loop damping ratio of the rigid design",
                                     between(0.01, 10))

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
        """Take the whole undeformed spacecraft's inertia about its centre of mass from the model
        (:attr:`flexsat.model.reduced.ReducedModel.inertia_com`) and verify the sampled loop
        on the flexible model (:func:`flexsat.controllers.design.check_sampled_loop`).

        Parameters
        ----------
        context : ControlContext
            Model, control interval, torque limit and maneuver of the run.
        """
        self.reset_filter(context)
        self.inertia = context.model.inertia_com
        wn, z = self.params.bandwidth, self.params.damping_ratio
        #: (K_p, K_d) of :func:`pd_feedback`: I omega_n^2 (N m/rad), I 2 zeta omega_n (N m s/rad).
        self.gains = (self.inertia * wn**2, self.inertia * (2 * z * wn))
        self._n_modes = context.model.n_modes
        if self.command_filter is not None:  # the loop with the filter in series, delay included
            self.design = filtered_loop_check(design_model(context.model, context.dt), self.feedback(),
                                              context.delay_steps, self.name)
            return
        self.design = check_sampled_loop(context.model, context.dt, self._gain, self.name, "bandwidth",
                                         self.params.bandwidth, "rad/s")
        if context.delay_steps:
            dm = design_model(context.model, context.dt)
            self.design["delayed_spectral_radius"] = check_delay(
                dm.phi, dm.gamma, self._gain(dm, self.params.bandwidth), context.delay_steps, self.name, context.dt)

    def _gain(self, dm: DesignModel, bandwidth: float) -> np.ndarray:
        """The PD as state feedback u = -K x on the design model's [theta, eta, theta', eta']."""
        n, z = dm.n_modes, self.params.damping_ratio
        k = np.zeros((3, dm.n_states))
        k[:, 0:3] = self.inertia * bandwidth**2
        k[:, AttitudeLayout(n).body_rate] = self.inertia * 2 * z * bandwidth
        return k

    def full_state_gain(self) -> np.ndarray | None:
        """K (3, 2 (3 + N)) of the PD as state feedback on the design model's error state (the drive-angle
        robustness check); None for a subclass that shapes the reference, or with a structural filter."""
        if type(self).reference is not RigidPD.reference or self.command_filter is not None:
            return None
        n = self._n_modes
        k = np.zeros((3, 6 + 2 * n))
        k[:, 0:3] = self.inertia * self.params.bandwidth**2
        k[:, AttitudeLayout(n).body_rate] = self.inertia * 2 * self.params.damping_ratio * self.params.bandwidth
        return k

    def compiled_stage(self, run):
        """The law as a :class:`flexsat.controllers.stages.PDStage` (the compiled closed loop): a subclass
        that shapes the reference gives its reference per instant.

        Parameters
        ----------
        run : flexsat.dynamics.loop.LoopContext
        """
        from .stages import PDStage

        return PDStage(self, shaped=type(self).reference is not RigidPD.reference)

    def feedback(self) -> Feedback:
        """The PD as a static law on [attitude error, rate error]: v = -I (omega_n^2 e + 2 zeta omega_n e'), the
        structural filter in series (:func:`flexsat.controllers.filters.series`: its state the law's)."""
        wn, z = self.params.bandwidth, self.params.damping_ratio
        d = -np.hstack([self.inertia * wn**2, self.inertia * 2 * z * wn])
        return series(Feedback(np.zeros((0, 0)), np.zeros((0, 6)), np.zeros((3, 0)), d, "sensors"),
                      self.command_filter)

    def design_summary(self) -> dict:
        """The sampled closed loop of the rigid design on the flexible model (``summary.json``)."""
        return {"gain_shape": [3, 6], **self.design, **self.filter_summary()}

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
        v = pd_feedback(NUMPY, *self.gains, error_rotvec(ref.quaternion, meas.quaternion), meas.body_rate - ref.rate)
        # T = T_ff + v through the structural filter placed as filter_on says (F(T) or T_ff + F(v))
        return ControlOutput(torque=self.commanded(feedforward(self.inertia, ref, meas), v))
