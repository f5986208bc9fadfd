"""No literal state offsets outside the layouts (issue 36): an offset into a state, a rates vector or a
compiled stage's memory is taken from :mod:`flexsat.common.layout` by name (python-control's
``find_state`` style), not written as ``x[nd + 6:]`` or ``memory[49: 49 + 4 * d]``.

The checker walks the AST of every module of the package (``flexsat/`` and ``controllers/``) except
the layout module itself and flags a line when one of its slices (a subscript's ``a:b``, also the
ranges of ``np.r_[...]`` and a ``slice(a, b)`` written out) has a bound that is

- **R1** arithmetic that combines an integer literal with a *state size*: the literal a summand next
  to a state size (``nd + 3``, ``6 + nm``, ``n + 1 + 3 * (d + 1)``, ``self.n_memory - 3``) or a factor
  of one (``3 * d``, ``2 * nd``);
- **R2** a non-zero integer literal while the slice's other bound holds a state size (``x[6:nd]``,
  ``tip[:, 3:nd]``);
- **R3** a non-zero integer literal in a slice of a compiled stage's ``memory`` (``memory[43:46]``).

A *state size* is a name (or an attribute) among :data:`STATE_SIZES`: the state counts (n, nd, nm,
n_design, ...), the delay d and the wheel ``count``. Honest slices are not flagged: ``[:3]`` of a
3-vector or ``u[3:6]`` of [T, F] (no state size), ``shape[0]``, differences ``a[1:] - a[:-1]``, the
blocks of a stacked horizon ``k * n:(k + 1) * n`` (the literal belongs to the counter, not to a size),
chunks ``lo: lo + 256``.

What is left is in :data:`ALLOWED` (flagged lines per module); it may only shrink: a module with
fewer flagged lines than allowed fails too, until its entry is lowered (or removed).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: The layout modules, where the offsets are defined.
LAYOUT_MODULES = ("flexsat/common/layout.py",)

#: Names (or attribute names) that stand for a state's size or a block count of one.
STATE_SIZES = frozenset({"n", "nd", "nm", "nc", "nt", "nx", "nh", "npri", "n_design", "n_modes", "n_dof",
                         "n_states", "d", "delay", "count", "n_memory", "nf"})

#: Names of the compiled stages' memory vectors (R3).
MEMORY_NAMES = frozenset({"memory"})

#: The literal state offsets left, flagged lines per module (before issue 36: 65 lines in 12 modules; none now).
ALLOWED: dict[str, int] = {}


def _is_int(node) -> bool:
    return isinstance(node, ast.Constant) and type(node.value) is int


def _mentions_size(node) -> bool:
    """Whether the expression holds a state size (a name or an attribute in STATE_SIZES)."""
    for sub in ast.walk(node):
        if isinstance(sub, ast.Name) and sub.id in STATE_SIZES:
            return True
        if isinstance(sub, ast.Attribute) and sub.attr in STATE_SIZES:
            return True
    return False


def _is_size(node) -> bool:
    return (isinstance(node, ast.Name) and node.id in STATE_SIZES) or (
        isinstance(node, ast.Attribute) and node.attr in STATE_SIZES)


def _terms(node) -> list:
    """The summands of an expression (a - b gives a and b)."""
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Add | ast.Sub):
        return _terms(node.left) + _terms(node.right)
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        return _terms(node.operand)
    return [node]


def _factors(node) -> list:
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Mult):
        return _factors(node.left) + _factors(node.right)
    return [node]


def _r1(bound) -> bool:
    """R1: an integer literal as a summand next to a state size, or as a factor of one."""
    if not isinstance(bound, ast.BinOp):
        return False
    terms = _terms(bound)
    sized = any(_is_size(t) for t in terms)
    literal = any(any(_is_int(f) for f in _factors(t)) for t in terms)
    scaled = any(any(_is_int(f) for f in _factors(t)) and any(_mentions_size(f) for f in _factors(t)) for t in terms)
    return (sized and literal) or scaled


def _literal(bound) -> bool:
    """A non-zero integer literal (-3 included)."""
    if isinstance(bound, ast.UnaryOp) and isinstance(bound.op, ast.USub):
        bound = bound.operand
    return _is_int(bound) and bound.value != 0


def flagged_slice(sl: ast.Slice, target=None) -> bool:
    """Whether a slice is a literal state offset (R1, R2, R3 of the module docstring).

    Parameters
    ----------
    sl : ast.Slice
    target : ast.expr, optional
        What is subscripted (for R3).
    """
    bounds = [b for b in (sl.lower, sl.upper) if b is not None]
    if any(_r1(b) for b in bounds):
        return True
    if len(bounds) == 2 and any(_literal(b) for b in bounds) and any(_mentions_size(b) for b in bounds):
        return True
    return isinstance(target, ast.Name) and target.id in MEMORY_NAMES and any(_literal(b) for b in bounds)


def flagged_lines(source: str) -> list[int]:
    """The lines of ``source`` with a literal state offset (sorted, each once).

    Parameters
    ----------
    source : str
        A module's text.
    """
    lines = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "slice" \
                and len(node.args) == 2 and not node.keywords:  # slice(a, b) written out
            if flagged_slice(ast.Slice(lower=node.args[0], upper=node.args[1])):
                lines.add(node.lineno)
        if isinstance(node, ast.Subscript):
            parts = node.slice.elts if isinstance(node.slice, ast.Tuple) else [node.slice]
            for part in parts:
                if isinstance(part, ast.Slice) and flagged_slice(part, node.value):
                    lines.add(part.lineno)
    return sorted(lines)


def _modules() -> dict[str, Path]:
    paths = [p for pkg in ("flexsat", "controllers") for p in sorted((ROOT / pkg).rglob("*.py"))]
    return {p.relative_to(ROOT).as_posix(): p for p in paths if p.relative_to(ROOT).as_posix() not in LAYOUT_MODULES}


def _found() -> dict[str, list[int]]:
    out = {}
    for name, path in _modules().items():
        hits = flagged_lines(path.read_text())
        if hits:
            out[name] = hits
    return out


@pytest.mark.parametrize("snippet", [
    "estimates, truths = memory[49: 49 + 4 * d], memory[49 + 4 * d: 49 + 8 * d]",
    "modal_rate(model, x[6:nd], x[nd + 6:])",
    "self.u[6 : 6 + self.wheels.count] = self.motor",
    "pick = np.r_[0:3, 3 : 3 + n_design, nd : nd + 3, nd + 3 : nd + 3 + n_design]",
    "q[3 + nm : 6 + nm] = weights.rate_weight",
    "hist = memory[n + 1: n + 1 + 3 * (d + 1)]",
    "gamma[n + 3 * d :] = np.eye(3)",
    "tip[:, 3:nd] = model.tip_matrix",
    "lay_rate = slice(3 + dm.n_modes, 6 + dm.n_modes)",
    "q, bias = memory[0:4], memory[4:7]",
    "t_prev = memory[self.n_memory - 3:]",
])
def test_the_checker_flags_a_literal_state_offset(snippet):
    assert flagged_lines(snippet) == [1]


@pytest.mark.parametrize("snippet", [
    "torque, force = u[:3], u[3:6]",
    "rate = np.diff(x, axis=0)[1:] - x[:-1]",
    "rows = matrix.shape[0]",
    "su[k * n : (k + 1) * n, j * m : (j + 1) * m] = block",
    "ok = resting[lo: lo + 256].all()",
    "x_hat = memory[0:n]",
    "y = x[lay.modal_rate]",
    "tail = couplings[i + 1 :]",
    "text = text[: named.end() - 2]",
])
def test_the_checker_passes_an_honest_slice(snippet):
    assert flagged_lines(snippet) == []


def test_literal_state_offsets_only_shrink():
    """Each module has exactly the flagged lines ALLOWED: more is a new literal offset (take it from
    flexsat.common.layout), fewer means lowering its entry."""
    found = _found()
    counts = {name: len(lines) for name, lines in found.items()}
    allowed = {name: c for name, c in ALLOWED.items() if c}
    over = {name: found[name] for name in counts if counts[name] > allowed.get(name, 0)}
    assert not over, f"new literal state offsets (module: lines); use flexsat.common.layout: {over}"
    under = {name: (counts.get(name, 0), c) for name, c in allowed.items() if counts.get(name, 0) < c}
    assert not under, f"fewer literal offsets than ALLOWED (module: (found, allowed)); lower ALLOWED: {under}"


def test_the_layout_modules_exist():
    for name in LAYOUT_MODULES:
        assert (ROOT / name).is_file(), name


# -- the layouts the offsets now come from -------------------------------------------------------------


def test_the_rates_layout_is_the_state_layouts_nu_block():
    from flexsat.dynamics.layout import RatesLayout, StateLayout

    for n in (0, 1, 5):
        state, rates = StateLayout(n), RatesLayout(n)
        nu = list(range(state.size))[state.nu]
        for name in ("velocity", "body_rate", "modal_rate"):
            assert nu[getattr(rates, name)] == list(range(state.size))[getattr(state, name)], (n, name)
        assert rates.size == len(nu)
        q = list(range(state.size))[state.coordinates]
        assert q[rates.modal] == list(range(state.size))[state.modal]


def test_a_memory_layout_names_its_blocks_and_refuses_a_twin():
    from flexsat.dynamics.layout import MemoryLayout

    lay = MemoryLayout([("a", 2), ("b", 0), ("c", 3)])
    assert (lay["a"], lay["b"], lay["c"], lay.size) == (slice(0, 2), slice(2, 2), slice(2, 5), 5)
    assert lay.span("a", "c") == slice(0, 5) and "b" in lay and "d" not in lay
    with pytest.raises(KeyError, match="'d': not in this layout; the blocks are a, b, c"):
        lay["d"]
    with pytest.raises(ValueError, match="'a' appears twice"):
        MemoryLayout([("a", 1), ("a", 2)])


def test_the_design_states_are_picked_out_of_the_truths_by_name():
    """AttitudeLayout.indices gives what robustness.py wrote as np.r_[0:3, 3:3 + n_d, nd:nd + 3, ...]."""
    import numpy as np

    from flexsat.dynamics.layout import AttitudeLayout

    for n, n_design in ((4, 2), (3, 3), (5, 0)):
        nd = 3 + n
        old = np.r_[0:3, 3 : 3 + n_design, nd : nd + 3, nd + 3 : nd + 3 + n_design]
        assert AttitudeLayout(n).indices(AttitudeLayout(n_design)) == old.tolist()
    with pytest.raises(ValueError, match="'eta_3': not in this layout"):
        AttitudeLayout(2).indices(AttitudeLayout(3))


def test_the_observer_memory_is_the_stage_memory():
    """The blocks of the LQR/MPC stages' memory add up to the sizes they had as literals
    (n + 1 + 6 (d + 1) [+ 3 integral] [+ n_f] [+ 3 last torque])."""
    from flexsat.controllers.stages import _observer_memory

    for n, d, integral, nf, last in ((8, 0, False, 0, False), (30, 2, True, 6, False), (30, 3, False, 0, True)):
        lay = _observer_memory(n, d, integral, nf, last)
        assert lay.size == n + 1 + 6 * (d + 1) + 3 * integral + nf + 3 * last
        assert lay.span("history", "applied") == slice(n + 1, n + 1 + 3 * (d + 1))
        assert lay.span("feedforward", "feedforward_applied") == slice(n + 1 + 3 * (d + 1), n + 1 + 6 * (d + 1))


def test_the_mekf_memory_layout_is_its_initial_memory():
    """The MEKF stage's named blocks cover its memory0 (49 + 8 d values) in order."""
    import numpy as np

    from flexsat.dynamics.layout import MemoryLayout

    for d in (0, 3):
        lay = MemoryLayout([("quaternion", 4), ("bias", 3), ("covariance", 36), ("last_gyro", 3), ("true_bias", 3),
                            ("estimates", 4 * d), ("truths", 4 * d)])
        assert lay.size == 49 + 8 * d and lay["truths"] == slice(49 + 4 * d, 49 + 8 * d)
        assert np.array_equal(np.arange(lay.size)[lay["covariance"]], np.arange(7, 43))


def test_the_plant_input_layout_puts_the_motor_torques_after_t_and_f():
    """u = [T, F, tau]: the nonlinear plant writes the wheels' motor torques where Equations.inputs says."""
    from flexsat import Spacecraft, reduced_model, solve_global_modes
    from flexsat.dynamics.equations import Equations
    from flexsat.hardware.actuators import ReactionWheels
    from flexsat.hardware.reaction_wheels import ReactionWheelEffector

    model = reduced_model(solve_global_modes(Spacecraft.table2(), 7, 3), 2)
    wheels = ReactionWheelEffector(ReactionWheels())
    eq = Equations(model, [wheels])
    count = len(wheels.input_names())
    assert (eq.inputs["torque"], eq.inputs["force"]) == (slice(0, 3), slice(3, 6))
    assert eq.inputs["reaction_wheels"] == slice(6, 6 + count) and eq.n_inputs == eq.inputs.size == 6 + count
    assert Equations(model, []).inputs.size == 6
