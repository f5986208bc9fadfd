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

from flexsat.common.cache import memoized, remembered
from flexsat.common.rotations import error_rotvec
from flexsat.dynamics.equations import zoh_matrices
from flexsat.dynamics.layout import AttitudeLayout, MemoryLayout
from flexsat.hardware.arrays import NUMPY
from flexsat.model.feedforward import reference_torque
from flexsat.model.interface import Measurement
from flexsat.model.maneuver import ReferenceSample
from flexsat.model.reduced import STRAIN_POINTS, ReducedModel, first_order, strain_matrix

from .laws import kalman_update, predicted, quasi_static, reference_state, state_measurement

__all__ = ["DesignModel", "design_model", "with_modal_dynamics", "feedforward", "check_sampled_loop", "loop_summary",
           "check_delay", "delayed_loop_radius", "StatePredictor", "design_kalman_filter", "kalman_process_noise",
           "measurement_matrices", "measurement_state_feed"]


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
    strain : ndarray, shape (4, n), optional
        Surface strain at each of :data:`flexsat.model.reduced.STRAIN_POINTS` from the state.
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
    strain: np.ndarray | None = None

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
        n, lay = self.n_modes, AttitudeLayout(self.n_modes)
        rate = np.atleast_2d(rate)
        x = np.zeros((rate.shape[0], self.n_states))
        x[:, lay.body_rate] = rate
        if n:
            x[:, lay.modal] = -(np.atleast_2d(acceleration) @ self.coupling) / self.modal_stiffness
        return x

    def reference_state(self, ref: ReferenceSample) -> np.ndarray:
        """:meth:`reference_states` of one reference sample, shape (n_states,).

        Parameters
        ----------
        ref : ReferenceSample
        """
        return reference_state(NUMPY, AttitudeLayout(self.n_modes), self.quasi_static(ref.acceleration), ref.rate)

    def quasi_static(self, acceleration: np.ndarray) -> np.ndarray:
        """eta_qs = -K_eta^-1 M_eta,theta' alpha_ref (:func:`flexsat.controllers.laws.quasi_static`), shape (N,).

        Parameters
        ----------
        acceleration : ndarray, shape (3,)
            rad/s^2.
        """
        if not self.n_modes:
            return np.zeros(0)
        return quasi_static(NUMPY, self.coupling, self.modal_stiffness, acceleration)

    def feedforward(self, ref: ReferenceSample, meas: Measurement) -> np.ndarray:
        """The feed-forward torque of :func:`feedforward`, N m.

        Parameters
        ----------
        ref : ReferenceSample
        meas : Measurement
        """
        return feedforward(self.inertia, ref, meas)

    def error_state(self, meas: Measurement, ref: ReferenceSample) -> np.ndarray:
        """x_c - x_ref from a full measurement: attitude error as the rotation vector of
        R_ref^-1 R (body axes), rate, modal coordinates and rates.

        Parameters
        ----------
        meas : Measurement
        ref : ReferenceSample
        """
        return state_measurement(NUMPY, AttitudeLayout(self.n_modes), error_rotvec(ref.quaternion, meas.quaternion),
                                 meas.body_rate - ref.rate, meas.modal, meas.modal_rate,
                                 self.quasi_static(ref.acceleration))


def feedforward(inertia: np.ndarray, ref: ReferenceSample, meas: Measurement) -> np.ndarray:
    """The controllers' feed-forward torque T_ff = I alpha_ref + omega x (I omega + h_w), N m
    (:func:`flexsat.model.feedforward.reference_torque`), with omega the measured body rate and h_w the
    measured wheel momentum (the plant's rigid gyroscopic torque, cancelled).

    Parameters
    ----------
    inertia : ndarray, shape (3, 3)
        The spacecraft's inertia about its centre of mass, kg m^2.
    ref : ReferenceSample
    meas : Measurement
    """
    return reference_torque(inertia, ref.acceleration, meas.body_rate, meas.wheel_momentum)


def design_model(model: ReducedModel, dt: float) -> DesignModel:
    """Condense the translation out of ``model`` and discretise it with a ZOH of ``dt`` s (once per model
    object and ``dt`` in a process, :func:`flexsat.common.cache.remembered`: its arrays are read-only).

    Parameters
    ----------
    model : ReducedModel
    dt : float
        Control interval, s.
    """
    return remembered(model, ("design_model", float(dt)), lambda: _design_model(model, float(dt)))


def _design_model(model: ReducedModel, dt: float) -> DesignModel:
    n = model.n_modes
    mc, cc, kc, bc = model.attitude_matrices()
    a, b = first_order(mc, cc, kc, bc)
    lay = AttitudeLayout(n)
    phi, gamma = zoh_matrices(a, b, dt)
    tip = np.zeros((6, lay.size))
    tip[:, lay.modal] = model.tip_matrix
    strain = np.zeros((len(STRAIN_POINTS), lay.size))
    strain[:, lay.modal] = strain_matrix(model, tuple(range(len(STRAIN_POINTS))))
    return DesignModel(a, b, phi, gamma, tip, model.inertia_com, float(dt), n,
                       np.diag(model.stiffness)[6:].copy(), mc[:3, 3:].copy(), strain)


