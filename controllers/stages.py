"""The controllers' compiled stages (:class:`flexsat.dynamics.loop.Stage`): the same laws as their
``__call__`` (:mod:`flexsat.controllers.laws`, each written once on an array namespace), as casadi expressions
for the compiled closed loop (:mod:`flexsat.dynamics.loop`).

Each stage reads what the controller is shown (``seen_quaternion``, ``seen_rate``, the truth's modal
signals for ``modal_feedback = "truth"``), the reference, and writes ``command``; the gains and
matrices are data, so one compiled library serves every design of the same structure.
"""

from __future__ import annotations

import numpy as np

from flexsat.common.rotations import error_rotvec
from flexsat.dynamics.build import dense_product
from flexsat.dynamics.layout import AttitudeLayout, MemoryLayout
from flexsat.dynamics.loop import Stage, conj_mul, feedforward, rotvec
from flexsat.hardware.arrays import casadi_arrays

from .laws import (
    integral_step,
    issued,
    kalman_update,
    lqr_feedback,
    mapped_modes,
    pd_feedback,
    predicted,
    quasi_static,
    rate_rows,
    reference_state,
    sensor_measurement,
    state_measurement,
    tip_bound_active,
    tip_rows,
    torque_rows,
    within,
)

__all__ = ["LQRStage", "PDStage", "ProfileStage", "reference_steps"]


def reference_steps(slew, dm, t: np.ndarray) -> np.ndarray:
    """:meth:`flexsat.controllers.design.Observer.reference_step` at every instant of ``t``, vectorised:
    Phi x_ref(t_k - dt) - x_ref(t_k), the attitude rows of x_ref(t_k - dt) the error of q_ref(t_k - dt)
    against q_ref(t_k) (x_ref: :meth:`~flexsat.controllers.design.DesignModel.reference_states`), shape
    (t.size, n). The reference states are zero where the reference rests at both instants (same
    attitude, no rate, no acceleration), and so is the step: only the other rows are computed, the
    product by Phi too (a long run's hour at rest costs a zero array; BLAS may round a row of a product
    of fewer rows differently, ~1e-16 relative).

    Parameters
    ----------
    slew : Slew
    dm : DesignModel
    t : ndarray, shape (n,)
        s.
    """
    q0, r0, a0 = slew.references(t - dm.dt)
    q1, r1, a1 = slew.references(t)
    moving = np.any(q0 != q1, axis=1) | np.any(r0 != 0.0, axis=1) | np.any(a0 != 0.0, axis=1)
    moving |= np.any(r1 != 0.0, axis=1) | np.any(a1 != 0.0, axis=1)
    rows = np.flatnonzero(moving)
    out = np.zeros((t.size, dm.n_states))
    if rows.size:
        x0 = dm.reference_states(r0[rows], a0[rows])
        x0[:, 0:3] = error_rotvec(q1[rows], q0[rows])
        out[rows] = x0 @ dm.phi.T - dm.reference_states(r1[rows], a1[rows])
    return out


def _observer_data(dm, obs, run, gain, gain_i, limit, tip: bool) -> list[np.ndarray]:
    """The data of :class:`LQRStage` (and :class:`MPCStage`) up to their own: [K, K_i, I, M_eta,theta' (3, N), the
    modal map, the torque limit, Phi, Gamma, dt (s), K_eta (N, 1)] (eta_qs: :func:`~.laws.quasi_static`),
    then the Kalman filter's [L, H, feed, the tip rows (zeros without ``tip``)] and the Smith predictor's [Phi^d,
    inputs] where the observer has them."""
    n, nm = dm.n_states, dm.n_modes
    mm = np.eye(nm) if run.modal_map is None else np.asarray(run.modal_map, dtype=float)
    data = [gain, gain_i, dm.inertia, np.asarray(dm.coupling, dtype=float).reshape(3, nm), mm,
            np.asarray(limit).reshape(3, 1), dm.phi, dm.gamma, np.array([[dm.dt]]),
            np.asarray(dm.modal_stiffness, dtype=float).reshape(nm, 1)]
    if obs.kf is not None:
        data += [obs.kf.gain, obs.kf.h, obs.kf.feed, dm.tip[:, :] if tip else np.zeros((6, n))]
    if obs.predictor is not None:
        data += [obs.predictor.phi_d, obs.predictor.inputs]
    return data


