"""Parameter studies of Sect. 3.3 against the events the paper reports."""

import numpy as np
import pytest

from flexsat.structure.convergence import convergence_study
from flexsat.structure.sweep import cube_hub_mass, sweep


def test_cube_hub_of_table2():
    assert cube_hub_mass(100.0, 1.0) == pytest.approx(150.0)


@pytest.fixture(scope="module")
def inertia_sweep(table2):
    return sweep(table2, "hub-inertia", np.geomspace(1.0, 200.0, 90), count=8, mt=9, nt=5,
                 scale_hub_mass=True)


def _events(result, a, b):
    return [e for e in result.events if set(e.curves) == {a, b}]


def test_sect33_AS21_S12_exchange_order_near_10_and_54_kg_m2(inertia_sweep):
    """'When 0 < J_R <= 10 ... AS(2,1) and S(1,2); when J_R is in 10-53 ... S(1,2) and AS(2,1) ...
    again when J_R ~ 54 kg m^2' (Sect. 3.3, Fig. 12)."""
    ev = sorted(e.value for e in _events(inertia_sweep, "AS(2,1)", "S(1,2)"))
    assert len(ev) == 2
    assert 9.0 < ev[0] < 11.5 and 52.0 < ev[1] < 56.0


def test_sect33_AS12_meets_S21_and_AS21(inertia_sweep):
    """Fig. 12, areas No. 1 and No. 4: AS(1,2) with S(2,1), and AS(1,2) with AS(2,1)."""
    assert _events(inertia_sweep, "AS(1,2)", "S(2,1)")
    assert _events(inertia_sweep, "AS(1,2)", "AS(2,1)")


def test_sect33_AS12_independent_of_hub_inertia(inertia_sweep):
    i = inertia_sweep.labels.index("AS(1,2)")
    f = inertia_sweep.frequency_hz[:, i]
    assert np.ptp(f) < 1e-9 * f.mean()


def test_sect33_attitude_modes_fall_towards_translation_modes(inertia_sweep):
    """AS(m,1) frequencies decrease with J_R and stay above S(m,1) (conclusion 1)."""
    lab = inertia_sweep.labels
    for m in (1, 2):
        a = inertia_sweep.frequency_hz[:, lab.index(f"AS({m},1)")]
        s = inertia_sweep.frequency_hz[:, lab.index(f"S({m},1)")]
        assert np.all(np.diff(a) < 0) and np.all(a > s)


def test_sect33_fig13_S31_AS31_replace_22_modes_near_5_5_m(table2):
    """'AS(2,2) and S(2,2) ... are the 7th and 8th modes when L < 5.5 m and then are displaced by
    S(3,1) and AS(3,1) when L exceeds 5.5 m' (Fig. 13b, J_R = 100 kg m^2)."""
    r = sweep(table2, "length", np.linspace(4.5, 6.5, 41), count=8, mt=9, nt=5)
    ev = [e.value for e in r.events if {"S(3,1)", "AS(3,1)"} & set(e.curves)
          and {"S(2,2)", "AS(2,2)"} & set(e.curves)]
    assert ev and all(5.2 < v < 5.8 for v in ev)


def test_sweep_rejects_bad_values(table2):
    with pytest.raises(ValueError, match="values"):
        sweep(table2, "length", [4.0, 3.0, 5.0])
    with pytest.raises(ValueError, match="parameter"):
        sweep(table2, "mass", [1.0, 2.0])


def test_figs7_8_relative_tolerance_small_at_paper_truncation(table2):
    """Sect. 3.1: Rt of the 2nd frequency < 1 % already at m_t = n_t = 3, and all small at (11, 7)."""
    r = convergence_study(table2, orders=(2, 8), mt_values=(3, 11), nt_values=(3, 7))
    assert abs(r.tolerance_percent[0, 0, 0]) < 1.0
    assert np.all(np.abs(r.tolerance_percent[:, 1, 1]) < 0.05)
    assert np.all(r.tolerance_percent >= -1e-9)  # Ritz values approach the reference from above


def test_sect33_fig13c_second_replacement_near_30_8_m(table2):
    """'Similar mode replacement happens again near L = 30.8 m' (Fig. 13c)."""
    r = sweep(table2, "length", np.linspace(29.0, 32.0, 16), count=8, mt=9, nt=5)
    assert r.events and all(abs(e.value - 30.8) < 0.3 for e in r.events)
    assert any({"S(1,2)", "S(4,1)"} == set(e.curves) for e in r.events)  # a width mode leaves the first 8


def test_single_wing_sweep_has_mt_nt_modes_and_a_heavy_hub_gives_the_cantilever(table2):
    """A single wing has m_t n_t modes (one block of Eq. 21 per panel), so a sweep may track all of them and
    no more; as the hub grows heavy (a solid cube's mass with its inertia) the root becomes a clamp and the
    frequencies tend to the hub-fixed panel's (Table 6's cantilever, solved independently)."""
    from flexsat.structure.cantilever import solve_cantilever_modes

    wing = table2.replace(panels="right")
    every = sweep(wing, "length", np.linspace(6.0, 8.0, 3), count=8, mt=4, nt=2)
    assert every.sorted_hz.shape == (3, 8)
    with pytest.raises(ValueError, match=r"count=9: the truncation \(4, 2\) with one panel has only 8 modes"):
        sweep(wing, "length", np.linspace(6.0, 8.0, 3), count=9, mt=4, nt=2)
    heavy = sweep(wing, "hub-inertia", np.geomspace(1e2, 1e8, 4), count=4, mt=4, nt=2, scale_hub_mass=True)
    clamped = solve_cantilever_modes(wing, 4, 2).frequency_hz[:4]
    assert np.allclose(heavy.sorted_hz[-1], clamped, rtol=1e-5)
    assert not np.allclose(heavy.sorted_hz[0], clamped, rtol=1e-2)  # a light hub is no clamp
