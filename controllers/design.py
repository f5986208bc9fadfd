"""The attitude design model: the reduced model with the hub translation condensed out.

Torques cannot change the spacecraft's linear momentum, so the translation states are
uncontrollable (and LQR would have no stabilising solution with them). With no external force and
the spacecraft starting at rest, the linear momentum stays zero, M_tt v + M_t,(theta,eta) [omega,
eta'] = 0, and eliminating v gives the attitude–flexible model on q_c = [theta (3), eta (N)]

    M_c = M_cc - M_ct M_tt^-1 M_tc,   M_c q_c'' + C_c q_c' + K_c q_c = B_c T,

with the same K and C (they do not involve translation). Its state is x_c = [theta, eta, theta',
eta'] (2 (3 + N)); the controllers work on the error from the reference, x_c - x_ref.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexsat.dynamics import zoh_matrices
from flexsat.interface import Measurement
from flexsat.maneuver import ReferenceSample
from flexsat.reduced import ReducedModel, first_order
from flexsat.rotations import error_rotvec

__all__ = ["DesignModel", "design_model"]


@dataclass(frozen=True)
class DesignModel:
    """Continuous and ZOH-discrete attitude design model (see :func:`design_model`).

    Attributes
    ----------
    a, b : ndarray, shapes (n, n), (n, 3)
        x' = a x + b T, n = 2 (3 + N).
    phi, gamma : ndarray
        x_{k+1} = phi x_k + gamma T_k over the control interval ``dt``.
    tip : ndarray, shape (6, n)
        Elastic tip deflections (m) from the state.
    inertia : ndarray, shape (3, 3)
        Whole-spacecraft inertia (the theta block of M_c), kg m^2.
    dt : float
        Control interval, s.
    n_modes : int
        N.
    modal_stiffness : ndarray, shape (N,)
        omega_k^2, 1/s^2.
    coupling : ndarray, shape (3, N)
        The theta-eta block of M_c.
    """

    a: np.ndarray
    b: np.ndarray
    phi: np.ndarray
    gamma: np.ndarray
    tip: np.ndarray
    inertia: np.ndarray
    dt: float
    n_modes: int
    modal_stiffness: np.ndarray
    coupling: np.ndarray  # (3, N) M_c theta-eta block

    @property
    def n_states(self) -> int:
        return self.a.shape[0]

    def reference_states(self, rate: np.ndarray, acceleration: np.ndarray) -> np.ndarray:
        """x_ref = [0, eta_qs, omega_ref, 0] for reference body rates and accelerations.

        The attitude entries are zero (the error frame), the rate entries the reference rate, and
        the modal entries the quasi-static deflection eta_qs = -K^-1 M_eta,theta alpha_ref.

        Parameters
        ----------
        rate, acceleration : ndarray, shape (n_times, 3)
            rad/s and rad/s^2, body axes.

        Returns
        -------
        ndarray, shape (n_times, n_states)
        """
        n = self.n_modes
        rate = np.atleast_2d(rate)
        x = np.zeros((rate.shape[0], self.n_states))
        x[:, 3 + n : 6 + n] = rate
        if n:
            x[:, 3 : 3 + n] = -(np.atleast_2d(acceleration) @ self.coupling) / self.modal_stiffness
        return x

    def reference_state(self, ref: ReferenceSample) -> np.ndarray:
        """:meth:`reference_states` of one reference sample, shape (n_states,).

        Parameters
        ----------
        ref : ReferenceSample
        """
        return self.reference_states(ref.rate, ref.acceleration)[0]

    def feedforward(self, ref: ReferenceSample) -> np.ndarray:
        """Rigid feed-forward torque I alpha_ref, N m.

        Parameters
        ----------
        ref : ReferenceSample
        """
        return self.inertia @ ref.acceleration

    def error_state(self, meas: Measurement, ref: ReferenceSample) -> np.ndarray:
        """x_c - x_ref from a full measurement: attitude error as the rotation vector of
        R_ref^-1 R (body axes), rate, modal coordinates and rates.

        Parameters
        ----------
        meas : Measurement
        ref : ReferenceSample
        """
        x = np.concatenate([error_rotvec(ref.quaternion, meas.quaternion), meas.modal,
                            meas.body_rate, meas.modal_rate])
        return x - self.reference_state(ref)


def design_model(model: ReducedModel, dt: float) -> DesignModel:
    """Condense the translation out of ``model`` and discretise it with a ZOH of ``dt`` s.

    Parameters
    ----------
    model : ReducedModel
    dt : float
        Control interval, s.
    """
    n = model.n_modes
    m = model.mass
    keep = np.r_[3:6, 6 : 6 + n]
    trans = np.r_[0:3]
    mc = m[np.ix_(keep, keep)] - m[np.ix_(keep, trans)] @ np.linalg.solve(m[np.ix_(trans, trans)],
                                                                           m[np.ix_(trans, keep)])
    kc = model.stiffness[np.ix_(keep, keep)]
    cc = model.damping_matrix[np.ix_(keep, keep)]
    bc = model.input_matrix[np.ix_(keep, np.r_[0:3])]
    a, b = first_order(mc, cc, kc, bc)
    nd = 3 + n
    phi, gamma = zoh_matrices(a, b, dt)
    tip = np.zeros((6, 2 * nd))
    tip[:, 3:nd] = model.tip_matrix
    return DesignModel(a, b, phi, gamma, tip, mc[:3, :3].copy(), float(dt), n,
                       np.diag(model.stiffness)[6:].copy(), mc[:3, 3:].copy())