def _filter_parts(controller) -> tuple[int, list[np.ndarray]]:
    """(3 m, [A_f, B_f, C_f, D_f]) of the controller's structural filter (:mod:`flexsat.controllers.filters`),
    (0, []) without one: the stage's memory ends with the filter's state, its data with the matrices."""
    filt = getattr(controller, "command_filter", None)
    if filt is None:
        return 0, []
    return filt.a.shape[0], [filt.a, filt.b, filt.c, filt.d]


def _filter_key(controller) -> str:
    """The stage key's part for the structural filter: "" without one, ``_f<3 m>`` on the command,
    ``_f<3 m>v`` on the feedback (``[controller] filter_on``: a different expression, a different build)."""
    filt = getattr(controller, "command_filter", None)
    if filt is None:
        return ""
    return f"_f{filt.a.shape[0]}" + ("v" if controller.filter_on == "feedback" else "")


def _commanded(ca, filter_on, data, state, feedforward, feedback):
    """(T_k, x_f,k+1) on casadi symbols (:func:`flexsat.controllers.filters.placed_step`, the Python loop's
    placement): ``data`` [A_f, B_f, C_f, D_f], ``state`` x_f,k."""
    from .filters import placed_step

    return placed_step(casadi_arrays(ca), filter_on, *data, state, feedforward, feedback)


def _filtered(ca, data, state, torque):
    """The filter's output and next state on casadi symbols (:func:`flexsat.controllers.filters.filter_step`,
    the Python loop's formula): ``data`` [A_f, B_f, C_f, D_f], ``state`` x_f,k."""
    from .filters import filter_step

    return filter_step(casadi_arrays(ca), *data, state, torque)


def _observer_memory(n: int, d: int, integral: bool = False, nf: int = 0, last_torque: bool = False) -> MemoryLayout:
    """The memory of :class:`LQRStage` (and :class:`MPCStage`), by block: x_hat (n), started (1), the issued
    commands v of the last d intervals (``history``, 3 d, newest first) and the one applied now (``applied``,
    3), the feed-forward likewise (``feedforward``, ``feedforward_applied``), z (``integral``, 3 with the
    integral), x_f (``filter``, the structural filter's state) and the last applied torque (``last_torque``,
    3, the MPC's).

    Parameters
    ----------
    n : int
        The design state's size.
    d : int
        The observer's delay, control intervals.
    integral : bool
    nf : int
        The structural filter's states (0 without).
    last_torque : bool
    """
    return MemoryLayout([("x_hat", n), ("started", 1), ("history", 3 * d), ("applied", 3), ("feedforward", 3 * d),
                         ("feedforward_applied", 3), ("integral", 3 if integral else 0), ("filter", nf),
                         ("last_torque", 3 if last_torque else 0)])


def _col(ca, m):
    return m if m.shape[1] == 1 else ca.reshape(m, m.numel(), 1)


