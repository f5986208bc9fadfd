"""Loop margins of a sampled attitude loop, broken at the plant input, on a dense frequency grid.

The plant is a design model (:mod:`flexsat.controllers.design`) seen by the controller's sensors,
y_k = H x_k + D u_k-1 (:func:`~flexsat.controllers.design.measurement_matrices`), with the command
applied ``delay`` intervals late; the controller is its linear :class:`~flexsat.controllers.design.Feedback`
(u_k = v_k, saturation aside), its structural filter (``[controller] filters``,
:mod:`flexsat.controllers.filters`) included: the loop broken at the plant input sees it in series.
At z = exp(j omega dt), 0 < omega <= pi / dt,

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

import threading

import numpy as np

from flexsat.common.cache import memoized
from flexsat.dynamics.layout import AttitudeLayout, MemoryLayout

from .design import DesignModel, Feedback, measurement_matrices, measurement_state_feed

__all__ = ["loop_margins", "design_and_truth_margins", "truth_modal_map", "truth_loop", "closed_loop_matrix",
           "loop_response", "axis_loops", "plant_matrices", "siso_margins", "disk_margin", "frequency_grid", "low_end",
           "controller_response", "filtered_loop_check", "delay_split", "delayed_plant_matrices",
           "delayed_closed_loop_matrix", "delayed_loop_response", "crossing_delays", "all_axes_delay_margin",
           "crossing_modes", "margin_warnings", "alias_hz", "flown_closed_loop", "closed_loop_input"]

AXES = "xyz"
#: The grid's lowest frequency, Hz.
F_MIN_HZ = 1e-4
#: Log-spaced grid points per decade (on top of those clustered at each pole).
POINTS_PER_DECADE = 400


def _queue(n: int, slots: int, last: bool = False) -> MemoryLayout:
    """The state [x (n), the commands in flight (``flight_0`` the newest, ..., 3 each), the last interval's
    input (``last_input``, 3, with ``last``)] of a plant with its input delayed by ``slots`` intervals."""
    return MemoryLayout([("x", n)] + [(f"flight_{j}", 3) for j in range(slots)] + [("last_input", 3 if last else 0)])


def plant_matrices(dm: DesignModel, fb: Feedback, delay: int = 0, modal_map: np.ndarray | None = None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Phi_p, Gamma_p, H_p) of the plant the controller sees: state [x, u applied over the last
    interval, the d commands in flight], input the command u_k, output y_k (a fraction of an interval in
    the delay: :func:`delayed_plant_matrices`).

    Parameters
    ----------
    dm : DesignModel
    fb : Feedback
    delay : int
        d, control intervals.
    modal_map : ndarray, optional
        See :func:`~flexsat.controllers.design.measurement_matrices`.
    """
    h, feed = measurement_matrices(fb, dm, modal_map)
    d = int(delay)
    lay = _queue(dm.n_states, d, last=True)
    x, last, size = lay["x"], lay["last_input"], lay.size
    phi, gamma = np.zeros((size, size)), np.zeros((size, 3))
    applied = lay[f"flight_{d - 1}"] if d else None  # the oldest command in flight
    phi[x, x] = dm.phi
    if d:
        phi[x, applied] = dm.gamma
        phi[last, applied] = np.eye(3)  # it becomes "the last interval's input"
        for j in range(d - 1):
            phi[lay[f"flight_{j + 1}"], lay[f"flight_{j}"]] = np.eye(3)
        gamma[lay["flight_0"]] = np.eye(3)
    else:
        gamma[x] = dm.gamma
        gamma[last] = np.eye(3)
    hp = np.zeros((h.shape[0], size))
    hp[:, x] = h
    hp[:, last] = feed
    return phi, gamma, hp


def closed_loop_matrix(dm: DesignModel, fb: Feedback, delay: int = 0, modal_map: np.ndarray | None = None,
                       plant: tuple | None = None) -> np.ndarray:
    """The sampled closed loop of plant and controller, on [plant state, controller state].

    Parameters
    ----------
    dm, fb, delay, modal_map
        As :func:`plant_matrices`.
    plant : (Phi_p, Gamma_p, H_p), optional
        The plant instead of :func:`plant_matrices`' (delay-free: e.g. :func:`flexsat.controllers.flown.flown_plant`'s,
        the truth with its wheels, sensors and MEKF); ``delay`` intervals are queued in front of it.
    """
    return _closed(*(plant_matrices(dm, fb, delay, modal_map) if plant is None else _delayed(plant, delay)), fb)


def _closed(phi: np.ndarray, gamma: np.ndarray, h: np.ndarray, fb: Feedback) -> np.ndarray:
    """The plant (phi, gamma, h: x+ = phi x + gamma u, y = h x) closed by the controller ``fb``."""
    npl, nc = phi.shape[0], fb.a.shape[0]
    a = np.zeros((npl + nc, npl + nc))
    a[:npl, :npl] = phi + gamma @ fb.d @ h
    a[:npl, npl:] = gamma @ fb.c
    a[npl:, :npl] = fb.b @ h
    a[npl:, npl:] = fb.a
    return a


def filtered_loop_check(dm: DesignModel, fb: Feedback, delay: int, who: str) -> dict[str, float]:
    """:func:`loop_summary` of the whole sampled loop of ``fb`` (its structural filter included) on ``dm``
    (:func:`closed_loop_matrix`), a ``ValueError`` naming the filters when it
    is not strictly stable.

    Parameters
    ----------
    dm : DesignModel
    fb : Feedback
        The law with its filter.
    delay : int
        Control intervals.
    who : str
        The controller's name.
    """
    from .design import loop_summary

    a = closed_loop_matrix(dm, fb, delay)
    radius = float(np.max(np.abs(np.linalg.eigvals(a))))
    if not radius < 1.0 - 1e-9:
        raise ValueError(f"{who}: the sampled loop with its structural filters ([controller] filters) and {delay} "
                         f"intervals of delay is unstable on its design model (max |z| = {radius:.6f}); change the "
                         "filters or lower the gains")
    gamma = np.zeros((a.shape[0], 3))
    plant_gamma = plant_matrices(dm, fb, delay)[1]
    gamma[: plant_gamma.shape[0]] = plant_gamma
    return {**loop_summary(a, gamma, dm.dt), "closed_loop_spectral_radius": radius}