def with_modal_dynamics(dm: DesignModel, model: ReducedModel) -> DesignModel:
    """``design_model(model, dm.dt)`` for a ``model`` that differs from the one ``dm`` was built from only in its
    modal frequencies and damping (:meth:`flexsat.model.reduced.ReducedModel.with_modal`: the mass, input, tip
    and strain matrices the same), ~3 times faster: a, b, phi, gamma and the modal stiffness rebuilt, the rest
    kept (``flexsat robustness`` builds ~2,000 of them).

    Parameters
    ----------
    dm : DesignModel
        The design model of the unscaled model.
    model : ReducedModel
    """
    import dataclasses

    a, b = first_order(*model.attitude_matrices())
    phi, gamma = zoh_matrices(a, b, dm.dt)
    return dataclasses.replace(dm, a=a, b=b, phi=phi, gamma=gamma, modal_stiffness=np.diag(model.stiffness)[6:].copy())


def uncontrollable(phi_cl: np.ndarray, gamma: np.ndarray, tol: float = 1e-7) -> np.ndarray:
    """Which closed-loop eigenvalues belong to modes the input cannot reach (PBH test).

    A left eigenvector w of phi - gamma K with w' gamma = 0 is a left eigenvector of phi too: that
    mode is uncontrollable and keeps its open-loop eigenvalue under any feedback.

    Parameters
    ----------
    phi_cl : ndarray, shape (n, n)
        The sampled closed loop, phi - gamma K.
    gamma : ndarray, shape (n, m)

    Returns
    -------
    ndarray of bool, shape (n,)
        In the order of ``np.linalg.eig(phi_cl)``.
    """
    z, right = np.linalg.eig(phi_cl)
    left = np.linalg.inv(right)  # rows: left eigenvectors w' (w' phi_cl = z w')
    reach = np.linalg.norm(left @ gamma, axis=1) / (np.linalg.norm(left, axis=1) * np.linalg.norm(gamma))
    return reach < tol


def loop_summary(phi_cl: np.ndarray, gamma: np.ndarray, dt: float) -> dict[str, float]:
    """What ``summary.json`` records of a sampled closed loop x_k+1 = phi_cl x_k.

    Parameters
    ----------
    phi_cl : ndarray, shape (n, n)
        The discrete closed loop, phi - gamma K.
    gamma : ndarray, shape (n, m)
        Its input matrix (for the PBH test of :func:`uncontrollable`).
    dt : float
        Control interval, s.

    Returns
    -------
    dict
        ``spectral_radius`` (max |z|, every pole), ``slowest_controllable_time_constant_s`` (1 / min |Re s|
        over the poles s = ln z / dt of the modes the input reaches: an uncontrollable mode's decay is
        the plant's, not the controller's), ``uncontrollable_poles`` (how many were left out) and
        ``fastest_pole_hz`` (max |s| / 2 pi).
    """
    poles = np.linalg.eigvals(phi_cl)
    skip = uncontrollable(phi_cl, gamma)
    zero = poles == 0  # a pole at 0 (a one-step memory of the loop) has no time constant
    s = np.log(np.where(zero, 1.0, poles).astype(complex)) / dt
    reached = s[~skip & ~zero] if np.any(~skip & ~zero) else s
    return {"spectral_radius": float(np.max(np.abs(poles))),
            "slowest_controllable_time_constant_s": float(1.0 / np.min(np.abs(reached.real))),
            "uncontrollable_poles": int(np.sum(skip)),
            "fastest_pole_hz": float(np.max(np.abs(s)) / (2 * np.pi))}


def unstable_mode(dm: DesignModel, poles: np.ndarray, vectors: np.ndarray, labels, omega) -> str:
    """The kept mode carrying most modal energy in the least stable closed-loop eigenvector, as text.

    Parameters
    ----------
    dm : DesignModel
    poles : ndarray of complex
        Closed-loop eigenvalues.
    vectors : ndarray
        Their eigenvectors (columns).
    labels : sequence of str
        The kept modes' labels.
    omega : ndarray
        The kept modes' natural frequencies, rad/s.
    """
    k = int(np.argmax(np.abs(poles)))
    v = vectors[:, k]
    n = dm.n_modes
    if n == 0:
        return "the rigid attitude"
    lay = AttitudeLayout(n)
    energy = omega**2 * np.abs(v[lay.modal]) ** 2 + np.abs(v[lay.modal_rate]) ** 2  # modal T + U, x 2
    if not energy.sum() > 0:  # the unstable motion has no modal part
        return "the rigid attitude"
    j = int(np.argmax(energy))
    f_hz, nyquist = omega[j] / (2 * np.pi), 0.5 / dm.dt
    above = f", above the {nyquist:g} Hz Nyquist rate" if f_hz > nyquist else ""
    share = energy[j] / energy.sum()
    return f"mode {labels[j]} ({f_hz:.3g} Hz{above}; {share:.0%} of the unstable motion's modal energy)"


def _boundary(stable, start: float, factor: float, tries: int) -> float | None:
    """Step ``start`` by ``factor`` until ``stable``, then bisect (geometrically, to 5 %) back
    towards the last unstable value; the stable end of the bracket, or None."""
    bad = start
    for _ in range(tries):
        good = bad * factor
        if stable(good):
            break
        bad = good
    else:
        return None
    while abs(np.log(good / bad)) > np.log(1.05):
        mid = np.sqrt(good * bad)
        good, bad = (mid, bad) if stable(mid) else (good, mid)
    return float(good)


