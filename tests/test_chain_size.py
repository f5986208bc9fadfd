"""The compiled closed loop's controller/hardware chain (``flexsat_chain``, :class:`flexsat.dynamics.loop.CompiledLoop`)
grows about linearly with the model: its data-matrix products are calls of the never-inlined ``flow_product``
(:func:`flexsat.dynamics.build.dense_product`, the matrix passed as a pointer), not n^2 scalar multiply-adds
written into the chain. (At 200 modes the default run's chain was 339k lines of C, the recorded energy's
nu' M nu written out, and gcc ran for minutes at 6.5 GB.)"""

import casadi as ca
import numpy as np
import pytest
from flexsat.controllers import laws

from flexsat.cli.main import main
from flexsat.dynamics.loop import CompiledLoop
from flexsat.hardware.arrays import NUMPY, casadi_arrays

#: (modes, m_t, n_t): two sizes of the default scenario, the second with twice the modes.
SIZES = ((24, 11, 7), (48, 15, 11))


def _work(function) -> int:
    """The Function's instructions that compute (not the reads of its inputs' elements, which a call of
    ``flow_product`` on a whole input takes as one pointer)."""
    return sum(function.instruction_id(k) not in (ca.OP_INPUT, ca.OP_OUTPUT) for k in range(function.n_instructions()))


def _chain(monkeypatch, tmp_path, modes, mt, nt, extra=""):
    """The ``flexsat_chain`` of the default scenario plus the TOML ``extra`` at ``modes`` (captured before any
    compiling) and the loop."""
    seen = []

    def capture(self, compiler):
        seen.append(self)
        return False

    monkeypatch.setattr(CompiledLoop, "_load", lambda self: None)
    monkeypatch.setattr(CompiledLoop, "_build", capture)
    path = tmp_path / f"m{modes}.toml"
    path.write_text(f"[model]\nmodes = {modes}\nmt = {mt}\nnt = {nt}\n"
                    "[simulation]\nt_final = 0.3\ncompile = 'always'\n" + extra)
    main(["simulate", str(path), "--out", str(tmp_path / f"out{modes}")])
    assert seen, "the default scenario did not build a compiled loop"
    loop = seen[0]
    return loop.function(ca).find_function("flexsat_chain"), loop


#: The scenarios (TOML added to the default's) and the chain's computing instructions at 24 and 48 modes with the
#: n^2 products written out: the default LQG's recorded energy nu' M nu (M the truth's (6 + N)^2 mass matrix),
#: the full-state LQR's modal map (N x N) on the truth's modes and rates besides.
SCENARIOS = {
    "lqg": "",  # 2,772 -> 7,428 before; 1,003 -> 1,651 with the products calls
    "lqr-truth-modes": "[controller]\nmodal_feedback = 'truth'\n",  # 3,050 -> 10,200 before
    "mpc": "[controller]\ntype = 'mpc'\nhorizon = 40\nsolver = 'daqp'\n",
}


#: casadi before 3.8 inlines a never-inlined call inside an SX graph (:func:`flexsat.dynamics.build.dense_product`):
#: the products are then written out, n^2, by design of that casadi (the README's "Large models" says so).
OLD_CASADI = tuple(int(p) for p in ca.__version__.split(".")[:2]) < (3, 8)


@pytest.mark.skipif(OLD_CASADI, reason=f"casadi {ca.__version__} < 3.8 inlines the dense products (unrolled, n^2)")
@pytest.mark.parametrize("scenario", sorted(SCENARIOS))
def test_chain_grows_linearly_with_the_modes(monkeypatch, tmp_path, capsys, scenario):
    """24 -> 48 modes (the plant state 1.8 times as long) multiplies the chain's computing instructions by at most
    about that: an n^2 product written out multiplies them by ~3 (the numbers in :data:`SCENARIOS`)."""
    small, loop_s = _chain(monkeypatch, tmp_path, *SIZES[0], SCENARIOS[scenario])
    large, loop_l = _chain(monkeypatch, tmp_path, *SIZES[1], SCENARIOS[scenario])
    ratio = loop_l.ns / loop_s.ns  # the plant state's growth: a chain linear in it grows at most by this
    assert _work(large) < 1.1 * ratio * _work(small), (_work(small), _work(large))


def test_the_modal_map_law_on_numpy_equals_the_law_on_casadi():
    """:func:`flexsat.controllers.laws.mapped_modes` (the full-state LQR's truth modes in the design's) is
    M eta and M eta' on both backends, the compiled one through the dense product's call."""
    rng = np.random.default_rng(4)
    mapping, eta, rate = rng.normal(size=(5, 7)), rng.normal(size=7), rng.normal(size=7)
    sm, se, sr = ca.SX.sym("m", 5, 7), ca.SX.sym("e", 7), ca.SX.sym("r", 7)
    f = ca.Function("f", [sm, se, sr], list(laws.mapped_modes(casadi_arrays(ca), sm, se, sr)))
    got = [np.asarray(v).ravel() for v in f(mapping, eta, rate)]
    expected = laws.mapped_modes(NUMPY, mapping, eta, rate)
    np.testing.assert_array_equal(expected[0], mapping @ eta)
    for g, e in zip(got, expected, strict=True):
        np.testing.assert_allclose(g, e, rtol=1e-14, atol=1e-14)
