"""Characteristic orthogonal polynomials, Eqs. (22)-(25) and Table 1."""

import numpy as np
import pytest
from numpy.polynomial import legendre

from flexsat.structure.polynomials import length_polynomials, width_polynomials


@pytest.mark.parametrize("make,scale", [(length_polynomials, 8.0), (width_polynomials, 1.0),
                                        (length_polynomials, 0.7), (width_polynomials, 2.5)])
def test_eq25_orthonormal_to_machine_precision_for_20_terms(make, scale):
    poly = make(20, scale)
    x, w = poly.quadrature(extra=10)
    v = poly.values(x, derivatives=0)[0]
    gram = (v * w) @ v.T
    assert np.abs(gram - np.eye(20)).max() < 1e-12


def test_table1_length_members_clamped_at_root():
    poly = length_polynomials(20, 8.0)
    v = poly.values(np.array([0.0]), derivatives=2)
    assert np.abs(v[0]).max() < 1e-14 and np.abs(v[1]).max() < 1e-14
    # and they are not trivially zero elsewhere
    assert np.all(np.abs(poly.values(np.array([8.0]), derivatives=0)[0]) > 1e-3)


def test_bhat_first_member_is_static_cantilever_deflection_free_at_tip():
    """psi_1 = s^2 (6 - 4 s + s^2): w''(L) = w'''(L) = 0 (free tip, Bhat 1985)."""
    poly = length_polynomials(1, 8.0)
    first = poly.first
    assert abs(first.deriv(2)(1.0)) < 1e-14 and abs(first.deriv(3)(1.0)) < 1e-14


def test_free_free_width_members_are_normalised_legendre():
    """With psi_1 = 1 on a symmetric interval the recurrence yields Legendre polynomials."""
    b = 1.3
    poly = width_polynomials(12, b)
    y = np.linspace(-b, b, 17)
    v = poly.values(y, derivatives=0)[0]
    for k in range(12):
        expected = legendre.legval(y / b, [0] * k + [1]) * np.sqrt((2 * k + 1) / (2 * b))
        assert np.allclose(v[k], expected, atol=1e-12)


def test_derivatives_match_finite_differences():
    poly = length_polynomials(10, 8.0)
    x = np.linspace(0.5, 7.5, 9)
    h = 1e-5
    v = poly.values(x, derivatives=2)
    vp = poly.values(x + h, derivatives=2)
    vm = poly.values(x - h, derivatives=2)
    assert np.allclose(v[1], (vp[0] - vm[0]) / (2 * h), rtol=1e-6, atol=1e-9)
    assert np.allclose(v[2], (vp[1] - vm[1]) / (2 * h), rtol=1e-6, atol=1e-9)


def test_power_series_equals_recurrence():
    poly = length_polynomials(12, 8.0)
    s = np.linspace(0, 1, 11)
    series = poly.power_series()
    v = poly.values(8.0 * s, derivatives=0)[0]
    for k in range(12):
        assert np.allclose(series[k](s), v[k], atol=1e-9)


@pytest.mark.parametrize("count", [0, -1, 2.5])
def test_bad_count_is_a_clear_error(count):
    with pytest.raises(ValueError, match="count"):
        length_polynomials(count, 8.0)
