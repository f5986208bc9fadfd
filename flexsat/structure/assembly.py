"""Stiffness and mass matrices of the hub–plate system, Eqs. (27)–(37).

Every integral of Eqs. (30)–(37) is a product of a length integral and a width integral, so the
panel blocks are Kronecker products of 1-D integral matrices (index ``(m - 1) * n_t + (n - 1)``, n
fastest, as in the vector X of Eq. 28).

Convention: the matrices here are the Hessians of T and U (T = X'MX/2, U = X'KX/2, so M carries the
physical masses and inertias). The paper's matrices are these times two (its M_11 = 16 rho L b H +
2 m_R); the eigenvalue problem (27) and its frequencies are the same.

Coordinates X = [x_o, y_o, z_o, theta_x, theta_y, theta_z, A^(1)_11 .. A^(1)_{mt nt},
A^(2)_11 .. A^(2)_{mt nt}] (Eq. 28): metres, radians, and plate coefficients in m^2 (the
orthonormal polynomials carry m^-1/2 each).

Unequal panels: each panel has its own characteristic orthogonal polynomials (its own length and
width, the same m_t, n_t) and its own blocks K_88, M_88, M_r8; the rigid block M_rr then keeps the
first-moment cross terms int rho x dV (M[y, theta_z] and M[z, theta_y]) that cancel between equal
panels. A single wing has no A^(2) at all: X = [rigid (6), A^(1)].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..common.cache import remembered
from ..common.params import check_truncation
from .polynomials import OrthogonalPolynomials, length_polynomials, width_polynomials
from .spacecraft import Spacecraft, drive_rotation

__all__ = ["system_matrices", "SystemMatrices", "rotate_coupling", "rotate_rigid", "drive_block"]

#: Names of the six rigid coordinates, in the order of Eq. (28).
RIGID_NAMES = ("x", "y", "z", "theta_x", "theta_y", "theta_z")




@dataclass(frozen=True)
class Basis:
    """The admissible functions of Eq. (21) for a truncation (m_t, n_t)."""

    x: OrthogonalPolynomials  # along the length, root at 0, tip at L
    y: OrthogonalPolynomials  # across the width, -b .. b

    @classmethod
    def build(cls, spacecraft: Spacecraft, mt: int, nt: int) -> Basis:
        """The right panel's basis."""
        return cls.for_panel(spacecraft.panel, mt, nt)

    @classmethod
    def for_panel(cls, panel, mt: int, nt: int) -> Basis:
        """The basis of a panel of length L and width 2b (:class:`flexsat.structure.spacecraft.Panel`)."""
        check_truncation(mt, nt)
        return cls(x=length_polynomials(mt, panel.length), y=width_polynomials(nt, panel.half_width))

    @property
    def mt(self) -> int:
        return self.x.count

    @property
    def nt(self) -> int:
        return self.y.count

    @property
    def size(self) -> int:
        """m_t n_t, coefficients per panel."""
        return self.x.count * self.y.count

    def index(self, m: int, n: int) -> int:
        """Position of A_mn (1-based m, n) in a panel's coefficient vector, Eq. (28)."""
        return (m - 1) * self.nt + (n - 1)


def drive_block(beta: float) -> np.ndarray:
    """B = diag(R_x(beta), R_x(beta)), shape (6, 6): a panel's drive rotation acting on the rigid
    coordinates (x_o, y_o, z_o, theta_x, theta_y, theta_z).

    Parameters
    ----------
    beta : float
        Drive angle, rad.
    """
    rot = drive_rotation(beta)
    out = np.zeros((6, 6))
    out[:3, :3] = rot
    out[3:, 3:] = rot
    return out


def rotate_coupling(coupling: np.ndarray, beta: float) -> np.ndarray:
    """A panel's coupling rows M_rA at drive angle beta (rad): B(beta) M_rA(0), shape (6, k).

    Parameters
    ----------
    coupling : ndarray, shape (6, k)
        The rows at beta = 0.
    beta : float
        rad.
    """
    return drive_block(beta) @ coupling if beta != 0.0 else coupling


def rotate_rigid(rigid: np.ndarray, beta: float) -> np.ndarray:
    """A panel's share of M_rr at drive angle beta (rad): B(beta) M_rr,panel(0) B(beta)', shape (6, 6).

    Parameters
    ----------
    rigid : ndarray, shape (6, 6)
        The panel's share at beta = 0.
    beta : float
        rad.
    """
    if beta == 0.0:
        return rigid
    b = drive_block(beta)
    out = b @ rigid @ b.T
    return 0.5 * (out + out.T)