class LQRStage(Stage):
    """:class:`flexsat.controllers.lqr.LQR` (and its observer, :class:`flexsat.controllers.design.Observer`)
    as a stage: the measurement vector (the error state on the truth, or the sensors' attitude and rate
    errors and tip deflections, plus the seeded noise), the steady-state Kalman update with the
    reference's step, the Smith predictor, the integral of the measured attitude error, the
    feed-forward at the (delay-aimed) reference, and the issued-command history.

    Memory (:func:`_observer_memory`): [x_hat (n), started (1), v history (3 (d + 1), newest first), feed-forward
    history (3 (d + 1)), z (3, with integral), x_f (3 m, the structural filter's state, with ``[controller] filters``)].
    Sequence per instant: [noise (n_y, when seeded), reference step Phi x_ref,k-1 - x_ref,k (n, with the
    Kalman filter), the aimed reference acceleration (3)]. The command is through the structural filter,
    F(T_ff + v) or T_ff + F(v) (``[controller] filter_on``), and that is what the history (the estimator's input)
    records.

    Parameters
    ----------
    lqr : LQR
        A reset LQR (its design, observer and slew).
    run : LoopContext
    """

    def __init__(self, lqr, run) -> None:
        p, obs, dm = lqr.params, lqr.observer, lqr.dm
        self.lqr, self.dm, self.obs = lqr, dm, obs
        n, d = dm.n_states, obs.delay
        self.n, self.d = n, d
        self.kalman = obs.kf is not None
        self.integral = bool(p.integral)
        self.predict = obs.predictor is not None
        self.tip = bool(obs.layout.tip) and self.kalman
        self.noise = lqr.rng is not None
        self.ny = obs.kf.h.shape[0] if self.kalman else n
        self.nf, fdata = _filter_parts(lqr)
        self.memory_layout = _observer_memory(n, d, self.integral, self.nf)
        self.n_memory = self.memory_layout.size
        self.n_sequence = (self.ny if self.noise else 0) + (n if self.kalman else 0) + 3
        gain = lqr.design.gain
        self.data = _observer_data(dm, obs, run, gain[:, :n], gain[:, n:] if self.integral else np.zeros((3, 3)),
                                   lqr.limit, self.tip) + fdata
        self.nplant = self.data[4].shape[1]
        self.reads = ("seen_quaternion", "seen_rate", "modal", "modal_rate", "tip", "wheel_momentum",
                      "ref_quaternion", "ref_rate", "ref_acceleration")
        self.writes = {"command": 3}
        self._record_estimate()
        self.key = (f"lqr_n{n}_m{dm.n_modes}_p{self.nplant}_d{d}_k{int(self.kalman)}_i{int(self.integral)}"
                    f"_s{int(self.predict)}_t{int(self.tip)}_w{int(self.noise)}_y{self.ny}"
                    + _filter_key(lqr))
        self.label = ("lqr" + ("+kalman" if self.kalman else "") + ("+integral" if self.integral else "")
                      + ("+filter" if self.nf else ""))

    def _record_estimate(self) -> None:
        """With the Kalman filter, write and record ``controller_attitude_estimate`` (3): the attitude block of the
        estimate x_hat at t_k (the memory's next ``x_hat``), what the Python loop records from
        :meth:`flexsat.controllers.design.Observer.attitude_estimate`."""
        self.records = {"controller_attitude_estimate": 3} if self.kalman else {}
        self.writes = self.writes | self.records

    def _estimated(self, x) -> dict:
        """The recorded signals of the estimate x (SX, the design state): its attitude block, with the Kalman filter."""
        return {name: x[AttitudeLayout(self.dm.n_modes).attitude] for name in self.records}

    def sequence(self, t: np.ndarray) -> np.ndarray:
        """The per-instant data at the instants ``t`` (see the class docstring).

        Parameters
        ----------
        t : ndarray, shape (n,)
            s.
        """
        dm, lqr, parts = self.dm, self.lqr, []
        if self.noise:  # the same stream the controller draws, one measurement vector per instant
            rng = np.random.default_rng(lqr.params.noise_seed)
            parts.append(lqr.kf.noise * rng.standard_normal((t.size, self.ny)))
        if self.kalman:  # Observer.reference_step at every instant, vectorised
            parts.append(reference_steps(lqr.slew, dm, t))
        if self.predict:  # the feed-forward aims at the command's own time
            parts.append(lqr.slew.references(t + self.d * dm.dt)[2])
        else:
            parts.append(lqr.slew.references(t)[2])
        return np.column_stack(parts)

    def _estimate(self, ca, signals, memory, seq, data):
        """The measurement vector y_k and the observer's estimate x_k (Observer.estimate), SX; the
        unused sequence and data after the observer's."""
        n, d, ny = self.n, self.d, self.ny
        gain, gain_i, inertia, coupling, mm, limit, phi, gamma, _, stiffness = data[:10]
        rest = data[10:]
        nm, ops, lay = self.dm.n_modes, casadi_arrays(ca), AttitudeLayout(self.dm.n_modes)
        q_ref, w_ref, a_ref = signals["ref_quaternion"], signals["ref_rate"], signals["ref_acceleration"]
        e_att = rotvec(ca, conj_mul(ca, q_ref, signals["seen_quaternion"]))
        eta_qs = quasi_static(ops, coupling, stiffness, a_ref) if nm else ca.SX(0, 1)
        if self.kalman:
            lk, h, feed, tipm = rest[:4]
            rest = rest[4:]
            tip = (signals["tip"], tipm, reference_state(ops, lay, eta_qs, w_ref)) if self.tip else ()
            y = sensor_measurement(ops, e_att, signals["seen_rate"] - w_ref, *tip)
        else:
            modal, modal_rate = mapped_modes(ops, mm, signals["modal"], signals["modal_rate"]) if nm \
                else (ca.SX(0, 1), ca.SX(0, 1))
            y = state_measurement(ops, lay, e_att, signals["seen_rate"] - w_ref, modal, modal_rate, eta_qs)
        iq = 0
        if self.noise:
            y = y + seq[0:ny]
            iq = ny
        lay = self.memory_layout
        x_hat, started = memory[lay["x_hat"]], memory[lay.index("started")]
        hist, applied = memory[lay["history"]], memory[lay["applied"]]
        if self.kalman:
            step = seq[iq: iq + n]
            iq += n
            x = kalman_update(ops, phi, gamma, lk, h, feed, x_hat, applied, started > 0.5, y,
                              memory[lay["feedforward_applied"]], step)
        else:
            x = y
        aimed = seq[iq: iq + 3]
        iq += 3
        if self.predict:
            phi_d, inputs = rest[:2]
            rest = rest[2:]
            older = ca.vertcat(*[hist[3 * j: 3 * j + 3] for j in range(d - 1, -1, -1)])
            ahead = predicted(ops, phi_d, inputs, x, older)
        else:
            ahead = x
        u_ff = feedforward(ca, inertia, aimed, signals["seen_rate"], signals["wheel_momentum"])
        return y, x, ahead, aimed, u_ff, seq[iq:], rest

    def _issue(self, ca, memory, x, torque, u_ff, aimed, data):
        """The observer's next memory after the command ``torque`` (Observer.issue of its saturated feedback part)."""
        n, d, lay = self.n, self.d, self.memory_layout
        v, ff_now = issued(casadi_arrays(ca), torque, u_ff, data[5], data[2], aimed)
        new_hist = ca.vertcat(v, memory[lay["history"]]) if d else v
        new_ffh = ca.vertcat(ff_now, memory[lay["feedforward"]]) if d else ff_now
        return ca.vertcat(x if self.kalman else ca.SX.zeros(n), 1.0, new_hist, new_ffh)

    def symbolic(self, ca, signals, memory, seq, data):
        """The command (and next memory) as casadi expressions (:meth:`flexsat.dynamics.loop.Stage.symbolic`).

        Parameters
        ----------
        ca : module
            casadi.
        signals : dict of str to SX
        memory, seq : SX
        data : list of SX
        """
        gain, gain_i, ops = data[0], data[1], casadi_arrays(ca)
        y, x, ahead, aimed, u_ff, _, rest = self._estimate(ca, signals, memory, seq, data)
        nxt_z = []
        if self.integral:
            z = memory[self.memory_layout["integral"]]
            v = lqr_feedback(ops, gain, ahead, gain_i, z)
            nxt_z = [integral_step(ops, z, data[8], y[0:3])]  # the interval as data, as every number of the design
        else:
            v = lqr_feedback(ops, gain, ahead)
        torque = u_ff + v
        if self.nf:  # the structural filter's output is the command, and what the estimator is fed
            torque, xf = _commanded(ca, self.lqr.filter_on, rest[-4:], memory[self.memory_layout["filter"]], u_ff, v)
            nxt_z.append(xf)
        nxt = ca.vertcat(self._issue(ca, memory, x, torque, u_ff, aimed, data), *nxt_z)
        return {"command": torque, **self._estimated(x)}, nxt