def _delayed(plant: tuple, delay: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Phi, Gamma, H) of ``plant`` with its input ``delay`` intervals late (a queue of 3 d states in front)."""
    phi0, gamma0, h0 = (np.asarray(m, dtype=float) for m in plant)
    d = int(delay)
    if not d:
        return phi0, gamma0, h0
    lay = _queue(phi0.shape[0], d)
    x, size = lay["x"], lay.size
    phi, gamma = np.zeros((size, size)), np.zeros((size, 3))
    phi[x, x] = phi0
    phi[x, lay[f"flight_{d - 1}"]] = gamma0  # the oldest command in flight enters the plant
    for j in range(d - 1):
        phi[lay[f"flight_{j + 1}"], lay[f"flight_{j}"]] = np.eye(3)
    gamma[lay["flight_0"]] = np.eye(3)
    return phi, gamma, np.hstack([h0, np.zeros((h0.shape[0], 3 * d))])


def delay_split(dm: DesignModel, delay_s: float) -> tuple[int, np.ndarray, np.ndarray]:
    """A transport delay tau = (d + f) dt (0 <= f < 1) of the zero-order-held input, exactly (the modified
    z-transform): over [k dt, (k + 1) dt] the plant receives u_k-d-1 for the first f dt and u_k-d after, so

        x_k+1 = Phi x_k + Gamma1 u_k-d + Gamma2 u_k-d-1,
        Gamma1 = G((1 - f) dt),  Gamma2 = e^{A (1 - f) dt} G(f dt),  G(h) = int_0^h e^{A s} ds B

    (Gamma1 + Gamma2 = Gamma; f = 0: Gamma1 = Gamma, Gamma2 = 0, the integer delay z^-d).

    Parameters
    ----------
    dm : DesignModel
        Its continuous (a, b) and sampled (phi, gamma) matrices and dt.
    delay_s : float
        tau, s, >= 0.

    Returns
    -------
    (d, Gamma1, Gamma2) : (int, ndarray, ndarray)
    """
    from flexsat.common.cache import unsaved
    from flexsat.hardware.actuators import transport_split
    from flexsat.model.reduced import split_zoh

    ratio = float(delay_s) / dm.dt
    if not np.isfinite(ratio) or ratio < 0:
        raise ValueError(f"delay_s = {delay_s!r}: a transport delay is a finite number of seconds >= 0")
    d, f = transport_split(delay_s, dm.dt)
    if not f:
        return d, dm.gamma, np.zeros_like(dm.gamma)
    if dm.n_states >= DECOMPOSE_FROM and (parts := _decomposed(dm.a)) is not None:
        early, late = _split_decomposed(parts, dm.b, dm.dt, f)  # O(n^2) a fraction, not two expm of n + 3
        return d, late, early
    with unsaved(("zoh",)):  # a margin's search tries many fractions: none is worth a cache entry
        _, early, late = split_zoh(dm.a, dm.b, dm.dt, f)
    return d, late, early


def _split_decomposed(parts, b: np.ndarray, dt: float, f: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`flexsat.model.reduced.split_zoh`'s (Gamma_early, Gamma_late) from :func:`_decompose`'s
    A = W blockdiag(T11, diag(lam)) W^-1: Gamma(h) = W blockdiag(int_0^h e^{T11 s} ds, diag((e^{lam h} - 1) / lam))
    W^-1 B (the small block by the expm of its augmented matrix) and Gamma_early = e^{A (1 - f) dt} Gamma(f dt)."""
    import scipy.linalg

    wmat, winv, t11, lam = parts
    k, m = t11.shape[0], b.shape[1]
    right = winv @ b

    def held(h: float) -> tuple[np.ndarray, np.ndarray]:
        """(e^{D h}, int_0^h e^{D s} ds W^-1 B) in the decomposed coordinates (D the block-diagonal form)."""
        aug = np.zeros((k + m, k + m), dtype=complex)
        aug[:k, :k], aug[:k, k:] = t11 * h, right[:k] * h
        e11 = scipy.linalg.expm(aug)
        x = lam * h
        small = np.abs(x) < 1e-8
        phi = np.where(small, h * (1 + x / 2), np.expm1(x) / np.where(small, 1.0, lam))
        return (e11[:k, :k], np.exp(x)), np.vstack([e11[:k, k:], phi[:, None] * right[k:]])

    _, g_early = held(f * dt)
    (e11, e2), g_late = held((1.0 - f) * dt)
    early = np.vstack([e11 @ g_early[:k], e2[:, None] * g_early[k:]])
    return (wmat @ early).real, (wmat @ g_late).real


def _splits(dm: DesignModel, delays_s) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """:func:`delay_split` of each input's delay (three; one computation per distinct delay)."""
    delays = np.broadcast_to(np.asarray(delays_s, dtype=float), (3,))
    done = {}
    for tau in delays:
        if float(tau) not in done:
            done[float(tau)] = delay_split(dm, float(tau))
    return [done[float(tau)] for tau in delays]


