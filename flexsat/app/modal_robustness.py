"""Robustness to the modal structure we don't know (issue #35; application layer): ``flexsat robustness`` and
``summary.json`` ``controller_design.robustness``.

Every FE model's frequencies are a few per cent off. The design exactly as flown (the controller's whole linear
feedback, estimator included, on the truth, the command ``delay_steps`` late:
:func:`flexsat.controllers.margins.closed_loop_matrix`, zero-order hold at the control interval) is checked
with the truth's modal frequencies or damping ratios scaled
(:meth:`flexsat.model.reduced.ReducedModel.with_modal`: omega_k -> s omega_k with zeta_k held, or
zeta_k -> r zeta_k; the shapes unchanged). For each kept mode alone (the others nominal), all modes together,
and all damping ratios together: the connected interval of scale containing 1 over which the spectral radius
max |z| < 1, found on a log grid over :data:`SCALE_BOUNDS` (neighbours at most :data:`GRID_RATIO` apart)
walked outward from s = 1 to its first unstable point, then by bisection between it and the last stable one
to :data:`SCALE_TOL`; the reported end is the bracket's stable side.

That search costs about (N + 2) x 140 eigen-solves of the closed loop (4 N + 18 states for the LQG): O(N^4),
hours at 96-200 modes. ``[output] modal_robustness`` (:data:`ROBUSTNESS_SETTINGS`) says what a run computes:
"full" the search, "auto" (the default) the search up to :data:`MAX_AUTO_STATES` closed-loop states and above
only the nominal spectral radius, the skip said in the result (the loop's size, the estimated time from the
nominal solve's measured cost, how to get it), "none" nothing; ``flexsat robustness`` always searches.
"""

from __future__ import annotations

import numpy as np

from ..model.reduced import ReducedModel

__all__ = ["ModalLoop", "modal_robustness", "robustness_curves", "scale_grid", "SCALE_BOUNDS", "GRID_RATIO",
           "SCALE_TOL", "ROBUSTNESS_SETTINGS", "MAX_AUTO_STATES", "estimated_solves", "search_cost",
           "duration_text"]

#: The range of scale searched, for the frequencies and the damping ratios, -.
SCALE_BOUNDS = (0.5, 2.0)
#: The ratio between neighbouring scales of the search grid (1 %: an unstable band narrower than this may be
#: stepped over; the default's narrowest, S(1,2) at 0.933-0.958, is 2.6 % wide).
GRID_RATIO = 1.01
#: The bisection's bracket on each end of an interval, in scale.
SCALE_TOL = 1e-4
#: ``[output] modal_robustness``: the whole search, the search while the loop is small, nothing.
ROBUSTNESS_SETTINGS = ("auto", "full", "none")
#: The largest closed loop (states) "auto" searches: every shipped scenario (<= 69) and 24 modes of LQG with
#: up to 10 steps of delay (4 N + 21 + 3 delay <= 147; 22 s at 24 modes) as before; 40 modes (178) took 127-188 s.
MAX_AUTO_STATES = 150
#: How ``summary.json`` says to get a skipped search.
FULL_HOW = '[output] modal_robustness = "full" or `flexsat robustness`'