class PDStage(Stage):
    """:class:`flexsat.controllers.pd.RigidPD` (and the shaped PD) as a stage:
    T = T_ff(I, alpha_r, omega, h_w) - I (omega_n^2 e + 2 zeta omega_n (omega - omega_r)), with the
    reference (q_r, omega_r, alpha_r) the slew's or, for a shaping subclass, its shaped reference as the
    per-instant sequence (``controller.reference(t, ref)``), through the structural filter when there is one
    (memory: its state x_f, 3 m), on the whole command or on the feedback only (``[controller] filter_on``).

    Parameters
    ----------
    pd : RigidPD
        A reset PD.
    shaped : bool
        The reference is the controller's own (:meth:`RigidPD.reference`), given as the sequence.
    """

    reads = ("seen_quaternion", "seen_rate", "wheel_momentum", "ref_quaternion", "ref_rate", "ref_acceleration")
    writes = {"command": 3}

    def __init__(self, pd, shaped: bool) -> None:
        self.pd, self.shaped = pd, bool(shaped)
        self.n_memory, fdata = _filter_parts(pd)
        self.data = [pd.inertia, *pd.gains] + fdata
        self.n_sequence = 10 if self.shaped else 0
        self.key = f"pd_shaped{int(self.shaped)}" + _filter_key(pd)
        self.label = ("shaped-pd" if self.shaped else "pd") + ("+filter" if self.n_memory else "")

    def sequence(self, t: np.ndarray) -> np.ndarray:
        """The per-instant data at the instants ``t`` (see the class docstring).

        Parameters
        ----------
        t : ndarray, shape (n,)
            s.
        """
        if not self.shaped:
            return np.zeros((t.size, 0))
        from flexsat.model.maneuver import ReferenceSample

        slew = self.pd.slew
        q, r, a = slew.references(t)
        rows = []
        for k in range(t.size):
            s = self.pd.reference(float(t[k]), ReferenceSample(q[k], r[k], a[k]))
            rows.append(np.concatenate([s.quaternion, s.rate, s.acceleration]))
        return np.array(rows)

    def symbolic(self, ca, signals, memory, seq, data):
        """The command (and next memory) as casadi expressions (:meth:`flexsat.dynamics.loop.Stage.symbolic`).

        Parameters
        ----------
        ca : module
            casadi.
        signals : dict of str to SX
        memory, seq : SX
        data : list of SX
        """
        inertia, kp, kd = data[:3]
        if self.shaped:
            q_ref, w_ref, a_ref = seq[0:4], seq[4:7], seq[7:10]
        else:
            q_ref, w_ref, a_ref = signals["ref_quaternion"], signals["ref_rate"], signals["ref_acceleration"]
        e = rotvec(ca, conj_mul(ca, q_ref, signals["seen_quaternion"]))
        v = pd_feedback(casadi_arrays(ca), kp, kd, e, signals["seen_rate"] - w_ref)
        t_ff = feedforward(ca, inertia, a_ref, signals["seen_rate"], signals["wheel_momentum"])
        if self.n_memory:  # through the structural filter, placed as filter_on says
            torque, memory = _commanded(ca, self.pd.filter_on, data[3:], memory, t_ff, v)
        else:
            torque = t_ff + v
        return {"command": torque}, memory