def delayed_plant_matrices(dm: DesignModel, fb: Feedback, delays_s, modal_map: np.ndarray | None = None
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Phi_p, Gamma_p, H_p) of the plant with input j held and applied ``delays_s[j]`` seconds late, any delay
    >= 0 realised exactly (:func:`delay_split`): state [x, u_k-1, ..., u_k-m] (m = max d_j + 2, so that
    the interval's input w_k-1 = x_k - Phi x_k-1 of an accelerometer's reading,
    :func:`~flexsat.controllers.design.measurement_state_feed`, is a state), input the command u_k, output y_k.
    Whole intervals give :func:`plant_matrices`' dynamics (its d).

    Parameters
    ----------
    dm, fb, modal_map
        As :func:`plant_matrices`.
    delays_s : float or array_like, shape (3,)
        Each input's delay, s, >= 0.
    """
    h, e = measurement_state_feed(fb, dm, modal_map)
    n = dm.n_states
    splits = _splits(dm, delays_s)
    m = max(d for d, _, _ in splits) + 2
    lay = MemoryLayout([("x", n), *((f"u{k}", 3) for k in range(1, m + 1))])  # block u{k} holds u_k-k
    x = lay["x"]
    phi, gamma, hp = np.zeros((lay.size, lay.size)), np.zeros((lay.size, 3)), np.zeros((h.shape[0], lay.size))
    phi[x, x] = dm.phi
    gamma[lay["u1"]] = np.eye(3)  # u_k becomes the state u_k-1
    for k in range(2, m + 1):
        phi[lay[f"u{k}"], lay[f"u{k - 1}"]] = np.eye(3)
    hp[:, x] = h
    for j, (d, g1, g2) in enumerate(splits):
        for lag, g in ((d, g1[:, j]), (d + 1, g2[:, j])):
            if lag == 0:
                gamma[x, j] += g
            else:
                phi[x, lay[f"u{lag}"].start + j] += g
            hp[:, lay[f"u{lag + 1}"].start + j] += e @ g  # w_k-1 holds u_k-1-lag
    return phi, gamma, hp


def delayed_closed_loop_matrix(dm: DesignModel, fb: Feedback, delays_s, modal_map: np.ndarray | None = None
                               ) -> np.ndarray:
    """The sampled closed loop with the inputs delayed by ``delays_s`` (exactly: :func:`delayed_plant_matrices`),
    on [plant state, controller state]: its spectral radius says whether that delay destabilises the loop.

    Parameters
    ----------
    dm, fb, delays_s, modal_map
        As :func:`delayed_plant_matrices`.
    """
    return _closed(*delayed_plant_matrices(dm, fb, delays_s, modal_map), fb)


#: A matrix of at least this many states is decomposed once (:func:`_decompose`) for its frequency responses
#: instead of solved densely at each frequency (the same method for every z of a matrix, so that a grid and the
#: root searches refining it agree; the default model's matrices, < 64 states, are solved as before).
DECOMPOSE_FROM = 64
#: The largest condition number of the decomposition's similarity accepted (else the dense solve at each z).
DECOMPOSE_COND = 1e6
#: Eigenvalues closer than this (relative to max(1, |lambda|)) are kept together in a small dense block.
CLUSTER_TOL = 1e-6
_DECOMPOSED: dict = {}
_DECOMPOSED_LOCK = threading.Lock()


def _dense_response(a: np.ndarray, b: np.ndarray, c: np.ndarray, z: np.ndarray) -> np.ndarray:
    """c (z I - a)^-1 b by a dense solve at each z, in chunks of ~2e6 matrix entries, shape (n_z, rows c, cols b)."""
    out = np.empty((z.size, c.shape[0], b.shape[1]), dtype=complex)
    eye = np.eye(a.shape[0])
    step = max(1, int(2e6 // (a.shape[0] ** 2)))
    for i in range(0, z.size, step):
        zz = z[i : i + step]
        m = zz[:, None, None] * eye - a
        out[i : i + step] = c @ np.linalg.solve(m, np.broadcast_to(b, (zz.size, *b.shape)))
    return out


def _decompose(a: np.ndarray):
    """a = W blockdiag(T11, diag(lam)) W^-1, or None when that is ill-conditioned: a complex Schur form with the
    clustered eigenvalues (a rigid body's repeated 1, a queue's 0: Jordan blocks) ordered first into the small
    block T11, decoupled from the rest by a Sylvester solve, and the rest (distinct eigenvalues) diagonalised.
    Returns (W, W^-1, T11, lam); O(n^3) once, then :func:`_response` is O(n) per frequency and right-hand side."""
    import scipy.linalg

    n = a.shape[0]
    w = np.linalg.eigvals(a)
    gap = np.abs(w[:, None] - w[None, :])
    np.fill_diagonal(gap, np.inf)
    clustered = np.min(gap, axis=1) < CLUSTER_TOL * np.maximum(1.0, np.abs(w))
    marks = w[clustered]

    def first(x):
        return bool(marks.size) and bool(np.min(np.abs(marks - x)) < 1e3 * CLUSTER_TOL * max(1.0, abs(x)))

    t, q, k = scipy.linalg.schur(a, output="complex", sort=first)
    if k > max(8, n // 4):
        return None
    x = scipy.linalg.solve_sylvester(t[:k, :k], -t[k:, k:], -t[:k, k:]) if k else np.zeros((0, n - k))
    lam, v = np.linalg.eig(t[k:, k:])
    s = np.eye(n, dtype=complex)
    s[:k, k:] = x
    vb = np.eye(n, dtype=complex)
    vb[k:, k:] = v
    wmat = q @ s @ vb
    try:
        winv = np.linalg.solve(vb, np.linalg.solve(s, q.conj().T))
    except np.linalg.LinAlgError:
        return None
    if not np.linalg.norm(wmat, 2) * np.linalg.norm(winv, 2) <= DECOMPOSE_COND:
        return None
    rebuilt = (wmat[:, :k] @ t[:k, :k] @ winv[:k] + (wmat[:, k:] * lam) @ winv[k:]).real
    if not np.linalg.norm(rebuilt - a) <= 1e-11 * max(np.linalg.norm(a), 1.0):
        return None
    return wmat, winv, t[:k, :k], lam


def _decomposed(a: np.ndarray):
    """:func:`_decompose` of ``a``, remembered for the last few matrices (a margin's search asks the same plant
    and controller again and again)."""
    key = (a.shape, a.tobytes())
    with _DECOMPOSED_LOCK:  # a campaign's threads share the module
        if key in _DECOMPOSED:
            return _DECOMPOSED[key]
    parts = _decompose(a)
    with _DECOMPOSED_LOCK:
        while len(_DECOMPOSED) >= 8:
            _DECOMPOSED.pop(next(iter(_DECOMPOSED)))
        _DECOMPOSED[key] = parts
    return parts


def _response(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray | None, z: np.ndarray) -> np.ndarray:
    """c (z I - a)^-1 b (+ d) at each z, shape (n_z, rows c, cols b).

    For ``a`` of :data:`DECOMPOSE_FROM` states or more, from one decomposition of ``a`` (:func:`_decompose`:
    O(n^3) once, then O(n) per frequency and column, no (n_z, n, n) array), when it is well conditioned; else a
    dense solve at each z (O(n^3) each)."""
    z = np.asarray(z)
    if a.shape[0] == 0:
        out = np.zeros((z.size, c.shape[0], b.shape[1]), dtype=complex)
    elif a.shape[0] >= DECOMPOSE_FROM and (parts := _decomposed(a)) is not None:
        wmat, winv, t11, lam = parts
        k = t11.shape[0]
        left, right = c @ wmat, winv @ b
        out = np.empty((z.size, c.shape[0], b.shape[1]), dtype=complex)
        step = max(1, int(2e6 // (lam.size * c.shape[0] + 1)))
        for i in range(0, z.size, step):
            zz = z[i : i + step]
            out[i : i + step] = (left[None, :, k:] / (zz[:, None] - lam[None, :])[:, None, :]) @ right[k:]
        if k:
            m = z[:, None, None] * np.eye(k) - t11
            out += left[:, :k] @ np.linalg.solve(m, np.broadcast_to(right[:k], (z.size, *right[:k].shape)))
    else:
        out = _dense_response(a, b, c, z)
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
    n_y = fb.b.shape[1]
    if r.size >= DECOMPOSE_FROM:  # G [a_r,j ... | b_r] on the constant columns, then Aq's powers of z^-1 after
        rhs = np.concatenate([fb.a[np.ix_(r, q)], fb.b[r]], axis=1)
        g = _response(fb.a[np.ix_(r, r)], rhs, fb.c[:, r], None, z)  # (n_z, 3, 3 slots + n_y)
        g_aq = np.einsum("kj,kajb->kab", powers, g[:, :, :nq].reshape(z.size, 3, slots, 3))
        g_b = g[:, :, nq:]
    elif r.size:
        a_rq, a_rr = fb.a[np.ix_(r, q)].reshape(r.size, slots, 3), fb.a[np.ix_(r, r)]
        g = np.empty((z.size, 3, 3 + n_y), dtype=complex)
        step = max(1, int(1e6 // r.size**2))  # chunks: no (n_z, n_r, n_r) array
        for i in range(0, z.size, step):
            aq = np.einsum("kj,ajb->kab", powers[i : i + step], a_rq)
            rhs = np.concatenate([aq, np.broadcast_to(fb.b[r], (aq.shape[0], r.size, n_y))], axis=2)
            m = z[i : i + step, None, None] * np.eye(r.size) - a_rr
            g[i : i + step] = fb.c[:, r] @ np.linalg.solve(m, rhs)
        g_aq, g_b = g[:, :, :3], g[:, :, 3:]
    else:
        g_aq, g_b = np.zeros((z.size, 3, 3)), np.zeros((z.size, 3, n_y))
    return np.linalg.solve(np.eye(3) - cq - g_aq, g_b + fb.d)


def loop_response(dm: DesignModel, fb: Feedback, omega: np.ndarray, delay: int = 0,
                  modal_map: np.ndarray | None = None, plant: tuple | None = None) -> np.ndarray:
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
    plant : (Phi_p, Gamma_p, H_p), optional
        The delay-free plant instead of :func:`plant_matrices`' (:func:`closed_loop_matrix`).
    """
    phi, gamma, h = plant_matrices(dm, fb, 0, modal_map) if plant is None else plant  # the delay is z^-d
    z = np.exp(1j * np.asarray(omega, dtype=float) * dm.dt)
    p = _response(phi, gamma, h, None, z)
    c = controller_response(fb, z)
    loop = -(c @ p)
    if delay:
        loop *= np.exp(-1j * int(delay) * np.asarray(omega, dtype=float) * dm.dt)[:, None, None]
    return loop