class ModalLoop:
    """The sampled closed loop of a designed controller flown on a truth whose modal frequencies and damping
    ratios are scaled (module docstring): :meth:`radius` is its spectral radius.

    Parameters
    ----------
    controller : Controller
        After ``reset``, with ``feedback()``.
    design, truth : ReducedModel
        The model it designs on and the one it flies (the one scaled).
    dt : float
        Control interval, s.
    delay : int
        Control intervals between a command and its application.
    match : ModeMatch, optional
        The design's modes matched in the truth, made already (a run's plan,
        :func:`flexsat.controllers.margins.truth_modal_map`).
    """

    def __init__(self, controller, design: ReducedModel, truth: ReducedModel, dt: float, delay: int = 0,
                 match=None) -> None:
        from ..controllers.design import design_model
        from ..controllers.margins import truth_modal_map

        self.fb = controller.feedback()
        self.truth, self.dt, self.delay = truth, float(dt), int(delay)
        self.modal_map = truth_modal_map(self.fb, design, truth, match)
        self.nominal = design_model(truth, self.dt)

    def matrix(self, frequency_scale=1.0, damping_scale=1.0) -> np.ndarray:
        """The closed loop's matrix on the truth :meth:`~flexsat.model.reduced.ReducedModel.with_modal` scaled."""
        from ..controllers.design import with_modal_dynamics
        from ..controllers.margins import closed_loop_matrix

        model = self.truth.with_modal(frequency_scale, damping_scale)
        return closed_loop_matrix(with_modal_dynamics(self.nominal, model), self.fb, self.delay, self.modal_map)

    def radius(self, frequency_scales, damping_scales) -> np.ndarray:
        """max |z| of the loop at each pair of scales (each a scalar or one per mode), shape (n,)."""
        from ..common.cache import unsaved

        with unsaved(("zoh",)):  # each scaled truth's hold is used once: kept off the disk
            mats = np.stack([self.matrix(f, d) for f, d in zip(frequency_scales, damping_scales, strict=True)])
        return np.max(np.abs(np.linalg.eigvals(mats)), axis=1)

    def scales(self, which: int | str, s: np.ndarray) -> tuple[list, list]:
        """The (frequency, damping) scale arguments of :meth:`radius` for the scales ``s`` applied to ``which``:
        a mode's index (0-based), ``"all_modes"`` or ``"damping"``."""
        n = self.truth.n_modes
        if which == "all_modes":
            return list(s), [1.0] * len(s)
        if which == "damping":
            return [1.0] * len(s), list(s)
        freq = []
        for value in s:
            f = np.ones(n)
            f[which] = value
            freq.append(f)
        return freq, [1.0] * len(s)

    def radius_at(self, which: int | str, s) -> np.ndarray:
        """max |z| with the scales ``s`` (array_like) applied to ``which`` (see :meth:`scales`)."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        return self.radius(*self.scales(which, s))


def scale_grid(bounds: tuple[float, float] = SCALE_BOUNDS, ratio: float = GRID_RATIO) -> tuple[np.ndarray, np.ndarray]:
    """The search grid's two halves walked outward from s = 1: down to ``bounds[0]`` and up to ``bounds[1]``,
    neighbours at most ``ratio`` apart (log-spaced), each starting at 1 and ending at its bound."""
    lo, hi = bounds
    down = np.geomspace(1.0, lo, int(np.ceil(np.log(1.0 / lo) / np.log(ratio))) + 1)
    up = np.geomspace(1.0, hi, int(np.ceil(np.log(hi) / np.log(ratio))) + 1)
    return down, up


def _walk(loop: ModalLoop, which, side: np.ndarray, chunk: int = 24) -> tuple[float, bool]:
    """The stable end of the interval along ``side`` (from 1 outward): (scale, limited by the search)."""
    start = 1
    while start < side.size:
        part = side[start : start + chunk]
        radius = loop.radius_at(which, part)
        bad = np.flatnonzero(radius >= 1.0)
        if bad.size:
            k = start + int(bad[0])
            good, worse = float(side[k - 1]), float(side[k])
            while abs(worse - good) > SCALE_TOL:
                mid = 0.5 * (good + worse)
                if loop.radius_at(which, mid)[0] < 1.0:
                    good = mid
                else:
                    worse = mid
            return good, False
        start += chunk
    return float(side[-1]), True


def _interval(loop: ModalLoop, which, down: np.ndarray, up: np.ndarray) -> dict:
    lo, lo_limited = _walk(loop, which, down)
    hi, hi_limited = _walk(loop, which, up)
    return {"stable_scale": [lo, hi], "lo_limited_by_search": lo_limited, "hi_limited_by_search": hi_limited}


def modal_robustness(controller, design: ReducedModel, truth: ReducedModel, dt: float, delay: int = 0,
                     match=None, setting: str = "full", progress=None, announce=None) -> dict:
    """``flexsat robustness`` and ``summary.json`` ``controller_design.robustness``: the intervals of modal
    frequency and damping scale over which the loop as flown stays stable (module docstring).

    Parameters
    ----------
    controller : Controller
        After ``reset``; one without ``feedback()`` (open loop) has no loop to check.
    design, truth : ReducedModel
        The models it designs on and flies.
    dt : float
        Control interval, s.
    delay : int
        Control intervals between a command and its application.
    match : ModeMatch, optional
        The design's modes matched in the truth, made already (:class:`ModalLoop`).
    setting : str
        One of :data:`ROBUSTNESS_SETTINGS` (``[output] modal_robustness``): "full" searches, "auto" searches a
        loop of at most :data:`MAX_AUTO_STATES` states, "none" computes nothing.
    progress : callable, optional
        ``progress(done, total)`` after each interval the search finds (N + 2 of them).
    announce : callable, optional
        ``announce(cost)`` before a search of a loop larger than :data:`MAX_AUTO_STATES` (the ``skipped``
        entry's numbers: its size, the solves and the estimated time).

    Returns
    -------
    dict
        ``{"nominal_stable", "nominal_spectral_radius", "modes": [{"mode", "label", "frequency_hz",
        "stable_scale", "stable_frequency_hz", "lo_limited_by_search", "hi_limited_by_search"}, ...],
        "all_modes": {...}, "damping": {...}, "search": {...}, "delay_steps"}``; ``stable_scale`` is
        ``[lo, hi]`` (null when the nominal loop is unstable); read from the artefact cache when computed
        before (keyed by the truth's sampled model, its modes, the feedback and the delay). A search not made
        has no ``modes``: ``{"skipped": {"setting", ...}, "note"}`` (with "auto" also ``nominal_stable``,
        ``nominal_spectral_radius``, ``delay_steps`` and the ``skipped`` loop's ``closed_loop_states``,
        ``max_auto_states``, ``estimated_solves``, ``seconds_per_solve``, ``estimated_s``, ``how``).
    """
    if not hasattr(controller, "feedback"):
        return {"note": "no feedback loop (open loop): no robustness to check"}
    if setting not in ROBUSTNESS_SETTINGS:
        raise ValueError(f"modal_robustness: setting = {setting!r}: must be one of {', '.join(ROBUSTNESS_SETTINGS)}")
    if setting == "none":
        return {"skipped": {"setting": "none", "how": FULL_HOW},
                "note": f'the modal robustness is not computed ([output] modal_robustness = "none"); {FULL_HOW}'}
    from ..common.cache import memoized
    from ..controllers import design as design_module
    from ..controllers import margins as margins_module
    from ..model import reduced as reduced_module

    loop = ModalLoop(controller, design, truth, dt, delay, match)
    if setting == "auto" and closed_loop_states(loop) > MAX_AUTO_STATES:  # the size first: timed only to skip
        return _skipped(loop, search_cost(loop))
    inputs = (loop.nominal, truth.omega, truth.zeta, loop.fb, loop.delay, loop.modal_map,
              SCALE_BOUNDS, GRID_RATIO, SCALE_TOL)
    files = (__file__, margins_module.__file__, design_module.__file__, reduced_module.__file__)
    return memoized("robustness", inputs, lambda: {"robustness": _modal_robustness(loop, progress, announce)},
                    files, ("scipy",))["robustness"]


def estimated_solves(n_modes: int) -> int:
    """The eigen-solves of the search over ``n_modes`` modes, about: each of its N + 2 intervals walks both
    halves of :func:`scale_grid` (140 scales besides s = 1; fewer where it meets an unstable scale, plus ~14 of
    bisection)."""
    down, up = scale_grid()
    return (int(n_modes) + 2) * (down.size + up.size - 2)


def closed_loop_states(loop: ModalLoop) -> int:
    """The states of the nominal closed loop (the size "auto" decides on), from its matrix (its hold the run's)."""
    from ..common.cache import unsaved

    with unsaved(("zoh",)):
        return int(loop.matrix().shape[0])


def search_cost(loop: ModalLoop) -> dict:
    """The nominal loop's spectral radius (:meth:`ModalLoop.radius_at` 1, the same number) with what a search
    would cost: ``{"nominal_spectral_radius", "closed_loop_states", "estimated_solves", "seconds_per_solve",
    "estimated_s"}``;
    ``seconds_per_solve`` (s) timed on one of the search's steps (every frequency scaled to the grid's first
    scale below 1: a fresh zero-order hold and an eigen-solve, as each step; the nominal's hold is cached), after
    one untimed step."""
    import time

    from ..common.cache import unsaved

    with unsaved(("zoh",)):
        mat = loop.matrix()
    radius = float(np.max(np.abs(np.linalg.eigvals(mat[None]))))  # radius_at("all_modes", 1.0)'s
    down, up = scale_grid()
    loop.radius_at("all_modes", up[1])  # the first scaled hold pays a one-off ~0.15 s: not a step's cost
    start = time.perf_counter()
    loop.radius_at("all_modes", down[1])
    per_solve = time.perf_counter() - start
    solves = estimated_solves(loop.truth.n_modes)
    return {"nominal_spectral_radius": radius, "closed_loop_states": int(mat.shape[0]), "estimated_solves": solves,
            "seconds_per_solve": per_solve, "estimated_s": solves * per_solve}


def duration_text(seconds: float) -> str:
    """``seconds`` as a rounded duration: '40 s', '12 min', '1.5 h'."""
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def _skipped(loop: ModalLoop, cost: dict) -> dict:
    """The result of "auto" on a loop too large to search: the nominal spectral radius and why not more."""
    radius, n = cost["nominal_spectral_radius"], cost["closed_loop_states"]
    note = (f"the modal robustness search is skipped: the closed loop has {n} states (> {MAX_AUTO_STATES}), its "
            f"search ~{cost['estimated_solves']} eigen-solves of {cost['seconds_per_solve']:.2g} s, "
            f"~{duration_text(cost['estimated_s'])}; only the nominal spectral radius ({radius:.6g}) computed; "
            f"for the intervals: {FULL_HOW}")
    skipped = {"setting": "auto", "closed_loop_states": n, "max_auto_states": MAX_AUTO_STATES,
               "estimated_solves": cost["estimated_solves"], "seconds_per_solve": cost["seconds_per_solve"],
               "estimated_s": cost["estimated_s"], "how": FULL_HOW}
    return {"nominal_stable": radius < 1.0, "nominal_spectral_radius": radius, "delay_steps": loop.delay,
            "skipped": skipped, "note": note}


def _modal_robustness(loop: ModalLoop, progress=None, announce=None) -> dict:
    truth = loop.truth
    if announce is not None:
        cost = search_cost(loop)
        if cost["closed_loop_states"] > MAX_AUTO_STATES:
            announce(cost)
    nominal = float(loop.radius_at("all_modes", 1.0)[0])
    search = {"scale_bounds": list(SCALE_BOUNDS), "grid_ratio": GRID_RATIO, "tolerance": SCALE_TOL}
    out: dict = {"nominal_stable": nominal < 1.0, "nominal_spectral_radius": nominal, "delay_steps": loop.delay,
                 "search": search}
    hz = truth.omega / (2 * np.pi)
    modes = [{"mode": k + 1, "label": label, "frequency_hz": float(hz[k])}
             for k, label in enumerate(truth.mode_labels)]
    if nominal >= 1.0:
        out["note"] = (f"the nominal loop on the truth is unstable (max |z| = {nominal:.6g}): no stable interval "
                       "of scale contains 1")
        empty = {"stable_scale": None, "lo_limited_by_search": None, "hi_limited_by_search": None}
        out["modes"] = [{**m, **empty, "stable_frequency_hz": None} for m in modes]
        out["all_modes"], out["damping"] = dict(empty), dict(empty)
        return out
    down, up = scale_grid()
    total = len(modes) + 2
    out["modes"] = []
    for k, m in enumerate(modes):
        found = _interval(loop, k, down, up)
        band = [s * m["frequency_hz"] for s in found["stable_scale"]]
        out["modes"].append({**m, **found, "stable_frequency_hz": band})
        if progress is not None:
            progress(k + 1, total)
    out["all_modes"] = _interval(loop, "all_modes", down, up)
    if progress is not None:
        progress(total - 1, total)
    out["damping"] = _interval(loop, "damping", down, up)
    if progress is not None:
        progress(total, total)
    return out


def robustness_curves(loop: ModalLoop, bounds: tuple[float, float] = SCALE_BOUNDS,
                      ratio: float = GRID_RATIO) -> dict:
    """max |z| on the whole search grid (the plot's curves), for each mode, all modes and the damping.

    Returns
    -------
    dict
        ``{"scale": ndarray (n,), "modes": [ndarray (n,), ...], "all_modes": ndarray, "damping": ndarray}``.
    """
    down, up = scale_grid(bounds, ratio)
    grid = np.concatenate([down[::-1], up[1:]])
    return {"scale": grid, "modes": [loop.radius_at(k, grid) for k in range(loop.truth.n_modes)],
            "all_modes": loop.radius_at("all_modes", grid), "damping": loop.radius_at("damping", grid)}