def check_sampled_loop(model: ReducedModel, dt: float, gain_for, who: str, tuning: str,
                       value: float, unit: str) -> dict[str, float]:
    """Verify that the sampled loop u = -K x on the design model is strictly stable.

    The design model is the reduced model with the translation condensed out (exact for the
    zero linear momentum of a slew from rest), discretised exactly at the control interval; a
    controller's linear feedback about the reference closes it. If max |z| >= 1 - 1e-9 a
    ``ValueError`` names the rate, the mode that breaks the loop and a rate and a ``tuning`` value
    that give a stable loop.

    Parameters
    ----------
    model : ReducedModel
    dt : float
        Control interval, s.
    gain_for : callable
        ``gain_for(dm, value) -> K`` (3, n_states) for a design model and a tuning value.
    who : str
        The controller's name, for the message.
    tuning : str
        The name of the tuning parameter (e.g. "bandwidth").
    value : float
        Its value.
    unit : str
        Its unit.

    Returns
    -------
    dict
        :func:`loop_summary` of the loop.
    """
    def poles(dm, v):
        return np.linalg.eig(dm.phi - dm.gamma @ gain_for(dm, v))

    dm = design_model(model, dt)
    z, vec = poles(dm, value)
    if np.max(np.abs(z)) < 1.0 - 1e-9:
        return loop_summary(dm.phi - dm.gamma @ gain_for(dm, value), dm.gamma, dt)
    culprit = unstable_mode(dm, z, vec, model.mode_labels, model.omega)
    rate = 1.0 / dt

    def stable_rate(r: float) -> bool:
        return np.max(np.abs(poles(design_model(model, 1.0 / r), value)[0])) < 1.0 - 1e-9

    def stable_value(v: float) -> bool:
        return np.max(np.abs(poles(dm, v)[0])) < 1.0 - 1e-9

    faster = _boundary(stable_rate, rate, 2.0, 10)  # the lowest stable rate found, within 5 %
    lower = _boundary(stable_value, value, 0.5, 20)  # the highest stable tuning value
    fixes = ([f"rate_hz >= {faster:.3g}"] if faster else []) + ([f"{tuning} <= {lower:.3g} {unit}"] if lower else [])
    hint = " or ".join(fixes) if fixes else "no faster rate or lower gain found"
    raise ValueError(f"{who}: the sampled loop at {rate:g} Hz is unstable (max |z| = {np.max(np.abs(z)):.4f}), "
                     f"driven by {culprit}; stable with {hint}")


def delayed_loop_radius(phi: np.ndarray, gamma: np.ndarray, gain: np.ndarray, delay: int) -> float:
    """max |z| of x_k+1 = Phi x_k + Gamma u_k-d, u_k = -K x_k: the loop with the command applied
    ``delay`` intervals late, on the augmented state [x_k, u_k-d, ..., u_k-1].

    Parameters
    ----------
    phi : ndarray, shape (n, n)
    gamma : ndarray, shape (n, m)
    gain : ndarray, shape (m, n) or (m, n + d m)
        K on x_k, or on the whole delayed state [x_k, u_k-d, ..., u_k-1] (a predictor's law).
    delay : int
        d >= 0, control intervals.
    """
    n, m = gamma.shape
    if delay == 0:
        return float(np.max(np.abs(np.linalg.eigvals(phi - gamma @ gain))))
    size = n + delay * m
    a = np.zeros((size, size))
    a[:n, :n] = phi
    a[:n, n : n + m] = gamma  # the oldest queued command acts now
    for j in range(delay - 1):  # the queue shifts
        a[n + j * m : n + (j + 1) * m, n + (j + 1) * m : n + (j + 2) * m] = np.eye(m)
    a[n + (delay - 1) * m :, : gain.shape[1]] = -gain  # the new command joins the queue
    return float(np.max(np.abs(np.linalg.eigvals(a))))


def check_delay(phi: np.ndarray, gamma: np.ndarray, gain: np.ndarray, delay: int, who: str, dt: float) -> float:
    """Verify that the loop stays strictly stable with the command ``delay`` intervals late.

    Raises a ``ValueError`` naming ``delay_steps``, the spectral radius and the largest stable
    delay; returns the spectral radius of the delayed loop.

    Parameters
    ----------
    phi, gamma, gain : ndarray
        The sampled design model and the feedback gain (u = -K x).
    delay : int
        ``[controller] delay_steps``.
    who : str
        The controller's name.
    dt : float
        Control interval, s.
    """
    radius = delayed_loop_radius(phi, gamma, gain, delay)
    if radius < 1.0 - 1e-9:
        return radius
    stable = max((d for d in range(delay) if delayed_loop_radius(phi, gamma, gain, d) < 1.0 - 1e-9), default=None)
    hint = f"stable up to delay_steps = {stable}" if stable is not None else "not stable even without delay"
    raise ValueError(f"{who}: with delay_steps = {delay} ({delay * dt:g} s) the sampled loop is unstable "
                     f"(max |z| = {radius:.4f}); {hint}, or lower the gains")