def delayed_loop_response(dm: DesignModel, fb: Feedback, omega: np.ndarray, delays_s,
                          modal_map: np.ndarray | None = None) -> np.ndarray:
    """L(exp(j omega dt)) = -C P_tau, the loop broken at the plant input with input j applied ``delays_s[j]``
    seconds late, exactly (the sampled response of :func:`delayed_plant_matrices`): with
    :func:`delay_split`'s (d_j, Gamma1, Gamma2), the input's column of the plant is

        P_tau,j(z) = [H (z I - Phi)^-1 + E z^-1] (Gamma1_j + Gamma2_j z^-1) z^-d_j

    (H, E of :func:`~flexsat.controllers.design.measurement_state_feed`); whole intervals give
    :func:`loop_response` (z^-d), a fraction of one is not the factor exp(-j omega tau) (the aliases of the
    held input are delayed too).

    Parameters
    ----------
    dm, fb, delays_s, modal_map
        As :func:`delayed_plant_matrices`.
    omega : ndarray
        rad/s, in (0, pi / dt].
    """
    h, e = measurement_state_feed(fb, dm, modal_map)
    z = np.exp(1j * np.atleast_1d(np.asarray(omega, dtype=float)) * dm.dt)
    splits = _splits(dm, delays_s)
    g = np.empty((z.size, dm.n_states, 3), dtype=complex)
    for j, (d, g1, g2) in enumerate(splits):
        g[:, :, j] = (g1[:, j][None, :] + g2[:, j][None, :] / z[:, None]) * (z ** -d)[:, None]
    if dm.n_states >= DECOMPOSE_FROM:  # H (z I - Phi)^-1 on the constant columns [Gamma1_j | Gamma2_j], then combined
        cols = np.stack([np.stack([g1[:, j], g2[:, j]], axis=1) for j, (_, g1, g2) in enumerate(splits)], axis=1)
        hx = _response(dm.phi, cols.reshape(dm.n_states, 6), h, None, z).reshape(z.size, h.shape[0], 3, 2)
        lag = np.stack([z ** -d for d, _, _ in splits], axis=1)  # (n_z, 3)
        p = (hx[..., 0] + hx[..., 1] / z[:, None, None]) * lag[:, None, :]
    else:
        p = h @ np.linalg.solve(z[:, None, None] * np.eye(dm.n_states) - dm.phi, g)
    p = p + (e @ g) / z[:, None, None]
    return -(controller_response(fb, z) @ p)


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


def _lag(value: complex) -> float:
    """The phase lag (rad, in [0, 2 pi)) that puts ``value`` on the negative real axis: a delay tau lags a loop
    by omega tau, so the lag that reaches -1 from a point of unit gain at phase phi is (phi + pi) mod 2 pi (a
    phase below -180 deg, a lead of |PM|, needs a lag of 2 pi - |PM|)."""
    return float((np.angle(value) + np.pi) % (2 * np.pi))


def _delay_root(value_of, w0: float, base: complex, nyq: float) -> tuple[float, float] | None:
    """The smallest delay tau >= 0 (s) and frequency w (rad/s) near the unit-gain point w0 at which the delayed
    loop quantity ``value_of(w, tau)`` (complex) is -1, solved for (w, tau) together (MINPACK's hybrid Newton
    on log(-value) = 0, from the exp(-j w tau) estimate tau0 = lag / w0, then tau0 + 2 pi / w0 if that root is
    negative; ``base`` the unit-gain value at w0); None when no root with 0 < w < nyq is found (one at the Nyquist
    rate is :func:`_nyquist_delay`'s).
    """
    from scipy.optimize import root

    for turn in (0, 1):
        tau0 = (_lag(base) + 2 * np.pi * turn) / w0

        def resid(x, tau0=tau0):
            w = w0 * np.exp(x[0])
            if not w < nyq:
                return [1e3 * (1 + x[0]), 1e3]
            try:  # the search may step onto a pole of the loop or of the others' closed loop
                v = complex(value_of(w, max(tau0 + x[1] / w0, 0.0)))
            except np.linalg.LinAlgError:
                return [1e3, 1e3]
            r = np.log(-v) if v != 0 and np.isfinite(v) else complex(1e3)
            return [r.real, r.imag]

        sol = root(resid, [0.0, 0.0], method="hybr", options={"xtol": 1e-13})
        w, tau = w0 * np.exp(sol.x[0]), tau0 + sol.x[1] / w0
        if tau >= -1e-12 * max(tau0, 1.0) and w < nyq and np.max(np.abs(resid(sol.x, tau0))) < 1e-8:
            return max(float(tau), 0.0), float(w)
        if tau >= 0.0:
            break
    return None


def _nyquist_delay(real_of, nyq: float, count: int = 33) -> float | None:
    """The smallest delay tau in [0, 2 dt) (s, dt = pi / nyq) with ``real_of(tau)`` = 0, where ``real_of`` is
    1 + l (or det(I + L)) at the Nyquist rate z = -1: a real pole reaching -1. The sampled response of a real loop
    is real at z = -1 whatever the delay, and a held input's delay by (d + f) dt multiplies it by (-1)^d, so the
    pattern repeats every 2 dt and [0, 2 dt) holds the smallest root (scanned at ``count`` points, then Brent).
    None when there is no root (or the quantity is not real: a loop whose delay is the factor exp(-j w tau)).
    """
    from scipy.optimize import brentq

    dt = np.pi / nyq
    taus = np.linspace(0.0, 2 * dt, count)
    try:
        vals = np.array([real_of(t) for t in taus])
    except np.linalg.LinAlgError:  # the others' closed loop singular at z = -1: no verdict there
        return None
    if not np.all(np.isfinite(vals)) or np.max(np.abs(vals.imag)) > 1e-9 * max(1.0, np.max(np.abs(vals))):
        return None
    g = vals.real
    for k in range(count - 1):
        if g[k] == 0.0:
            return float(taus[k])
        if g[k] * g[k + 1] < 0:
            return float(brentq(lambda t: real_of(t).real, taus[k], taus[k + 1], xtol=1e-15, rtol=1e-14))
    return None


