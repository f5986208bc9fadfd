"""The spacecraft description: Table 2, Eqs. (3)-(4), and clear errors for bad input."""

import math

import pytest

from flexsat import Honeycomb, Spacecraft
from flexsat.structure.spacecraft import PARAMETERS


def test_eq3_eq4_equivalent_plate_of_table2():
    hc = Honeycomb()
    rho_c = 8 * 0.0254e-3 / (3 * 6.35e-3) * 2.8e3
    t = math.sqrt(12 * 0.00985**2 + 12 * 0.00985 * 0.15e-3 + 4 * (0.15e-3) ** 2)
    plate = hc.equivalent_plate()
    assert hc.core_density == pytest.approx(rho_c)
    assert plate.thickness == pytest.approx(t)
    assert plate.youngs_modulus == pytest.approx(2 * 0.15e-3 * 6.89e10 / t)
    assert plate.shear_modulus == pytest.approx(2 * 0.15e-3 * 6.89e10 / (2 * 1.33) / t)
    assert plate.density == pytest.approx((2 * 0.15e-3 * 2.8e3 + 0.0197 * rho_c) / t)
    assert hc.total_height == pytest.approx(0.02)  # Table 2: 2h = 0.02 m


def test_equivalent_plate_keeps_the_sandwich_bending_stiffness():
    """E t^3 / 12 of Eq. (4) equals the face sheets' E_f [(h_c + h_f)^3 - h_c^3] 2/3."""
    hc = Honeycomb()
    plate = hc.equivalent_plate()
    h_c, h_f = 0.5 * hc.core_height, hc.face_thickness
    sandwich = hc.youngs_modulus * 2 / 3 * ((h_c + h_f) ** 3 - h_c**3)
    assert plate.youngs_modulus * plate.thickness**3 / 12 == pytest.approx(sandwich)


@pytest.mark.parametrize("params,name", [
    ({"panel_length": -1.0}, "panel_length"),
    ({"panel_width": 0.0}, "panel_width"),
    ({"hub_mass": float("nan")}, "hub_mass"),
    ({"hub_inertia": [1.0, 2.0]}, "hub_inertia"),
    ({"poisson_ratio": 0.5}, "poisson_ratio"),
    ({"poisson_ratio": -1.2}, "poisson_ratio"),
    ({"wall_thickness": 5e-3}, "wall_thickness"),
    ({"youngs_modulus": "stiff"}, "youngs_modulus"),
])
def test_bad_parameters_raise_value_error_naming_them(params, name):
    with pytest.raises(ValueError, match=name):
        Spacecraft.from_parameters(params)


def test_unknown_parameter_suggests_the_right_one():
    with pytest.raises(ValueError, match="did you mean 'panel_length'"):
        Spacecraft.from_parameters({"panel_lenght": 4.0})


def test_core_taller_than_panel_is_an_error():
    with pytest.raises(ValueError, match="core_height"):
        Honeycomb.from_total_height(0.02, 0.021)
    assert Honeycomb.from_total_height(0.02, 0.0197).face_thickness == pytest.approx(0.15e-3)


def test_parameters_round_trip():
    sc = Spacecraft.table2().replace(panel_length=4.0, hub_inertia=[50.0, 60.0, 70.0])
    assert Spacecraft.from_parameters(sc.parameters()) == sc


def test_one_declaration_bounds_python_the_scenario_file_and_the_command_line():
    """Each [spacecraft] bound is the field's declaration (params.param): Spacecraft.replace, a scenario's
    [spacecraft] table and the command line's typed option refuse the same value with the same text."""
    import argparse

    from flexsat.app.scenario import ScenarioError, scenario_from_dict
    from flexsat.cli.main import build_parser
    from flexsat.common.params import LIMITS

    options = {a.dest: a for a in build_parser()._subparsers._group_actions[0].choices["modes"]._actions}
    cli = {"panel_length": "length", "panel_width": "width", "hub_mass": "hub_mass", "hub_inertia": "hub_inertia",
           "panel_length_left": "length_left", "panel_width_left": "width_left"}
    for key, dest in cli.items():
        unit = PARAMETERS[key][2]
        too_big = 10.0 * LIMITS["unit_ranges"][unit][1]
        with pytest.raises(ValueError) as python:
            Spacecraft.table2().replace(**{key: too_big})
        assert str(python.value).startswith(f"{key} = {too_big!r}: must be in [")
        with pytest.raises(ScenarioError) as toml:
            scenario_from_dict({"spacecraft": {key: too_big}})
        assert str(toml.value).endswith(f"[spacecraft] {python.value}")
        with pytest.raises(argparse.ArgumentTypeError) as command_line:
            options[dest].type(repr(too_big))
        assert str(command_line.value) == str(python.value)


def test_flat_keys_are_derived_from_the_declarations():
    """spacecraft.PARAMETERS is the components' declared keys, in the order summary.json lists them."""
    assert list(PARAMETERS) == [
        "panel_length", "panel_width", "hub_half_side", "hub_mass", "hub_inertia", "hub_products_of_inertia",
        "core_height", "face_thickness", "cell_size", "wall_thickness", "youngs_modulus", "density", "poisson_ratio",
        "shear_modulus", "panel_length_left", "panel_width_left", "panels", "drive_angle_deg", "drive_angle_left_deg"]
    assert Spacecraft.table2().replace(hub_inertia=120).hub.inertia == (120.0, 120.0, 120.0)
    with pytest.raises(ValueError, match=r"^drive_angle_left_deg = 400: must be in \[-360, 360\]"):
        Spacecraft.table2().replace(drive_angle_left_deg=400)
    with pytest.raises(ValueError, match=r"^poisson_ratio = 0.5: must be in the open interval \(-1, 0.5\)"):
        Spacecraft.table2().replace(poisson_ratio=0.5)


def test_panel_matrices_from_kept_terms_equal_a_fresh_assembly_bit_for_bit(table2, monkeypatch):
    """The panel's Kronecker terms are kept per basis (assembly._panel_terms): a spacecraft of another
    material and hub mass on the same basis reuses them, and its K, M and coupling equal an assembly on a
    fresh basis (polynomials built anew, its terms formed anew) bit for bit. (The terms' formulas are held to
    the paper by test_table3 and test_table5.)"""
    import numpy as np

    from flexsat.structure import assembly
    from flexsat.structure.assembly import Basis, panel_matrices
    from flexsat.structure.polynomials import _FAMILIES, OrthogonalPolynomials

    cached = Basis.build(table2, 5, 3)
    panel_matrices(table2, cached)
    calls = []
    real = assembly._integrals_1d
    monkeypatch.setattr(assembly, "_integrals_1d", lambda *a, **k: calls.append(1) or real(*a, **k))
    other = table2.replace(youngs_modulus=7.3e10, hub_mass=table2.hub.mass * 1.07)
    kept = panel_matrices(other, Basis.build(other, 5, 3))
    assert calls == []  # the terms were kept
    fresh_basis = Basis(x=OrthogonalPolynomials.build(5, *_FAMILIES["length"], cached.x.scale),
                        y=OrthogonalPolynomials.build(3, *_FAMILIES["width"], cached.y.scale))
    fresh = panel_matrices(other, fresh_basis)
    assert calls  # a new basis forms its own
    for name in ("stiffness", "mass", "coupling"):
        assert np.array_equal(getattr(kept, name), getattr(fresh, name)), name