@dataclass
class StatePredictor:
    """The state a command issued now will meet, d intervals ahead (a Smith predictor):
    x_k+d = Phi^d x_k + sum_j Phi^(d-1-j) Gamma v_k-d+j, from the feedback parts v (N m) of the
    commands issued but not yet applied, oldest first.

    Parameters
    ----------
    delay : int
        d, control intervals.
    phi_d : ndarray, shape (n, n)
        Phi^d of the design model.
    inputs : ndarray, shape (n, d m)
        [Phi^(d-1) Gamma, ..., Gamma].
    queue : ndarray, shape (d, m)
        The feedback parts of the commands in flight, N m.
    """

    delay: int
    phi_d: np.ndarray
    inputs: np.ndarray
    queue: np.ndarray

    @classmethod
    def build(cls, dm: DesignModel, delay: int) -> StatePredictor:
        """The predictor of ``dm`` for ``delay`` intervals, nothing in flight.

        Parameters
        ----------
        dm : DesignModel
        delay : int
        """
        powers = [np.eye(dm.n_states)]
        for _ in range(delay):
            powers.append(dm.phi @ powers[-1])
        inputs = np.hstack([powers[delay - 1 - j] @ dm.gamma for j in range(delay)])
        return cls(delay, powers[delay], inputs, np.zeros((delay, dm.gamma.shape[1])))

    @property
    def matrix(self) -> np.ndarray:
        """x_k+d as a map of the delayed loop's state [x_k, v_k-d, ..., v_k-1], shape (n, n + d m)."""
        return np.hstack([self.phi_d, self.inputs])

    def predict(self, x: np.ndarray) -> np.ndarray:
        """x_k+d from the error state now and the commands in flight.

        Parameters
        ----------
        x : ndarray, shape (n,)
        """
        return self.phi_d @ x + self.inputs @ self.queue.ravel()

    def issue(self, v: np.ndarray) -> None:
        """A new command's feedback part (N m) joins the queue; the oldest has been applied.

        Parameters
        ----------
        v : ndarray, shape (m,)
        """
        self.queue = np.vstack([self.queue[1:], v])


@dataclass(frozen=True)
class Feedback:
    """A controller's linear feedback about the reference, as a discrete system from its measurement
    vector y_k to the feedback part v_k of its torque (T_k = T_ff,k + v_k), saturation aside:

        xc_k+1 = a xc_k + b y_k,   v_k = c xc_k + d y_k.

    y_k is what :func:`measurement_matrices` builds from a model's state: ``"state"``, the whole
    error state [e_att, eta, omega - omega_ref, eta'] (modal coordinates mapped into the
    controller's by ``modal_map``), or ``"sensors"``, the attitude error and rate error (and, with
    ``tip``, the six elastic tip deflections, and the mean elastic accelerations over the last
    interval at ``accelerometers``, indices into :data:`flexsat.model.reduced.TIP_POINTS`, then the surface
    strains at ``strain_gauges``, indices into :data:`flexsat.model.reduced.STRAIN_POINTS`).

    Parameters
    ----------
    a, b, c, d : ndarray
        The controller's state-space matrices (a may be 0 x 0: a static gain d).
    measures : str
        "state" or "sensors".
    tip : bool
        y includes the six tip deflections (m).
    accelerometers : tuple of int
        y includes the elastic accelerations (m/s^2) at these tip points.
    strain_gauges : tuple of int
        y includes the surface strains (-) at these strain points.
    queue : tuple of int
        (start, slots): the states start .. start + 3 slots hold the commands' feedback parts v_k-1, ...,
        v_k-slots (the first slot's rows of a and b are c and d, each next slot the one before): then
        exactly z^-(j+1) v, which :func:`flexsat.controllers.margins.controller_response` uses; (0, 0): none.
    """

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    measures: str = "sensors"
    tip: bool = False
    accelerometers: tuple[int, ...] = ()
    strain_gauges: tuple[int, ...] = ()
    queue: tuple[int, int] = (0, 0)


def measurement_matrices(fb: Feedback, dm: DesignModel, modal_map: np.ndarray | None = None
                         ) -> tuple[np.ndarray, np.ndarray]:
    """H and D with y_k = H x_k + D u_k-1 on the design model ``dm`` (u_k-1 the torque applied over
    the last interval, N m), for the measurement vector of ``fb``: D = E Gamma of
    :func:`measurement_state_feed` (the interval's input w_k-1 = Gamma u_k-1 under a ZOH).

    Parameters
    ----------
    fb, dm, modal_map
        As :func:`measurement_state_feed`.
    """
    h, e = measurement_state_feed(fb, dm, modal_map)
    return h, e @ dm.gamma