def crossing_delays(value_of, crossings: list[tuple[float, complex]], nyq: float, nyquist_of=None) -> dict:
    """Every unit-gain crossing of a loop quantity (l_i, or an eigenvalue of L) with its phase margin and the
    smallest extra delay that puts it on -1 there, and the delay margin over them all.

    Parameters
    ----------
    value_of : callable
        ``value_of(w, tau)``: the quantity at w (rad/s, scalar) with an extra delay tau (s) on the loop; for a
        sampled loop with a held input, the exact delayed response (:func:`delayed_loop_response`), else
        ``l(w) exp(-j w tau)``.
    crossings : list of (float, complex)
        Where the quantity has unit gain (rad/s) and its value there (undelayed).
    nyq : float
        The Nyquist rate pi / dt, rad/s.
    nyquist_of : callable, optional
        ``nyquist_of(tau)``: 1 + l (or det(I + L)) at z = -1 with the delay tau (:func:`_nyquist_delay`).

    Returns
    -------
    dict
        ``gain_crossings_hz`` (each ``{frequency_hz, phase_deg, phase_margin_deg, delay_margin_s}``: the phase in
        (-180, 180] deg, the margin signed, > 0 a lag and < 0 a lead to the nearest -180 - k 360 deg, the delay
        the smallest >= 0 that destabilises through that crossing), ``delay_margin_s`` (their minimum, with the
        Nyquist rate's) and ``delay_margin_hz`` (where the loop then has a pole on the unit circle); a
        ``note`` for a crossing whose delay was not refined (its exp(-j w tau) estimate stands).
    """
    two_pi = 2 * np.pi
    rows, candidates, notes = [], [], []
    for w, v in crossings:
        pm = (np.degrees(np.angle(v)) + 360.0) % 360.0 - 180.0
        found = _delay_root(value_of, w, v, nyq)
        if found is None:
            tau, at = _lag(v) / w, w
            notes.append(f"the delay margin at the {w / two_pi:.4g} Hz crossing is its exp(-j w tau) estimate "
                         "(no root of the delayed sampled loop found near it)")
        else:
            tau, at = found
        rows.append({"frequency_hz": float(w / two_pi), "phase_deg": float(np.degrees(np.angle(v))),
                     "phase_margin_deg": float(pm), "delay_margin_s": float(tau)})
        candidates.append((tau, at))
    if nyquist_of is not None:
        tau = _nyquist_delay(nyquist_of, nyq)
        if tau is not None:
            candidates.append((tau, nyq))
    out = {"gain_crossings_hz": rows}
    if candidates:
        tau, at = min(candidates)
        out.update(delay_margin_s=float(tau), delay_margin_hz=float(at / two_pi))
    else:
        out.update(delay_margin_s=None, delay_margin_hz=None)
        notes.append("delay margin infinite: no unit-gain crossing")
    if notes:
        out["note"] = "; ".join(notes)
    return out