class ProfileStage(Stage):
    """A command known before the run (open loop): the controller's torque at each instant as the sequence
    (:meth:`flexsat.controllers.open_loop.OpenLoop.profile`), through the structural filter when there is one
    (memory: its state x_f, 3 m).

    Parameters
    ----------
    controller : OpenLoop
        A reset open-loop controller (its command depends on t only).
    """

    n_sequence = 3
    writes = {"command": 3}
    key = "profile"
    label = "open-loop"

    def __init__(self, controller) -> None:
        self.controller = controller
        self.n_memory, self.data = _filter_parts(controller)
        if self.n_memory:
            self.key, self.label = f"profile_f{self.n_memory}", "open-loop+filter"

    def sequence(self, t: np.ndarray) -> np.ndarray:
        """The per-instant data at the instants ``t`` (see the class docstring).

        Parameters
        ----------
        t : ndarray, shape (n,)
            s.
        """
        return np.array([np.asarray(self.controller.profile(float(tk)), dtype=float) for tk in t]).reshape(-1, 3)

    def symbolic(self, ca, signals, memory, seq, data):
        """The command (and next memory) as casadi expressions (:meth:`flexsat.dynamics.loop.Stage.symbolic`).

        Parameters
        ----------
        ca : module
            casadi.
        signals : dict of str to SX
        memory, seq : SX
        data : list of SX
        """
        if self.n_memory:
            torque, memory = _filtered(ca, data, memory, seq)
            return {"command": torque}, memory
        return {"command": seq}, memory