def measurement_state_feed(fb: Feedback, dm: DesignModel, modal_map: np.ndarray | None = None
                           ) -> tuple[np.ndarray, np.ndarray]:
    """H and E with y_k = H x_k + E w_k-1 on the design model ``dm``, w_k-1 = x_k - Phi x_k-1 the state
    increment the inputs drove over the last interval (whatever their timing: a ZOH gives Gamma u_k-1, a
    transport delay :func:`flexsat.controllers.margins.delay_split`'s two terms), for the measurement
    vector of ``fb``.

    An accelerometer reports the mean elastic acceleration over the interval,
    T_tip (eta'_k - eta'_k-1) / dt, and x_k-1 = Phi^-1 (x_k - w_k-1) (the step backwards),
    so H = T_tip S (I - Phi^-1) / dt and E = T_tip S Phi^-1 / dt, S selecting eta'.

    Parameters
    ----------
    fb : Feedback
    dm : DesignModel
        The model whose state x_k is measured.
    modal_map : ndarray, shape (N_controller, N), optional
        The controller's modal coordinates from the model's (full-state feedback on another model);
        default: the identity.
    """
    n, nm, lay = dm.n_states, dm.n_modes, AttitudeLayout(dm.n_modes)
    if fb.measures == "state":
        mm = np.eye(nm) if modal_map is None else modal_map
        seen = AttitudeLayout(mm.shape[0])  # the controller's states
        h = np.zeros((seen.size, n))
        h[seen.attitude, lay.attitude] = np.eye(3)
        h[seen.modal, lay.modal] = mm
        h[seen.body_rate, lay.body_rate] = np.eye(3)
        h[seen.modal_rate, lay.modal_rate] = mm
        return h, np.zeros((h.shape[0], n))
    rows = [np.eye(n)[lay.attitude], np.eye(n)[lay.body_rate]]
    feed = [np.zeros((6, n))]
    if fb.tip:
        rows.append(dm.tip)
        feed.append(np.zeros((6, n)))
    if fb.accelerometers:
        tip = dm.tip[list(fb.accelerometers), lay.modal]
        select = np.zeros((nm, n))
        select[:, lay.modal_rate] = np.eye(nm)
        back = np.linalg.inv(dm.phi)
        rows.append(tip @ select @ (np.eye(n) - back) / dm.dt)
        feed.append(tip @ select @ back / dm.dt)
    if fb.strain_gauges:
        rows.append(dm.strain[list(fb.strain_gauges)])
        feed.append(np.zeros((len(fb.strain_gauges), n)))
    return np.vstack(rows), np.vstack(feed)


@dataclass(frozen=True)
class KalmanDesign:
    """Steady-state Kalman filter (measurement-update form) on a design model's error state:
    prior x_k^- = Phi x_k-1 + Gamma v_k-1, x_k = x_k^- + L (y_k - H x_k^- - D v_k-1).

    Attributes
    ----------
    gain : ndarray, shape (n, n_y)
        L = P H' (H P H' + R)^-1, P from the filter's discrete Riccati equation.
    h, feed : ndarray
        H and D of :func:`measurement_matrices`.
    noise : ndarray, shape (n_y,)
        The measurement noise standard deviations it was designed for.
    """

    gain: np.ndarray
    h: np.ndarray
    feed: np.ndarray
    noise: np.ndarray

    def spectral_radius(self, dm: DesignModel) -> float:
        """max |z| of the estimation error, (I - L H) Phi."""
        return float(np.max(np.abs(np.linalg.eigvals((np.eye(dm.n_states) - self.gain @ self.h) @ dm.phi))))


def design_kalman_filter(dm: DesignModel, fb: Feedback, noise: np.ndarray, torque_noise: float,
                         modal_process_noise: float = 0.0) -> KalmanDesign:
    """The steady-state Kalman filter of ``fb``'s sensors on ``dm`` (measurement-update form, :class:`KalmanDesign`);
    raises ``ValueError`` if the estimator is not stable.

    Discrete noise model over each control interval dt (the README's "The Kalman filter as built"):

        x_k+1 = Phi x_k + Gamma (u_k + w_k) + E w_eta,k,   y_k = H x_k + D u_k-1 + v_k,

    w_k a white torque sequence held over each interval (zero-order hold, as the command), 1 sigma
    ``torque_noise`` (N m) on each axis; w_eta,k a white change of each modal coordinate eta over one interval,
    1 sigma ``modal_process_noise`` (kg^1/2 m), E = [0; I_N; 0; 0] (the modal coordinates' rows); v_k white,
    1 sigma ``noise`` per measurement. So

        Q = torque_noise^2 Gamma Gamma' + modal_process_noise^2 E E',   R = diag(noise^2),

    P the stabilising solution of P = Phi P Phi' - Phi P H' (H P H' + R)^-1 H P Phi' + Q (the prior covariance,
    :func:`stabilizing_dare`; ``control.dlqe(Phi, [Gamma, E], H, diag(torque_noise^2 I3, modal_process_noise^2
    I_N), R)`` returns the same P), and L = P H' (H P H' + R)^-1. Nothing else is added to Q.

    Parameters
    ----------
    dm : DesignModel
    fb : Feedback
        Its ``measures`` must be "sensors".
    noise : ndarray, shape (n_y,)
        1-sigma noise of each measurement, per sample (rad, rad/s, m, m/s^2, strain).
    torque_noise : float
        1 sigma of the held torque disturbance per interval and axis, N m.
    modal_process_noise : float
        1 sigma of each modal coordinate's unmodelled change over one interval, kg^1/2 m (0: none).
    """
    h, feed = measurement_matrices(fb, dm)
    rn = np.diag(np.square(noise))
    qn = kalman_process_noise(dm, torque_noise, modal_process_noise)
    p = discrete_are(dm.phi.T, h.T, qn, rn, "Kalman filter", "change the noise levels (torque_noise, "
                     "modal_process_noise, attitude_noise, rate_noise, tip_noise), give the modes damping "
                     "([model] damping) or use modal_feedback = 'truth'")
    gain = p @ h.T @ np.linalg.inv(h @ p @ h.T + rn)
    out = KalmanDesign(gain, h, feed, np.asarray(noise, dtype=float))
    if not out.spectral_radius(dm) < 1.0:
        raise ValueError("Kalman filter: the estimator is not stable for these noise levels")
    return out


