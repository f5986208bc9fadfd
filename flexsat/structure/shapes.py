"""Analytical mode shapes W_i(x, y) of Eq. (21), as callables and as polynomial expressions.

Panel coordinates follow Table 1: the right panel's x runs from its root (0) to its tip (L), the left
panel's from its root (0) to its tip (-L); y runs over [-b, b] on both. Deflections are along the
body z axis (along the panel's turned normal (0, -sin beta, cos beta) at a drive angle beta), in the units of the mode
vector (m per unit modal coordinate for M-normalised modes).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .assembly import Basis

__all__ = ["ModeShape"]

PANELS = ("right", "left")


@dataclass(frozen=True)
class ModeShape:
    """One global mode's panel deflections and rigid amplitudes.

    Attributes
    ----------
    basis : Basis
        The right panel's polynomials.
    hub_half_side : float
        r0, m.
    rigid : tuple of float
        (x_o, y_o, z_o, theta_x, theta_y, theta_z) amplitudes.
    right, left : ndarray, shape (mt, nt)
        A^(1)_mn and A^(2)_mn of Eq. (21).
    frequency_hz : float
    label : str
    left_basis : Basis or None
        The left panel's polynomials (None for a single wing).
    drive_angles : tuple of float
        Each panel's drive angle beta (rad, right then left); the deflection W lies along the
        panel's normal n = (0, -sin beta, cos beta).
    """

    basis: Basis
    hub_half_side: float
    rigid: tuple[float, ...]
    right: np.ndarray
    left: np.ndarray
    frequency_hz: float
    label: str
    left_basis: Basis | None
    drive_angles: tuple[float, ...] = (0.0, 0.0)

    def _coefficients(self, panel: str) -> tuple[np.ndarray, float]:
        if panel not in PANELS:
            raise ValueError(f"panel={panel!r}: must be 'right' or 'left'")
        if panel == "left" and self.left_basis is None:
            raise ValueError("panel='left': this spacecraft has a single wing (no left panel)")
        return (self.right, 1.0) if panel == "right" else (self.left, -1.0)

    def panel_basis(self, panel: str) -> Basis:
        """The polynomials of ``panel`` ("right" or "left")."""
        self._coefficients(panel)
        return self.basis if panel == "right" else self.left_basis

    def __call__(self, x: np.ndarray, y: np.ndarray, panel: str = "right") -> np.ndarray:
        """Elastic deflection W_i(x, y), Eq. (21), at panel coordinates (m); arrays broadcast."""
        a, side = self._coefficients(panel)
        x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        xi = side * x
        basis = self.panel_basis(panel)
        length = basis.x.scale
        if np.any((xi < -1e-12 * length) | (xi > length * (1 + 1e-12))):
            raise ValueError(f"x: must lie on the {panel} panel, {'0..L' if side > 0 else '-L..0'} m")
        px = basis.x.values(xi.ravel(), derivatives=0)[0]  # (mt, n_points)
        py = basis.y.values(y.ravel(), derivatives=0)[0]  # (nt, n_points)
        return np.einsum("mn,mp,np->p", a, px, py).reshape(x.shape)

    def displacement(self, x: np.ndarray, y: np.ndarray, panel: str = "right") -> np.ndarray:
        """Total displacement of a panel point along the panel's normal n = (0, -sin beta, cos beta):
        the rigid part n . (r_o + theta x p) = -s y_o + c z_o + y theta_x - X (c theta_y + s theta_z)
        plus W (m); at beta = 0, z_o + y theta_x - X theta_y + W.

        X is the point's body-frame x, +-(r0 + |x|); c, s = cos beta, sin beta.
        """
        _, side = self._coefficients(panel)
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        body_x = side * self.hub_half_side + x
        beta = self.drive_angles[0 if side > 0 else 1]
        c, s = np.cos(beta), np.sin(beta)
        y0, z0, tx, ty, tz = self.rigid[1:6]
        return -s * y0 + c * z0 + y * tx - body_x * (c * ty + s * tz) + self(x, y, panel)

    def polynomial(self, panel: str = "right") -> np.ndarray:
        """Coefficients c_ij of W(x, y) = sum c_ij xi^i eta^j with xi = |x| / L, eta = y / b.

        Returns
        -------
        ndarray, shape (deg_x + 1, deg_y + 1)
        """
        a, _ = self._coefficients(panel)
        basis = self.panel_basis(panel)
        px = basis.x.power_series()
        py = basis.y.power_series()
        cx = np.zeros((len(px), max(p.degree() for p in px) + 1))
        cy = np.zeros((len(py), max(p.degree() for p in py) + 1))
        for k, p in enumerate(px):
            cx[k, : p.coef.size] = p.coef
        for k, p in enumerate(py):
            cy[k, : p.coef.size] = p.coef
        return cx.T @ a @ cy

    def expression(self, panel: str = "right", digits: int = 6) -> str:
        """W(x, y) as a polynomial in xi = |x|/L and eta = y/b (a valid Python expression)."""
        c = self.polynomial(panel)
        scale = np.abs(c).max() or 1.0
        terms = []
        for i in range(c.shape[0]):
            for j in range(c.shape[1]):
                if abs(c[i, j]) <= 1e-12 * scale:
                    continue
                mono = "*".join(f for f in (
                    f"xi**{i}" if i > 1 else ("xi" if i == 1 else ""),
                    f"eta**{j}" if j > 1 else ("eta" if j == 1 else "")) if f)
                coef = f"{c[i, j]:+.{digits}e}"
                terms.append(f"{coef}*{mono}" if mono else coef)
        index = 1 if panel == "right" else 2
        body = " ".join(terms) if terms else "0"
        return f"W{index}(x, y) = {body}"