def siso_margins(l_of, omega: np.ndarray, values: np.ndarray, l_delayed=None) -> dict:
    """Gain, phase margins, crossover and peak sensitivity of one loop l (see the module docstring), and every
    unit-gain crossing with its delay margin (:func:`crossing_delays`).

    Parameters
    ----------
    l_of : callable
        l(omega) for an array of omega (rad/s), exact.
    omega : ndarray
        The grid, rad/s, increasing; its last point is the Nyquist rate.
    values : ndarray of complex
        l on the grid.
    l_delayed : callable, optional
        ``l_delayed(w, tau)``: l at w (rad/s, scalar) with the input delayed tau (s) more, exactly (a sampled
        loop's held input: :func:`delayed_loop_response`); default l(w) exp(-j w tau).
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
    if l_delayed is None:
        def l_delayed(w, tau):
            return complex(l_of(np.array([w]))[0] * np.exp(-1j * w * tau))
        nyquist_of = None
    else:
        def nyquist_of(tau):
            return 1.0 + l_delayed(float(omega[-1]), tau)
    delays = crossing_delays(l_delayed, [(w, complex(l_of(np.array([w]))[0])) for w in gain], float(omega[-1]),
                             nyquist_of)
    if "note" in delays:
        notes.append(delays.pop("note"))
    sens = np.abs(1.0 / (1.0 + values))
    out = {"gain_margin_db": None if gm is None else float(gm[0]),
           "gain_margin_hz": None if gm is None else gm[1] / two_pi,
           "gain_reduction_margin_db": None if gr is None else float(gr[0]),
           "phase_margin_deg": None if pm is None else float(pm),
           "crossover_hz": None if wc is None else wc / two_pi,
           "peak_sensitivity_db": float(20 * np.log10(sens.max())),
           "peak_sensitivity_hz": float(omega[int(np.argmax(sens))] / two_pi), **delays}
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


def all_axes_delay_margin(loop_of, omega: np.ndarray, loop: np.ndarray, loop_delayed=None) -> dict:
    """The smallest delay tau common to every input that destabilises the loop: det(I + L_tau(w)) = 0 for some
    w, i.e. an eigenvalue lambda(w) of L_tau at -1. With L_tau = L exp(-j w tau) that is an eigenvalue of L of
    unit modulus rotated onto -1 (tau = ((arg lambda + pi) mod 2 pi) / w, :func:`crossing_delays`); the unit-modulus
    points are where prod_k (|lambda_k| - 1) changes sign on the grid (a symmetric function of the eigenvalues,
    continuous however they are ordered), solved by Brent, and each delay is then solved on the exactly
    delayed loop ``loop_delayed`` (the eigenvalue nearest -1), with the Nyquist rate's real poles.

    Parameters
    ----------
    loop_of : callable
        ``loop_of(omega)`` -> L at those rad/s, shape (n_omega, 3, 3).
    omega : ndarray
        The grid, rad/s, increasing; its last point the Nyquist rate.
    loop : ndarray, shape (n_omega, 3, 3)
        L on the grid.
    loop_delayed : callable, optional
        ``loop_delayed(w, tau)`` -> L (3, 3) at w (rad/s, scalar) with every input delayed tau (s) more, exactly
        (:func:`delayed_loop_response`); default L(w) exp(-j w tau).

    Returns
    -------
    dict
        As :func:`crossing_delays` (the crossings where an eigenvalue of L has unit modulus).
    """
    nyq = float(omega[-1])
    lam = np.linalg.eigvals(loop)

    def off_unit(w):
        return float(np.prod(np.abs(np.linalg.eigvals(loop_of(np.array([w]))[0])) - 1.0))

    crossings = []
    for w in _roots(off_unit, omega, np.prod(np.abs(lam) - 1.0, axis=1)):
        ev = np.linalg.eigvals(loop_of(np.array([w]))[0])
        crossings.append((w, complex(ev[int(np.argmin(np.abs(np.abs(ev) - 1.0)))])))
    if loop_delayed is None:
        def loop_delayed(w, tau):
            return loop_of(np.array([w]))[0] * np.exp(-1j * w * tau)
        nyquist_of = None
    else:
        def nyquist_of(tau):
            return complex(np.linalg.det(np.eye(3) + loop_delayed(nyq, tau)))

    def nearest(w, tau):
        ev = np.linalg.eigvals(loop_delayed(w, tau))
        return complex(ev[int(np.argmin(np.abs(ev + 1.0)))])

    return crossing_delays(nearest, crossings, nyq, nyquist_of)


def disk_margin(loop: np.ndarray, omega: np.ndarray, loop_of=None) -> dict:
    """The symmetric MIMO disk margin of the loop at the plant input (see the module docstring): the peak of
    mu(S - I / 2) on the grid, refined (with ``loop_of``) by a bounded Brent search between the grid's
    neighbours of each of its three highest local peaks.

    Parameters
    ----------
    loop : ndarray, shape (n_omega, 3, 3)
    omega : ndarray
        rad/s.
    loop_of : callable, optional
        ``loop_of(omega)`` -> L at those rad/s (exact); without it the grid's peak.
    """
    from scipy.optimize import minimize_scalar

    def mu_of(lp):
        return _mu_upper(np.linalg.inv(np.eye(3) + lp) - 0.5 * np.eye(3))

    mu = mu_of(loop)
    k = int(np.argmax(mu))
    peak, at = float(mu[k]), float(omega[k])
    if loop_of is not None:
        inner = (mu[1:-1] >= mu[:-2]) & (mu[1:-1] >= mu[2:])
        local = np.concatenate([[mu[0] > mu[1]], inner, [mu[-1] > mu[-2]]]) if mu.size > 2 else np.ones(mu.size, bool)
        for j in sorted(np.flatnonzero(local), key=lambda i: -mu[i])[:3]:
            lo, hi = omega[max(j - 1, 0)], omega[min(j + 1, omega.size - 1)]
            res = minimize_scalar(lambda w: -float(mu_of(loop_of(np.array([w])))[0]), bounds=(lo, hi),
                                  method="bounded", options={"xatol": 1e-13 * hi})
            if -res.fun > peak:
                peak, at = float(-res.fun), float(res.x)
    alpha = float(1.0 / peak)
    gain_db = float(20 * np.log10((2 + alpha) / (2 - alpha))) if alpha < 2 else None
    out = {"alpha": alpha, "gain_db": gain_db, "phase_deg": float(np.degrees(2 * np.arctan(alpha / 2))),
           "frequency_hz": at / (2 * np.pi)}
    if gain_db is None:
        out["note"] = "alpha >= 2: the disk includes every gain increase (gain margin infinite)"
    return out


def alias_hz(frequency_hz, dt: float):
    """Where a sampled loop sees a motion of ``frequency_hz`` (Hz): folded into [0, 1 / (2 dt)] about multiples of
    the sampling rate 1 / dt.

    Parameters
    ----------
    frequency_hz : float or ndarray
    dt : float
        The sampling interval, s.
    """
    fs = 1.0 / dt
    f = np.asarray(frequency_hz, dtype=float)
    return np.abs(f - fs * np.round(f / fs))


def crossing_modes(crossings: list[dict], omega: np.ndarray, gain: np.ndarray, dm: DesignModel, axis: int) -> None:
    """Mark each 0 dB crossing of axis ``axis``'s loop (in place) as the rigid crossover or a mode's: the lowest
    crossing where |l| falls (a rigid body's loop falls from infinity) is the rigid crossover (``mode_index``
    None); every other bounds a band where |l| > 1 (from a rising crossing to the next one, or to the
    Nyquist rate; to a falling one from the one before), a resonance lifted above 0 dB, stable only through
    its phase (phase-stabilised), matched to the mode whose frequency as the loop sees it (:func:`alias_hz`)
    is nearest the band's peak of |l|, among the modes the axis's torque couples to (``dm.coupling``).
    Adds ``phase_stabilised`` (every crossing but the rigid crossover), ``mode_index`` (into the model's modes;
    None for the rigid crossover or when the model has no mode to match), ``mode_hz`` (its frequency, Hz) and
    ``alias_hz`` (where the sampled loop sees it; the same below the Nyquist rate).

    Parameters
    ----------
    crossings : list of dict
        :func:`crossing_delays`' ``gain_crossings_hz`` of that axis, in increasing frequency.
    omega : ndarray
        The grid, rad/s.
    gain : ndarray
        |l| on the grid.
    dm : DesignModel
        The model of the loop.
    axis : int
    """
    freqs = [c["frequency_hz"] * 2 * np.pi for c in crossings]
    k = np.clip(np.searchsorted(omega, freqs) - 1, 0, omega.size - 2)
    rising = [bool(gain[j + 1] > gain[j]) for j in k]
    rigid = next((n for n, r in enumerate(rising) if not r), None)
    if rigid is not None and rigid > 0:
        rigid = None  # |l| < 1 below the lowest crossing: no rigid crossover
    hz = np.sqrt(np.maximum(dm.modal_stiffness, 0.0)) / (2 * np.pi)
    seen = alias_hz(hz, dm.dt)
    couple = np.abs(dm.coupling[axis]) if dm.n_modes else np.zeros(0)
    pool = np.flatnonzero(couple > 1e-9 * couple.max()) if couple.size and couple.max() > 0 else np.arange(dm.n_modes)
    for n, c in enumerate(crossings):
        c.update(phase_stabilised=n != rigid, mode_index=None, mode_hz=None, alias_hz=None)
        if n == rigid or not pool.size:
            continue
        if rising[n]:
            lo, hi = freqs[n], freqs[n + 1] if n + 1 < len(freqs) else omega[-1]
        else:
            lo, hi = freqs[n - 1] if n > 0 else omega[0], freqs[n]
        band = (omega >= lo) & (omega <= hi)
        peak = omega[band][np.argmax(gain[band])] / (2 * np.pi) if band.any() else freqs[n] / (2 * np.pi)
        m = int(pool[np.argmin(np.abs(seen[pool] - peak))])
        c.update(mode_index=m, mode_hz=float(hz[m]), alias_hz=float(seen[m]))


def margin_warnings(res: dict, dt: float, which: str, labels=None) -> list[str]:
    """What an engineer signing the loop must be told about :func:`loop_margins`' result ``res``: a delay
    margin under two control intervals (per axis and for a common delay on every input), and 0 dB
    crossings above the rigid crossover (phase-stabilised modes, named by ``labels`` when given).

    Parameters
    ----------
    res : dict
        :func:`loop_margins`.
    dt : float
        The control interval, s.
    which : str
        "design" or "truth" (the model named in the text).
    labels : sequence of str, optional
        The model's mode labels (``mode_index`` into them).
    """
    out = []
    if not res.get("closed_loop_stable"):
        return out
    limit = 2 * dt
    for axis, m in res["axes"].items():
        dm_s = m.get("delay_margin_s")
        if dm_s is not None and dm_s < limit:
            out.append(f"margins on the {which} model, {axis} axis: delay margin {dm_s:.4g} s (a pole reaches the unit "
                       f"circle at {m['delay_margin_hz']:.4g} Hz) is under two {dt:g} s control intervals: an "
                       "unmodelled delay that long destabilises the loop")
        upper = [c for c in m.get("gain_crossings_hz", []) if c.get("phase_stabilised")]
        if upper:
            parts = []
            for index in dict.fromkeys(c["mode_index"] for c in upper):
                at = [c for c in upper if c["mode_index"] == index]
                where = " and ".join(format(c["frequency_hz"], ".4g") for c in at)
                if index is None:
                    parts.append(f"{where} Hz (no mode matched)")
                    continue
                name = labels[index] if labels is not None else f"mode {index + 1}"
                first = at[0]
                seen = f", aliased to {first['alias_hz']:.4g} Hz" if first["alias_hz"] != first["mode_hz"] else ""
                parts.append(f"{name} ({first['mode_hz']:.4g} Hz{seen}) at {where} Hz")
            rigid = next((c for c in m["gain_crossings_hz"] if not c.get("phase_stabilised")), None)
            above = f" above the rigid crossover {rigid['frequency_hz']:.4g} Hz" if rigid else ""
            out.append(f"margins on the {which} model, {axis} axis: 0 dB crossings{above}: {'; '.join(parts)}: "
                       "phase-stabilised mode(s), stable only through the loop's phase there")
    every = res.get("all_axes", {}).get("delay_margin_s")
    if every is not None and every < limit:
        out.append(f"margins on the {which} model: a common delay of {every:.4g} s on every input (under two {dt:g} s "
                   f"control intervals) destabilises the loop at {res['all_axes']['delay_margin_hz']:.4g} Hz")
    return out


def loop_margins(dm: DesignModel, fb: Feedback, delay: int = 0, modal_map: np.ndarray | None = None,
                 extra_poles: np.ndarray | None = None, plant: tuple | None = None) -> dict:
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
    plant : (Phi_p, Gamma_p, H_p), optional
        The delay-free plant instead of :func:`plant_matrices`' (:func:`closed_loop_matrix`); its delay
        margins then take an extra delay as the factor exp(-j omega tau) (exact for whole intervals: the
        fractional split needs the continuous plant).

    Returns
    -------
    dict
        ``{"closed_loop_stable", "closed_loop_spectral_radius", "axes": {"x": {...}, ...},
        "disk_margin": {...}}``; read from the artefact cache (:mod:`flexsat.common.cache`, keyed by
        every argument) when computed before.
    """
    from . import design

    plant = None if plant is None else tuple(np.asarray(m, dtype=float) for m in plant)
    inputs = (dm, fb, int(delay), modal_map, extra_poles) + (() if plant is None else plant)
    return memoized("margins", inputs, lambda: {"margins": _loop_margins(dm, fb, delay, modal_map, extra_poles,
                                                                         plant)},
                    (__file__, design.__file__), ("scipy",))["margins"]


