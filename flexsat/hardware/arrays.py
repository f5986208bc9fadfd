"""The array operations of the hardware's formulas, on numpy or on casadi symbols: one definition, two backends.

Each formula of the gyro, the star tracker, the MEKF, the wheels' command distribution and the controllers' laws
(:mod:`flexsat.controllers.laws`) is written once on an ``ops`` namespace (:data:`NUMPY`, or :func:`casadi_arrays`
for the compiled loop's stages, :mod:`flexsat.hardware.stages`, :mod:`flexsat.controllers.stages`): vectors are
numpy 1-d arrays or casadi column vectors, matrices 2-d arrays or casadi matrices, a branch is
``ops.where(condition, a, b)`` (numpy takes the branch, casadi builds both and ``if_else`` picks one), and
``ops.dense(a, x)`` is a @ x for a dense data matrix (on casadi :func:`flexsat.dynamics.build.dense_product`, a
vectorised column loop in the generated code; ``mtimes`` writes the product out). Quaternion formulas go through
the scalar formulas of :mod:`flexsat.common.rotations` (``ops.scalar``: :data:`~flexsat.common.rotations.MATH` or
:func:`flexsat.dynamics.equations.casadi_ops`), so the numpy path keeps the arithmetic it had.

>>> import numpy as np
>>> NUMPY.elements(NUMPY.mtimes(NUMPY.eye(2), np.array([1.0, 2.0])))
[1.0, 2.0]
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from ..common.rotations import MATH

__all__ = ["NUMPY", "casadi_arrays"]


def _np_where(cond, a, b):
    return a if cond else b


#: The array operations on numpy arrays and Python floats.
NUMPY = SimpleNamespace(
    scalar=MATH,
    vec=lambda items: np.array(items, dtype=float),
    cat=lambda *parts: np.concatenate([np.atleast_1d(np.asarray(p, dtype=float)) for p in parts]),
    elements=lambda v: np.asarray(v, dtype=float).tolist(),
    eye=np.eye,
    zeros=lambda r, c=1: np.zeros((r, c)) if c != 1 else np.zeros(r),
    block=lambda rows: np.block(rows),
    mtimes=lambda a, b: a @ b,
    dense=lambda a, x: a @ x,
    T=lambda a: a.T,
    solve=np.linalg.solve,
    sqrt=np.sqrt,
    abs=np.abs,
    diag=np.diag,
    where=_np_where,
    both=lambda a, b: bool(a) and bool(b),
    fmin=min,
    fmax=max,
    clip=np.clip,
    reshape=lambda v, r, c: np.reshape(v, (r, c), order="F"),
    flat=lambda m: np.reshape(m, -1, order="F"),
    norm=np.linalg.norm,
    mat=lambda rows: np.array(rows, dtype=float),
    flag=lambda b: np.asarray(b, dtype=float),
    ewhere=np.where,
    vmax=lambda v: float(np.max(v)),
    vmin=lambda v: float(np.min(v)),
    pick=lambda table, index: table[int(round(float(index)))],
    emax=np.maximum,
    settled=lambda blocked: not np.any(blocked),
)


def casadi_arrays(ca) -> SimpleNamespace:
    """The array operations of the module docstring on casadi SX symbols.

    Parameters
    ----------
    ca : module
        casadi.
    """
    from ..dynamics.build import dense_product
    from ..dynamics.equations import casadi_ops

    return SimpleNamespace(
        scalar=casadi_ops(ca),
        vec=lambda items: ca.vertcat(*items),
        cat=lambda *parts: ca.vertcat(*parts),
        elements=lambda v: [v[i] for i in range(v.shape[0])],
        eye=lambda n: ca.SX.eye(n),
        zeros=lambda r, c=1: ca.SX.zeros(r, c),
        block=lambda rows: ca.blockcat(rows),
        mtimes=ca.mtimes,
        dense=lambda a, x: dense_product(ca, a, x),
        T=lambda a: a.T,
        solve=ca.solve,
        sqrt=ca.sqrt,
        abs=ca.fabs,
        diag=ca.diag,
        where=ca.if_else,
        both=ca.logic_and,
        fmin=ca.fmin,
        fmax=ca.fmax,
        clip=lambda v, lo, hi: ca.fmin(ca.fmax(v, lo), hi),
        reshape=ca.reshape,
        flat=lambda m: ca.reshape(m, -1, 1),
        norm=ca.norm_2,
        mat=lambda rows: ca.vertcat(*[ca.horzcat(*r) for r in rows]),
        flag=lambda b: b,
        ewhere=ca.if_else,
        vmax=ca.mmax,
        vmin=ca.mmin,
        pick=lambda table, index: sum(ca.if_else(index == m, entry, 0 * entry) for m, entry in enumerate(table)),
        emax=ca.fmax,
        settled=lambda blocked: False,
    )