class MPCStage(LQRStage):
    """:class:`flexsat.controllers.mpc.MPC` as a stage: its unconstrained step on the compiled loop, its QP in
    Python where a bound binds.

    Each instant the stage computes the observer's estimate (the LQR's: :meth:`LQRStage._estimate`, with
    the Smith predictor when the MPC has one) and the unconstrained minimiser of the condensed QP,
    V* = -H^-1 (G_x x_0 + G_w w) = M_x x_0 + V_w (V_w the reference drift's part, known before the run,
    per instant in the sequence), and checks it against every bound of the QP exactly as
    :meth:`MPC.__call__` does (torque limits about the feed-forward, the torque-rate rows with the last
    applied torque, the tip rows). Feasible: V* is the QP's optimum (the QP is convex) and T = T_ff,0 + V*_0.
    Infeasible: the stage writes ``stop``; the compiled call returns at that instant, :meth:`resolve`
    sets the Python MPC's state from the stage's memory (the observer's estimate, histories, the last
    applied torque) and calls it (its QP with the existing casadi solver, or its LQR fallback), and the
    instant is re-run with that torque forced (the sequence's force flag), so the run equals the
    Python loop's. Memory: the observer's (:class:`LQRStage`) then the last applied torque (3).

    Parameters
    ----------
    mpc : MPC
        A reset MPC.
    run : LoopContext
    """

    def __init__(self, mpc, run) -> None:
        p, obs, dm = mpc.params, mpc.observer, mpc.dm
        self.lqr, self.mpc, self.dm, self.obs = None, mpc, dm, obs
        n, d = dm.n_states, obs.delay
        self.n, self.d, self.horizon = n, d, p.horizon
        self.kalman, self.integral, self.noise = obs.kf is not None, False, False
        self.predict = obs.predictor is not None
        self.tip = bool(obs.layout.tip) and self.kalman
        self.ny = obs.kf.h.shape[0] if self.kalman else n
        self.rate = p.torque_rate_limit is not None
        self.bound = p.tip_bound is not None
        big = 3 * p.horizon
        self.memory_layout = _observer_memory(n, d, last_torque=True)
        self.n_memory = self.memory_layout.size
        self.n_sequence = (n if self.kalman else 0) + 3 + big + (big - 3) + (6 * p.horizon if self.bound else 0) + 4
        self.data = _observer_data(dm, obs, run, mpc.k_lqr, np.zeros((3, 3)), mpc.limit, False)
        self.data += [-mpc.h_inv @ mpc.g_x]
        if self.rate:
            self.data += [np.array([[p.torque_rate_limit * dm.dt]])]
        if self.bound:
            self.data += [mpc.tip_sx, mpc.tip_su]
        self.reads = ("seen_quaternion", "seen_rate", "modal", "modal_rate", "tip", "wheel_momentum",
                      "ref_quaternion", "ref_rate", "ref_acceleration")
        self.writes = {"command": 3, "stop": 1, "tip_bound_active": 1}
        self._record_estimate()
        self.info = {"tip_bound_active": 1} if self.bound else {}
        self.key = (f"mpc_n{n}_m{dm.n_modes}_p{self.data[4].shape[1]}_d{d}_k{int(self.kalman)}_s{int(self.predict)}"
                    f"_N{p.horizon}_r{int(self.rate)}_b{int(self.bound)}")
        self.label = "mpc" + ("+kalman" if self.kalman else "")
        self.resolved: dict[int, dict] = {}
        self.tip_active = None

    def sequence(self, t: np.ndarray) -> np.ndarray:
        """The per-instant data at the instants ``t`` (see the class docstring).

        Parameters
        ----------
        t : ndarray, shape (n,)
            s.
        """
        dm, slew = self.dm, self.mpc.slew
        parts = []
        if self.kalman:  # Observer.reference_step at t_k
            parts.append(reference_steps(slew, dm, t))
        aimed = t + (self.d * dm.dt if self.predict else 0.0)  # the plan's time
        parts.append(slew.references(aimed)[2])
        # MPC._reference over the horizon, in blocks of 256 plan times: a block whose horizons all miss the
        # slew [0, duration) rests over every horizon, so its rows are those of one resting instant (each
        # exactly zero; a long run's hour at the target costs a copy, not a horizon per instant); the
        # others are computed whole, as before (BLAS may round a row differently in a smaller product)
        span = self.horizon * dm.dt
        resting = (aimed + span < 0.0) | (aimed >= slew.duration)
        rest = self._horizon_rows(np.array([-span - 1.0, slew.duration]))
        blocks = []
        for lo in range(0, t.size, 256):
            if resting[lo: lo + 256].all():
                pick = np.where(aimed[lo: lo + 256] < 0.0, 0, 1)
                blocks.append([r[pick] for r in rest])
            else:
                blocks.append(self._horizon_rows(aimed[lo: lo + 256]))
        width = len(rest)
        parts += [np.vstack([b[i] for b in blocks]) if blocks else rest[i][:0] for i in range(width)]
        parts.append(np.zeros((t.size, 4)))  # force flag, forced torque
        self.resolved = {}
        return np.column_stack(parts)

    def _horizon_rows(self, ta: np.ndarray) -> list[np.ndarray]:
        """MPC._reference over the horizon from each plan time of ``ta`` (s, at most 256), vectorised: the
        rows [v_w, u_ff (from the second interval), tip terms (with the tip bound)], each (ta.size, .)."""
        from flexsat.model.feedforward import reference_torque

        mpc, dm, big_n = self.mpc, self.dm, self.horizon
        slew = mpc.slew
        mw = -mpc.h_inv @ mpc.g_w
        axis = np.asarray(slew.axis)
        m = ta.size
        times = ta[:, None] + dm.dt * np.arange(big_n + 1)[None, :]
        theta, rate, acc = (v.reshape(m, big_n + 1) for v in slew.angle_profile(times.ravel()))
        alpha = acc[..., None] * axis
        omega = rate[..., None] * axis
        x_ref = dm.reference_states(omega.reshape(-1, 3), alpha.reshape(-1, 3)).reshape(m, big_n + 1, -1)
        x_ref[..., 0:3] = (theta - theta[:, :1])[..., None] * axis
        u_ff = reference_torque(dm.inertia, alpha[:, :-1].reshape(-1, 3), omega[:, :-1].reshape(-1, 3),
                                np.zeros(3)).reshape(m, big_n, 3)
        drift = x_ref[:, :-1] @ dm.phi.T + alpha[:, :-1] @ dm.inertia.T @ dm.gamma.T - x_ref[:, 1:]
        w = drift.reshape(m, -1)
        out = [w @ mw.T, u_ff[:, 1:].reshape(m, -1)]
        if self.bound:
            out.append(w @ mpc.tip_sw.T + (x_ref[:, 1:] @ mpc.tip_ref.T).reshape(m, -1))
        return out

    def symbolic(self, ca, signals, memory, seq, data):
        """The command (and next memory) as casadi expressions (:meth:`flexsat.dynamics.loop.Stage.symbolic`).

        Parameters
        ----------
        ca : module
            casadi.
        signals : dict of str to SX
        memory, seq : SX
        data : list of SX
        """
        big, ops = 3 * self.horizon, casadi_arrays(ca)
        y, x, x0, aimed, u_ff, rest, drest = self._estimate(ca, signals, memory, seq, data)
        limit = data[5]
        vw, ffr = rest[0:big], rest[big: 2 * big - 3]
        rest = rest[2 * big - 3:]
        mx = drest[0]
        drest = drest[1:]
        v = dense_product(ca, mx, x0) + vw
        ff = ca.vertcat(u_ff, ffr)
        rows = [torque_rows(ops, v, ff, ca.repmat(limit, self.horizon, 1))]
        if self.rate:
            rows.append(rate_rows(ops, v, ff, memory[self.memory_layout["last_torque"]], drest[0]))
            drest = drest[1:]
        active = ca.SX(0.0)
        if self.bound:
            tip_sx, tip_su = drest[0], drest[1]
            base = dense_product(ca, tip_sx, x0) + rest[0: 6 * self.horizon]
            rest = rest[6 * self.horizon:]
            tv = dense_product(ca, tip_su, v)
            rows.append(tip_rows(ops, tv, base))
            active = tip_bound_active(ops, tv, base)
        ok = within(ops, *rows)
        force, forced = rest[0], rest[1:4]
        torque = ca.if_else(force > 0.5, forced, u_ff + v[0:3])
        stop = ca.if_else(force > 0.5, 0.0, 1.0 - ok)
        clipped = ca.fmin(ca.fmax(torque, -limit), limit)
        nxt = ca.vertcat(self._issue(ca, memory, x, torque, u_ff, aimed, data), clipped)
        return {"command": torque, "stop": stop, "tip_bound_active": active, **self._estimated(x)}, nxt

    def resolve(self, k: int, memory: np.ndarray, seen, row: np.ndarray) -> np.ndarray:
        """Instant k in Python (the QP, or the LQR fallback): the MPC's state set from ``memory``, its torque
        returned as the forced command of instant k's sequence row.

        Parameters
        ----------
        k : int
        memory : ndarray, shape (n_memory,)
        seen : Measurement
            What the controller is shown at t_k.
        row : ndarray, shape (n_sequence,)
            The sequence row at k.
        """
        mpc, obs, d, lay = self.mpc, self.obs, self.d, self.memory_layout
        obs.x_hat = memory[lay["x_hat"]].copy()
        obs.started = bool(memory[lay.index("started")] > 0.5)
        obs.history = memory[lay.span("history", "applied")].reshape(d + 1, 3).copy()
        obs.feedforward = memory[lay.span("feedforward", "feedforward_applied")].reshape(d + 1, 3).copy()
        mpc.t_prev = memory[lay["last_torque"]].copy()
        t = float(seen.t)
        ref = mpc.slew.at(t)
        out = mpc(t, seen, ref)
        self.resolved[k] = dict(out.info)
        return np.concatenate([row[:-4], [1.0], np.asarray(out.torque, dtype=float)])

    def info_series(self, n: int, seconds: float, compiled: dict) -> dict:
        """The MPC's ``info`` series: at the compiled instants the unconstrained step was optimal (no fallback)
        and its time is the compiled loop's wall time per interval (plant included: an upper bound);
        at the resolved instants, the Python MPC's own.

        Parameters
        ----------
        n : int
            Instants.
        seconds : float
            The compiled loop's wall time per interval, s.
        compiled : dict of str to ndarray
            The stage's ``info`` signals recorded at every instant.
        """
        out = {"solve_time_s": np.full(n, seconds), "fallback": np.zeros(n)}
        if self.bound:
            out["tip_bound_active"] = np.asarray(compiled["tip_bound_active"], dtype=float).copy()
        for k, info in self.resolved.items():
            for key, value in info.items():
                if key in out:
                    out[key][k] = value
        return out
