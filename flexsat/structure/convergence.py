"""Convergence study of Figs. 7–8: relative tolerance of chosen frequencies over (m_t, n_t), Eq. (38).

    Rt = (f_{mt nt} - f_exact) / f_exact x 100 %,

with f_exact from a larger truncation (the paper uses m_t = n_t = 13).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ..common.params import ParameterError, max_aspect_ratio
from .modes import MAX_TERMS, GlobalModes, solve_global_modes
from .spacecraft import Spacecraft

__all__ = ["ConvergenceResult", "convergence_study", "BasisChoice", "BASIS_TOLERANCE", "larger_basis", "check_basis",
           "resolving_basis"]


@dataclass(frozen=True)
class ConvergenceResult:
    """Relative tolerances on a grid of truncations.

    Attributes
    ----------
    orders : tuple of int
        Frequency orders studied (1-based, flexible modes).
    mt_values, nt_values : ndarray of int
    tolerance_percent : ndarray, shape (n_orders, n_mt, n_nt)
        Rt of Eq. (38), %.
    frequency_hz : ndarray, shape (n_orders, n_mt, n_nt)
    exact_hz : ndarray, shape (n_orders,)
    reference : tuple of int
        (m_t, n_t) of f_exact, the finest truncation (the reference, not an exact value).
    labels : tuple of str
        The S/AS(m, n) label of each order at the reference truncation.
    """

    orders: tuple[int, ...]
    mt_values: np.ndarray
    nt_values: np.ndarray
    tolerance_percent: np.ndarray
    frequency_hz: np.ndarray
    exact_hz: np.ndarray
    reference: tuple[int, int]
    labels: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, object]:
        """The result as JSON-ready data (``convergence.json``).

        Returns
        -------
        dict
            JSON-ready: reference, grids and per-order frequencies and tolerances.
        """
        return {
            "reference": list(self.reference),
            "mt": self.mt_values.tolist(),
            "nt": self.nt_values.tolist(),
            "orders": [
                {"order": o, "label": self.labels[i] if self.labels else None,
                 "exact_hz": float(self.exact_hz[i]),
                 "frequency_hz": _json_grid(self.frequency_hz[i]),
                 "tolerance_percent": _json_grid(self.tolerance_percent[i])}
                for i, o in enumerate(self.orders)
            ],
        }


def _json_grid(values: np.ndarray) -> list:
    """Full precision; None where a coarse truncation has no mode of that order."""
    return [[None if np.isnan(v) else float(v) for v in row] for row in values]


def convergence_study(
    spacecraft: Spacecraft,
    orders: Sequence[int] = (2, 8),
    mt_values: Sequence[int] = tuple(range(3, 14)),
    nt_values: Sequence[int] = tuple(range(3, 14)),
    reference: tuple[int, int] = (13, 13),
    progress: Callable[[int, int], None] | None = None,
) -> ConvergenceResult:
    """Eq. (38) for the given frequency orders over the (m_t, n_t) grid.

    Parameters
    ----------
    spacecraft : Spacecraft
    orders : sequence of int
        1-based frequency orders.
    mt_values, nt_values : sequence of int
        The grid of truncations.
    reference : tuple of int
        (m_t, n_t) of the reference frequencies f_exact (the finest truncation).
    progress : callable, optional
        ``progress(done, total)`` after each grid point.
    """
    orders = tuple(int(o) for o in orders)
    if not orders or min(orders) < 1:
        raise ValueError(f"orders={orders!r}: frequency orders are 1-based integers >= 1")
    ref_modes = solve_global_modes(spacecraft, *reference)
    exact = ref_modes.frequency_hz
    if max(orders) > exact.size:
        raise ValueError(f"orders={orders!r}: the reference truncation has {exact.size} modes")
    mt_values = np.asarray(mt_values, dtype=int)
    nt_values = np.asarray(nt_values, dtype=int)
    freq = np.full((len(orders), mt_values.size, nt_values.size), np.nan)
    total = mt_values.size * nt_values.size
    done = 0
    idx = np.asarray(orders) - 1
    for i, mt in enumerate(mt_values):
        for j, nt in enumerate(nt_values):
            f = solve_global_modes(spacecraft, int(mt), int(nt)).frequency_hz
            ok = idx < f.size
            freq[ok, i, j] = f[idx[ok]]
            done += 1
            if progress is not None:
                progress(done, total)
    exact_hz = exact[idx]
    tol = (freq - exact_hz[:, None, None]) / exact_hz[:, None, None] * 100.0
    labels = tuple(ref_modes.labels[i].name for i in idx)
    return ConvergenceResult(orders, mt_values, nt_values, tol, freq, exact_hz, tuple(reference), labels)


#: The relative tolerance a Ritz basis resolves its kept modes to: every kept frequency within it of the next
#: larger basis' (:func:`larger_basis`). By Rayleigh-Ritz the frequencies only fall as the basis grows, so the
#: check is one-sided: f_k(basis) / f_k(larger) - 1 <= BASIS_TOLERANCE. 0.2 %: the paper's (11, 7) agrees with
#: ANSYS to 0.21 % (Sect. 3.1), and every shipped scenario's (11, 7) meets it (the single wing's 12 modes
#: at 1.4e-3 of (13, 9), the two wings' at 1.7e-4).
BASIS_TOLERANCE = 2e-3
#: The paper's truncation (Table 3), where every search for a resolving basis starts.
PAPER_BASIS = (11, 7)
#: How much :func:`larger_basis` grows m_t and n_t.
BASIS_STEP = 2


@dataclass(frozen=True)
class BasisChoice:
    """A Ritz basis (m_t, n_t) checked against the next larger one on the kept modes.

    Attributes
    ----------
    mt, nt : int
        The basis.
    modes : int
        The kept modes checked (the lowest, at this basis).
    error : float
        max_k f_k / f_k(larger) - 1 over the kept modes (relative, >= 0 to rounding by Rayleigh-Ritz).
    worst : int
        1-based order of the mode of that error.
    larger : tuple of int
        The basis it was checked against (:func:`larger_basis`); equal to (mt, nt) at the largest basis.
    chosen : bool
        True: chosen by :func:`resolving_basis`; False: given by the file.
    resolves : bool
        error <= :data:`BASIS_TOLERANCE`.
    instead : tuple of int, optional
        A given basis that does not resolve them: the basis :func:`resolving_basis` chooses.
    refusal : str, optional
        A given basis that does not resolve them where no basis does: why (the most modes resolved).
    """

    mt: int
    nt: int
    modes: int
    error: float
    worst: int
    larger: tuple[int, int]
    chosen: bool
    resolves: bool
    instead: tuple[int, int] | None = None
    refusal: str | None = None

    @property
    def reason(self) -> str:
        """Why this basis, in words (``summary.json``, ``flexsat modes``)."""
        how = "chosen" if self.chosen else "given"
        if self.larger == (self.mt, self.nt):
            return f"{how}: the largest basis; its {self.modes} kept modes cannot be checked against a larger one"
        verdict, near = ("within", "within") if self.resolves else ("beyond", "up to")
        return (f"{how}: its {self.modes} kept modes {near} {self.error:.2g} of the ({self.larger[0]}, "
                f"{self.larger[1]}) basis' frequencies (mode {self.worst}; {verdict} the tolerance "
                f"{BASIS_TOLERANCE:g})")

    def to_dict(self) -> dict[str, object]:
        """JSON-ready: ``mt``, ``nt``, ``chosen``, ``resolves``, ``error``, ``worst_mode``, ``checked_against``,
        ``tolerance`` and ``reason``."""
        return {"mt": self.mt, "nt": self.nt, "chosen": self.chosen, "resolves": self.resolves,
                "error": self.error, "worst_mode": self.worst, "checked_against": list(self.larger),
                "tolerance": BASIS_TOLERANCE, "reason": self.reason,
                "resolving": list(self.instead) if self.instead else None}

    def warning(self, section: str = "model") -> str | None:
        """The ``warning:`` text of a given basis that does not resolve the kept modes, else None.

        Parameters
        ----------
        section : str
            The scenario section that gave it ("model" or "design").
        """
        if self.resolves:
            return None
        worst = (f"the basis has only {self.worst - 1} modes" if not np.isfinite(self.error) else
                 f"mode {self.worst} is {self.error:.2g} above its frequency on the ({self.larger[0]}, "
                 f"{self.larger[1]}) basis")
        fix = (f"({self.instead[0]}, {self.instead[1]}) resolves them (drop mt and nt to choose it)"
               if self.instead else f"no basis resolves them: {self.refusal}")
        return (f"[{section}] mt, nt = ({self.mt}, {self.nt}) do not resolve the {self.modes} kept modes: {worst} "
                f"(tolerance {BASIS_TOLERANCE:g}); {fix}; the run goes on at ({self.mt}, {self.nt})")


def larger_basis(spacecraft: Spacecraft, mt: int, nt: int) -> tuple[int, int]:
    """The next basis of the search: m_t and n_t each grown by :data:`BASIS_STEP`, m_t at most
    :data:`flexsat.structure.modes.MAX_TERMS`, n_t at most what every panel's aspect ratio allows
    (:func:`flexsat.common.params.max_aspect_ratio`); (mt, nt) itself when neither can grow.

    Parameters
    ----------
    spacecraft : Spacecraft
    mt, nt : int
        Length and width polynomials.
    """
    ratio = max(w[2].length / w[2].width for w in spacecraft.wings)
    grown = min(nt + BASIS_STEP, MAX_TERMS)
    while grown > nt and max_aspect_ratio(grown) < ratio:
        grown -= 1
    return min(mt + BASIS_STEP, MAX_TERMS), grown


def check_basis(spacecraft: Spacecraft, mt: int, nt: int, count: Callable[[GlobalModes], int], *,
                chosen: bool = False, cache: bool = False, solve: Callable | None = None) -> BasisChoice:
    """How well (mt, nt) resolves its kept modes: their frequencies against :func:`larger_basis`'.

    Parameters
    ----------
    spacecraft : Spacecraft
    mt, nt : int
    count : callable
        ``count(modes)``: how many of the lowest modes the model keeps at a basis (more than it has: not
        resolved, error inf).
    chosen : bool
        Recorded in the result.
    cache : bool
        The eigen-solutions through the artefact cache.
    solve : callable, optional
        ``solve(mt, nt) -> GlobalModes`` of this spacecraft (a search's, each basis solved once).
    """
    solve = solve or _solver(spacecraft, cache)
    modes = solve(mt, nt)
    kept = int(count(modes))
    larger = larger_basis(spacecraft, mt, nt)
    if kept > modes.omega.size:
        return BasisChoice(mt, nt, kept, float("inf"), modes.omega.size + 1, larger, chosen, False)
    if larger == (mt, nt) or kept == 0:
        return BasisChoice(mt, nt, kept, 0.0, 0, larger, chosen, True)
    ref = solve(*larger).frequency_hz
    err = modes.frequency_hz[:kept] / ref[:kept] - 1.0
    worst = int(np.argmax(err))
    return BasisChoice(mt, nt, kept, float(err[worst]), worst + 1, larger, chosen,
                       bool(err[worst] <= BASIS_TOLERANCE))


def resolving_basis(spacecraft: Spacecraft, count: Callable[[GlobalModes], int], *, cache: bool = False,
                    key: str = "modes", value: object = None) -> BasisChoice:
    """The paper's (11, 7) when it resolves the kept modes (:func:`check_basis`), else the first basis of the
    sequence :func:`larger_basis` grows from it that does.

    Parameters
    ----------
    spacecraft : Spacecraft
    count : callable
        ``count(modes)``: how many of the lowest modes the model keeps at a basis (more than the basis has:
        it does not resolve them).
    cache : bool
        The eigen-solutions through the artefact cache.
    key : str
        The key named in the refusal.
    value : object, optional
        Its value (default: the count of modes asked at the largest basis).

    Raises
    ------
    ParameterError
        Naming ``key`` when even the largest basis does not resolve them, with the most modes it resolves.
    """
    mt, nt = PAPER_BASIS
    solve = _solver(spacecraft, cache)
    while True:
        larger = larger_basis(spacecraft, mt, nt)
        if larger == (mt, nt):
            break
        choice = check_basis(spacecraft, mt, nt, count, chosen=True, solve=solve)
        if choice.resolves:
            return choice
        mt, nt = larger
    prev = _smaller(spacecraft, mt, nt)
    f, ref = (solve(*b).frequency_hz for b in (prev, (mt, nt)))
    n = min(f.size, ref.size)
    ok = f[:n] / ref[:n] - 1.0 <= BASIS_TOLERANCE
    most = int(np.argmin(ok)) if not ok.all() else n
    asked = count(solve(mt, nt)) if value is None else value
    raise ParameterError(key, asked, f"the largest Ritz basis ({prev[0]}, {prev[1]}) checked against ({mt}, {nt}) "
                         f"resolves at most {most} modes of this spacecraft within {BASIS_TOLERANCE:g}")


def _smaller(spacecraft: Spacecraft, mt: int, nt: int) -> tuple[int, int]:
    """The basis of the sequence from :data:`PAPER_BASIS` whose :func:`larger_basis` is (mt, nt)."""
    b = PAPER_BASIS
    while larger_basis(spacecraft, *b) != (mt, nt):
        b = larger_basis(spacecraft, *b)
    return b


def _solver(spacecraft: Spacecraft, cache: bool) -> Callable[[int, int], GlobalModes]:
    """``solve(mt, nt)``: the global modes of ``spacecraft``, each basis solved once per search."""
    solved: dict[tuple[int, int], GlobalModes] = {}

    def solve(mt: int, nt: int) -> GlobalModes:
        if (mt, nt) not in solved:
            solved[(mt, nt)] = solve_global_modes(spacecraft, mt, nt, cache=cache)
        return solved[(mt, nt)]

    return solve
