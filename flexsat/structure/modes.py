"""Global modes of the hub–plate spacecraft: the eigenvalue problem (K - omega^2 M) X = 0, Eq. (27).

The solvers give the same answer on the paper's spacecraft (``method="auto"`` picks the blocks for
two equal panels and the whole condensed problem for unequal panels or a single wing, where no
symmetry splits it):

``"block"`` (default)
    The spacecraft is mirror-symmetric, so with A_s = (A^(1) + A^(2)) / sqrt(2) and
    A_a = (A^(1) - A^(2)) / sqrt(2), and the width polynomials split by parity in y, Eq. (27) falls
    into four independent blocks: S/even-y (coupled with z_o), AS/even-y (theta_y), S/odd-y
    (theta_x) and AS/odd-y (no rigid motion). The rigid coordinates are condensed exactly: the
    first six rows of Eq. (27) read M_rr r + M_rA a = 0 for omega != 0 (momentum conservation), so
    each block solves K_aa a = omega^2 (M_aa - M_ar M_rr^-1 M_ra) a. The six rigid modes are exact
    (a = 0) and all vectors are M-normalised.
``"whole"``
    The same exact condensation of the rigid coordinates, on all the panels' coefficients at once:
    K_AA a = omega^2 (M_AA - M_Ar M_rr^-1 M_rA) a. It assumes no symmetry and keeps the low modes'
    full relative precision (``stiffness_first_eigh``): the solver for unequal panels and a single
    wing, equal to the blocks to rounding when the panels are equal.
``"dense"``
    One dense generalised ``eigh`` of the full (6 + 2 m_t n_t) system of Eqs. (29) and (32); the six
    lowest eigenvalues are the rigid modes. It assumes no symmetry (an independent check).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..common.cache import memoized
from ..common.params import LIMITS, check_aspect_ratio, check_truncation, require
from .assembly import Basis, SystemMatrices, system_matrices
from .classify import ModeLabel, classify
from .shapes import ModeShape
from .spacecraft import Spacecraft

__all__ = ["GlobalModes", "solve_global_modes"]

METHODS = ("auto", "block", "whole", "dense")
#: The largest m_t and n_t accepted (the polynomials lose precision beyond).
MAX_TERMS = LIMITS["terms"][1]
#: The source files that compute an eigen-solution from the spacecraft (the cache's code tag).
SOLUTION_FILES = tuple(str(Path(__file__).with_name(n)) for n in ("modes.py", "assembly.py", "polynomials.py",
                                                                   "spacecraft.py"))
#: Eigenvalues below this fraction of the largest count as rigid (zero-frequency) in the dense path.
RIGID_TOLERANCE = 1e-13


@dataclass(frozen=True)
class GlobalModes:
    """Frequencies and analytical shapes of the global modes (Sect. 3.2).

    Attributes
    ----------
    spacecraft : Spacecraft
    matrices : SystemMatrices
        K, M and the basis of the truncation.
    omega : ndarray, shape (n_modes,)
        Flexible circular frequencies, rad/s, ascending (the six zero frequencies excluded).
    vectors : ndarray, shape (6 + 2 mt nt, n_modes)
        Eigenvectors X of Eq. (28) as columns, M-normalised (X'MX = 1, units kg^-1/2 scaled).
    rigid_vectors : ndarray, shape (6 + 2 mt nt, 6)
        The six zero-frequency modes, M-normalised.
    method : str
        "block", "whole" or "dense": the solver used.
    """

    spacecraft: Spacecraft
    matrices: SystemMatrices
    omega: np.ndarray
    vectors: np.ndarray
    rigid_vectors: np.ndarray
    method: str

    @functools.cached_property
    def labels(self) -> tuple[ModeLabel, ...]:
        """S/AS(m, n) (equal panels) or R/L/RL(m, n) (unequal panels, a single wing) and the rigid
        coupling of each flexible mode (Table 5), computed on first use."""
        return self._classified(self.vectors)

    def labels_upto(self, count: int) -> tuple[ModeLabel, ...]:
        """``labels[:count]``, classifying only the first ``count`` modes when the others are not labelled
        yet (a label depends on its own mode and, through the order m that counts its family in ascending
        frequency, on the modes below it only): a reduced model of 12 modes labels 12, not every Ritz mode.
        The names, orders and couplings are the whole labelling's; the energy shares equal its to
        rounding (summed over arrays of another size).

        Parameters
        ----------
        count : int
            How many of the lowest modes, >= 0.
        """
        if "labels" in self.__dict__ or count >= self.vectors.shape[1]:
            return self.labels[:count]
        return self._classified(self.vectors[:, : max(int(count), 0)])

    def _classified(self, vectors: np.ndarray) -> tuple[ModeLabel, ...]:
        hub = self.spacecraft.hub
        hub_mass = np.array([hub.mass] * 3 + list(hub.inertia))
        right, left = self.matrices.split(vectors)
        return tuple(classify(np.moveaxis(right, -1, 0), np.moveaxis(left, -1, 0), vectors[:6], hub_mass,
                              symmetric=self.spacecraft.symmetric))

    @property
    def basis(self) -> Basis:
        return self.matrices.basis

    @property
    def mt(self) -> int:
        return self.basis.mt

    @property
    def nt(self) -> int:
        return self.basis.nt

    @property
    def frequency_hz(self) -> np.ndarray:
        """f = omega / (2 pi), Hz, shape (n_modes,)."""
        return self.omega / (2.0 * np.pi)

    @property
    def rigid_amplitudes(self) -> np.ndarray:
        """(x_o, y_o, z_o, theta_x, theta_y, theta_z) of each flexible mode, shape (n_modes, 6)."""
        return self.vectors[:6].T.copy()

    def coefficients(self, mode: int) -> tuple[np.ndarray, np.ndarray]:
        """A^(1)_mn and A^(2)_mn of flexible mode ``mode`` (0-based), each shape (mt, nt), Eq. (21)
        (A^(2) zero for a single wing).

        Parameters
        ----------
        mode : int
            0-based flexible mode.
        """
        self._check_mode(mode)
        return self.matrices.split(self.vectors[:, mode])

    def shape(self, mode: int) -> ModeShape:
        """The analytical mode shape W_i(x, y) of flexible mode ``mode`` (0-based), Eq. (21).

        Parameters
        ----------
        mode : int
            0-based flexible mode.
        """
        a1, a2 = self.coefficients(mode)
        return ModeShape(
            basis=self.basis,
            left_basis=self.matrices.left_basis,
            hub_half_side=self.spacecraft.hub.half_side,
            rigid=tuple(float(v) for v in self.vectors[:6, mode]),
            right=a1,
            left=a2,
            frequency_hz=float(self.frequency_hz[mode]),
            label=self.labels[mode].name,
            drive_angles=self.matrices.drive_angles,
        )

    def summary(self, count: int) -> list[dict[str, object]]:
        """The first ``count`` flexible modes as plain records (the CLI's JSON rows).

        Parameters
        ----------
        count : int
            Modes to list.
        """
        rows = []
        for i in range(min(count, self.omega.size)):
            lab = self.labels[i]
            rows.append({
                "order": i + 1,
                "frequency_hz": float(self.frequency_hz[i]),
                "label": lab.name,
                "symmetry": lab.symmetry,
                "m": lab.m,
                "n": lab.n,
                "coupled": list(lab.coupled),
            })
        return rows

    def _check_mode(self, mode: int) -> None:
        if isinstance(mode, bool) or not isinstance(mode, (int, np.integer)) or not 0 <= mode < self.omega.size:
            raise ValueError(f"mode={mode!r}: must be in 0..{self.omega.size - 1} (0-based flexible mode)")


def check_basis_limits(spacecraft: Spacecraft, mt: int, nt: int) -> None:
    """Refuse, before any solve, a truncation or a panel outside :data:`flexsat.common.params.LIMITS`.

    Parameters
    ----------
    spacecraft : Spacecraft
    mt, nt : int
        Length and width polynomials per panel (Eq. 21).
    """
    check_truncation(mt, nt)
    for key, panel in (("panel_length", spacecraft.panel), ("panel_length_left", spacecraft.left_panel)):
        if panel is not None and (key == "panel_length" or not spacecraft.symmetric):
            check_aspect_ratio(key, panel.length, panel.width, nt)


def solve_global_modes(spacecraft: Spacecraft, mt: int = 11, nt: int = 7, method: str = "auto", *,
                       cache: bool = False) -> GlobalModes:
    """Solve Eq. (27) for the global modes with m_t x n_t polynomial terms per panel.

    Parameters
    ----------
    spacecraft : Spacecraft
    mt, nt : int
        Numbers of length and width polynomials (Eq. 21); the paper converges at (11, 7).
    method : {"auto", "block", "whole", "dense"}
        Symmetry-split, whole condensed, or one dense ``eigh`` (see module docstring); "auto": the
        blocks for equal panels, the whole condensed problem otherwise.
    cache : bool
        Read the eigen-solution from the artefact cache (:mod:`flexsat.common.cache`, keyed by the
        spacecraft, mt, nt and method) when solved before, and store it otherwise (a run's model: the
        next run skips the solve and scipy's import); off for the studies that solve many
        spacecraft once each (sweeps, convergence).

    Returns
    -------
    GlobalModes
    """
    require("spacecraft", spacecraft, Spacecraft)
    if method not in METHODS:
        raise ValueError(f"method={method!r}: must be one of {', '.join(METHODS)}")
    if method == "auto":
        method = "block" if spacecraft.symmetric else "whole"
    elif method == "block" and not spacecraft.symmetric:
        raise ValueError("method='block': the symmetry blocks need two equal panels; this spacecraft has "
                         "unequal panels or a single wing (use method='whole', 'dense' or 'auto')")
    check_basis_limits(spacecraft, mt, nt)
    with np.errstate(all="ignore"):  # a panel the basis cannot resolve is reported below, not warned about
        try:
            mats = system_matrices(spacecraft, mt, nt)
            if cache:
                sol = memoized("modes", (spacecraft, int(mt), int(nt), method),
                               lambda: dict(zip(("omega2", "vectors", "rigid"), SOLVERS[method](mats), strict=True)),
                               SOLUTION_FILES, ("scipy",))
                omega2, vectors, rigid = sol["omega2"], sol["vectors"], sol["rigid"]
            else:
                omega2, vectors, rigid = SOLVERS[method](mats)
            ok = bool(np.all(np.isfinite(omega2)) and np.all(np.isfinite(vectors)) and omega2.min() > 0)
        except (RuntimeError, np.linalg.LinAlgError, ValueError):
            ok = False
    if not ok:
        # name the panel the basis resolves worst: the one whose aspect ratio is furthest from 1
        name, _, panel = max(spacecraft.wings, key=lambda w: abs(np.log(w[2].length / w[2].width)))
        suffix = "_left" if name == "left" and not spacecraft.symmetric else ""
        raise ValueError(
            f"panel_length{suffix} = {panel.length:g} m, panel_width{suffix} = {panel.width:g} m: the ({mt}, {nt}) "
            "polynomial "
            f"basis cannot resolve this panel in double precision (aspect ratio L/2b = "
            f"{panel.length / panel.width:.3g}; at (11, 7) about 1e-3 to 1e3 resolves); use fewer width "
            "polynomials (nt), fewer length polynomials (mt), or a less extreme panel")
    omega = np.sqrt(omega2)
    return GlobalModes(spacecraft, mats, omega, vectors, rigid, method)


def _solve_dense(mats: SystemMatrices) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    k, m = mats.full()
    omega2, vecs = generalized_eigh(k, m)
    n_rigid = int(np.sum(omega2 < RIGID_TOLERANCE * omega2[-1]))
    if n_rigid != 6:
        raise RuntimeError(f"expected six rigid modes, found {n_rigid}: the system matrices are defective")
    return omega2[6:], vecs[:, 6:], vecs[:, :6]


def _solve_blocks(mats: SystemMatrices) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    basis = mats.basis
    n = basis.size
    size = mats.size
    mrr_inv = np.linalg.inv(mats.rigid_mass)
    c_right, c_left = mats.coupling(1), mats.coupling(-1)
    n_index = np.tile(np.arange(basis.nt), basis.mt)
    omegas, columns = [], []
    couplings = []
    for sign in (1.0, -1.0):  # S then AS
        coupling = (c_right + sign * c_left) / np.sqrt(2.0)
        for parity in (0, 1):  # even-y (n odd) then odd-y (n even)
            idx = np.flatnonzero(n_index % 2 == parity)
            if idx.size == 0:  # n_t = 1: no odd-y member
                continue
            c_b = coupling[:, idx]
            couplings.append((c_b, idx, sign))
            k_b = mats.panel.stiffness[np.ix_(idx, idx)]
            m_b = mats.panel.mass[np.ix_(idx, idx)] - c_b.T @ mrr_inv @ c_b
            w2, a = stiffness_first_eigh(k_b, m_b)
            x = np.zeros((size, idx.size))
            x[:6] = -mrr_inv @ c_b @ a
            x[6 + idx] = a / np.sqrt(2.0)
            x[6 + n + idx] = sign * a / np.sqrt(2.0)
            omegas.append(w2)
            columns.append(x)
    _check_blocks_independent(couplings, mrr_inv)
    omega2 = np.concatenate(omegas)
    vectors = np.concatenate(columns, axis=1)
    order = np.argsort(omega2, kind="stable")
    rigid = _rigid_modes(mats)
    return omega2[order], vectors[:, order], rigid


def _rigid_modes(mats: SystemMatrices) -> np.ndarray:
    """The six zero-frequency modes: the hub moving rigidly with the undeformed panels, M-normalised."""
    rigid = np.zeros((mats.size, 6))
    evals, evecs = np.linalg.eigh(mats.rigid_mass)
    rigid[:6] = evecs / np.sqrt(evals)
    return rigid


def _solve_whole(mats: SystemMatrices) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All panel coefficients at once, the rigid coordinates condensed exactly (module docstring)."""
    k, m = mats.full()
    mrr_inv = np.linalg.inv(mats.rigid_mass)
    m_ar = m[6:, :6]
    w2, a = stiffness_first_eigh(k[6:, 6:], m[6:, 6:] - m_ar @ mrr_inv @ m_ar.T)
    x = np.zeros((mats.size, a.shape[1]))
    x[:6] = -mrr_inv @ m_ar.T @ a
    x[6:] = a
    rigid = _rigid_modes(mats)
    return w2, x, rigid


def stiffness_first_eigh(k: np.ndarray, m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """omega^2 ascending and M-normalised vectors of K a = omega^2 M a for SPD K and M.

    Solved as M a = lambda K a with lambda = 1 / omega^2: a dense eigensolver's error is relative
    to the largest eigenvalue, which is then the lowest frequency, so the low modes (those that
    matter) keep full relative precision even when the truncation's spectrum spans many decades
    (narrow or long panels, high n_t). The highest modes take the rounding instead.
    """
    lam, a = generalized_eigh(m, k)  # a' K a = 1
    lam, a = lam[::-1], a[:, ::-1]
    if lam[-1] <= 0:
        raise RuntimeError("the stiffness matrix of a block is not positive definite")
    return 1.0 / lam, a / np.sqrt(lam)  # a' M a = lambda a' K a = 1 after dividing by sqrt(lambda)


def generalized_eigh(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``scipy.linalg.eigh(a, b)``: eigenvalues ascending and b-normalised vectors of a x = lambda b x
    (scipy imported on the first call).

    Parameters
    ----------
    a, b : ndarray, shape (n, n)
        Symmetric; b positive definite.
    """
    import scipy.linalg

    return scipy.linalg.eigh(a, b, check_finite=False)


def _check_blocks_independent(couplings: list, mrr_inv: np.ndarray) -> None:
    """The split is exact only if no two blocks couple through the rigid body."""
    scale = max(np.abs(c.T @ mrr_inv @ c).max() for c, _, _ in couplings) or 1.0
    for i, (ci, _, _) in enumerate(couplings):
        for cj, _, _ in couplings[i + 1 :]:
            if np.abs(ci.T @ mrr_inv @ cj).max() > 1e-10 * scale:
                raise RuntimeError("the spacecraft is not mirror-symmetric; use method='dense'")



#: Solver name -> function(SystemMatrices) -> (omega^2, vectors, rigid vectors).
SOLVERS = {"block": _solve_blocks, "whole": _solve_whole, "dense": _solve_dense}