def _loop_margins(dm: DesignModel, fb: Feedback, delay: int, modal_map: np.ndarray | None,
                  extra_poles: np.ndarray | None, plant: tuple | None = None) -> dict:
    cl = np.linalg.eigvals(closed_loop_matrix(dm, fb, delay, modal_map, plant))
    radius = float(np.max(np.abs(cl)))
    out = {"closed_loop_stable": bool(radius < 1.0), "closed_loop_spectral_radius": radius}
    if radius >= 1.0:
        out["note"] = "the closed loop is unstable on this model: margins are undefined"
        return out
    poles = np.concatenate([cl, np.linalg.eigvals(dm.phi), [] if extra_poles is None else extra_poles])

    flown = {} if plant is None else {"plant": plant}

    def loops(w):
        return axis_loops(loop_response(dm, fb, w, delay, modal_map, **flown))

    def l_axis(i):
        return lambda w: loops(w)[:, i]

    base = int(delay) * dm.dt

    def l_delayed(i):  # axis i's input delayed tau more, exactly (the other inputs as they are)
        return lambda w, tau: complex(axis_loops(delayed_loop_response(
            dm, fb, np.array([w]), [base + (tau if j == i else 0.0) for j in range(3)], modal_map))[0, i])

    def every_delayed(w, tau):
        return delayed_loop_response(dm, fb, np.array([w]), [base + tau] * 3, modal_map)[0]

    def loop_of(w):
        return loop_response(dm, fb, w, delay, modal_map, **flown)

    exact = plant is None  # a flown plant's extra delay: exp(-j omega tau) (siso_margins' fallback)

    lowest, found = low_end(loops, dm.dt)
    omega = frequency_grid(dm.dt, poles, lowest)
    loop = loop_of(omega)
    per_axis = axis_loops(loop)
    out["axes"] = {AXES[i]: siso_margins(l_axis(i), omega, per_axis[:, i], l_delayed(i) if exact else None)
                   for i in range(3)}
    for i in range(3):
        crossing_modes(out["axes"][AXES[i]]["gain_crossings_hz"], omega, np.abs(per_axis[:, i]), dm, i)
    out["all_axes"] = all_axes_delay_margin(loop_of, omega, loop, every_delayed if exact else None)
    if not found:
        out["note"] = (f"the loop's low-frequency asymptote was not reached above {lowest / (2 * np.pi):.3g} Hz: "
                       "a crossing below it is not searched")
    out["disk_margin"] = disk_margin(loop, omega, loop_of)
    return out


def truth_modal_map(fb: Feedback, design, truth, match=None) -> np.ndarray | None:
    """The ``modal_map`` of the controller's loop flown on ``truth``: full-state feedback reads the truth's
    modes matched by shape to the design's (:func:`flexsat.model.reduced.match_modes`); None (the identity)
    for a sensor-fed controller or when the controller designs on the truth.

    Parameters
    ----------
    fb : Feedback
    design, truth : ReducedModel
    match : ModeMatch, optional
        ``match_modes(design, truth)`` made already (a run's plan, :attr:`flexsat.sim.plan.RunPlan.match`).
    """
    if fb.measures != "state" or design is truth:
        return None
    from flexsat.model.reduced import match_modes

    return (match if match is not None else match_modes(design, truth)).map


def design_and_truth_margins(controller, design, truth, dt: float, delay: int = 0, hardware=None,
                             match=None) -> dict:
    """``summary.json`` ``controller_design.margins``: :func:`loop_margins` of the controller's
    feedback on its design model and on the truth model (full-state feedback reads the truth's
    modes matched by shape, :func:`flexsat.model.reduced.match_modes`); the truth loop is the one that flies,
    with the run's wheels, gyro, star tracker and MEKF linearised (:func:`flexsat.controllers.flown.flown_plant`;
    ``truth.flown`` says what it includes).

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
    hardware : Scenario or object, optional
        Anything with the run's ``actuators``, ``sensors``, ``estimator`` and ``t_final`` (a
        :class:`~flexsat.app.scenario.Scenario`); None: ideal torque and the true attitude and rate.
    match : ModeMatch, optional
        The design's modes matched in the truth, made already (a run's plan, :func:`truth_modal_map`).
    """
    from .design import design_model
    from .flown import flown_plant

    if not hasattr(controller, "feedback"):
        return {"note": "no feedback loop (open loop): no margins"}
    fb = controller.feedback()
    modal_map = truth_modal_map(fb, design, truth, match)
    dm_design = design_model(design, dt)
    dm_truth = dm_design if design is truth else design_model(truth, dt)
    on_design = loop_margins(dm_design, fb, delay)
    flown = None
    if hardware is not None:
        flown = flown_plant(dm_truth, fb, truth, modal_map, hardware.actuators, hardware.sensors, hardware.estimator,
                            hardware.t_final)
        if not flown.includes["wheels"] and flown.includes["estimator"] == "truth":
            flown = None  # ideal torque, the true states: the plain truth loop
    if flown is None:
        on_truth = on_design if design is truth else loop_margins(dm_truth, fb, delay, modal_map)
    else:
        on_truth = {**loop_margins(dm_truth, fb, delay, modal_map, plant=(flown.phi, flown.gamma, flown.h)),
                    "flown": flown.includes}
    warnings = margin_warnings(on_design, dt, "design", design.mode_labels)
    if on_truth is not on_design:
        warnings += margin_warnings(on_truth, dt, "truth", truth.mode_labels)
    for res, model in ((on_design, design), (on_truth, truth)):
        for m in res.get("axes", {}).values():
            for c in m["gain_crossings_hz"]:
                c["mode"] = None if c["mode_index"] is None else model.mode_labels[c["mode_index"]]
    out = {"design": on_design, "truth": on_truth,
           "broken_at": "plant input, each axis with the others closed; disk margin and all_axes: all inputs at once",
           "delay_steps": int(delay), "warnings": warnings}
    filt = getattr(controller, "command_filter", None)
    if filt is not None:  # in the loop (controller.feedback() has it in series): said with the margins
        out["structural_filter"] = filt.summary()
    return out


