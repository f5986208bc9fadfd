"""Hub-fixed ("cantilever", assumed-mode) panel modes, Table 6.

One panel clamped to a hub that cannot move: K_77 a = omega^2 M_77 a (Eqs. 30 and 36 without the
rigid coordinates), in the same characteristic-polynomial basis as the global modes. Modes are
labelled (m, n): n the dominant width polynomial, m the order within that n family.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..common.params import require
from .assembly import Basis, panel_matrices
from .classify import dominant_n, family_labels
from .modes import check_basis_limits, stiffness_first_eigh
from .spacecraft import Spacecraft

__all__ = ["CantileverModes", "solve_cantilever_modes"]


@dataclass(frozen=True)
class CantileverModes:
    """Frequencies and shapes of one hub-fixed panel.

    Attributes
    ----------
    omega : ndarray, shape (n_modes,)
        rad/s, ascending.
    coefficients : ndarray, shape (n_modes, mt, nt)
        A_mn of each mode (Eq. 21), M_77-normalised.
    m, n : ndarray of int, shape (n_modes,)
        Mode numbers along the length and the width.
    basis : Basis
        The panel's polynomials.
    """

    basis: Basis
    omega: np.ndarray
    coefficients: np.ndarray
    m: np.ndarray
    n: np.ndarray

    @property
    def frequency_hz(self) -> np.ndarray:
        return self.omega / (2.0 * np.pi)

    def label(self, mode: int) -> str:
        """The label (m,n) of mode ``mode``.

        Parameters
        ----------
        mode : int
            0-based mode index.
        """
        return f"({int(self.m[mode])},{int(self.n[mode])})"

    def frequency_of(self, m: int, n: int) -> float:
        """Frequency (Hz) of the (m, n) cantilever mode.

        Parameters
        ----------
        m, n : int
            Mode numbers along the length and the width.
        """
        hit = np.flatnonzero((self.m == m) & (self.n == n))
        if hit.size == 0:
            raise ValueError(f"(m, n)=({m}, {n}): no such mode in this truncation")
        return float(self.frequency_hz[hit[0]])

    def summary(self, count: int) -> list[dict[str, object]]:
        """The first ``count`` modes as plain records (the CLI's JSON rows).

        Parameters
        ----------
        count : int
            Modes to list.
        """
        return [
            {"order": i + 1, "frequency_hz": float(self.frequency_hz[i]),
             "label": self.label(i), "m": int(self.m[i]), "n": int(self.n[i]), "coupled": []}
            for i in range(min(count, self.omega.size))
        ]


def solve_cantilever_modes(spacecraft: Spacecraft, mt: int = 11, nt: int = 7) -> CantileverModes:
    """Modes of one panel clamped to a fixed hub (Table 6's cantilever solar panel).

    Parameters
    ----------
    spacecraft : Spacecraft
    mt, nt : int
        Length and width polynomials.
    """
    require("spacecraft", spacecraft, Spacecraft)
    check_basis_limits(spacecraft, mt, nt)
    basis = Basis.build(spacecraft, mt, nt)
    mats = panel_matrices(spacecraft, basis)
    w2, a = stiffness_first_eigh(mats.stiffness, mats.mass)
    coef = a.T.reshape(-1, mt, nt)
    n = dominant_n(coef[:, None])
    m = np.array(family_labels([(int(v),) for v in n]))
    return CantileverModes(basis, np.sqrt(np.maximum(w2, 0.0)), coef, m, n)
