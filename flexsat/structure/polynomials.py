"""Characteristic orthogonal polynomials by the Gram–Schmidt recurrence, Eqs. (22)–(25).

The panels' admissible functions are Bhat's characteristic orthogonal polynomials: a first member
that satisfies the boundary conditions, then the three-term recurrence

    psi_2 = (xi - B_1) psi_1,
    psi_{k+1} = (xi - B_k) psi_k - C_k psi_{k-1},          Eq. (22)

with B_k and C_k the ratios of integrals of Eq. (23), each member normalised to unit L2 norm on its
interval, Eq. (24). The members are then orthonormal, Eq. (25).

The recurrence is run in a scaled variable ``s`` (``s = x / L`` on [0, 1] along the length,
``s = y / b`` on [-1, 1] across the width) and evaluated pointwise with its derivatives, which is
stable for many terms; Gauss–Legendre quadrature with enough nodes makes every integral exact
(up to rounding), because every integrand is a polynomial.

References
----------
R. B. Bhat, "Natural frequencies of rectangular plates using characteristic orthogonal polynomials
in Rayleigh–Ritz method", J. Sound Vib. 102(4), 493–499 (1985).
"""

from __future__ import annotations

import functools
import threading
from dataclasses import dataclass, field

import numpy as np
from numpy.polynomial import Polynomial

__all__ = ["OrthogonalPolynomials", "length_polynomials", "width_polynomials"]

#: Bhat's first member along the length: the static deflection of a cantilever of unit length
#: under a uniform load, s^2 (6 - 4 s + s^2), which is clamped at s = 0 (w = w' = 0) and free at
#: s = 1 (w'' = w''' = 0).
CANTILEVER_FIRST_MEMBER = Polynomial([0.0, 0.0, 6.0, -4.0, 1.0])
#: First member across a free-free width: the constant 1.
FREE_FREE_FIRST_MEMBER = Polynomial([1.0])


