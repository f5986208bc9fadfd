"""Linear MPC (casadi) for slews with torque, torque-rate and tip-deflection limits.

On the design model's ZOH discretisation (:mod:`flexsat.controllers.design`), with the error state
x_k = x_c - x_ref and the torque T_k = T_ff,k + v_k (T_ff the controllers' feed-forward,
:func:`flexsat.controllers.design.feedforward`), the horizon-N problem

    min  sum_{k<N} x_k' Q x_k + v_k' R v_k + x_N' P x_N
    s.t. x_{k+1} = Phi x_k + Gamma v_k,
         |T_ff,k + v_k| <= T_max                              (per axis),
         |T_k - T_{k-1}| <= dT_max dt                          (optional),
         |tip_j(x_k + x_ref,k)| <= w_max, k = 1..N              (optional)

is condensed (x eliminated: X = S_x x_0 + S_u V) into a dense QP in V. Each step first tries the
unconstrained minimiser V* = -H^-1 g: the QP is convex, so when V* meets every bound it is the
optimum, exactly, at the cost of one matrix-vector product; only when a constraint binds is the
QP solved. It is built once, with
casadi's ``conic`` interface to ``daqp`` (the fastest here by measurement: ~1.6 ms per solve at
nx = 30, N = 40, against ~2.7 ms for qpOASES and ~45 ms for sparse OSQP), and re-solved every step
with the current state and the reference's feed-forward as data. P is the LQR Riccati solution, so
without active constraints the first move equals the LQR's. Every solve's status is checked; on a
failure the controller applies the saturated LQR torque for that step and counts it
(``info["fallback"]``). Solve times are reported in ``info["solve_time_s"]``.
"""

from __future__ import annotations

import contextlib
import io
import sys
import time
from dataclasses import dataclass

import numpy as np

from flexsat.common.io import fd_redirected
from flexsat.common.params import between, int_range, param
from flexsat.hardware.arrays import NUMPY
from flexsat.model.feedforward import reference_torque
from flexsat.model.interface import ControlContext, ControlOutput, Measurement
from flexsat.model.maneuver import ReferenceSample

from .base import Controller
from .design import Feedback, check_delay, design_model, feedforward, loop_summary
from .laws import issued, rate_rows, tip_bound_active, tip_rows, torque_rows, within
from .lqr import (
    MODAL_FEEDBACK,
    LQRWeights,
    ObserverStaged,
    build_observer,
    design_lqr,
    measurement_vector,
    verify_loop,
)

__all__ = ["MPC", "MPCParams"]

QP_SOLVERS = ("daqp", "qpoases", "osqp")


@contextlib.contextmanager
def _c_stdout_silenced():
    """Silence standard output at both levels: ``sys.stdout`` (casadi routes its messages there) and
    file descriptor 1 (where a C library writes directly)."""
    sys.stdout.flush()
    with fd_redirected(1):
        try:
            with contextlib.redirect_stdout(io.StringIO()):
                yield
        finally:
            _flush_c_stdio()  # what the library buffered goes to /dev/null too


#: Per process: (design model, its MPC design) by (id(model), dt, params, limit). A campaign's runs
#: share one design model, so each worker builds the condensed QP once (~60 ms at N = 40).
_DESIGNS: dict = {}


def _flush_c_stdio() -> None:
    import ctypes

    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):  # pragma: no cover - no C library to flush
        pass


