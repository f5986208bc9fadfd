"""LQR attitude-maneuver and vibration-suppression controller (python-control ``dlqr``).

The controller tracks the slew reference with its feed-forward torque and regulates the error
state of the design model (:mod:`flexsat.controllers.design`):

    T_k = T_ff - K (x_c - x_ref) [- K_i z],   z_{k+1} = z_k + dt e_att  (integral action, of the
    measured attitude error),  T_ff = I alpha_ref + omega x (I omega + h_w)
    (:func:`flexsat.controllers.design.feedforward`),

with K from ``control.dlqr`` on the exact ZOH discretisation at the controller rate, weights on the
attitude error (1/rad^2), rates (s^2/rad^2), modal coordinates and modal rates (vibration
suppression) and torque (1/(N m)^2). The design helper checks the closed-loop poles itself:
``dlqr`` can return a marginally stable loop without complaint.

By default the controller uses the full state (a perfect observer). With ``estimator="kalman"``
it runs a steady-state Kalman filter on attitude and rate measurements (and optionally the tip
deflections), as a flight system must: modal coordinates are not measured.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from flexsat.common.cache import digest, memoized, remembered
from flexsat.common.params import ParameterError, between, int_range, param, validate
from flexsat.common.rotations import error_rotvec
from flexsat.dynamics.layout import AttitudeLayout
from flexsat.hardware.arrays import NUMPY
from flexsat.model.interface import ControlContext, ControlOutput, Measurement
from flexsat.model.maneuver import ReferenceSample

from . import design as design_module
from .base import Controller
from .design import (
    DesignModel,
    Feedback,
    KalmanDesign,
    Observer,
    check_delay,
    design_kalman_filter,
    design_model,
    loop_summary,
    stabilizing_dare,
    uncontrollable,
)
from .laws import integral_step, issued, lqr_feedback, sensor_measurement

__all__ = ["verify_loop", "LQR", "LQRParams", "LQRWeights", "LQRDesign", "design_lqr", "checked_dlqr", "design_kalman",
           "sensor_layout", "measurement_vector", "build_observer", "MODAL_FEEDBACK", "ObserverStaged"]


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

    attitude_weight: float = param(1e4, "1/rad^2", "LQR weight on attitude error",
                                   between(0, 1e12, open_lo=True, note="an unweighted attitude leaves the rigid "
                                           "rotation out of the cost: no gain stabilises it"))
    rate_weight: float = param(2e3, "s^2/rad^2", "weight on rate error (2e3: the default meets [controller] criteria; "
                               "1e5 before issue 35 left a 0.095 s delay margin)", between(0, 1e12))
    modal_weight: float = param(1.0, "1/(kg m^2)", "weight on modal coordinates (vibration)",
                                 between(0, 1e12))
    modal_rate_weight: float = param(1.0, "s^2/(kg m^2)", "weight on modal rates (1: the modes gain-stabilised; 1e2 "
                                     "before issue 35)", between(0, 1e12))
    torque_weight: float = param(1.0, "1/(N m)^2", "weight on torque", between(1e-12, 1e12))
    integral_weight: float = param(1e2, "1/(rad s)^2", "weight on the attitude-error integral (with integral)",
                                   between(0, 1e12))

    def __post_init__(self) -> None:
        validate(self)


#: ``modal_feedback``: the flexible states from a Kalman filter on the design model, or read from the truth.
MODAL_FEEDBACK = ("kalman", "truth")


@dataclass(frozen=True)
class LQRParams(LQRWeights):
    """Parameters of the LQR controller: the weights, integral action and the estimator.

    Parameters
    ----------
    attitude_weight, rate_weight, modal_weight, modal_rate_weight, torque_weight, integral_weight : float
        See :class:`LQRWeights`.
    integral : bool
        Add attitude-error integral action.
    modal_feedback : str
        "kalman" (default, flight-like): the gain acts on a steady-state Kalman filter's estimate of
        the error state, on the controller's own design model, from the attitude and rate it is given
        (and the optional tip sensors); "truth": on the truth model's modal coordinates, matched to the
        design model's modes by shape (MAC), allowed only when every design mode has a match.
    measure_tip : bool
        The Kalman filter also measures the six elastic tip deflections.
    attitude_noise, rate_noise, tip_noise : float
        Sensor noise standard deviations for the Kalman design: rad, rad/s, m.
    torque_noise : float
        Process noise of the Kalman design: 1 sigma of a white torque held over each control interval, per
        axis, N m (Q gains torque_noise^2 Gamma Gamma').
    modal_process_noise : float
        Process noise of the Kalman design on each modal coordinate: 1 sigma of its unmodelled change over
        one control interval, kg^1/2 m (Q gains modal_process_noise^2 on each eta's diagonal entry; the
        default 1e-6 is the one-step prediction error of the default slew's residual AS(1,1) vibration,
        4.6e-5 kg^1/2 m at 0.91 Hz, under a 2.5 % frequency error: 0.025 x 5.73 rad/s x 0.1 s x 4.6e-5).
    noise_seed : int, optional
        With the Kalman filter, add seeded white noise of those levels to its measurements.
    delay_compensation : bool
        With ``[controller] delay_steps`` d > 0 (no integral action): command for the state
        predicted d intervals ahead from the commands already issued (a Smith predictor on the design
        model), x_k+d = Phi^d x_k + sum_j Phi^(d-1-j) Gamma v_k-d+j, so the nominal loop keeps the
        undelayed poles; false: the plain law, refused when the delay destabilises it.
    """

    integral: bool = param(False, "", "add attitude-error integral action")
    modal_feedback: str = param("kalman", "", "flexible states: Kalman estimate on the design model (flight-like) "
                                "or the truth model's (matched by shape)", choices=MODAL_FEEDBACK)
    measure_tip: bool = param(False, "", "Kalman filter also measures the tip deflections")
    attitude_noise: float = param(1e-5, "rad", "attitude sensor noise (Kalman design)",
                                   between(1e-12, 1))
    rate_noise: float = param(1e-6, "rad/s", "rate sensor noise (Kalman design)", between(1e-12, 1))
    tip_noise: float = param(1e-4, "m", "tip sensor noise (Kalman design)", between(1e-12, 1))
    torque_noise: float = param(1e-2, "N m", "torque disturbance (Kalman design)", between(1e-12, 100))
    modal_process_noise: float = param(1e-6, "kg^1/2 m", "modal process noise per control interval (Kalman design)",
                                       between(0, 1))
    noise_seed: int | None = param(None, "-", "add seeded sensor noise of those levels (Kalman only)",
                                  int_range(0, 2**63 - 1))
    delay_compensation: bool = param(True, "", "with delay_steps > 0, command for the state predicted that many "
                                     "intervals ahead (Smith predictor)")

    def __post_init__(self) -> None:
        validate(self)
        if self.integral and self.integral_weight == 0:
            raise ParameterError("integral_weight", self.integral_weight, "must be > 0 with integral = true: an "
                                 "unweighted integral is left out of the cost and marginal (|z| = 1)")
        if self.noise_seed is not None and self.modal_feedback != "kalman":
            raise ParameterError("noise_seed", self.noise_seed,
                                 "sensor noise applies to the Kalman filter (modal_feedback = 'kalman')")
        if self.measure_tip and self.modal_feedback != "kalman":
            raise ParameterError("measure_tip", self.measure_tip,
                                 "tip sensors feed the Kalman filter (modal_feedback = 'kalman')")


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
    """Discrete LQR on the design model; raises if the loop is not strictly stable (designed once per design
    model object and weights in a process, :func:`flexsat.common.cache.remembered`).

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
    # only what the design reads: an LQRParams' or MPCParams' other fields (a campaign run's noise seed, the
    # horizon) do not change it
    key = ("lqr", tuple(float(getattr(weights, f.name)) for f in dataclasses.fields(LQRWeights)), bool(integral),
           float(max_spectral_radius))
    return remembered(dm, key, lambda: _design_lqr(dm, weights, bool(integral), float(max_spectral_radius)))


def _design_lqr(dm: DesignModel, weights: LQRWeights, integral: bool, max_spectral_radius: float) -> LQRDesign:
    n, lay = dm.n_states, AttitudeLayout(dm.n_modes)
    q = np.zeros(n)
    q[lay.attitude] = weights.attitude_weight
    q[lay.modal] = weights.modal_weight
    q[lay.body_rate] = weights.rate_weight
    q[lay.modal_rate] = weights.modal_rate_weight
    if integral:
        q = np.concatenate([q, np.full(3, weights.integral_weight)])
    qm = np.diag(q)
    r = np.eye(3) * weights.torque_weight
    phi, gamma = _augmented(dm, integral)
    gain, riccati, poles = checked_dlqr(phi, gamma, qm, r, max_spectral_radius)
    return LQRDesign(gain, riccati, poles, qm, r, integral)


def checked_dlqr(phi: np.ndarray, gamma: np.ndarray, q: np.ndarray, r: np.ndarray,
                 max_spectral_radius: float = 1.0 - 1e-6) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``control.dlqr``'s answer: gain K = (R + Gamma'S Gamma)^-1 Gamma'S Phi (u = -K x), Riccati solution S
    (:func:`flexsat.controllers.design.stabilizing_dare`, the Kalman filter's guard too: scipy's solve, then
    its fallbacks) and closed-loop poles, verified stable.

    Raises ``ValueError`` if no stabilising solution exists, or if max |eig(phi - gamma K)| >=
    ``max_spectral_radius``: a Riccati solver can return a marginal loop (e.g. an unweighted rigid mode)
    without complaint.

    Parameters
    ----------
    phi, gamma : ndarray
        x_{k+1} = phi x_k + gamma u_k.
    q, r : ndarray
        State and input weights.
    max_spectral_radius : float
        Largest admissible |z|.
    """
    def solve() -> dict:
        import scipy.linalg  # imported only when an LQR is designed (a cache miss)

        s = stabilizing_dare(phi, gamma, q, r, "LQR weights", "weight every uncontrolled-but-stabilisable state "
                             "(attitude_weight, rate_weight, modal_weight, modal_rate_weight), or give the modes "
                             "damping ([model] damping)")
        k = scipy.linalg.solve(gamma.T @ s @ gamma + r, gamma.T @ s @ phi)  # as control.dlqr computes it
        return {"gain": np.asarray(k, dtype=float), "riccati": np.asarray(s, dtype=float)}

    arrays = tuple(np.asarray(m, dtype=float) for m in (phi, gamma, q, r))
    phi, gamma, q, r = arrays
    found = memoized("dlqr", arrays, solve, (__file__, design_module.__file__), ("scipy",))
    gain, riccati = found["gain"], found["riccati"]
    poles = np.linalg.eigvals(phi - gamma @ gain)  # checked here, not taken on trust
    radius = float(np.max(np.abs(poles)))
    if not np.isfinite(radius) or not radius < max_spectral_radius:
        unreached = np.isfinite(radius) and np.all(uncontrollable(phi - gamma @ gain, gamma)[
            np.abs(np.linalg.eig(phi - gamma @ gain)[0]) >= max_spectral_radius])  # in eig's order
        if unreached:
            fix = ("the torque cannot reach that motion (an uncontrollable mode, as good as undamped): no weight "
                   "damps it; give the modes damping ([model] damping) or keep fewer modes ([model] modes)")
        else:
            fix = ("increase the attitude/rate weights relative to torque_weight (attitude_weight, rate_weight; "
                   "integral_weight with integral; modal_weight, modal_rate_weight)")
        raise ValueError(f"LQR weights give a marginal closed loop (max |z| = {radius:.9f} >= "
                         f"{max_spectral_radius}); {fix}")
    return gain, riccati, poles


def design_kalman(dm: DesignModel, attitude_noise: float, rate_noise: float, torque_noise: float,
                  tip_noise: float | None = None, accelerometers: tuple[int, ...] = (),
                  accelerometer_noise: float = 1e-4, strain_gauges: tuple[int, ...] = (),
                  strain_noise: float = 1e-7, modal_process_noise: float = 0.0) -> KalmanDesign:
    """Kalman filter from attitude (rad) and rate (rad/s) measurements, optionally the six tip
    deflections (m) and tip accelerometers (m/s^2), with process noise on the torque (N m)
    (:func:`flexsat.controllers.design.design_kalman_filter`), designed once per design model object and
    noise levels in a process (:func:`flexsat.common.cache.remembered`).

    Parameters
    ----------
    dm : DesignModel
    attitude_noise : float
        Attitude measurement noise, rad (1 sigma).
    rate_noise : float
        Rate measurement noise, rad/s.
    torque_noise : float
        Process noise on the torque, N m (1 sigma, held over each interval).
    tip_noise : float, optional
        Tip deflection measurement noise, m; None: the tips are not measured.
    accelerometers : tuple of int
        Tip points (indices of :data:`flexsat.model.reduced.TIP_POINTS`) with an accelerometer.
    accelerometer_noise : float
        Their noise, m/s^2.
    strain_gauges : tuple of int
        Strain points (indices of :data:`flexsat.model.reduced.STRAIN_POINTS`) with a gauge.
    strain_noise : float
        Their noise (strain, -).
    modal_process_noise : float
        Process noise on each modal coordinate, kg^1/2 m per control interval (1 sigma).
    """
    key = ("kalman", float(attitude_noise), float(rate_noise), float(torque_noise),
           None if tip_noise is None else float(tip_noise), tuple(accelerometers), float(accelerometer_noise),
           tuple(strain_gauges), float(strain_noise), float(modal_process_noise))
    return remembered(dm, key, lambda: _design_kalman(dm, attitude_noise, rate_noise, torque_noise, tip_noise,
                                                      accelerometers, accelerometer_noise, strain_gauges,
                                                      strain_noise, modal_process_noise))


def _design_kalman(dm, attitude_noise, rate_noise, torque_noise, tip_noise, accelerometers, accelerometer_noise,
                   strain_gauges, strain_noise, modal_process_noise=0.0) -> KalmanDesign:
    fb = sensor_layout(tip_noise is not None, accelerometers, strain_gauges)
    noise = np.r_[np.full(3, attitude_noise), np.full(3, rate_noise),
                  np.full(6 if tip_noise is not None else 0, tip_noise or 0.0),
                  np.full(len(accelerometers), accelerometer_noise), np.full(len(strain_gauges), strain_noise)]
    return design_kalman_filter(dm, fb, noise, torque_noise, modal_process_noise)


def sensor_layout(tip: bool, accelerometers: tuple[int, ...] = (), strain_gauges: tuple[int, ...] = ()) -> Feedback:
    """The measurement layout of a controller on sensors (no law yet).

    Parameters
    ----------
    tip : bool
        The six tip deflections are measured.
    accelerometers : tuple of int
        Tip points with an accelerometer (indices of :data:`flexsat.model.reduced.TIP_POINTS`).
    strain_gauges : tuple of int
        Strain points with a gauge (indices of :data:`flexsat.model.reduced.STRAIN_POINTS`).
    """
    empty = np.zeros((0, 0))
    return Feedback(empty, empty, empty, empty, "sensors", tip, tuple(accelerometers), tuple(strain_gauges))


def measurement_vector(dm: DesignModel, layout: Feedback, meas: Measurement, ref: ReferenceSample) -> np.ndarray:
    """y_k of :func:`flexsat.controllers.design.measurement_matrices` from a measurement, about the reference:
    the whole error state (``"state"``), or the attitude error (rotation vector of q_ref^-1 q, rad),
    the rate error (rad/s), the tip deflections less their quasi-static reference (m) and the tip
    accelerations (m/s^2).

    Parameters
    ----------
    dm : DesignModel
    layout : Feedback
    meas : Measurement
    ref : ReferenceSample
    """
    if layout.measures == "state":
        return dm.error_state(meas, ref)
    e = error_rotvec(ref.quaternion, meas.quaternion)
    tip = (meas.tip, dm.tip, dm.reference_state(ref)) if layout.tip else ()
    parts = [sensor_measurement(NUMPY, e, meas.body_rate - ref.rate, *tip)]
    if layout.accelerometers:
        parts.append(np.asarray(meas.acceleration, dtype=float))
    if layout.strain_gauges:
        gauges = dm.strain[list(layout.strain_gauges)]
        parts.append(np.asarray(meas.strain, dtype=float) - gauges @ dm.reference_state(ref))
    return np.concatenate(parts)


def build_observer(dm: DesignModel, p, context: ControlContext, predict: bool) -> Observer:
    """The observer of an LQR or MPC with parameters ``p`` (``modal_feedback``, the noise levels) on
    the sensors of ``context``.

    Parameters
    ----------
    dm : DesignModel
    p : LQRParams or MPCParams
    context : ControlContext
    predict : bool
        Use a Smith predictor for the context's delay.
    """
    if p.modal_feedback == "truth":
        layout = Feedback(*(np.zeros((0, 0)),) * 4, measures="state")
        return Observer(dm, layout, None, context.delay_steps, predict)
    tip = bool(getattr(p, "measure_tip", False))
    kf = design_kalman(dm, p.attitude_noise, p.rate_noise, p.torque_noise, p.tip_noise if tip else None,
                       context.accelerometers, context.accelerometer_noise, context.strain_gauges, context.strain_noise,
                       p.modal_process_noise)
    return Observer(dm, sensor_layout(tip, context.accelerometers, context.strain_gauges), kf, context.delay_steps,
                    predict)


def verify_loop(dm: DesignModel, fb: Feedback, delay: int, who: str) -> float:
    """max |z| of the whole sampled loop on the design model (plant, sensors, delay and the controller's
    estimator, predictor and integrator: :func:`flexsat.controllers.margins.closed_loop_matrix`);
    a ``ValueError`` naming the controller when it is not strictly stable.

    Parameters
    ----------
    dm : DesignModel
    fb : Feedback
    delay : int
        Control intervals.
    who : str
        The controller's name.
    """
    from .margins import closed_loop_matrix

    def radius_of() -> float:
        return float(np.max(np.abs(np.linalg.eigvals(closed_loop_matrix(dm, fb, delay)))))

    radius = remembered(dm, ("loop", digest(fb), int(delay)), radius_of)  # once per design and law
    if not radius < 1.0 - 1e-9:
        raise ValueError(f"{who}: the sampled loop with its estimator and {delay} intervals of delay is unstable on "
                         f"its design model (max |z| = {radius:.6f}); lower the gains or the delay")
    return radius


class ObserverStaged:
    """The compiled stage of a controller acting on an :class:`~flexsat.controllers.design.Observer` (the LQR's and
    the MPC's, written once): ``stage`` names its class in :mod:`flexsat.controllers.stages`, built as
    ``stage(controller, run)``; a measurement with tip accelerometers or strain gauges has none (the run takes the
    Python loop, :meth:`python_loop_reason` says why)."""

    #: The stage's class name in :mod:`flexsat.controllers.stages`.
    stage = ""

    def python_loop_reason(self) -> str | None:
        """Why the controller has no compiled stage (:meth:`compiled_stage` None: the run takes the Python loop), or
        None."""
        layout = self.observer.layout
        if layout.accelerometers or layout.strain_gauges:
            return f"the {self.name.upper()} reading tip accelerometers or strain gauges has no compiled stage"
        return None

    def compiled_stage(self, run):
        """The law as its stage (:attr:`stage`, the compiled closed loop); None when :meth:`python_loop_reason`
        gives a reason.

        Parameters
        ----------
        run : flexsat.dynamics.loop.LoopContext
        """
        if self.python_loop_reason():
            return None
        from . import stages

        return getattr(stages, self.stage)(self, run)

    def attitude_estimate(self) -> np.ndarray | None:
        """The Kalman filter's attitude-error estimate at the last instant commanded (rad, body axes, shape (3,);
        :meth:`flexsat.controllers.design.Observer.attitude_estimate`), None without a Kalman filter: what the run
        records as ``controller_attitude_estimate``."""
        return self.observer.attitude_estimate()


class LQR(ObserverStaged, Controller):
    """LQR slew controller with feed-forward, optional integral action, on a Kalman estimate (LQG)
    by default.

    The law, each control instant k (see :mod:`flexsat.controllers.lqr` and the README's
    "The LQR as built"):

        T_k = T_ff,k + v_k,  T_ff = I alpha_ref + omega x (I omega + h_w),  v_k = -K x_k [- K_i z_k],

    x_k the error state [e_att, eta - eta_qs, omega - omega_ref, eta'] of the design model
    (:meth:`flexsat.controllers.design.DesignModel.reference_state`: eta_qs = -K_eta^-1 M_eta,theta
    alpha_ref, the quasi-static deflection the reference's acceleration causes), K = ``control.dlqr``
    of (Phi, Gamma) with Q = diag(attitude_weight I3, modal_weight I_N, rate_weight I3,
    modal_rate_weight I_N) and R = torque_weight I3 (integral: Q gains integral_weight I3 on z).
    x_k is the Kalman filter's estimate (``modal_feedback = "kalman"``) or the truth mapped by shape
    (``"truth"``).

    Parameters
    ----------
    params : LQRParams, optional
        Or its fields as keywords (``attitude_weight``, ``integral``, ``modal_feedback``, ...).
    **fields
        The fields of ``LQRParams``.
    """

    name = "lqr"
    Params = LQRParams
    stage = "LQRStage"
    design: LQRDesign | None = None

    @property
    def reads_modal_state(self) -> bool:
        """True when the law reads the truth model's modal coordinates (``modal_feedback = "truth"``)."""
        return self.params.modal_feedback == "truth"

    def reset(self, context: ControlContext) -> None:
        """Design the gain (and Kalman filter) on the model at the control interval.

        Parameters
        ----------
        context : ControlContext
            Model, control interval, torque limit and maneuver of the run.
        """
        p = self.params
        self.reset_filter(context)
        self.dm = design_model(context.model, context.dt)
        self.design = design_lqr(self.dm, p, p.integral)
        d = context.delay_steps
        self.observer = build_observer(self.dm, p, context, predict=bool(d and p.delay_compensation
                                                                         and not p.integral))
        self.kf = self.observer.kf
        self.delayed_radius = None
        if d:
            self.delayed_radius = check_delay(*self._delay_check(), d, self.name, context.dt)
        self.loop_radius = verify_loop(self.dm, self.feedback(), d, self.name)
        self.slew = context.maneuver
        self.limit = context.torque_limit
        self.z = np.zeros(3)
        self.rng = np.random.default_rng(p.noise_seed) if p.noise_seed is not None else None

    def _delay_check(self):
        """(phi, gamma, gain) of the delayed loop on the full state (the filter's own delay handling aside)."""
        phi, gamma = _augmented(self.dm, self.params.integral)
        gain = self.design.gain
        pred = self.observer.predictor
        if pred is not None:
            gain = gain @ pred.matrix  # u_k = -K x_k+d on the state [x_k, v_k-d .. v_k-1]
        return phi, gamma, gain

    def _closed_loop(self):
        phi, gamma = _augmented(self.dm, self.params.integral)
        return phi - gamma @ self.design.gain, gamma

    def feedback(self) -> Feedback:
        """The linear feedback law (estimator, predictor, gain and structural filter) as a :class:`Feedback`
        (the margins')."""
        n = self.dm.n_states
        k = self.design.gain
        return self.observer.feedback(k[:, :n], k[:, n:] if self.params.integral else None, self.command_filter)

    def full_state_gain(self) -> np.ndarray | None:
        """K (3, 2 (3 + N)) of T = T_ff - K (x - x_ref) on the design model's error state, for the full-state law
        without integral action, delay or structural filter (the drive-angle robustness check); None otherwise."""
        if self.kf is not None or self.params.integral or self.observer.delay or self.command_filter is not None:
            return None
        return self.design.gain

    def design_summary(self) -> dict:
        """Gain shape and the verified sampled closed loop (and the estimator's) for ``summary.json``."""
        out = {"gain_shape": list(self.design.gain.shape), "modal_feedback": self.params.modal_feedback,
               **loop_summary(*self._closed_loop(), self.dm.dt)}
        out["closed_loop_spectral_radius"] = self.loop_radius
        if self.delayed_radius is not None:
            out["delayed_spectral_radius"] = self.delayed_radius
        if self.kf is not None:
            out["estimator_spectral_radius"] = self.kf.spectral_radius(self.dm)
            out["estimator_measurements"] = int(self.kf.h.shape[0])
        out.update(self.filter_summary())
        return out

    def state(self, meas: Measurement, ref: ReferenceSample, t: float | None = None) -> np.ndarray:
        """The error state the gain acts on: measured, or estimated by the Kalman filter (whose prior
        follows the slew's reference when the time ``t`` is given).

        Parameters
        ----------
        meas : Measurement
        ref : ReferenceSample
        t : float, optional
            s.
        """
        y = measurement_vector(self.dm, self.observer.layout, meas, ref)
        if self.rng is not None:
            y = y + self.kf.noise * self.rng.standard_normal(y.size)
        self.measured_attitude = y[:3]
        step = self.observer.reference_step(self.slew, t) if (t is not None and self.kf is not None) else None
        return self.observer.estimate(y, step)

    def __call__(self, t: float, meas: Measurement, ref: ReferenceSample) -> ControlOutput:
        x = self.state(meas, ref, t)
        k = self.design.gain
        n = self.dm.n_states
        obs = self.observer
        aimed = self.slew.at(t + obs.delay * self.dm.dt) if obs.predictor is not None else ref  # the command's time
        u_ff = self.dm.feedforward(aimed, meas)
        if self.params.integral:
            v = lqr_feedback(NUMPY, k[:, :n], obs.ahead(x), k[:, n:], self.z)
            self.z = integral_step(NUMPY, self.z, self.dm.dt, self.measured_attitude)  # the sensed error: no bias
        else:
            v = lqr_feedback(NUMPY, k[:, :n], obs.ahead(x))
        torque = self.commanded(u_ff, v)  # through the structural filter (F(u_ff + v) or u_ff + F(v)): what is
        # commanded, and what the estimator is fed; the filter's linear model takes the feed-forward's I alpha_ref
        # (its gyroscopic part cancels omega x I omega)
        obs.issue(*issued(NUMPY, torque, u_ff, self.limit, self.dm.inertia, aimed.acceleration))
        return ControlOutput(torque=torque)