@dataclass(frozen=True)
class OrthogonalPolynomials:
    """Orthonormal polynomials phi_k on the physical interval [a1, a2], Eqs. (22)–(24).

    Built in the scaled variable ``s = x / scale`` on ``[s1, s2] = [a1, a2] / scale``; the physical
    functions are ``phi_k(x) = phihat_k(x / scale) / sqrt(scale)`` so that
    ``int_{a1}^{a2} phi_i phi_j dx = delta_ij`` (Eq. 25).

    Parameters
    ----------
    count : int
        Number of members (k = 1 .. count).
    first : numpy.polynomial.Polynomial
        First member psi_1 in the scaled variable.
    interval : tuple of float
        Scaled interval (s1, s2).
    scale : float
        Length scale, m: L along the length, b across the width.
    """

    count: int
    first: Polynomial
    interval: tuple[float, float]
    scale: float
    b_coef: np.ndarray  # B_k, Eq. (23), k = 1 .. count - 1
    c_coef: np.ndarray  # C_k, Eq. (23), k = 2 .. count - 1 (index 0 unused)
    norms: np.ndarray  # sqrt(int psi_k^2 ds), Eq. (24)
    #: The members' values at the point sets asked for already (:meth:`values`): the polynomials are fixed,
    #: so a campaign's runs over one geometry evaluate them once.
    _values: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __getstate__(self) -> dict:
        """Pickled without the kept values (a basis sent to a worker does not carry them)."""
        state = dict(self.__dict__)
        state["_values"] = {}
        return state

    def __setstate__(self, state: dict) -> None:
        for name in ("b_coef", "c_coef", "norms"):
            state[name] = np.array(state[name])
            state[name].flags.writeable = False
        self.__dict__.update(state)

    @classmethod
    def build(
        cls, count: int, first: Polynomial, interval: tuple[float, float], scale: float
    ) -> OrthogonalPolynomials:
        """Run the Gram–Schmidt recurrence of Eqs. (22)–(23) for ``count`` members."""
        count = _count(count)
        if not scale > 0:
            raise ValueError(f"scale={scale!r}: the length scale must be > 0 m")
        s_nodes, weights = _gauss(interval, first.degree() + count + 2)
        # On a symmetric interval with an even or odd first member, every member has a definite
        # parity and B_k = 0 exactly; setting it so keeps the parity free of rounding.
        coef = first.coef
        symmetric = interval[0] == -interval[1] and (
            not np.any(coef[1::2]) or not np.any(coef[0::2]))
        b_coef = np.zeros(count)
        c_coef = np.zeros(count)
        norms = np.zeros(count)
        prev = np.zeros_like(s_nodes)
        cur = first(s_nodes)
        prev_sq = 1.0
        for k in range(count):
            cur_sq = float(weights @ (cur * cur))
            norms[k] = np.sqrt(cur_sq)
            if k == count - 1:
                break
            b_coef[k] = 0.0 if symmetric else float(weights @ (s_nodes * cur * cur)) / cur_sq
            c_coef[k] = float(weights @ (s_nodes * prev * cur)) / prev_sq if k > 0 else 0.0
            prev, cur = cur, (s_nodes - b_coef[k]) * cur - c_coef[k] * prev
            prev_sq = cur_sq
        for a in (b_coef, c_coef, norms):  # the basis is shared (length_polynomials): never changed
            a.flags.writeable = False
        return cls(
            count=int(count),
            first=first,
            interval=(float(interval[0]), float(interval[1])),
            scale=float(scale),
            b_coef=b_coef,
            c_coef=c_coef,
            norms=norms,
        )

    @property
    def bounds(self) -> tuple[float, float]:
        """The physical interval (a1, a2), m."""
        return self.interval[0] * self.scale, self.interval[1] * self.scale

    def scaled_values(self, s: np.ndarray, derivatives: int = 2) -> np.ndarray:
        """Normalised members and derivatives in the scaled variable.

        Returns
        -------
        ndarray, shape (derivatives + 1, count, n_points)
            ``out[d, k]`` is the d-th s-derivative of phihat_{k+1} at ``s``.
        """
        s = np.asarray(s, dtype=float)
        npts = s.size
        vals = np.zeros((derivatives + 1, self.count, npts))
        first = [self.first.deriv(d)(s.ravel()) if d else self.first(s.ravel())
                 for d in range(derivatives + 1)]
        prev = np.zeros((derivatives + 1, npts))
        cur = np.array(first)
        for k in range(self.count):
            vals[:, k] = cur / self.norms[k]
            if k == self.count - 1:
                break
            shift = s.ravel() - self.b_coef[k]
            nxt = shift * cur - self.c_coef[k] * prev
            for d in range(1, derivatives + 1):
                nxt[d] += d * cur[d - 1]  # Leibniz rule for (s - B_k) psi_k
            prev, cur = cur, nxt
        return vals

    def values(self, x: np.ndarray, derivatives: int = 2) -> np.ndarray:
        """Normalised members phi_k and their x-derivatives at physical points ``x`` (m).

        Returns
        -------
        ndarray, shape (derivatives + 1, count, n_points)
            ``out[d, k]`` is d^d phi_{k+1} / dx^d, in m^(-1/2 - d).
        """
        x = np.asarray(x, dtype=float).ravel()
        key = (int(derivatives), x.tobytes())
        vals = self._values.get(key)
        if vals is None:
            vals = self.scaled_values(x / self.scale, derivatives)
            vals.flags.writeable = False
            with _VALUES_LOCK:  # a threaded scheduler's tasks may share the basis
                while len(self._values) >= VALUES_KEPT:
                    self._values.pop(next(iter(self._values)))  # the oldest
                self._values[key] = vals
        factors = self.scale ** (-0.5 - np.arange(derivatives + 1))
        return vals * factors[:, None, None]

    def quadrature(self, extra: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Gauss–Legendre nodes (m) and weights exact for every product of two members."""
        s, w = _gauss(self.interval, self.first.degree() + self.count + 2 + extra)
        return s * self.scale, w * self.scale

    def power_series(self) -> list[Polynomial]:
        """Each normalised member as a power series in the scaled variable ``s``.

        For display (Eq. 21 as an explicit polynomial); numerics use :meth:`values`.
        """
        s = Polynomial([0.0, 1.0])
        out = []
        prev, cur = Polynomial([0.0]), self.first
        for k in range(self.count):
            out.append(cur / self.norms[k] / np.sqrt(self.scale))
            if k == self.count - 1:
                break
            prev, cur = cur, (s - self.b_coef[k]) * cur - self.c_coef[k] * prev
        return out


#: Point sets whose values a basis keeps (:meth:`OrthogonalPolynomials.values`).
VALUES_KEPT = 32
_VALUES_LOCK = threading.Lock()


@functools.lru_cache(maxsize=64)
def _legendre_gauss(n: int) -> tuple[np.ndarray, np.ndarray]:
    nodes, weights = np.polynomial.legendre.leggauss(n)
    nodes.flags.writeable = False
    weights.flags.writeable = False
    return nodes, weights


def _gauss(interval: tuple[float, float], n: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss–Legendre rule with ``n`` nodes on ``interval``, exact to degree 2n - 1."""
    nodes, weights = _legendre_gauss(int(n))
    lo, hi = interval
    half = 0.5 * (hi - lo)
    return lo + half * (nodes + 1.0), half * weights


def length_polynomials(count: int, length: float) -> OrthogonalPolynomials:
    """Members phi_m(x) along a panel, clamped at the root x = 0 and free at the tip x = L (one object per
    count and length: a campaign over materials and masses builds each basis once).

    ``x`` is the distance from the root, 0 <= x <= L (m); the left panel's functions are the mirror
    image, phi^(2)(x) = phi^(1)(-x) (Table 1).
    """
    return _built(_count(count), "length", float(length))


def width_polynomials(count: int, half_width: float) -> OrthogonalPolynomials:
    """Members phi_n(y) across a free-free panel width, -b <= y <= b (m), first member 1 (one object per
    count and half-width)."""
    return _built(_count(count), "width", float(half_width))


def _count(count) -> int:
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
        raise ValueError(f"count={count!r}: the number of polynomials must be an integer >= 1")
    return int(count)


#: The two families: first member and scaled interval.
_FAMILIES = {"length": (CANTILEVER_FIRST_MEMBER, (0.0, 1.0)), "width": (FREE_FREE_FIRST_MEMBER, (-1.0, 1.0))}


@functools.lru_cache(maxsize=64)
def _built(count: int, family: str, scale: float) -> OrthogonalPolynomials:
    return OrthogonalPolynomials.build(count, *_FAMILIES[family], scale)