def truth_loop(controller, design, truth, dt: float, delay: int = 0, transport_s: float = 0.0,
               hardware=None, match=None) -> dict | None:
    """The loop that flies, linearised: the controller's feedback (its estimator included) on the truth model
    as flown (:func:`flexsat.controllers.flown.flown_plant`: the run's wheels, gyro and MEKF where
    ``hardware`` has them, as the truth margins take them), with the computation delay and the transport
    delay ``[actuators] transport_delay_s`` exactly (its whole intervals queued as states, its fraction by
    the split hold); the loop whose spectral radius decides whether a run's truth is stable.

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
    hardware : Scenario or object, optional
        Anything with the run's ``actuators``, ``sensors``, ``estimator`` and ``t_final``; None: ideal torque
        and the true attitude and rate.
    match : ModeMatch, optional
        The design's modes matched in the truth, made already (:func:`truth_modal_map`).

    Returns
    -------
    dict or None
        ``spectral_radius`` (max |z| of the closed loop), ``stable`` (< 1), ``delay_steps``,
        ``transport_delay_s``, ``includes`` (what the linearised loop holds, :attr:`FlownPlant.includes`) and
        ``least_stable``: the eigenvalue of largest |z|, its ``abs_z``, ``frequency_hz`` (|arg z| / (2 pi dt)),
        ``mode``, the truth's flexible mode with the most energy in the eigenvector
        (omega_i^2 |eta_i|^2 + |eta_i'|^2; None on a rigid model), and ``modal_energy_fraction``, the flexible
        modes' share of that energy and the rigid body's (omega^T I omega, I the whole spacecraft's inertia;
        the coupling's cross terms left out).
    """
    if not hasattr(controller, "feedback"):
        return None
    dm, fb, flown, slots, a = flown_closed_loop(controller, design, truth, dt, delay, transport_s, hardware, match)
    values, vectors = np.linalg.eig(a)
    i = int(np.argmax(np.abs(values)))
    radius, z, v = float(np.abs(values[i])), values[i], vectors[:, i]
    n, lay = dm.n_modes, AttitudeLayout(dm.n_modes)
    rigid = float(np.real(np.conj(v[lay.body_rate]) @ dm.inertia @ v[lay.body_rate]))
    modal = dm.modal_stiffness * np.abs(v[lay.modal]) ** 2 + np.abs(v[lay.modal_rate]) ** 2
    total = rigid + float(modal.sum())
    return {"spectral_radius": radius, "stable": bool(radius < 1.0), "delay_steps": int(delay),
            "transport_delay_s": float(transport_s), "includes": flown.includes,
            "least_stable": {"abs_z": radius, "frequency_hz": float(abs(np.angle(z)) / (2 * np.pi * dt)),
                             "mode": truth.mode_labels[int(np.argmax(modal))] if n else None,
                             "modal_energy_fraction": float(modal.sum() / total) if total > 0 else 0.0}}


def flown_closed_loop(controller, design, truth, dt: float, delay: int = 0, transport_s: float = 0.0, hardware=None,
               match=None, measurement_noise: np.ndarray | None = None) -> tuple:
    """The loop that flies (:func:`truth_loop`'s): (dm, fb, flown, slots, A) with dm the truth's design model, fb
    the controller's feedback, flown its :class:`~flexsat.controllers.flown.FlownPlant` (its noise sources, the
    controller's own ``measurement_noise`` among them), slots the whole intervals of delay queued in front of it
    and A the sampled closed loop (:func:`closed_loop_matrix`) on [plant, queue, controller state].

    Parameters
    ----------
    controller, design, truth, dt, delay, transport_s, hardware, match
        As :func:`truth_loop` (the controller has ``feedback()``).
    measurement_noise : ndarray, optional
        :func:`~flexsat.controllers.flown.flown_plant`'s.
    """
    from flexsat.hardware.actuators import transport_split

    from .design import design_model
    from .flown import flown_plant

    fb = controller.feedback()
    modal_map = truth_modal_map(fb, design, truth, match)
    dm = design_model(truth, dt)
    whole, fraction = transport_split(transport_s, dt)
    kit = {} if hardware is None else {"actuators": hardware.actuators, "sensors": hardware.sensors,
                                       "estimator": hardware.estimator, "t_final": hardware.t_final}
    flown = flown_plant(dm, fb, truth, modal_map, fraction=fraction, measurement_noise=measurement_noise, **kit)
    slots = int(delay) + whole
    a = closed_loop_matrix(dm, fb, slots, modal_map, plant=(flown.phi, flown.gamma, flown.h))
    return dm, fb, flown, slots, a


def closed_loop_input(plant: tuple, fb: Feedback, delay: int, g: np.ndarray, e: np.ndarray) -> np.ndarray:
    """The input matrix of the closed loop :func:`closed_loop_matrix` (``plant`` given, ``delay`` intervals queued)
    for an input w_k that reaches the plant's next state and its measurement now, x_k+1 = Phi x_k + Gamma u_k +
    G w_k, y_k = H x_k + E w_k: [G + Gamma_q d E; 0 (the queue); b E] on [plant, queue, controller state]
    (u_k = c xc_k + d y_k, xc_k+1 = a xc_k + b y_k; Gamma_q the delayed plant's input, :func:`_delayed`).

    Parameters
    ----------
    plant : (Phi, Gamma, H)
        The delay-free plant.
    fb : Feedback
    delay : int
        Whole intervals queued in front of the plant.
    g, e : ndarray
        G (n_plant, m) and E (n_y, m); complex allowed (a phasor's).
    """
    phi, gamma, _ = _delayed(plant, delay)
    g_q = np.zeros((phi.shape[0], g.shape[1]), dtype=np.result_type(g, e, float))
    g_q[: g.shape[0]] = g
    return np.vstack([g_q + gamma @ fb.d @ e, fb.b @ e])
