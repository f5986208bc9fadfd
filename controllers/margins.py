"""Loop margins of a sampled attitude loop, broken at the plant input, on a dense frequency grid.

The plant is a design model (:mod:`flexsat.controllers.design`) seen by the controller's sensors,
y_k = H x_k + D u_k-1 (:func:`~flexsat.controllers.design.measurement_matrices`), with the command
applied ``delay`` intervals late; the controller is its linear :class:`~flexsat.controllers.design.Feedback`
(u_k = v_k, saturation aside). At z = exp(j omega dt), 0 < omega <= pi / dt,

    P(z) = H_p (z I - Phi_p)^-1 Gamma_p,   C(z) = c (z I - a)^-1 b + d,   L(z) = -C(z) P(z)  (3 x 3),

so the loop is stable with the return difference I + L. For each axis i the loop is broken at input
i with the other two closed (Skogestad & Postlethwaite, *Multivariable Feedback Control*, 2005,
Sect. 9.2: loop-at-a-time),

    l_i = L_ii - L_i,o (I + L_oo)^-1 L_o,i,

and its gain margin (the smallest gain increase, -20 log10 |l_i| where l_i crosses the negative real
axis with |l_i| < 1; ``gain_reduction_margin_db`` where |l_i| > 1), phase margin (min |180 deg + arg l_i|
where |l_i| = 1: the smallest phase change, lag or lead, that makes the loop unstable, >= 0; a note says when
it is a lead), crossover and peak sensitivity max |1 / (1 + l_i)| are found on a log grid from
1e-4 Hz (lower when the loop's low-frequency asymptote lies lower: :func:`low_end`) to the Nyquist rate,
refined near every open- and closed-loop pole (so a resonance of damping zeta is resolved), each crossing
then solved to 1e-12 by Brent's method on the exact response, never from python-control's
``stability_margins`` of a sampled loop.

The MIMO disk margin (Seiler, Packard & Gahinet, "An introduction to disk margins", IEEE Control
Systems 40(5), 2020, Eq. 12 with sigma = 0): simultaneous, independent gain and phase variations
in every input channel within the disk of size alpha keep the loop stable for

    alpha = 1 / max_omega mu(S - I / 2),   S = (I + L)^-1,

reported with mu bounded above by min(sigma_max(M), sigma_max(D M D^-1)) (D the Osborne balancing of
M): a guaranteed (slightly conservative) margin. alpha gives the gain range [(2 - alpha) / (2 + alpha),
(2 + alpha) / (2 - alpha)] (``gain_db`` its upper end) and phase +-2 arctan(alpha / 2) (``phase_deg``).

A margin that does not exist (no crossing) is ``None`` with a note; a loop that is not closed-loop
stable has no margins (``closed_loop_stable`` false).
"""

from __future__ import annotations

import numpy as np

from flexsat.common.cache import memoized

from .design import DesignModel, Feedback, measurement_matrices

__all__ = ["loop_margins", "design_and_truth_margins", "closed_loop_matrix", "truth_loop", "loop_response",
           "axis_loops", "plant_matrices", "siso_margins", "disk_margin", "frequency_grid", "low_end",
           "controller_response"]

AXES = "xyz"
#: The grid's lowest frequency, Hz.
F_MIN_HZ = 1e-4
#: Log-spaced grid points per decade (on top of those clustered at each pole).
POINTS_PER_DECADE = 400


