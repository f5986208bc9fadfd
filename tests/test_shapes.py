"""Analytical mode shapes W_i(x, y), Eq. (21)."""

import numpy as np
import pytest


def test_shape_satisfies_clamped_root(modes_11x7):
    shape = modes_11x7.shape(0)
    y = np.linspace(-1, 1, 7)
    assert np.abs(shape(0 * y, y)).max() < 1e-14
    h = 1e-6
    assert np.abs(shape(h + 0 * y, y)).max() < 1e-9  # zero slope: W ~ x^2 near the root


def test_symmetric_mode_mirrors_antisymmetric_mode_flips(modes_11x7):
    x = np.linspace(0, 8, 9)
    y = np.full_like(x, 0.3)
    s, a = modes_11x7.shape(0), modes_11x7.shape(1)  # S(1,1), AS(1,1)
    assert np.allclose(s(x, y, "right"), s(-x, y, "left"))
    assert np.allclose(a(x, y, "right"), -a(-x, y, "left"))


def test_expression_evaluates_to_the_callable(modes_11x7):
    shape = modes_11x7.shape(5)  # S(1,2)
    text = shape.expression("right", digits=15)
    assert text.startswith("W1(x, y) = ")
    x = np.linspace(0, 8, 5)
    y = np.linspace(-1, 1, 5)
    value = eval(text.split("=", 1)[1], {"xi": x / 8.0, "eta": y / 1.0})
    assert np.allclose(value, shape(x, y), rtol=1e-7, atol=1e-10)


def test_total_displacement_includes_rigid_motion(modes_11x7):
    shape = modes_11x7.shape(1)  # AS(1,1): theta_y
    ty = shape.rigid[4]
    assert shape.displacement(0.0, 0.0, "right") == pytest.approx(-1.0 * ty)


def test_off_panel_point_is_an_error(modes_11x7):
    with pytest.raises(ValueError, match="x"):
        modes_11x7.shape(0)(np.array([9.0]), np.array([0.0]))
    with pytest.raises(ValueError, match="panel"):
        modes_11x7.shape(0)(0.0, 0.0, panel="middle")
    with pytest.raises(ValueError, match="mode"):
        modes_11x7.shape(10_000)