def kalman_process_noise(dm: DesignModel, torque_noise: float, modal_process_noise: float = 0.0) -> np.ndarray:
    """Q = torque_noise^2 Gamma Gamma' + modal_process_noise^2 E E' of :func:`design_kalman_filter`, shape (n, n):
    the covariance of the discrete process noise over one control interval.

    Parameters
    ----------
    dm : DesignModel
    torque_noise : float
        N m, 1 sigma per axis, held over the interval.
    modal_process_noise : float
        kg^1/2 m, 1 sigma per modal coordinate per interval.
    """
    qn = float(torque_noise) ** 2 * dm.gamma @ dm.gamma.T
    lay = AttitudeLayout(dm.n_modes)
    modal = np.arange(dm.n_states)[lay.modal]
    qn[modal, modal] += float(modal_process_noise) ** 2
    return qn


def discrete_are(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray, who: str = "Riccati equation",
                 fix: str = "change the weights") -> np.ndarray:
    """The stabilising X of X = A'XA - A'XB (R + B'XB)^-1 B'XA + Q (:func:`stabilizing_dare`), read from the
    artefact cache (:mod:`flexsat.common.cache`, keyed by the four matrices) when solved before (scipy is
    imported on a miss only).

    Parameters
    ----------
    a, b, q, r : ndarray
    who, fix : str
        The refusal's subject and what to change (:func:`stabilizing_dare`).
    """
    arrays = tuple(np.ascontiguousarray(m, dtype=float) for m in (a, b, q, r))
    return memoized("dare", arrays, lambda: {"x": stabilizing_dare(*arrays, who, fix)}, (__file__,), ("scipy",))["x"]


def stabilizing_dare(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray, who: str, fix: str) -> np.ndarray:
    """The stabilising X of the discrete Riccati equation X = A'XA - A'XB (R + B'XB)^-1 B'XA + Q (the LQR's with
    (Phi, Gamma), the Kalman filter's with (Phi', H')): the one guard of every Riccati solve of the controllers.

    ``scipy.linalg.solve_discrete_are`` first (its answer as it is when A - B K is strictly stable). Its
    ordered QZ can fail on a badly scaled pencil ("Reordering of (A, B) failed ...": e.g. a 1 m panel's
    modes, 22-160 Hz, sampled at 10 Hz, with noise variances of 1e-12); then the same equation with Q and R
    divided by max |R_ii| (X scales back, the gain K = (R + B'XB)^-1 B'XA is unchanged), then the
    structure-preserving doubling algorithm (Huang, Li & Lin, *Structure-Preserving Doubling Algorithms for
    Nonlinear Matrix Equations*, SIAM, 2018: A_k+1 = A_k (I + G_k H_k)^-1 A_k,
    G_k+1 = G_k + A_k (I + G_k H_k)^-1 G_k A_k', H_k+1 = H_k + A_k' H_k (I + G_k H_k)^-1 A_k from A,
    B R^-1 B', Q; H_k -> X). A fallback's X is kept only if it is finite, solves the equation to 1e-8
    (relative) and leaves A - B K strictly stable.

    Parameters
    ----------
    a, b, q, r : ndarray
        Shapes (n, n), (n, m), (n, n), (m, m).
    who : str
        What is designed ("LQR weights", "Kalman filter"), the refusal's subject.
    fix : str
        What to change, the refusal's end.

    Raises
    ------
    ValueError
        ``"{who}: the Riccati equation has no stabilising solution (...); {fix}"`` when no solver finds one.
    """
    import scipy.linalg

    try:
        x = scipy.linalg.solve_discrete_are(a, b, q, r)
        if _is_stabilising(a, b, q, r, x, residual=False):
            return x
        first = "its solution does not stabilise"
    except (ValueError, np.linalg.LinAlgError) as exc:
        first = " ".join(str(exc).split())
    scale = float(np.max(np.abs(np.diag(r)))) or 1.0
    for solve in (lambda: scale * scipy.linalg.solve_discrete_are(a, b, q / scale, r / scale),
                  lambda: _doubling(a, b, q, r)):
        try:
            x = solve()
        except (ValueError, np.linalg.LinAlgError):
            continue
        if _is_stabilising(a, b, q, r, x):
            return x
    raise ValueError(f"{who}: the Riccati equation has no stabilising solution (scipy: {first}; neither a rescaled "
                     f"solve nor the doubling algorithm found one); {fix}")


def _doubling(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray, sweeps: int = 80) -> np.ndarray:
    """X of the discrete Riccati equation by the structured doubling algorithm (:func:`stabilizing_dare`):
    each sweep squares the closed loop's contraction, so ~log2(log(eps) / log(max |z|)) sweeps."""
    n = a.shape[0]
    ak, gk, hk = a.copy(), b @ np.linalg.solve(r, b.T), q.copy()
    gk, hk = (gk + gk.T) / 2, (hk + hk.T) / 2
    for _ in range(sweeps):
        w = np.eye(n) + gk @ hk
        wa, wg = np.linalg.solve(w, ak), np.linalg.solve(w, gk)
        h_next = hk + ak.T @ hk @ wa
        gk, ak = gk + ak @ wg @ ak.T, ak @ wa
        gk, h_next = (gk + gk.T) / 2, (h_next + h_next.T) / 2
        if not np.all(np.isfinite(h_next)):
            raise np.linalg.LinAlgError("the doubling iteration diverged")
        done = np.linalg.norm(h_next - hk) <= 1e-14 * np.linalg.norm(h_next)
        hk = h_next
        if done:
            return hk
    raise np.linalg.LinAlgError("the doubling iteration did not converge")


