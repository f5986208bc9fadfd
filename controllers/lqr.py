"""LQR attitude-maneuver and vibration-suppression controller (python-control ``dlqr``).

The controller tracks the slew reference with its feed-forward torque and regulates the error
state of the design model (:mod:`flexsat.controllers.design`):

    T_k = I alpha_ref - K (x_c - x_ref) [- K_i z],   z_{k+1} = z_k + dt e_att  (integral action),

with K from ``control.dlqr`` on the exact ZOH discretisation at the controller rate, weights on the
attitude error (1/rad^2), rates (s^2/rad^2), modal coordinates and modal rates (vibration
suppression) and torque (1/(N m)^2). The design helper checks the closed-loop poles itself:
``dlqr`` can return a marginally stable loop without complaint.

By default the controller uses the full state (a perfect observer). With ``estimator="kalman"``
it runs a steady-state Kalman filter on attitude and rate measurements (and optionally the tip
deflections), as a flight system must: modal coordinates are not measured.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from flexsat.interface import ControlContext, ControlOutput, Measurement
from flexsat.maneuver import ReferenceSample
from flexsat.params import ParameterError, between, int_range, param, validate
from flexsat.rotations import error_rotvec

from .base import Controller
from .design import DesignModel, StatePredictor, check_delay, design_model, loop_summary

__all__ = ["LQR", "LQRParams", "LQRWeights", "LQRDesign", "design_lqr", "checked_dlqr", "design_kalman"]


@dataclass(frozen=True)
class LQRWeights:
    """Diagonal LQR weights (per unit squared of each state and input).

    Parameters
    ----------
    attitude_weight : float
        On the attitude error, 1/rad^2.
    rate_weight : float
        On the rate error, s^2/rad^2.
    modal_weight : float
        On the modal coordinates (vibration), 1/(kg m^2).
    modal_rate_weight : float
        On the modal rates, s^2/(kg m^2).
    torque_weight : float
        On the torque, 1/(N m)^2 (> 0).
    integral_weight : float
        On the attitude-error integral (with integral action), 1/(rad s)^2.
    """

    attitude_weight: float = param(1e4, "1/rad^2", "LQR weight on attitude error", between(0, 1e12))
    rate_weight: float = param(1e5, "s^2/rad^2", "weight on rate error", between(0, 1e12))
    modal_weight: float = param(1.0, "1/(kg m^2)", "weight on modal coordinates (vibration)",
                                 between(0, 1e12))
    modal_rate_weight: float = param(1e2, "s^2/(kg m^2)", "weight on modal rates", between(0, 1e12))
    torque_weight: float = param(1.0, "1/(N m)^2", "weight on torque", between(1e-12, 1e12))
    integral_weight: float = param(1e2, "1/(rad s)^2", "weight on the attitude-error integral (with integral)",
                                   between(0, 1e12))

    def __post_init__(self) -> None:
        validate(self)


ESTIMATORS = ("none", "kalman")


@dataclass(frozen=True)
class LQRParams(LQRWeights):
    """Parameters of the LQR controller: the weights, integral action and the estimator.

    Parameters
    ----------
    attitude_weight, rate_weight, modal_weight, modal_rate_weight, torque_weight, integral_weight : float
        See :class:`LQRWeights`.
    integral : bool
        Add attitude-error integral action.
    estimator : str
        "none" (full state from the simulator) or "kalman" (from attitude and rate measurements).
    measure_tip : bool
        The Kalman filter also measures the tip deflections.
    attitude_noise, rate_noise, tip_noise : float
        Sensor noise standard deviations for the Kalman design: rad, rad/s, m.
    torque_noise : float
        Process noise on the torque for the Kalman design, N m.
    noise_seed : int, optional
        With the Kalman estimator, add seeded white noise of those levels to its measurements.
    delay_compensation : bool
        With ``[controller] delay_steps`` d > 0 (full state, no integral action): command for the state
        predicted d intervals ahead from the commands already issued (a Smith predictor on the design
        model), x_k+d = Phi^d x_k + sum_j Phi^(d-1-j) Gamma v_k-d+j, so the nominal loop keeps the
        undelayed poles; false: the plain law, refused when the delay destabilises it.
    """

    integral: bool = param(False, "", "add attitude-error integral action")
    estimator: str = param("none", "", "state source", choices=ESTIMATORS)
    measure_tip: bool = param(False, "", "Kalman filter also measures the tip deflections")
    attitude_noise: float = param(1e-5, "rad", "attitude sensor noise (Kalman design)",
                                   between(1e-12, 1))
    rate_noise: float = param(1e-6, "rad/s", "rate sensor noise (Kalman design)", between(1e-12, 1))
    tip_noise: float = param(1e-4, "m", "tip sensor noise (Kalman design)", between(1e-12, 1))
    torque_noise: float = param(1e-2, "N m", "torque disturbance (Kalman design)", between(1e-12, 100))
    noise_seed: int | None = param(None, "", "add seeded sensor noise of those levels (Kalman only)",
                                  int_range(0, 2**63 - 1))
    delay_compensation: bool = param(True, "", "with delay_steps > 0, command for the state predicted that many "
                                     "intervals ahead (Smith predictor)")

    def __post_init__(self) -> None:
        validate(self)
        if self.noise_seed is not None and self.estimator != "kalman":
            raise ParameterError("noise_seed", self.noise_seed,
                                 "sensor noise applies to the Kalman estimator (estimator = 'kalman')")


@dataclass(frozen=True)
class LQRDesign:
    """Gain, Riccati solution and verified closed loop.

    Attributes
    ----------
    gain : ndarray, shape (3, n) or (3, n + 3)
        State feedback (the last three columns act on the attitude-error integral, if any).
    riccati : ndarray, shape of q
        S, the discrete Riccati solution (the MPC's terminal weight).
    poles : ndarray of complex, shape (n,) or (n + 3,)
        Closed-loop eigenvalues of phi - gamma K (discrete, |z| < 1).
    q, r : ndarray
        The weights used.
    integral : bool
        Whether the design has integral action.
    """

    gain: np.ndarray
    riccati: np.ndarray
    poles: np.ndarray
    q: np.ndarray
    r: np.ndarray
    integral: bool

    @property
    def spectral_radius(self) -> float:
        """max |z| of the closed loop."""
        return float(np.max(np.abs(self.poles)))


def _augmented(dm: DesignModel, integral: bool) -> tuple[np.ndarray, np.ndarray]:
    if not integral:
        return dm.phi, dm.gamma
    n = dm.n_states
    phi = np.zeros((n + 3, n + 3))
    phi[:n, :n] = dm.phi
    phi[n:, :3] = dm.dt * np.eye(3)
    phi[n:, n:] = np.eye(3)
    gamma = np.vstack([dm.gamma, np.zeros((3, 3))])
    return phi, gamma


def design_lqr(dm: DesignModel, weights: LQRWeights | None = None, integral: bool = False,
               max_spectral_radius: float = 1.0 - 1e-6) -> LQRDesign:
    """Discrete LQR on the design model; raises if the loop is not strictly stable.

    Parameters
    ----------
    dm : DesignModel
    weights : LQRWeights
    integral : bool
        Augment with the attitude-error integral (weight ``weights.integral_weight``).
    max_spectral_radius : float
        Largest admissible |z| of the closed loop.
    """
    weights = weights if weights is not None else LQRWeights()
    n, nm = dm.n_states, dm.n_modes
    q = np.zeros(n)
    q[0:3] = weights.attitude_weight
    q[3 : 3 + nm] = weights.modal_weight
    q[3 + nm : 6 + nm] = weights.rate_weight
    q[6 + nm :] = weights.modal_rate_weight
    if integral:
        q = np.concatenate([q, np.full(3, weights.integral_weight)])
    qm = np.diag(q)
    r = np.eye(3) * weights.torque_weight
    phi, gamma = _augmented(dm, integral)
    gain, riccati, poles = checked_dlqr(phi, gamma, qm, r, max_spectral_radius)
    return LQRDesign(gain, riccati, poles, qm, r, integral)


def checked_dlqr(phi: np.ndarray, gamma: np.ndarray, q: np.ndarray, r: np.ndarray,
                 max_spectral_radius: float = 1.0 - 1e-6) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``control.dlqr``: gain K (u = -K x), Riccati solution S and closed-loop poles, verified stable.

    Raises ``ValueError`` if max |eig(phi - gamma K)| >= ``max_spectral_radius``: python-control can
    return a marginal loop (e.g. an unweighted rigid mode) without complaint.

    Parameters
    ----------
    phi, gamma : ndarray
        x_{k+1} = phi x_k + gamma u_k.
    q, r : ndarray
        State and input weights.
    max_spectral_radius : float
        Largest admissible |z|.
    """
    import control  # python-control is imported only when an LQR is designed

    try:
        gain, riccati, _ = control.dlqr(phi, gamma, q, r)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise ValueError(f"LQR weights admit no stabilising solution ({exc}); weight every "
                         "uncontrolled-but-stabilisable state, or add damping") from None
    gain = np.asarray(gain)
    poles = np.linalg.eigvals(phi - gamma @ gain)  # checked here, not taken on trust
    radius = float(np.max(np.abs(poles)))
    if not radius < max_spectral_radius:
        raise ValueError(f"LQR weights give a marginal closed loop (max |z| = {radius:.9f} >= "
                         f"{max_spectral_radius}); increase the attitude/rate weights")
    return gain, np.asarray(riccati), poles


@dataclass(frozen=True)
class KalmanFilter:
    """Steady-state discrete Kalman filter on the design model's error state."""

    gain: np.ndarray  # (n, n_meas)
    h: np.ndarray  # (n_meas, n)
    phi: np.ndarray
    gamma: np.ndarray

    def predict(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        return self.phi @ x + self.gamma @ v

    def update(self, x_pred: np.ndarray, y: np.ndarray) -> np.ndarray:
        return x_pred + self.gain @ (y - self.h @ x_pred)


def design_kalman(dm: DesignModel, attitude_noise: float, rate_noise: float, torque_noise: float,
                  tip_noise: float | None = None) -> KalmanFilter:
    """Kalman filter from attitude (rad) and rate (rad/s) measurements, optionally the six tip
    deflections (m), with process noise on the torque (N m) and a small modal excitation.

    Parameters
    ----------
    dm : DesignModel
    attitude_noise : float
        Attitude measurement noise, rad (1 sigma).
    rate_noise : float
        Rate measurement noise, rad/s.
    torque_noise : float
        Process noise on the torque, N m.
    tip_noise : float, optional
        Tip deflection measurement noise, m; None: the tips are not measured.
    """
    n, nm = dm.n_states, dm.n_modes
    h = np.zeros((6, n))
    h[0:3, 0:3] = np.eye(3)
    h[3:6, 3 + nm : 6 + nm] = np.eye(3)
    noise = [attitude_noise] * 3 + [rate_noise] * 3
    if tip_noise is not None:
        h = np.vstack([h, dm.tip])
        noise += [tip_noise] * 6
    rn = np.diag(np.square(noise))
    qn = torque_noise**2 * dm.gamma @ dm.gamma.T + 1e-12 * np.eye(n)
    # filter (measurement-update) form: P from the DARE, K_f = P H' (H P H' + R)^-1
    p = scipy.linalg.solve_discrete_are(dm.phi.T, h.T, qn, rn)
    gain = p @ h.T @ np.linalg.inv(h @ p @ h.T + rn)
    est_poles = np.linalg.eigvals((np.eye(n) - gain @ h) @ dm.phi)
    if not np.max(np.abs(est_poles)) < 1.0:
        raise ValueError("Kalman filter: the estimator is not stable for these noise levels")
    return KalmanFilter(gain, h, dm.phi, dm.gamma)


class LQR(Controller):
    """LQR slew controller with feed-forward, optional integral action and Kalman estimator.

    Parameters
    ----------
    params : LQRParams, optional
        Or its fields as keywords (``attitude_weight``, ``integral``, ``estimator``, ...).
    **fields
        The fields of ``LQRParams``.
    """

    name = "lqr"
    Params = LQRParams
    design: LQRDesign | None = None

    def reset(self, context: ControlContext) -> None:
        """Design the gain (and Kalman filter) on the model at the control interval.

        Parameters
        ----------
        context : ControlContext
            Model, control interval, torque limit and maneuver of the run.
        """
        p = self.params
        self.dm = design_model(context.model, context.dt)
        self.design = design_lqr(self.dm, p, p.integral)
        self.delayed_radius = None
        self.predictor = None
        d = context.delay_steps
        if d:
            phi, gamma = _augmented(self.dm, p.integral)
            gain = self.design.gain
            if p.delay_compensation and not p.integral and p.estimator == "none":
                self.predictor = StatePredictor.build(self.dm, d)
                gain = gain @ self.predictor.matrix  # u_k = -K x_k+d on the state [x_k, v_k-d .. v_k-1]
            self.delayed_radius = check_delay(phi, gamma, gain, d, self.name, context.dt)
            self.slew = context.maneuver
        self.limit = context.torque_limit
        self.z = np.zeros(3)
        self.kf = None
        if p.estimator == "kalman":
            self.kf = design_kalman(self.dm, p.attitude_noise, p.rate_noise, p.torque_noise,
                                    p.tip_noise if p.measure_tip else None)
            self.x_hat = np.zeros(self.dm.n_states)
            self.v_prev = np.zeros(3)
            self.first = True
            self.rng = np.random.default_rng(p.noise_seed) if p.noise_seed is not None else None

    def affine_law(self):
        """The full-state law without integral action as an :class:`flexsat.closed_loop.AffineLaw`
        (the simulator's compiled fast path); None with a Kalman estimator or integral action."""
        if self.kf is not None or self.params.integral:
            return None
        from flexsat.closed_loop import AffineLaw

        dm = self.dm
        return AffineLaw(self.design.gain, dm.inertia, dm.coupling, dm.modal_stiffness)

    def design_summary(self) -> dict:
        """Gain shape and the verified sampled closed loop (and the estimator's) for ``summary.json``."""
        out = {"gain_shape": list(self.design.gain.shape), **loop_summary(self.design.poles, self.dm.dt)}
        if self.delayed_radius is not None:
            out["delayed_spectral_radius"] = self.delayed_radius
        if self.kf is not None:
            est = np.linalg.eigvals((np.eye(self.dm.n_states) - self.kf.gain @ self.kf.h) @ self.dm.phi)
            out["estimator_spectral_radius"] = float(np.max(np.abs(est)))
        return out

    def state(self, meas: Measurement, ref: ReferenceSample) -> np.ndarray:
        """The error state the gain acts on: measured, or estimated by the Kalman filter.

        Parameters
        ----------
        meas : Measurement
        ref : ReferenceSample
        """
        if self.kf is None:
            return self.dm.error_state(meas, ref)
        p = self.params
        # measurements of the error state: y = H (x_c - x_ref)
        y = np.concatenate([error_rotvec(ref.quaternion, meas.quaternion), meas.body_rate - ref.rate])
        if p.measure_tip:
            y = np.concatenate([y, meas.tip - self.dm.tip @ self.dm.reference_state(ref)])
        if self.rng is not None:
            sigma = np.r_[np.full(3, p.attitude_noise), np.full(3, p.rate_noise), np.full(y.size - 6, p.tip_noise)]
            y = y + sigma * self.rng.standard_normal(y.size)
        pred = self.x_hat if self.first else self.kf.predict(self.x_hat, self.v_prev)
        self.first = False
        self.x_hat = self.kf.update(pred, y)
        return self.x_hat

    def __call__(self, t: float, meas: Measurement, ref: ReferenceSample) -> ControlOutput:
        x = self.state(meas, ref)
        k = self.design.gain
        n = self.dm.n_states
        if self.predictor is not None:  # the command acts d intervals from now: aim at that state
            future = self.slew.at(t + self.predictor.delay * self.dm.dt)
            u_ff = self.dm.feedforward(future)
            v = -k[:, :n] @ self.predictor.predict(x)
            self.predictor.issue(np.clip(u_ff + v, -self.limit, self.limit) - u_ff)
            return ControlOutput(torque=u_ff + v)
        u_ff = self.dm.feedforward(ref)
        v = -k[:, :n] @ x
        if self.params.integral:
            v -= k[:, n:] @ self.z
            self.z = self.z + self.dm.dt * x[:3]
        torque = u_ff + v
        if self.kf is not None:
            self.v_prev = np.clip(torque, -self.limit, self.limit) - u_ff
        return ControlOutput(torque=torque)
