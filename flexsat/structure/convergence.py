"""Convergence study of Figs. 7–8: relative tolerance of chosen frequencies over (m_t, n_t), Eq. (38).

    Rt = (f_{mt nt} - f_exact) / f_exact x 100 %,

with f_exact from a larger truncation (the paper uses m_t = n_t = 13).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from .modes import solve_global_modes
from .spacecraft import Spacecraft

__all__ = ["ConvergenceResult", "convergence_study"]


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