@dataclass(frozen=True)
class PanelMatrices:
    """One panel's blocks, Eqs. (30), (34), (36), for the right panel (the left is its mirror).

    Attributes
    ----------
    stiffness : ndarray, shape (mt nt, mt nt)
        K_77 (= K_88), N m.
    mass : ndarray, shape (mt nt, mt nt)
        M_77 (= M_88), kg.
    coupling : ndarray, shape (6, mt nt)
        Rows (x_o, y_o, z_o, theta_x, theta_y, theta_z) of M_37, M_47, M_57 (the x_o, y_o, theta_z
        rows are zero in the zero-order approximation). The left panel's theta_y row is the negative
        (M_58 = -M_57 in mirror coordinates); the others are equal.
    """

    stiffness: np.ndarray
    mass: np.ndarray
    coupling: np.ndarray


@dataclass(frozen=True)
class SystemMatrices:
    """K and M of Eq. (27) with their parts, in this module's (physical) convention.

    ``left_basis`` and ``left_panel`` are the left panel's (the same objects as the right's for
    equal panels; None for a single wing). ``drive_angles`` are the panels' beta (rad, right then
    left), ``hub_mass`` the hub's own 6 x 6 share of M_rr and ``panel_rigid`` each panel's share at
    beta = 0 (so that rigid_mass = hub_mass + sum_i B(beta_i) panel_rigid_i B(beta_i)').
    """

    basis: Basis
    panel: PanelMatrices
    rigid_mass: np.ndarray  # (6, 6) M_rr: the undeformed spacecraft's mass matrix, Eq. (33)
    left_basis: Basis | None = None
    left_panel: PanelMatrices | None = None
    drive_angles: tuple[float, ...] = (0.0, 0.0)
    hub_mass: np.ndarray | None = None
    panel_rigid: tuple[np.ndarray, ...] = ()

    @property
    def n_right(self) -> int:
        """m_t n_t, the right panel's coefficients."""
        return self.basis.size

    @property
    def n_left(self) -> int:
        """The left panel's coefficients (0 for a single wing)."""
        return self.left_basis.size if self.left_basis is not None else 0

    @property
    def size(self) -> int:
        """6 + the panels' coefficients (6 + 2 m_t n_t with two panels)."""
        return 6 + self.n_right + self.n_left

    def blocks(self) -> tuple[tuple[int, slice, PanelMatrices], ...]:
        """(side, slice of X, panel matrices) of each panel present."""
        out = [(1, slice(6, 6 + self.n_right), self.panel)]
        if self.left_panel is not None:
            out.append((-1, slice(6 + self.n_right, self.size), self.left_panel))
        return tuple(out)

    def coupling(self, side: int, beta: float | None = None) -> np.ndarray:
        """M_r,A for the right (``side = +1``) or left (``side = -1``) panel at its drive angle (or at
        ``beta``, rad, when given), shape (6, mt nt)."""
        panel = self.panel if side > 0 else self.left_panel
        if panel is None:
            raise ValueError("side=-1: this spacecraft has no left panel (a single wing)")
        c = panel.coupling.copy()
        c[4] *= side
        if beta is None:
            beta = self.drive_angles[0 if side > 0 else 1]
        return rotate_coupling(c, beta)

    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The right and left coefficients of vectors X (rows of Eq. 28), each shape (mt, nt, ...);
        the left ones are zero for a single wing.

        Parameters
        ----------
        x : ndarray, shape (size, ...)
        """
        mt, nt = self.basis.mt, self.basis.nt
        right = x[6 : 6 + self.n_right].reshape(mt, nt, *x.shape[1:])
        if self.left_panel is None:
            return right, np.zeros_like(right)
        return right, x[6 + self.n_right :].reshape(mt, nt, *x.shape[1:])

    def full(self) -> tuple[np.ndarray, np.ndarray]:
        """The full K and M of Eqs. (29) and (32), each shape (size, size)."""
        k = np.zeros((self.size, self.size))
        m = np.zeros((self.size, self.size))
        m[:6, :6] = self.rigid_mass
        for side, sl, panel in self.blocks():
            k[sl, sl] = panel.stiffness
            m[sl, sl] = panel.mass
            m[:6, sl] = self.coupling(side)
            m[sl, :6] = self.coupling(side).T
        return k, m


def _integrals_1d(poly: OrthogonalPolynomials, offset: float = 0.0) -> dict[str, np.ndarray]:
    """1-D integral matrices of the members and their derivatives over the physical interval."""
    x, w = poly.quadrature()
    v = poly.values(x, derivatives=2)
    return {
        "00": (v[0] * w) @ v[0].T,
        "11": (v[1] * w) @ v[1].T,
        "22": (v[2] * w) @ v[2].T,
        "20": (v[2] * w) @ v[0].T,  # int phi_i'' phi_j
        "0": v[0] @ w,  # int phi_i
        "1": v[1] @ w,  # int phi_i'
        "x0": v[0] @ (w * (x + offset)),  # int (x + offset) phi_i
    }


def _panel_terms(basis: Basis, offset: float) -> dict[str, np.ndarray]:
    """The Kronecker products of the 1-D integrals that :func:`panel_matrices` weighs by the plate's constants:
    they depend on the basis and the hub's half side ``offset`` (m) only, so they are kept per process for
    the basis's polynomials (:func:`flexsat.common.cache.remembered`; the bases are built once per process):
    a campaign over materials and masses forms them once (~1.5 ms a run)."""

    def compute():
        ix = _integrals_1d(basis.x, offset=offset)
        iy = _integrals_1d(basis.y)
        yq, wq = basis.y.quadrature()
        y1 = basis.y.values(yq, derivatives=0)[0] @ (wq * yq)  # int y phi_n
        return basis.y, {
            "22.00": np.kron(ix["22"], iy["00"]), "00.22": np.kron(ix["00"], iy["22"]),
            "20.20": np.kron(ix["20"].T, iy["20"]) + np.kron(ix["20"], iy["20"].T),
            "11.11": np.kron(ix["11"], iy["11"]), "11.00": np.kron(ix["11"], iy["00"]),
            "00.11": np.kron(ix["00"], iy["11"]), "00.00": np.kron(ix["00"], iy["00"]),
            "0.0": np.kron(ix["0"], iy["0"]), "x0.0": np.kron(ix["x0"], iy["0"]), "1.0": np.kron(ix["1"], iy["0"]),
            "0.1": np.kron(ix["0"], iy["1"]), "0.y": np.kron(ix["0"], y1),
        }

    # the value holds the width polynomials, so their id is not reused while it is kept
    y, terms = remembered(basis.x, ("panel_terms", id(basis.y), float(offset)), compute)
    return terms if y is basis.y else compute()[1]


def panel_matrices(spacecraft: Spacecraft, basis: Basis) -> PanelMatrices:
    """The right panel's K_77 (Eq. 30), M_77 (Eq. 36) and coupling rows (Eq. 34), via Kronecker products
    (:func:`_panel_terms`)."""
    plate = spacecraft.plate
    h = plate.half_thickness
    rho = plate.density
    t = _panel_terms(basis, spacecraft.hub.half_side)
    bend = 2.0 / 3.0 * h**3
    stiffness = bend * (
        plate.q11 * t["22.00"]
        + plate.q12 * t["20.20"]
        + plate.q11 * t["00.22"]  # Q22 = Q11 for the isotropic plate
        + 4.0 * plate.q66 * t["11.11"]
    )
    mass = rho * (bend * (t["11.00"] + t["00.11"]) + 2.0 * h * t["00.00"])
    coupling = np.zeros((6, basis.size))
    coupling[2] = rho * 2.0 * h * t["0.0"]
    coupling[3] = rho * (2.0 * h * t["0.y"] + bend * t["0.1"])
    coupling[4] = -rho * (2.0 * h * t["x0.0"] + bend * t["1.0"])
    return PanelMatrices(stiffness=0.5 * (stiffness + stiffness.T), mass=0.5 * (mass + mass.T),
                         coupling=coupling)


def rigid_mass_matrix(spacecraft: Spacecraft, basis: Basis | tuple[tuple[float, Basis], ...]) -> np.ndarray:
    """M_rr of Eq. (33): mass and inertia of the undeformed spacecraft, shape (6, 6).

    Rows/columns (x_o, y_o, z_o, theta_x, theta_y, theta_z). The panels' integrals of Eq. (33) are
    evaluated by quadrature over each panel (body x = +-(r0 + xi), 0 <= xi <= L). With the panels'
    first moment S = int rho p dV, the translation–rotation block is -[S]x (M_16, M_26, M_34,
    M_35), zero for the mirror-symmetric spacecraft. Each panel's share is turned by its drive
    angle (:func:`rotate_rigid`).

    Parameters
    ----------
    spacecraft : Spacecraft
    basis : Basis or tuple of (side, Basis)
        One basis for two equal panels, or each present panel's side (+1 right, -1 left) and basis.
    """
    panels = ((1.0, basis), (-1.0, basis)) if isinstance(basis, Basis) else basis
    return _rigid_sum(spacecraft, tuple(panel_rigid_mass(spacecraft, side, b) for side, b in panels))


def _rigid_sum(spacecraft: Spacecraft, parts: tuple[np.ndarray, ...]) -> np.ndarray:
    """M_rr from the panels' shares at beta = 0 (:func:`panel_rigid_mass`): the hub's plus each share turned by
    its drive angle."""
    out = hub_rigid_mass(spacecraft)
    for part, beta in zip(parts, spacecraft.drive_angles, strict=True):
        out = out + rotate_rigid(part, beta)
    return out


def hub_rigid_mass(spacecraft: Spacecraft) -> np.ndarray:
    """The hub's own share of M_rr, diag(m_R, m_R, m_R) and the hub's inertia tensor (its principal
    moments J_x, J_y, J_z and any products of inertia), shape (6, 6)."""
    out = np.zeros((6, 6))
    out[:3, :3] = spacecraft.hub.mass * np.eye(3)
    out[3:, 3:] = spacecraft.hub.tensor  # the principal moments and any products (hub_products_of_inertia)
    return out


def panel_rigid_mass(spacecraft: Spacecraft, side: float, panel_basis: Basis) -> np.ndarray:
    """One panel's share of M_rr at beta = 0 (Eq. 33), shape (6, 6), by quadrature over the panel.

    Parameters
    ----------
    spacecraft : Spacecraft
    side : float
        +1 right, -1 left.
    panel_basis : Basis
        The panel's polynomials (their quadrature spans the panel).
    """
    plate = spacecraft.plate
    rho, h = plate.density, plate.half_thickness
    r0 = spacecraft.hub.half_side
    out = np.zeros((6, 6))
    z_moments = (2.0 * h, 0.0, 2.0 * h**3 / 3.0)  # int z^k dz over -H..H, k = 0, 1, 2
    xq, wx = panel_basis.x.quadrature()
    yq, wy = panel_basis.y.quadrature()
    bx = side * (r0 + xq)
    # second-moment tensor int rho p p^T dV and first moment int rho p dV
    mx = [wx @ bx**k for k in range(3)]
    my = [wy @ yq**k for k in range(3)]
    mom = np.zeros((3, 3, 3))  # mom[i, j, k] = int x^i y^j z^k
    for i in range(3):
        for j in range(3 - i):
            for k in range(3 - i - j):
                mom[i, j, k] = rho * mx[i] * my[j] * z_moments[k]
    mass = mom[0, 0, 0]
    first = np.array([mom[1, 0, 0], mom[0, 1, 0], mom[0, 0, 1]])
    second = np.array([
        [mom[2, 0, 0], mom[1, 1, 0], mom[1, 0, 1]],
        [mom[1, 1, 0], mom[0, 2, 0], mom[0, 1, 1]],
        [mom[1, 0, 1], mom[0, 1, 1], mom[0, 0, 2]],
    ])
    out[:3, :3] += mass * np.eye(3)
    out[3:, 3:] += np.trace(second) * np.eye(3) - second
    cross = np.array([[0.0, -first[2], first[1]], [first[2], 0.0, -first[0]],
                      [-first[1], first[0], 0.0]])
    out[:3, 3:] -= cross
    out[3:, :3] += cross
    return out


def system_matrices(spacecraft: Spacecraft, mt: int, nt: int) -> SystemMatrices:
    """Assemble K and M of Eq. (27) for the truncation (m_t, n_t), each panel in its own basis and
    turned by its drive angle (module docstring)."""
    basis = Basis.build(spacecraft, mt, nt)
    panel = panel_matrices(spacecraft, basis)
    left = spacecraft.left_panel
    if left is None:
        left_basis, left_panel = None, None
    elif spacecraft.panel_left is None:  # the mirror image of the right panel: the same blocks
        left_basis, left_panel = basis, panel
    else:
        left_basis = Basis.for_panel(left, mt, nt)
        left_panel = panel_matrices(spacecraft, left_basis)
    wings = ((1.0, basis),) + (((-1.0, left_basis),) if left_basis is not None else ())
    parts = tuple(panel_rigid_mass(spacecraft, side, b) for side, b in wings)
    angles = spacecraft.drive_angles
    return SystemMatrices(basis=basis, panel=panel, rigid_mass=_rigid_sum(spacecraft, parts),
                          left_basis=left_basis, left_panel=left_panel,
                          drive_angles=angles + (0.0,) * (2 - len(angles)), hub_mass=hub_rigid_mass(spacecraft),
                          panel_rigid=parts)
