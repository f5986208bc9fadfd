"""Labels S(m, n) / AS(m, n) and rigid coupling of global modes, by the scheme of Table 5.

- Symmetry: S when the two panels deflect as mirror images (A^(2) = A^(1), Table 1's mirror
  coordinates), AS when A^(2) = -A^(1) (Sect. 3.2, Fig. 9). With unequal panels or a single wing
  no mode is either: the label says where the deflection lives, R(m, n) or L(m, n) when more than
  :data:`ONE_PANEL_SHARE` of sum A^2 (the share of int W^2 dA) is on the right or left panel, and
  RL(m, n) when it is shared.
- n: the width polynomial that carries most of the panels' deflection, argmax over n of
  sum_m (A^(1)_mn^2 + A^(2)_mn^2); the members are orthonormal, so this is the share of
  int W^2 dA (Eq. 25).
- m: the order of the mode, by frequency, within its (symmetry, n) family.
- Coupling: a rigid coordinate j is coupled when the hub's motion in it carries more than
  :data:`COUPLING_THRESHOLD` of the mode's kinetic energy: h_j X_j^2 / X'MX > threshold, with h_j
  the hub's own mass m_R or moment of inertia J_j. T = T_hub + T_panels with both parts
  non-negative, so each share lies in [0, 1]. Uncoupled by symmetry gives shares below 1e-20 (at
  rounding level, either solver); the weakest physical coupling of the Table 2 spacecraft's 154
  modes at (11, 7) is above 1e-10, hence the threshold 1e-12.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .assembly import RIGID_NAMES

__all__ = ["ModeLabel"]

#: A rigid coordinate whose kinetic-energy share exceeds this is reported as coupled.
COUPLING_THRESHOLD = 1e-12
#: A mode with more than this share of its deflection on one panel is labelled R or L.
ONE_PANEL_SHARE = 0.9


@dataclass(frozen=True)
class ModeLabel:
    """Identity of one flexible global mode (Table 5)."""

    symmetry: str  # "S" or "AS" (equal panels); "R", "L" or "RL" (where the deflection lives) otherwise
    m: int
    n: int
    coupled: tuple[str, ...]  # names from RIGID_NAMES, in that order
    symmetric_share: float  # ||A1 + A2||^2 / (2 ||A||^2) (1 for S, 0 for AS); the right share ||A1||^2 / ||A||^2
    # for R/L/RL labels
    rigid_share: tuple[float, ...]  # share of the kinetic energy in the hub's motion, per coordinate

    @property
    def name(self) -> str:
        """``"S(1,1)"``-style label."""
        return f"{self.symmetry}({self.m},{self.n})"

    def __str__(self) -> str:
        return self.name


def dominant_n(coefficients: np.ndarray) -> np.ndarray:
    """n (1-based) carrying most of each mode's deflection.

    Parameters
    ----------
    coefficients : ndarray, shape (n_modes, n_panels, mt, nt)
    """
    weight = np.sum(coefficients**2, axis=(1, 2))
    return np.argmax(weight, axis=1) + 1


def family_labels(keys: list[tuple]) -> list[int]:
    """Order m of each entry within its family, counting in the given (frequency) order."""
    seen: dict[tuple, int] = {}
    out = []
    for key in keys:
        seen[key] = seen.get(key, 0) + 1
        out.append(seen[key])
    return out


def classify(right: np.ndarray, left: np.ndarray, rigid: np.ndarray, hub_mass: np.ndarray, symmetric: bool = True,
             threshold: float = COUPLING_THRESHOLD) -> list[ModeLabel]:
    """Labels for mass-normalised global modes given in ascending frequency.

    Parameters
    ----------
    right, left : ndarray, shape (n_modes, mt, nt)
        A^(1) and A^(2) of each mode (zero for an absent panel), X'MX = 1.
    rigid : ndarray, shape (6, n_modes)
        The modes' rigid amplitudes.
    hub_mass : ndarray, shape (6,)
        (m_R, m_R, m_R, J_x, J_y, J_z), kg and kg m^2.
    symmetric : bool
        Two equal panels (S/AS labels); else R/L/RL labels.
    threshold : float
        Kinetic-energy share above which a rigid coordinate counts as coupled.
    """
    n_modes = right.shape[0]
    norm = np.sum(right**2 + left**2, axis=(1, 2))
    if symmetric:
        share_of = np.sum((right + left) ** 2, axis=(1, 2)) / (2.0 * norm)
        symmetries = ["S" if s >= 0.5 else "AS" for s in share_of]
    else:
        share_of = np.sum(right**2, axis=(1, 2)) / norm
        symmetries = ["R" if s > ONE_PANEL_SHARE else "L" if s < 1.0 - ONE_PANEL_SHARE else "RL" for s in share_of]
    ns = dominant_n(np.stack([right, left], axis=1))
    share = np.asarray(hub_mass)[None, :] * np.asarray(rigid).T ** 2
    ms = family_labels([(s, int(n)) for s, n in zip(symmetries, ns, strict=True)])
    labels = []
    for i in range(n_modes):
        coupled = tuple(RIGID_NAMES[j] for j in range(6) if share[i, j] > threshold)
        labels.append(ModeLabel(symmetries[i], ms[i], int(ns[i]), coupled, float(share_of[i]),
                                tuple(float(v) for v in share[i])))
    return labels