def condensed_matrices(phi: np.ndarray, gamma: np.ndarray,
                       horizon: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """S_x (N n, n), S_u (N n, N m) and S_w (N n, N n) with
    [x_1 .. x_N] = S_x x_0 + S_u [v_0 .. v_{N-1}] + S_w [w_0 .. w_{N-1}] for
    x_{k+1} = Phi x_k + Gamma v_k + w_k.

    Parameters
    ----------
    phi : ndarray, shape (n, n)
    gamma : ndarray, shape (n, m)
    horizon : int
        N, steps.
    """
    n, m = gamma.shape
    sx = np.zeros((horizon * n, n))
    su = np.zeros((horizon * n, horizon * m))
    sw = np.zeros((horizon * n, horizon * n))
    power = np.eye(n)
    powers = []
    for k in range(horizon):
        powers.append(power)  # Phi^k
        power = phi @ power
        sx[k * n : (k + 1) * n] = power
    for k in range(horizon):
        for j in range(k + 1):
            su[k * n : (k + 1) * n, j * m : (j + 1) * m] = powers[k - j] @ gamma
            sw[k * n : (k + 1) * n, j * n : (j + 1) * n] = powers[k - j]
    return sx, su, sw


@dataclass(frozen=True)
class MPCParams(LQRWeights):
    """Parameters of the MPC: the LQR stage weights, the horizon and the constraints.

    Parameters
    ----------
    attitude_weight, rate_weight, modal_weight, modal_rate_weight, torque_weight, integral_weight : float
        Stage weights, see :class:`flexsat.controllers.lqr.LQRWeights` (the terminal weight is the
        matching Riccati solution; integral_weight is unused).
    horizon : int
        N, control steps, 1..100 (a solve takes ~1.3 ms at 40, ~10 ms at 100, ~65 ms at 200).
    torque_rate_limit : float, optional
        N m/s per axis.
    tip_bound : float, optional
        Bound on |elastic deflection| at every tip point, m.
    solver : str
        casadi QP solver: "daqp", "qpoases" or "osqp".
    delay_compensation : bool
        With ``[controller] delay_steps`` d > 0: solve from the state predicted d intervals ahead
        (the LQR's Smith predictor) against the reference of that time; false: refused when the
        delay destabilises the unconstrained loop.
    modal_feedback : str
        "kalman" (default): plan from the Kalman filter's estimate on the design model (the LQR's);
        "truth": from the truth model's modal coordinates matched by shape.
    attitude_noise, rate_noise, torque_noise, modal_process_noise : float
        The Kalman design's sensor and process noise: rad, rad/s, N m, kg^1/2 m (as the LQR's).
    """

    horizon: int = param(40, "-", "prediction horizon, control steps (at most 100: ~10 ms a solve)",
                         int_range(1, 100))
    torque_rate_limit: float | None = param(None, "N m/s", "torque-rate limit per axis", between(1e-6, 1e4))
    tip_bound: float | None = param(None, "m", "bound on |tip deflection|", between(1e-6, 10))
    solver: str = param("daqp", "", "casadi QP solver", choices=QP_SOLVERS)
    delay_compensation: bool = param(True, "", "with delay_steps > 0, solve from the state predicted that many "
                                     "intervals ahead (Smith predictor)")
    modal_feedback: str = param("kalman", "", "flexible states: Kalman estimate on the design model (flight-like) "
                                "or the truth model's (matched by shape)", choices=MODAL_FEEDBACK)
    attitude_noise: float = param(1e-5, "rad", "attitude sensor noise (Kalman design)", between(1e-12, 1))
    rate_noise: float = param(1e-6, "rad/s", "rate sensor noise (Kalman design)", between(1e-12, 1))
    torque_noise: float = param(1e-2, "N m", "torque disturbance (Kalman design)", between(1e-12, 100))
    modal_process_noise: float = param(1e-6, "kg^1/2 m", "modal process noise per control interval (Kalman design)",
                                       between(0, 1))


class MPC(ObserverStaged, Controller):
    """Condensed linear MPC (see the module docstring).

    Parameters
    ----------
    params : MPCParams, optional
        Or its fields as keywords (``horizon``, ``tip_bound``, the weights, ...).
    **fields
        The fields of ``MPCParams``.
    """

    name = "mpc"
    Params = MPCParams
    stage = "MPCStage"

    def reset(self, context: ControlContext) -> None:
        """Design the LQR (gain and terminal weight) and build the condensed QP once (reused for the same
        design model object, interval, limit and parameters).

        Parameters
        ----------
        context : ControlContext
            Model, control interval, torque limit and maneuver of the run.
        """
        self.reset_filter(context)
        key = (id(context.model), context.dt, self.params, tuple(np.asarray(context.torque_limit).tolist()))
        cached = _DESIGNS.get(key)
        if cached is None or cached[0] is not context.model:
            cached = (context.model, self._design(context))
            _DESIGNS[key] = cached
            while len(_DESIGNS) > 8:  # a few design models per process at most
                _DESIGNS.pop(next(iter(_DESIGNS)))
        for name, value in cached[1].items():
            setattr(self, name, value)
        d = context.delay_steps
        self.observer = build_observer(self.dm, self.params, context,
                                       predict=bool(d and self.params.delay_compensation))
        self.delayed_radius = None
        if d:  # the unconstrained MPC is the LQR (its terminal weight): check that loop
            gain = self.k_lqr
            if self.observer.predictor is not None:
                gain = gain @ self.observer.predictor.matrix
            self.delayed_radius = check_delay(self.dm.phi, self.dm.gamma, gain, d, self.name, context.dt)
        self.loop_radius = verify_loop(self.dm, self.feedback(), d, self.name)
        self.limit = context.torque_limit
        self.slew = context.maneuver
        self.t_prev = np.zeros(3)
        self.fallbacks = 0

    @property
    def reads_modal_state(self) -> bool:
        """True when the plan starts from the truth model's modal coordinates (``modal_feedback = "truth"``)."""
        return self.params.modal_feedback == "truth"

    def feedback(self) -> Feedback:
        """The unconstrained loop (the LQR gain on the observer's state, the structural filter after it) as a
        :class:`Feedback`."""
        return self.observer.feedback(self.k_lqr, filt=self.command_filter)

    def python_loop_reason(self) -> str | None:
        """Why the MPC has no compiled stage (:class:`flexsat.controllers.stages.MPCStage`: its unconstrained step
        compiled, its QP in Python where a bound binds), or None: the observer's reasons, and a structural filter."""
        reason = super().python_loop_reason()
        if reason is None and self.command_filter is not None:
            reason = "the MPC with a structural filter has no compiled stage"
        return reason

    def _design(self, context: ControlContext) -> dict:
        """The LQR and the condensed QP for this design model, interval, limit and parameters."""
        import casadi  # imported only when an MPC is built

        p = self.params
        dm = self.dm = design_model(context.model, context.dt)
        lqr = self.lqr = design_lqr(dm, p)
        self.k_lqr = lqr.gain
        m, big_n = 3, p.horizon
        p_term = lqr.riccati  # the LQR's own Riccati solution: without active constraints MPC = LQR
        sx, su, sw = condensed_matrices(dm.phi, dm.gamma, big_n)
        n = lqr.q.shape[0]
        qbar = np.zeros((big_n * n, big_n * n))  # block diagonal: Q on the first N - 1 blocks, P last
        for i in range(big_n):
            qbar[i * n:(i + 1) * n, i * n:(i + 1) * n] = lqr.q if i < big_n - 1 else p_term
        rbar = np.kron(np.eye(big_n), lqr.r)
        # cost x0'Q x0 + X' Qbar X + V' Rbar V with X = Sx x0 + Su V
        self.h = 2.0 * (su.T @ qbar @ su + rbar)
        self.h = 0.5 * (self.h + self.h.T)
        self.g_x = 2.0 * su.T @ qbar @ sx
        self.g_w = 2.0 * su.T @ qbar @ sw
        rows = []
        if p.torque_rate_limit is not None:
            d = np.eye(big_n * m) - np.eye(big_n * m, k=-m)  # v_k - v_{k-1}
            rows.append(d)
        if p.tip_bound is not None:
            tip_bar = np.kron(np.eye(big_n), dm.tip)
            # rows scaled by the bound so that the solver's feasibility tolerance is relative to it
            scale = 1.0 / p.tip_bound
            self.tip_sx, self.tip_su, self.tip_sw = (scale * tip_bar @ sx, scale * tip_bar @ su,
                                                     scale * tip_bar @ sw)
            self.tip_ref = scale * dm.tip
            rows.append(self.tip_su)
        self.a = np.vstack(rows) if rows else np.zeros((0, big_n * m))
        opts = {"error_on_fail": False}
        if p.solver == "qpoases":
            opts["printLevel"] = "none"
        elif p.solver == "osqp":
            opts["osqp"] = {"verbose": False}
        with _c_stdout_silenced():  # qpOASES prints its licence banner from C when its plugin loads
            self.qp = casadi.conic("mpc", p.solver, {"h": casadi.DM(self.h).sparsity(),
                                                     "a": casadi.DM(self.a).sparsity()}, opts)
        self.h_inv = np.linalg.inv(self.h)
        names = ("dm", "lqr", "k_lqr", "h", "h_inv", "g_x", "g_w", "a", "qp", "tip_sx", "tip_su", "tip_sw", "tip_ref")
        return {name: getattr(self, name) for name in names if hasattr(self, name)}

    def design_summary(self) -> dict:
        """The unconstrained loop (= the LQR's), the horizon and the QP's size (``summary.json``)."""
        closed = self.dm.phi - self.dm.gamma @ self.k_lqr
        out = {"gain_shape": list(self.k_lqr.shape), "modal_feedback": self.params.modal_feedback,
               **loop_summary(closed, self.dm.gamma, self.dm.dt),
               "horizon": self.params.horizon, "qp_variables": int(self.h.shape[0]),
               "qp_constraints": int(self.a.shape[0]), "closed_loop_spectral_radius": self.loop_radius,
               **self.filter_summary()}
        if self.delayed_radius is not None:
            out["delayed_spectral_radius"] = self.delayed_radius
        return out

    def _reference(self, t: float, meas: Measurement) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Over the horizon: feed-forward torques T_ff,k (N, 3), reference states x_ref,k for k = 0..N
        (N + 1, n) and the reference's drift w_k = Phi x_ref,k + Gamma I alpha_ref,k - x_ref,k+1 (N, n),
        which makes the predictions exact for the design model.

        T_ff,0 is the controllers' feed-forward (:func:`flexsat.controllers.design.feedforward`: the
        measured rate and wheel momentum); later steps take the reference's rate and hold the
        measured wheel momentum (they set only the torque bounds). The drift takes the linear part
        I alpha_ref: the gyroscopic part cancels the plant's, which the linear model does not have."""
        dm = self.dm
        times = t + dm.dt * np.arange(self.params.horizon + 1)
        theta, rate, acc = self.slew.angle_profile(times)
        axis = np.asarray(self.slew.axis)
        alpha = acc[:, None] * axis[None, :]
        x_ref = dm.reference_states(rate[:, None] * axis[None, :], alpha)
        # the drift needs the reference's own attitude (linear about the slew axis); the error
        # state's attitude entries are measured relative to it
        x_ref[:, 0:3] = (theta - theta[0])[:, None] * axis[None, :]
        omega = rate[:, None] * axis[None, :]
        u_ff = reference_torque(dm.inertia, alpha[:-1], omega[:-1], meas.wheel_momentum)
        u_ff[0] = feedforward(dm.inertia, self.slew.at(t), meas)
        drift = x_ref[:-1] @ dm.phi.T + alpha[:-1] @ dm.inertia.T @ dm.gamma.T - x_ref[1:]
        return u_ff, x_ref, drift

    def __call__(self, t: float, meas: Measurement, ref: ReferenceSample) -> ControlOutput:
        p = self.params
        obs = self.observer
        step = obs.reference_step(self.slew, t) if obs.kf is not None else None
        x0 = obs.estimate(measurement_vector(self.dm, obs.layout, meas, ref), step)
        if obs.predictor is not None:  # the command acts d intervals from now: plan from that state
            x0 = obs.ahead(x0)
            t = t + obs.delay * self.dm.dt
        u_ff, x_ref, drift = self._reference(t, meas)
        w = drift.ravel()
        ff = u_ff.ravel()
        start = time.perf_counter()
        g = self.g_x @ x0 + self.g_w @ w
        v = -self.h_inv @ g  # the unconstrained minimiser: if it is feasible it is the QP's optimum
        rows = [torque_rows(NUMPY, v, ff, np.tile(self.limit, p.horizon))]  # the QP's bounds, as the stage's
        if p.torque_rate_limit is not None:  # (ff_k + v_k) - (ff_k-1 + v_k-1); the first from the applied torque
            rows.append(rate_rows(NUMPY, v, ff, self.t_prev, p.torque_rate_limit * self.dm.dt))
        if p.tip_bound is not None:
            base = self.tip_sx @ x0 + self.tip_sw @ w + (x_ref[1:] @ self.tip_ref.T).ravel()
            rows.append(tip_rows(NUMPY, self.tip_su @ v, base))
        ok = within(NUMPY, *rows)
        if not ok:  # a constraint binds: the active-set solver (the rows of self.a: the rate rows, the tip rows)
            lba, uba = (np.concatenate([r[i] for r in rows[1:]]) if rows[1:] else np.zeros(0) for i in (1, 2))
            sol = self.qp(h=self.h, g=g, a=self.a, lbx=rows[0][1], ubx=rows[0][2], lba=lba, uba=uba)
            ok = bool(self.qp.stats()["success"])
            v = np.asarray(sol["x"]).ravel()
        elapsed = time.perf_counter() - start
        info = {"solve_time_s": elapsed, "fallback": float(not ok)}
        if p.tip_bound is not None:
            info["tip_bound_active"] = 0.0
        if ok:
            torque = u_ff[0] + v[:3]
            if p.tip_bound is not None:  # predicted |tip| within 0.1 % of the bound somewhere in the horizon
                info["tip_bound_active"] = tip_bound_active(NUMPY, self.tip_su @ v, base)
        else:  # saturated LQR for this step
            self.fallbacks += 1
            torque = np.clip(u_ff[0] - self.k_lqr @ x0, -self.limit, self.limit)
        self.t_prev = np.clip(torque, -self.limit, self.limit)  # the plan's last torque (its rate limit's start)
        if self.command_filter is not None:  # the structural filter's output is commanded, and fed to the estimator
            # filter_on = "feedback": the plan's feedback is its command minus the feed-forward it is built about
            torque = self.filtered(torque) if self.filter_on == "command" else self.commanded(u_ff[0], torque - u_ff[0])
        obs.issue(*issued(NUMPY, torque, u_ff[0], self.limit, self.dm.inertia, self.slew.at(t).acceleration))
        return ControlOutput(torque=torque, info=info)