def _is_stabilising(a, b, q, r, x, residual: bool = True) -> bool:
    """x is finite, A - B K is strictly stable (K = (R + B'XB)^-1 B'XA) and, with ``residual``, x solves the
    discrete Riccati equation to 1e-8 relative to its terms."""
    if not np.all(np.isfinite(x)):
        return False
    bxa = b.T @ x @ a
    gain = np.linalg.solve(r + b.T @ x @ b, bxa)
    if not np.max(np.abs(np.linalg.eigvals(a - b @ gain))) < 1.0:
        return False
    if not residual:
        return True
    rest = a.T @ x @ a - bxa.T @ gain + q - x
    return bool(np.linalg.norm(rest) <= 1e-8 * (np.linalg.norm(a.T @ x @ a) + np.linalg.norm(q) + np.linalg.norm(x)))


def controller_state(n_prior: int, d: int, integral: bool = False, nf: int = 0) -> MemoryLayout:
    """The state of :meth:`Observer.feedback`'s linear controller, by block: the filter's prior x_k^- (``prior``,
    n with a Kalman filter, else 0), the issued commands' feedback parts v_k-1, ..., v_k-1-d (``v_k-1`` ..
    ``v_k-{d+1}``, 3 each, newest first), z (``integral``, 3 with integral action) and x_f (``filter``, the
    structural filter's state).

    Parameters
    ----------
    n_prior : int
        The prior's size (the design state's with a filter, 0 without).
    d : int
        The observer's delay, control intervals.
    integral : bool
    nf : int
        The structural filter's states (0 without).
    """
    return MemoryLayout([("prior", n_prior)] + [(f"v_k-{j + 1}", 3) for j in range(d + 1)]
                        + [("integral", 3 if integral else 0), ("filter", nf)])


