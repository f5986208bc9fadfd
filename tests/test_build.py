"""The compiled libraries' build (flexsat.dynamics.build): the generated dense products rewritten as
column loops, the digest that guards loading."""

import hashlib

import numpy as np
import pytest

from flexsat.dynamics.build import compile_function, digest_path, vectorized, verified
from flexsat.dynamics.stepper import _compiler

ca = pytest.importorskip("casadi")


def _product(n, m=None):
    e, x = ca.SX.sym("e", m or n, n), ca.SX.sym("x", n)
    return ca.Function("flow_product", [e, x], [ca.mtimes(e, x)])


def test_casadis_generated_dense_product_is_rewritten_once(tmp_path):
    """The installed casadi's C for the stepper's product (a dependency, as in the step function, and
    alone) is found and rewritten; a product of another shape or name is left alone."""
    e, x = ca.MX.sym("e", 9, 9), ca.MX.sym("x", 9)
    outer = ca.Function("outer", [e, x], [_product(9)(e, x) + 1.0])
    for fn in (outer, _product(9)):
        gen = ca.CodeGenerator("t.c")
        gen.add(fn)
        gen.generate(str(tmp_path) + "/")
        source = (tmp_path / "t.c").read_text()
        out, count = vectorized(source)
        assert count == 1 and "flexsat.dynamics.build.vectorized" in out
    a, b = ca.SX.sym("a", ca.Sparsity.lower(4)), ca.SX.sym("b", 4)
    gen = ca.CodeGenerator("r.c")
    gen.add(ca.Function("flow_product", [a, b], [ca.mtimes(a, b)]))
    gen.generate(str(tmp_path) + "/")
    assert vectorized((tmp_path / "r.c").read_text())[1] == 0  # a sparse matrix: casadi's code stays


@pytest.mark.skipif(_compiler() is None, reason="no C compiler on this machine")
@pytest.mark.parametrize("shape", [(36, 36), (6, 43), (3, 36), (6, 18), (8, 9), (6, 6), (9, 12)])
def test_the_compiled_column_loop_is_the_product_to_rounding(tmp_path, shape):
    """E x against numpy's for random E of the stepper's shapes (the default model's flow matrix, the
    rigid rows of the forces' linear part, the momentum rows of the flow, the momenta's rate map), the
    few-row products in partial sums with each remainder of columns (3, 0, 2, 1), and a zero E."""
    m, n = shape
    lib = tmp_path / "p.so"
    assert compile_function(ca, _product(n, m), lib, _compiler()) and verified(lib)
    f = ca.external("flow_product", str(lib))
    rng = np.random.default_rng(0)
    e, x = rng.standard_normal((m, n)), rng.standard_normal(n)
    z = np.asarray(f(e, x)).ravel()
    assert np.allclose(z, e @ x, rtol=0, atol=1e-13 * np.abs(e).sum(axis=1).max() * np.abs(x).max())
    assert not np.asarray(f(np.zeros((m, n)), x)).any()


def test_a_cached_library_is_loaded_only_when_its_bytes_hash_to_its_digest(tmp_path):
    """Whole -> True; truncated, or without its digest -> removed, False."""
    lib = tmp_path / "x.so"
    data = bytes(range(256)) * 64
    lib.write_bytes(data)
    digest_path(lib).write_text(hashlib.sha256(data).hexdigest())
    assert verified(lib) and lib.exists()
    lib.write_bytes(data[:1000])  # truncated
    assert not verified(lib) and not lib.exists()
    lib.write_bytes(data)
    digest_path(lib).unlink()
    assert not verified(lib) and not lib.exists()
    assert not verified(tmp_path / "absent.so")
