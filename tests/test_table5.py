"""Mode numbers and coupled rigid motions: Table 5 (L = 8 m), Table 6 and the Sect. 3.2 rule."""

import numpy as np

from flexsat import solve_cantilever_modes

from .conftest import read_table


def test_table5_L8_labels_and_coupled_motion(modes_11x7):
    for row, lab in zip(read_table("table5_L8.csv"), modes_11x7.labels[:8], strict=True):
        assert lab.name == row["label"]
        expected = () if row["coupled"] == "-" else (row["coupled"],)
        assert lab.coupled == expected, (lab.name, lab.coupled)


def test_sect32_rule_n_odd_S_z_AS_theta_y_n_even_S_theta_x_AS_none(modes_11x7):
    """Conclusion (1): the coupling follows from symmetry and the parity of n, for every mode."""
    for lab in modes_11x7.labels:
        if lab.n % 2:
            assert lab.coupled == (("z",) if lab.symmetry == "S" else ("theta_y",)), lab
        else:
            assert lab.coupled == (("theta_x",) if lab.symmetry == "S" else ()), lab


def test_table6_global_frequencies_by_mode_number(modes_11x7):
    by_label = {lab.name: f for lab, f in zip(modes_11x7.labels, modes_11x7.frequency_hz, strict=True)}
    for row in read_table("table6_L8.csv"):
        m, n = row["m"], row["n"]
        assert f"{by_label[f'S({m},{n})']:.3f}" == row["symmetric"]
        assert f"{by_label[f'AS({m},{n})']:.3f}" == row["antisymmetric"]


def test_table6_AS12_equals_cantilever_12(table2, modes_11x7):
    """AS(1,2) couples with no rigid motion, so it is the hub-fixed panel's (1,2) mode."""
    cant = solve_cantilever_modes(table2, 11, 7)
    i = [lab.name for lab in modes_11x7.labels].index("AS(1,2)")
    assert np.isclose(modes_11x7.frequency_hz[i], cant.frequency_of(1, 2), rtol=1e-10)


def test_table6_coupled_modes_lie_above_their_cantilever_mode(table2, modes_11x7):
    cant = solve_cantilever_modes(table2, 11, 7)
    for lab, f in zip(modes_11x7.labels[:8], modes_11x7.frequency_hz[:8], strict=True):
        if lab.coupled:
            assert f > cant.frequency_of(lab.m, lab.n) * (1 + 1e-6), lab.name


def test_symmetric_spacecraft_every_mode_exactly_S_or_AS(table2):
    """Dense path (no symmetry assumed): the mirror symmetry shows in every eigenvector."""
    from flexsat import solve_global_modes

    dense = solve_global_modes(table2, 9, 5, method="dense")
    share = np.array([lab.symmetric_share for lab in dense.labels])
    assert np.all(np.minimum(share, 1 - share) < 1e-9)