class Observer:
    """What a state-feedback controller acts on, at run time and as a linear law.

    Each control instant: the error state x_k (measured whole, or estimated by ``kalman`` from the
    sensors), predicted ``delay`` intervals ahead when ``predict`` (a Smith predictor,
    x_k+d = Phi^d x_k + sum_j Phi^(d-1-j) Gamma v_k-d+j); after the command, :meth:`issue` records
    its feedback part v_k (saturated). The filter's prior uses the v applied over the last interval,
    v_k-1-d. :meth:`feedback` is the same computation as a :class:`Feedback` (unsaturated).

    Parameters
    ----------
    dm : DesignModel
    fb : Feedback
        Only its measurement layout (``measures``, ``tip``, ``accelerometers``) is used.
    kalman : KalmanDesign, optional
        None: the measurement is the error state itself (``fb.measures == "state"``).
    delay : int
        Control intervals between a command and its application.
    predict : bool
        Act on the state predicted ``delay`` intervals ahead.
    """

    def __init__(self, dm: DesignModel, fb: Feedback, kalman: KalmanDesign | None, delay: int,
                 predict: bool) -> None:
        self.dm, self.layout, self.kf, self.delay = dm, fb, kalman, int(delay)
        self.predictor = StatePredictor.build(dm, self.delay) if predict and self.delay else None
        self.history = np.zeros((self.delay + 1, 3))  # v_k-1, ..., v_k-1-d (newest first)
        self.feedforward = np.zeros((self.delay + 1, 3))  # the feed-forward issued with each
        self.x_hat = np.zeros(dm.n_states)
        self.started = False

    def estimate(self, y: np.ndarray, reference_step: np.ndarray | None = None) -> np.ndarray:
        """x_k from the measurement vector y_k (stored as ``x_hat``).

        With ``reference_step`` = Phi x_ref,k-1 - x_ref,k the prior is exact for the design model
        along the reference: x_k^- = Phi x_k-1 + Gamma (v + I alpha_ref)_applied + Phi x_ref,k-1 - x_ref,k
        (the feed-forward's gyroscopic part omega x (I omega + h_w) cancels the plant's own, which the
        linear model does not have)
        (the error state's own motion as the reference moves); without it, x_k^- = Phi x_k-1 +
        Gamma v_applied.

        Parameters
        ----------
        y : ndarray
            The measurement vector.
        reference_step : ndarray, shape (n,), optional
        """
        if self.kf is None:
            self.x_hat = np.asarray(y, dtype=float)
            return self.x_hat
        kf = self.kf
        self.x_hat = kalman_update(NUMPY, self.dm.phi, self.dm.gamma, kf.gain, kf.h, kf.feed, self.x_hat,
                                   self.history[self.delay], self.started, y, self.feedforward[self.delay],
                                   reference_step)
        self.started = True
        return self.x_hat

    def attitude_estimate(self) -> np.ndarray | None:
        """The Kalman filter's estimate of the attitude error at this instant (after :meth:`estimate`): x_hat's
        attitude block, the rotation vector of R_ref^-1 R (body axes, rad, shape (3,)); None without a Kalman
        filter (the measured state is acted on: nothing is estimated)."""
        if self.kf is None:
            return None
        return self.x_hat[AttitudeLayout(self.dm.n_modes).attitude].copy()

    def ahead(self, x: np.ndarray) -> np.ndarray:
        """The state the command now will meet: x itself, or predicted ``delay`` intervals ahead."""
        if self.predictor is None:
            return x
        older = self.history[: self.delay][::-1].ravel()  # v_k-d, ..., v_k-1
        return predicted(NUMPY, self.predictor.phi_d, self.predictor.inputs, x, older)

    def issue(self, v: np.ndarray, feedforward: np.ndarray | None = None) -> None:
        """The feedback part (N m) of the command just issued (after saturation), and its feed-forward."""
        self.history = np.vstack([v, self.history[:-1]])
        ff = np.zeros(3) if feedforward is None else feedforward
        self.feedforward = np.vstack([ff, self.feedforward[:-1]])

    def reference_step(self, slew, t: float) -> np.ndarray:
        """Phi x_ref,k-1 - x_ref,k for the slew at t_k = ``t`` (attitudes relative to the reference at t_k),
        the reference's part of the error state's step (:meth:`estimate`).

        Parameters
        ----------
        slew : Slew
        t : float
            s.
        """
        dm = self.dm
        q, rate, acc = slew.references(np.array([t - dm.dt, t]))  # any profile, the table's too
        x_ref = dm.reference_states(rate, acc)
        x_ref[0, 0:3] = error_rotvec(q[1], q[0])  # the reference at t_k-1 seen from the one at t_k
        return dm.phi @ x_ref[0] - x_ref[1]

    def feedback(self, gain: np.ndarray, integral_gain: np.ndarray | None = None, filt=None) -> Feedback:
        """The linear law v_k = -K x_k(+d) [- K_i z_k], z_k+1 = z_k + dt y_att,k (the measured attitude
        error: an estimate's would keep the bias an unmodelled constant torque leaves), as a :class:`Feedback`
        on the controller state [x_k^- (with a filter), v_k-1 .. v_k-1-d, z (with integral), x_f (with a
        structural filter)].

        With a structural filter ``filt`` (:class:`flexsat.controllers.filters.CommandFilter`) the law's
        output u_k = -K x_k(+d) [- K_i z_k] goes through it, v_k = C_f x_f,k + D_f u_k,
        x_f,k+1 = A_f x_f,k + B_f u_k, and v_k, the filtered command, is what the history records and the
        Kalman prior and the predictor are fed (as the run feeds them the command really issued).

        Parameters
        ----------
        gain : ndarray, shape (3, n)
        integral_gain : ndarray, shape (3, 3), optional
        filt : CommandFilter, optional
        """
        dm, d, n = self.dm, self.delay, self.dm.n_states
        h_y = self.kf.h.shape[0] if self.kf is not None else n
        ni, nf = integral_gain is not None, 0 if filt is None else filt.a.shape[0]
        lay = controller_state(n if self.kf is not None else 0, d, ni, nf)
        nc, prior = lay.size, lay["prior"]
        v = [lay[f"v_k-{j + 1}"] for j in range(d + 1)]  # the history's slots, v_k-1 .. v_k-1-d
        # x_hat = ex xc + ey y
        ex, ey = np.zeros((n, nc)), np.zeros((n, h_y))
        if self.kf is not None:
            ikh = np.eye(n) - self.kf.gain @ self.kf.h
            ex[:, prior] = ikh
            ex[:, v[d]] = -self.kf.gain @ self.kf.feed
            ey[:] = self.kf.gain
        else:
            ey[:] = np.eye(n)
        ux, uy = ex, ey
        if self.predictor is not None:
            hist = np.zeros((3 * d, nc))  # [v_k-d, ..., v_k-1] from the history slots
            for j in range(d):
                hist[3 * j : 3 * j + 3, v[d - 1 - j]] = np.eye(3)
            ux = self.predictor.phi_d @ ex + self.predictor.inputs @ hist
            uy = self.predictor.phi_d @ ey
        c, dd = -gain @ ux, -gain @ uy
        if ni:
            c[:, lay["integral"]] -= integral_gain
        a, b = np.zeros((nc, nc)), np.zeros((nc, h_y))
        if nf:  # u = c xc + dd y through the structural filter: v = C_f x_f + D_f u
            fs = lay["filter"]
            a[fs], b[fs] = filt.b @ c, filt.b @ dd
            a[fs, fs] += filt.a
            c, dd = filt.d @ c, filt.d @ dd
            c[:, fs] += filt.c
        if self.kf is not None:  # next prior: Phi x_hat + Gamma v_k-d
            a[prior] = dm.phi @ ex
            b[prior] = dm.phi @ ey
            if d == 0:
                a[prior] += dm.gamma @ c
                b[prior] += dm.gamma @ dd
            else:
                a[prior, v[d - 1]] += dm.gamma
        a[v[0]], b[v[0]] = c, dd  # the history shifts, v_k enters
        for j in range(d):
            a[v[j + 1], v[j]] = np.eye(3)
        if ni:  # the integral of the measured attitude error (y's first three entries in either layout)
            zs = lay["integral"]
            a[zs, zs] = np.eye(3)
            b[zs, :3] += dm.dt * np.eye(3)
        return Feedback(a, b, c, dd, self.layout.measures, self.layout.tip, self.layout.accelerometers,
                        self.layout.strain_gauges, (v[0].start, d + 1))
