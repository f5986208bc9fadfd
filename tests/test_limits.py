"""The model's limits are rules (``flexsat.common.params.LIMITS``), checked before any solve, each tested
on both sides (issue: a fresh install that works today and next year)."""

from __future__ import annotations

import numpy as np
import pytest

from flexsat import ModelSpec, Spacecraft, solve_cantilever_modes, solve_global_modes
from flexsat.common.params import LIMITS, ParameterError, check_truncation, max_aspect_ratio

TABLE2 = Spacecraft.table2()


def _panel(ratio: float, width: float = 2.0) -> Spacecraft:
    return TABLE2.replace(panel_length=ratio * width, panel_width=width)


@pytest.mark.parametrize("name", ["mt", "nt"])
def test_terms_limit_both_sides(name):
    lo, hi = LIMITS["terms"]
    for value in (lo, hi):
        check_truncation(**{"mt": 3, "nt": 3, name: value})
    for value in (lo - 1, hi + 1, 2.0, True):
        with pytest.raises(ParameterError, match=f"^{name} = "):
            check_truncation(**{"mt": 3, "nt": 3, name: value})


def test_terms_at_the_limit_solve():
    """m_t = 40 (the upper limit) with one width polynomial: a finite, positive spectrum."""
    modes = solve_global_modes(TABLE2, LIMITS["terms"][1], 1)
    assert np.all(np.isfinite(modes.omega)) and modes.omega[0] > 0


def test_modes_limit_both_sides():
    lo, hi = LIMITS["modes"]
    assert ModelSpec(modes=hi).modes == hi and ModelSpec(modes=lo).modes == lo
    for value in (lo - 1, hi + 1):
        with pytest.raises(ParameterError, match="^modes = "):
            ModelSpec(modes=value)


@pytest.mark.parametrize("nt", [1, 2, 3, 7, 13])
def test_aspect_ratio_inside_the_limit_is_resolved_to_1e_6_by_both_solvers(nt):
    """Just inside the stated limit the symmetry blocks and one dense eigh agree to 1e-6 (the
    limit's own definition: about half the ratio where they stop agreeing)."""
    sc = _panel(0.99 * max_aspect_ratio(nt))
    block = solve_global_modes(sc, 11, nt, method="block").omega[:6]
    dense = solve_global_modes(sc, 11, nt, method="dense").omega[:6]
    assert np.max(np.abs(block - dense) / dense) < 1e-6


@pytest.mark.parametrize("nt", [1, 2, 3, 7, 13])
def test_aspect_ratio_beyond_the_limit_is_refused_before_any_solve(nt, monkeypatch):
    import flexsat.structure.modes

    def no_solve(*args, **kwargs):
        raise AssertionError("assembled a refused spacecraft")

    monkeypatch.setattr(flexsat.structure.modes, "system_matrices", no_solve)
    with pytest.raises(ParameterError, match=r"^panel_length = .*aspect ratio L/2b = .* must be in"):
        solve_global_modes(_panel(1.01 * max_aspect_ratio(nt)), 11, nt)
    with pytest.raises(ParameterError, match="aspect ratio"):
        solve_cantilever_modes(_panel(1.01 * max_aspect_ratio(nt)), 11, nt)


def test_minimum_aspect_ratio_both_sides():
    lo = LIMITS["aspect_ratio_min"]
    modes = solve_global_modes(_panel(1.01 * lo), 11, 7)
    assert np.all(np.isfinite(modes.omega)) and modes.omega[0] > 0
    with pytest.raises(ParameterError, match="aspect ratio"):
        solve_global_modes(_panel(0.99 * lo), 11, 7)


def test_the_left_panel_is_checked_by_its_own_key():
    limit = max_aspect_ratio(7)
    sc = TABLE2.replace(panel_length_left=1.01 * limit * 2.0)
    with pytest.raises(ParameterError, match="^panel_length_left = "):
        solve_global_modes(sc, 11, 7)


def test_the_refusal_names_the_width_polynomials_that_resolve_it():
    with pytest.raises(ParameterError, match="n_t = 2 resolves it"):
        solve_global_modes(_panel(1000.0, width=0.1), 11, 7)


def test_the_paper_range_is_inside_the_limits():
    """Sect. 3.3 studies L = 1 to 32 m on 2b = 2 m at (11, 7): all inside the rule."""
    assert max_aspect_ratio(7) > 32.0 / 2.0 and LIMITS["aspect_ratio_min"] < 1.0 / 2.0
