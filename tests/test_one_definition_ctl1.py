"""Issue 36, "a controller is written once": each controller's law is one function on an array namespace
(controllers/laws.py, on flexsat.hardware.arrays' NUMPY or casadi_arrays), called by the controller's numpy
``__call__`` (the Python loop) and by its compiled stage's ``symbolic`` (the compiled loop): no second copy of the
formula in either, and the law on numpy equals the law on casadi evaluated numerically."""

from __future__ import annotations

import ast
import inspect
import textwrap

import casadi as ca
import numpy as np
import pytest
from flexsat.controllers import laws, stages
from flexsat.controllers.pd import RigidPD

from flexsat.hardware.arrays import NUMPY, casadi_arrays


def _calls(function) -> set[str]:
    """The names a function calls (``f(..)`` and ``x.f(..)``)."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(function)))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            f = node.func
            out.add(f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else "")
    return out


def _products(function) -> int:
    """The matrix products a function writes itself (``a @ b``, ``mtimes``, ``dense_product``)."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(function)))
    matmul = sum(isinstance(n, ast.BinOp) and isinstance(n.op, ast.MatMult) for n in ast.walk(tree))
    return matmul + len(_calls(function) & {"mtimes", "dense_product", "dense"})


def _on_casadi(law, *arrays):
    """``law`` built on casadi symbols of the shapes of ``arrays`` and evaluated at them (casadi's numbers)."""
    symbols = [ca.SX.sym(f"a{i}", *(a.shape if a.ndim == 2 else (a.size, 1))) for i, a in enumerate(arrays)]
    out = law(casadi_arrays(ca), *symbols)
    outs = list(out) if isinstance(out, tuple) else [out]
    f = ca.Function("law", symbols, outs)
    return [np.asarray(v).ravel() for v in f(*arrays)] if len(outs) > 1 else np.asarray(f(*arrays)).ravel()


def test_the_pd_law_is_one_function_called_by_the_python_call_and_the_compiled_stage():
    assert "pd_feedback" in _calls(RigidPD.__call__)
    assert "pd_feedback" in _calls(stages.PDStage.symbolic)
    # neither writes a product of its own: the gains act only inside the law
    assert _products(RigidPD.__call__) == 0
    assert _products(stages.PDStage.symbolic) == 0


@pytest.mark.parametrize("seed", range(5))
def test_the_pd_law_on_numpy_equals_the_law_on_casadi(seed):
    rng = np.random.default_rng(seed)
    kp, kd = rng.normal(size=(3, 3)) * 100, rng.normal(size=(3, 3)) * 300
    e, de = rng.normal(size=3) * 0.1, rng.normal(size=3) * 0.01
    np.testing.assert_allclose(laws.pd_feedback(NUMPY, kp, kd, e, de), _on_casadi(laws.pd_feedback, kp, kd, e, de),
                               rtol=1e-15, atol=1e-15 * np.abs(kp).max())
    # and it is the PD's law: -(I wn^2 e + I 2 zeta wn (omega - omega_ref))
    inertia, wn, z = np.diag([3e3, 4e3, 5e3]), 0.2, 0.7
    np.testing.assert_allclose(laws.pd_feedback(NUMPY, inertia * wn**2, inertia * (2 * z * wn), e, de),
                               -inertia @ (wn**2 * e + 2 * z * wn * de), rtol=1e-14)