def plant_matrices(dm: DesignModel, fb: Feedback, delay: int = 0, modal_map: np.ndarray | None = None,
                   fraction: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Phi_p, Gamma_p, H_p) of the plant the controller sees: state [x, u applied over the last
    interval, the d commands in flight], input the command u_k, output y_k.

    With ``fraction`` f > 0 (a transport delay's part of an interval, ``[actuators] transport_delay_s``) the
    input arrives (d + f) intervals late: x_k+1 = Phi x_k + Gamma_early u_k-d-1 + Gamma_late u_k-d
    (:func:`flexsat.model.reduced.split_zoh`), on the state [x, u_k-1 .. u_k-d-1 (newest first), u_k-d-2]
    and y_k = H x_k + D_early u_k-d-2 + D_late u_k-d-1 (the measurement's D of each part of the last
    interval's hold, :func:`~flexsat.controllers.design.measurement_matrices` of Gamma_early and Gamma_late).

    Parameters
    ----------
    dm : DesignModel
    fb : Feedback
    delay : int
        d, control intervals.
    modal_map : ndarray, optional
        See :func:`~flexsat.controllers.design.measurement_matrices`.
    fraction : float
        f, 0 <= f < 1.
    """
    if fraction:
        return _split_plant_matrices(dm, fb, int(delay), modal_map, float(fraction))
    h, feed = measurement_matrices(fb, dm, modal_map)
    n, d = dm.n_states, int(delay)
    size = n + 3 + 3 * d
    phi, gamma = np.zeros((size, size)), np.zeros((size, 3))
    applied = slice(n + 3 * d - 3, n + 3 * d) if d else None  # the oldest command in flight
    phi[:n, :n] = dm.phi
    if d:
        phi[:n, applied] = dm.gamma
        phi[n + 3 * d :, applied] = np.eye(3)  # it becomes "the last interval's input"
        for j in range(d - 1):
            phi[n + 3 * (j + 1) : n + 3 * (j + 2), n + 3 * j : n + 3 * j + 3] = np.eye(3)
        gamma[n : n + 3] = np.eye(3)
    else:
        gamma[:n] = dm.gamma
        gamma[n + 3 * d :] = np.eye(3)
    hp = np.zeros((h.shape[0], size))
    hp[:, :n] = h
    hp[:, n + 3 * d :] = feed
    return phi, gamma, hp


def _split_plant_matrices(dm: DesignModel, fb: Feedback, d: int, modal_map, f: float):
    """:func:`plant_matrices` with a fraction f > 0 of an interval in the delay."""
    import dataclasses

    from flexsat.model.reduced import split_zoh

    _, early, late = split_zoh(dm.a, dm.b, dm.dt, f)
    h, feed_early = measurement_matrices(fb, dataclasses.replace(dm, gamma=early), modal_map)
    feed_late = measurement_matrices(fb, dataclasses.replace(dm, gamma=late), modal_map)[1]
    n = dm.n_states
    size = n + 3 * (d + 1) + 3
    queue = [slice(n + 3 * j, n + 3 * j + 3) for j in range(d + 1)]  # u_k-1 .. u_k-d-1
    last = slice(n + 3 * (d + 1), size)  # u_k-d-2
    phi, gamma = np.zeros((size, size)), np.zeros((size, 3))
    phi[:n, :n] = dm.phi
    phi[:n, queue[d]] = early
    if d:
        phi[:n, queue[d - 1]] = late
    else:
        gamma[:n] = late
    gamma[queue[0]] = np.eye(3)
    for j in range(d):
        phi[queue[j + 1], queue[j]] = np.eye(3)
    phi[last, queue[d]] = np.eye(3)
    hp = np.zeros((h.shape[0], size))
    hp[:, :n] = h
    hp[:, last] = feed_early
    hp[:, queue[d]] = feed_late
    return phi, gamma, hp


def closed_loop_matrix(dm: DesignModel, fb: Feedback, delay: int = 0, modal_map: np.ndarray | None = None,
                       fraction: float = 0.0) -> np.ndarray:
    """The sampled closed loop of plant and controller, on [plant state, controller state].

    Parameters
    ----------
    dm, fb, delay, modal_map, fraction
        As :func:`plant_matrices`.
    """
    phi, gamma, h = plant_matrices(dm, fb, delay, modal_map, fraction)
    npl, nc = phi.shape[0], fb.a.shape[0]
    a = np.zeros((npl + nc, npl + nc))
    a[:npl, :npl] = phi + gamma @ fb.d @ h
    a[:npl, npl:] = gamma @ fb.c
    a[npl:, :npl] = fb.b @ h
    a[npl:, npl:] = fb.a
    return a


def _response(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray | None, z: np.ndarray) -> np.ndarray:
    """c (z I - a)^-1 b (+ d) at each z, shape (n_z, rows c, cols b), in chunks."""
    out = np.empty((z.size, c.shape[0], b.shape[1]), dtype=complex)
    if a.shape[0] == 0:
        out[:] = 0.0
    else:
        eye = np.eye(a.shape[0])
        step = max(1, int(2e6 // (a.shape[0] ** 2)))
        for i in range(0, z.size, step):
            zz = z[i : i + step]
            m = zz[:, None, None] * eye - a
            out[i : i + step] = c @ np.linalg.solve(m, np.broadcast_to(b, (zz.size, *b.shape)))
    if d is not None:
        out += d
    return out


def controller_response(fb: Feedback, z: np.ndarray) -> np.ndarray:
    """C(z) = c (z I - a)^-1 b + d of the controller, shape (n_z, 3, n_y), its command queue
    (``fb.queue``: h_j = v_k-1-j = z^-(j+1) v) eliminated: with r the other states,

        v = c_r r + Cq v + d y,   (z I - a_rr) r = Aq v + b_r y,   Cq = sum_j c_j z^-(j+1), Aq = sum_j a_r,j z^-(j+1),

    so C = (I - Cq - G Aq)^-1 (G b_r + d), G = c_r (z I - a_rr)^-1: a solve of the n_r states at each z,
    not of n_r + 3 (d + 1) (a delay of 100 intervals is 303 queue states). The general solve when the
    queue's rows are not the shift that ``fb.queue`` declares.

    Parameters
    ----------
    fb : Feedback
    z : ndarray of complex
    """
    start, slots = fb.queue
    nq = 3 * slots
    q = np.arange(start, start + nq)
    shift = np.zeros((nq, fb.a.shape[0]))
    if slots:
        shift[:3] = fb.c
        shift[3:, q[:-3]] = np.eye(nq - 3)
    rows_b = np.zeros((nq, fb.b.shape[1]))
    rows_b[:3] = fb.d if slots else 0.0
    if not slots or not (np.array_equal(fb.a[q], shift) and np.array_equal(fb.b[q], rows_b)):
        return _response(fb.a, fb.b, fb.c, fb.d, z)
    r = np.setdiff1d(np.arange(fb.a.shape[0]), q)
    powers = np.power.outer(1.0 / z, np.arange(1, slots + 1))  # z^-(j+1), (n_z, slots)
    cq = np.einsum("kj,ajb->kab", powers, fb.c[:, q].reshape(3, slots, 3))
    aq = np.einsum("kj,ajb->kab", powers, fb.a[np.ix_(r, q)].reshape(r.size, slots, 3))
    n_y = fb.b.shape[1]
    if r.size:
        rhs = np.concatenate([aq, np.broadcast_to(fb.b[r], (z.size, r.size, n_y))], axis=2)
        x = np.linalg.solve(z[:, None, None] * np.eye(r.size) - fb.a[np.ix_(r, r)], rhs)
        g = fb.c[:, r] @ x  # (n_z, 3, 3 + n_y)
        g_aq, g_b = g[:, :, :3], g[:, :, 3:]
    else:
        g_aq, g_b = np.zeros((z.size, 3, 3)), np.zeros((z.size, 3, n_y))
    return np.linalg.solve(np.eye(3) - cq - g_aq, g_b + fb.d)


def loop_response(dm: DesignModel, fb: Feedback, omega: np.ndarray, delay: int = 0,
                  modal_map: np.ndarray | None = None) -> np.ndarray:
    """L(exp(j omega dt)) = -C P z^-d, the loop broken at the plant input, shape (n_omega, 3, 3): a command
    applied d intervals late is the delay-free plant's input delayed by d samples, exactly z^-d
    (:func:`plant_matrices`' d-state queue gives the same response, at the cost of 3 d more states at
    every frequency).

    Parameters
    ----------
    dm, fb, delay, modal_map
        As :func:`plant_matrices`.
    omega : ndarray
        rad/s, in (0, pi / dt].
    """
    phi, gamma, h = plant_matrices(dm, fb, 0, modal_map)  # the delay-free plant; the delay is the factor z^-d
    z = np.exp(1j * np.asarray(omega, dtype=float) * dm.dt)
    p = _response(phi, gamma, h, None, z)
    c = controller_response(fb, z)
    loop = -(c @ p)
    if delay:
        loop *= np.exp(-1j * int(delay) * np.asarray(omega, dtype=float) * dm.dt)[:, None, None]
    return loop


def axis_loops(loop: np.ndarray) -> np.ndarray:
    """l_i = L_ii - L_i,o (I + L_oo)^-1 L_o,i for each axis i (the others closed), shape (n_omega, 3).

    Parameters
    ----------
    loop : ndarray, shape (n_omega, 3, 3)
    """
    out = np.empty(loop.shape[:2], dtype=complex)
    for i in range(3):
        o = [j for j in range(3) if j != i]
        l_oo = loop[:, o][:, :, o]
        rhs = loop[:, o, i][:, :, None]
        out[:, i] = loop[:, i, i] - (loop[:, i, o][:, None, :] @ np.linalg.solve(np.eye(2) + l_oo, rhs))[:, 0, 0]
    return out


def frequency_grid(dt: float, poles: np.ndarray, lowest: float | None = None) -> np.ndarray:
    """The dense grid, rad/s: log-spaced from F_MIN_HZ (or ``lowest``, :func:`low_end`) to the Nyquist
    rate pi / dt (included), plus 81 points across +-10 half-power bandwidths of each pole z (s = ln z / dt).

    Parameters
    ----------
    dt : float
        s.
    poles : ndarray of complex
        Discrete poles to resolve.
    lowest : float, optional
        The grid's lowest frequency, rad/s (default 2 pi F_MIN_HZ).
    """
    nyq = np.pi / dt
    lo = 2 * np.pi * F_MIN_HZ if lowest is None else min(float(lowest), 2 * np.pi * F_MIN_HZ)
    count = int(POINTS_PER_DECADE * np.log10(nyq / lo)) + 2
    grid = [np.geomspace(lo, nyq, count)]
    s = np.log(np.asarray(poles, dtype=complex)[np.abs(poles) > 1e-12]) / dt
    for w, sigma in zip(np.abs(s.imag), np.abs(s.real), strict=True):
        if lo < w < nyq:
            width = max(sigma, 1e-5 * w)
            grid.append(np.clip(w + width * np.linspace(-10.0, 10.0, 81), lo, nyq))
    return np.unique(np.concatenate(grid))


def low_end(loops_of, dt: float) -> tuple[float, bool]:
    """The lowest frequency (rad/s) the grid must reach so that no gain or phase crossing of the loops
    lies below it: from 2 pi F_MIN_HZ down a decade at a time until, over the window [w / 100, w] of
    every loop, log |l| is linear in log w (its slope per decade the same to 0.01 in both decades) and the
    phase constant (to 0.01 rad a decade): the loop's low-frequency asymptote l ~ c (j w)^-k, which
    crosses neither |l| = 1 nor the real axis further down when |l| - 1 and Im l keep their signs in the
    window and |l| moves away from 1 as w falls. (A PD of bandwidth w_n on a rigid body crosses over at
    ~1.5 w_n: at w_n = 1e-5 rad/s, 2e-6 Hz, below the fixed grid's 1e-4 Hz.)

    Parameters
    ----------
    loops_of : callable
        ``loops_of(omega)`` -> the loops at those frequencies (rad/s), shape (n_omega, n_loops).
    dt : float
        The sampling interval, s: the search stops at omega dt = 1e-12 (z = exp(j omega dt) is 1 to rounding
        below).

    Returns
    -------
    (omega, found) : (float, bool)
        ``found`` false: the floor was reached before the asymptote.
    """
    w, floor = 2 * np.pi * F_MIN_HZ, 1e-12 / dt
    while w / 100 > floor:
        window = np.array([w, w / 10, w / 100])
        resp = loops_of(window)
        mag = np.log10(np.abs(resp))
        phase = np.unwrap(np.angle(resp), axis=0)
        slope = np.diff(mag, axis=0)  # per decade, going down
        settled = (np.abs(slope[1] - slope[0]) < 0.01) & np.all(np.abs(np.diff(phase, axis=0)) < 0.01, axis=0)
        sided = np.all(np.sign(mag) == np.sign(mag[0]), axis=0) & np.all(np.sign(resp.imag) == np.sign(resp.imag[0]),
                                                                         axis=0)
        away = np.where(mag[2] >= 0, slope[1] >= -1e-3, slope[1] <= 1e-3)
        if np.all(settled & sided & away):
            return float(w), True
        w /= 10
    return float(w), False


def _roots(f, omega: np.ndarray, values: np.ndarray) -> list[float]:
    """Where the real function with samples ``values`` on ``omega`` changes sign, solved by Brent."""
    from scipy.optimize import brentq

    out = []
    sign = np.sign(values)
    for k in np.flatnonzero(sign[:-1] * sign[1:] < 0):
        out.append(float(brentq(f, omega[k], omega[k + 1], xtol=1e-12 * omega[k + 1], rtol=1e-14)))
    out += [float(omega[k]) for k in np.flatnonzero(values == 0.0)]
    return out


def siso_margins(l_of, omega: np.ndarray, values: np.ndarray) -> dict:
    """Gain, phase margins, crossover and peak sensitivity of one loop l (see the module docstring).

    Parameters
    ----------
    l_of : callable
        l(omega) for an array of omega (rad/s), exact.
    omega : ndarray
        The grid, rad/s, increasing; its last point is the Nyquist rate.
    values : ndarray of complex
        l on the grid.
    """
    two_pi = 2 * np.pi
    notes = []
    # phase crossings: Im l = 0 with Re l < 0 (the Nyquist point itself is real: counted when negative)
    phase = [w for w in _roots(lambda w: l_of(np.array([w]))[0].imag, omega, values.imag)
             if l_of(np.array([w]))[0].real < 0]
    end = values[-1]
    if abs(end.imag) <= 1e-9 * abs(end) and end.real < 0 and omega[-1] not in phase:
        phase.append(float(omega[-1]))
    up = [(-20 * np.log10(abs(l_of(np.array([w]))[0])), w) for w in phase]
    increase = [(g, w) for g, w in up if g > 0]
    reduce = [(-g, w) for g, w in up if g < 0]
    gm = min(increase) if increase else None
    gr = min(reduce) if reduce else None
    if gm is None:
        notes.append("gain margin infinite: the loop never crosses the negative real axis inside the unit circle")
    gain = [w for w in _roots(lambda w: abs(l_of(np.array([w]))[0]) - 1.0, omega, np.abs(values) - 1.0)]
    pms = []
    for w in gain:
        ph = np.degrees(np.angle(l_of(np.array([w]))[0]))
        pm = (180.0 + ph + 180.0) % 360.0 - 180.0  # the phase lag (> 0) or lead (< 0) that puts l(w) on -1
        pms.append((abs(pm), pm, w))
    if pms:
        pm, signed, wc = min(pms)
        if signed < 0:
            notes.append(f"phase margin to a phase lead: the phase at the {wc / two_pi:.4g} Hz crossover is "
                         f"{-180.0 - pm:.2f} deg, past -180 (a loop stable with several crossings)")
    else:
        pm = wc = None
        notes.append("phase margin infinite: |l| never crosses 1")
    sens = np.abs(1.0 / (1.0 + values))
    out = {"gain_margin_db": None if gm is None else float(gm[0]),
           "gain_margin_hz": None if gm is None else gm[1] / two_pi,
           "gain_reduction_margin_db": None if gr is None else float(gr[0]),
           "phase_margin_deg": None if pm is None else float(pm),
           "crossover_hz": None if wc is None else wc / two_pi,
           "peak_sensitivity_db": float(20 * np.log10(sens.max())),
           "peak_sensitivity_hz": float(omega[int(np.argmax(sens))] / two_pi)}
    if notes:
        out["note"] = "; ".join(notes)
    return out


def _mu_upper(m: np.ndarray) -> np.ndarray:
    """An upper bound of mu for a diagonal complex perturbation, at each frequency:
    min(sigma_max(M), sigma_max(D M D^-1)), D from 20 sweeps of Osborne's balancing of |M|
    (d_i <- d_i sqrt(column norm / row norm), which minimises the Frobenius norm of D M D^-1).

    Parameters
    ----------
    m : ndarray, shape (n_omega, k, k)
    """
    full = np.linalg.svd(m, compute_uv=False)[:, 0]
    a = np.abs(m) ** 2
    k = m.shape[1]
    d = np.ones(m.shape[:2])
    off = 1.0 - np.eye(k)
    for _ in range(20):
        scaled = a * (d[:, :, None] / d[:, None, :]) ** 2 * off
        rows, cols = scaled.sum(axis=2), scaled.sum(axis=1)
        ratio = np.where((rows > 0) & (cols > 0), np.sqrt(np.sqrt(np.divide(cols, rows, out=np.ones_like(rows),
                                                                            where=rows > 0))), 1.0)
        d = d * ratio
    bal = np.linalg.svd(m * (d[:, :, None] / d[:, None, :]), compute_uv=False)[:, 0]
    return np.minimum(full, bal)


def disk_margin(loop: np.ndarray, omega: np.ndarray) -> dict:
    """The symmetric MIMO disk margin of the loop at the plant input (see the module docstring).

    Parameters
    ----------
    loop : ndarray, shape (n_omega, 3, 3)
    omega : ndarray
        rad/s.
    """
    s = np.linalg.inv(np.eye(3) + loop)
    mu = _mu_upper(s - 0.5 * np.eye(3))
    k = int(np.argmax(mu))
    alpha = float(1.0 / mu[k])
    gain_db = float(20 * np.log10((2 + alpha) / (2 - alpha))) if alpha < 2 else None
    out = {"alpha": alpha, "gain_db": gain_db, "phase_deg": float(np.degrees(2 * np.arctan(alpha / 2))),
           "frequency_hz": float(omega[k] / (2 * np.pi))}
    if gain_db is None:
        out["note"] = "alpha >= 2: the disk includes every gain increase (gain margin infinite)"
    return out


def loop_margins(dm: DesignModel, fb: Feedback, delay: int = 0, modal_map: np.ndarray | None = None,
                 extra_poles: np.ndarray | None = None) -> dict:
    """Per-axis margins (the others closed) and the MIMO disk margin of the loop on ``dm``.

    Parameters
    ----------
    dm : DesignModel
        The plant model (the controller's design model, or the truth's).
    fb : Feedback
    delay : int
        Control intervals between a command and its application.
    modal_map : ndarray, optional
        Full-state feedback on a model other than the controller's: its modal coordinates in the
        controller's (shape match).
    extra_poles : ndarray of complex, optional
        More discrete poles to resolve on the grid.

    Returns
    -------
    dict
        ``{"closed_loop_stable", "closed_loop_spectral_radius", "axes": {"x": {...}, ...},
        "disk_margin": {...}}``; read from the artefact cache (:mod:`flexsat.common.cache`, keyed by
        every argument) when computed before.
    """
    from . import design

    inputs = (dm, fb, int(delay), modal_map, extra_poles)
    return memoized("margins", inputs, lambda: {"margins": _loop_margins(dm, fb, delay, modal_map, extra_poles)},
                    (__file__, design.__file__), ("scipy",))["margins"]


def _loop_margins(dm: DesignModel, fb: Feedback, delay: int, modal_map: np.ndarray | None,
                  extra_poles: np.ndarray | None) -> dict:
    cl = np.linalg.eigvals(closed_loop_matrix(dm, fb, delay, modal_map))
    radius = float(np.max(np.abs(cl)))
    out = {"closed_loop_stable": bool(radius < 1.0), "closed_loop_spectral_radius": radius}
    if radius >= 1.0:
        out["note"] = "the closed loop is unstable on this model: margins are undefined"
        return out
    poles = np.concatenate([cl, np.linalg.eigvals(dm.phi), [] if extra_poles is None else extra_poles])

    def loops(w):
        return axis_loops(loop_response(dm, fb, w, delay, modal_map))

    def l_axis(i):
        return lambda w: loops(w)[:, i]

    lowest, found = low_end(loops, dm.dt)
    omega = frequency_grid(dm.dt, poles, lowest)
    loop = loop_response(dm, fb, omega, delay, modal_map)
    per_axis = axis_loops(loop)
    out["axes"] = {AXES[i]: siso_margins(l_axis(i), omega, per_axis[:, i]) for i in range(3)}
    if not found:
        out["note"] = (f"the loop's low-frequency asymptote was not reached above {lowest / (2 * np.pi):.3g} Hz: "
                       "a crossing below it is not searched")
    out["disk_margin"] = disk_margin(loop, omega)
    return out


def design_and_truth_margins(controller, design, truth, dt: float, delay: int = 0) -> dict:
    """``summary.json`` ``controller_design.margins``: :func:`loop_margins` of the controller's
    feedback on its design model and on the truth model (full-state feedback reads the truth's
    modes matched by shape, :func:`flexsat.model.reduced.match_modes`).

    Parameters
    ----------
    controller : Controller
        After ``reset``; one without ``feedback()`` (open loop) has no margins.
    design, truth : ReducedModel
        The models it designs on and flies.
    dt : float
        Control interval, s.
    delay : int
        Control intervals between a command and its application.
    """
    from flexsat.model.reduced import match_modes

    from .design import design_model

    if not hasattr(controller, "feedback"):
        return {"note": "no feedback loop (open loop): no margins"}
    fb = controller.feedback()
    modal_map = None
    if fb.measures == "state" and design is not truth:
        modal_map = match_modes(design, truth).map
    dm_design = design_model(design, dt)
    dm_truth = dm_design if design is truth else design_model(truth, dt)
    on_design = loop_margins(dm_design, fb, delay)
    return {"design": on_design,
            "truth": on_design if design is truth else loop_margins(dm_truth, fb, delay, modal_map),
            "broken_at": "plant input, each axis with the others closed; disk margin: all inputs at once",
            "delay_steps": int(delay)}


def truth_loop(controller, design, truth, dt: float, delay: int = 0, transport_s: float = 0.0) -> dict | None:
    """The loop that flies, linearised: the controller's feedback (its estimator included) on the truth model
    with the computation delay and the transport delay ``[actuators] transport_delay_s`` exactly (its whole
    intervals as states, its fraction by the split hold, :func:`plant_matrices`); the loop of
    :func:`design_and_truth_margins`' truth (``closed_loop_stable``) with the delay the plant applies.

    Parameters
    ----------
    controller : Controller
        After ``reset``; one without ``feedback()`` (open loop) has no loop: None.
    design, truth : ReducedModel
    dt : float
        Control interval, s.
    delay : int
        The computation delay, control intervals.
    transport_s : float
        tau, s.

    Returns
    -------
    dict or None
        ``spectral_radius`` (max |z| of the closed loop), ``stable`` (< 1), ``delay_steps``,
        ``transport_delay_s``, and ``least_stable``: the eigenvalue of largest |z|, its ``abs_z``,
        ``frequency_hz`` (|arg z| / (2 pi dt)), ``mode``, the truth's flexible mode with the most energy in the
        eigenvector (omega_i^2 |eta_i|^2 + |eta_i'|^2; None on a rigid model), and ``modal_energy_fraction``,
        the flexible modes' share of that energy and the rigid body's (omega^T I omega, I the whole
        spacecraft's inertia; the coupling's cross terms left out).
    """
    from flexsat.hardware.actuators import transport_split
    from flexsat.model.reduced import match_modes

    from .design import design_model

    if not hasattr(controller, "feedback"):
        return None
    fb = controller.feedback()
    modal_map = None
    if fb.measures == "state" and design is not truth:
        modal_map = match_modes(design, truth).map
    dm = design_model(truth, dt)
    whole, fraction = transport_split(transport_s, dt)
    values, vectors = np.linalg.eig(closed_loop_matrix(dm, fb, int(delay) + whole, modal_map, fraction))
    i = int(np.argmax(np.abs(values)))
    radius, z, v = float(np.abs(values[i])), values[i], vectors[:, i]
    n = dm.n_modes
    rigid = float(np.real(np.conj(v[3 + n: 6 + n]) @ dm.inertia @ v[3 + n: 6 + n]))
    modal = np.array([dm.modal_stiffness[j] * abs(v[3 + j]) ** 2 + abs(v[6 + n + j]) ** 2 for j in range(n)])
    total = rigid + float(modal.sum())
    return {"spectral_radius": radius, "stable": bool(radius < 1.0), "delay_steps": int(delay),
            "transport_delay_s": float(transport_s),
            "least_stable": {"abs_z": radius, "frequency_hz": float(abs(np.angle(z)) / (2 * np.pi * dt)),
                             "mode": truth.mode_labels[int(np.argmax(modal))] if n else None,
                             "modal_energy_fraction": float(modal.sum() / total) if total > 0 else 0.0}}
