"""Solar-array drive angle beta (issue #25): the modes against symmetry theorems and hand formulas."""

import json
import math

import numpy as np
import pytest

from flexsat import solve_global_modes
from flexsat.common.params import ParameterError
from flexsat.structure.assembly import drive_block, system_matrices
from flexsat.structure.spacecraft import drive_rotation

ANISOTROPIC = [100.0, 60.0, 140.0]


@pytest.fixture(scope="module")
def base_9x5(table2):
    return solve_global_modes(table2, 9, 5)


def test_beta_zero_reproduces_the_paper_spacecraft_bit_for_bit(table2, modes_11x7):
    """drive_angle_deg = 0 (given explicitly, and on unequal panels) leaves M, K and the modes unchanged."""
    explicit = solve_global_modes(table2.replace(drive_angle_deg=0.0, drive_angle_left_deg=0.0), 11, 7)
    assert np.abs(explicit.omega - modes_11x7.omega).max() <= 1e-12 * modes_11x7.omega.max()
    assert np.array_equal(explicit.vectors, modes_11x7.vectors)
    unequal = table2.replace(panel_length_left=5.0)
    for a, b in zip(system_matrices(unequal, 9, 5).full(),
                    system_matrices(unequal.replace(drive_angle_deg=0.0), 9, 5).full(), strict=True):
        assert np.array_equal(a, b)


@pytest.mark.parametrize("beta", [30.0, 75.0, -140.0])
def test_isotropic_hub_both_panels_turned_only_reorients_the_spacecraft(table2, base_9x5, beta):
    """An isotropic hub (Table 2) with both panels at beta is the beta = 0 spacecraft turned by R_x(beta):
    the frequencies do not move and each mode's rigid part is B(beta) times the beta = 0 one (the
    elastic coefficients are the same, up to sign)."""
    turned = solve_global_modes(table2.replace(drive_angle_deg=beta), 9, 5)
    assert np.allclose(turned.omega, base_9x5.omega, rtol=1e-9, atol=0)
    b = drive_block(math.radians(beta))
    low = np.flatnonzero(np.diff(base_9x5.omega) > 1e-6 * base_9x5.omega[1:])[:20]  # distinct frequencies
    for k in low:
        sign = np.sign(turned.vectors[6:, k] @ base_9x5.vectors[6:, k])
        assert np.allclose(sign * turned.vectors[:6, k], b @ base_9x5.vectors[:6, k], atol=1e-9)
        assert np.allclose(sign * turned.vectors[6:, k], base_9x5.vectors[6:, k], atol=1e-9)
    assert [lab.name for lab in turned.labels[:8]] == [lab.name for lab in base_9x5.labels[:8]]


def test_s11_couples_with_y_and_z_and_as11_with_theta_y_and_theta_z_in_the_ratio_tan2(table2):
    """The issue's FE check: both panels at 30 deg, S(1,1) couples with y_o and z_o, AS(1,1) with theta_y
    and theta_z, the hub's kinetic-energy shares in the ratio tan^2 beta (n = (0, -sin beta, cos beta))."""
    beta = math.radians(30.0)
    modes = solve_global_modes(table2.replace(drive_angle_deg=30.0), 11, 7)
    s11, as11 = modes.labels[0], modes.labels[1]
    assert (s11.name, s11.coupled) == ("S(1,1)", ("y", "z"))
    assert (as11.name, as11.coupled) == ("AS(1,1)", ("theta_y", "theta_z"))
    assert s11.rigid_share[1] / s11.rigid_share[2] == pytest.approx(math.tan(beta) ** 2, rel=1e-9)
    assert as11.rigid_share[5] / as11.rigid_share[4] == pytest.approx(math.tan(beta) ** 2, rel=1e-9)
    # the translation is along the normal: y_o / z_o = -tan beta
    assert modes.vectors[1, 0] / modes.vectors[2, 0] == pytest.approx(-math.tan(beta), rel=1e-9)


def test_beta_90_equals_beta_0_with_jy_and_jz_exchanged(table2):
    """Both panels at 90 deg on a hub (Jx, Jy, Jz) is beta = 0 on the hub (Jx, Jz, Jy) turned by 90 deg."""
    turned = solve_global_modes(table2.replace(hub_inertia=ANISOTROPIC, drive_angle_deg=90.0), 9, 5)
    swapped = solve_global_modes(table2.replace(hub_inertia=[ANISOTROPIC[0], ANISOTROPIC[2], ANISOTROPIC[1]]), 9, 5)
    assert np.allclose(turned.omega, swapped.omega, rtol=1e-10, atol=0)
    assert turned.labels[1].name == "AS(1,1)" and turned.labels[1].coupled == ("theta_z",)


def test_anisotropic_hub_frequencies_move_with_beta(table2):
    """With J_y != J_z the AS(1,1) frequency moves (the issue's 'about a tenth' between 0 and 90 deg) and
    lies between the beta = 0 values of the hubs with J_y and J_z; S(1,1) (coupled with translation) does not."""
    sc = table2.replace(hub_inertia=ANISOTROPIC)
    f = np.array([solve_global_modes(sc.replace(drive_angle_deg=b), 9, 5).frequency_hz[:2] for b in (0.0, 45.0, 90.0)])
    assert np.allclose(f[:, 0], f[0, 0], rtol=1e-9)
    assert f[0, 1] > f[1, 1] > f[2, 1]
    assert 0.05 < 1 - f[2, 1] / f[0, 1] < 0.25


def test_mass_center_of_mass_and_inertia_tensor_against_hand_formulas(table2):
    """M_rr at unequal panels and angles against the plate formulas: the mass, the first moment (the centre
    of mass stays on the x axis: turning about x moves no mass off it) and the inertia tensor
    hub + sum_i R_x(beta_i) diag(I_x, I_y, I_z)_i R_x(beta_i)' with the products I_yz = c s (I_y - I_z)."""
    sc = table2.replace(panel_length_left=5.0, panel_width_left=1.5, hub_inertia=ANISOTROPIC,
                        drive_angle_deg=25.0, drive_angle_left_deg=-70.0)
    m_rr = system_matrices(sc, 11, 7).rigid_mass
    r0, h, rho_t = sc.hub.half_side, sc.plate.half_thickness, sc.plate.areal_density
    total = np.diag(ANISOTROPIC)
    mass, first_x = sc.hub.mass, 0.0
    for (length, width, side, beta) in ((8.0, 2.0, 1, 25.0), (5.0, 1.5, -1, -70.0)):
        m, b = rho_t * length * width, width / 2
        mass += m
        first_x += side * m * (r0 + length / 2)
        arm = (r0 + length / 2) ** 2 + length**2 / 12
        ix, iy, iz = m * (b**2 + h**2) / 3, m * (arm + h**2 / 3), m * (arm + b**2 / 3)
        c, s = math.cos(math.radians(beta)), math.sin(math.radians(beta))
        total = total + np.array([[ix, 0, 0], [0, c * c * iy + s * s * iz, c * s * (iy - iz)],
                                  [0, c * s * (iy - iz), s * s * iy + c * c * iz]])
    assert np.allclose(m_rr[:3, :3], mass * np.eye(3), rtol=1e-12)
    assert sc.total_mass == pytest.approx(mass, rel=1e-12)
    assert np.allclose(m_rr[3:, 3:], total, rtol=1e-12, atol=1e-9)
    assert np.allclose(sc.inertia_tensor, total, rtol=1e-12, atol=1e-9)
    assert np.allclose(sc.center_of_mass, [first_x / mass, 0, 0], rtol=1e-12)
    # M[y, theta_z] = S_x, M[z, theta_y] = -S_x (the first moment along x), nothing else
    assert m_rr[1, 5] == pytest.approx(first_x, rel=1e-12) and m_rr[2, 4] == pytest.approx(-first_x, rel=1e-12)
    assert np.allclose(m_rr[[0, 0, 0, 1, 1, 2], [3, 4, 5, 3, 4, 3]], 0, atol=1e-9)


@pytest.mark.parametrize("angles", [(30.0, 30.0), (30.0, -50.0), (90.0, 0.0)])
def test_six_rigid_modes_and_positive_definite_mass(table2, angles):
    """Any drive angles: the dense generalised eigh finds exactly six zero frequencies, M is SPD and the
    condensed solver agrees with the dense one."""
    sc = table2.replace(drive_angle_deg=angles[0], drive_angle_left_deg=angles[1])
    k, m = system_matrices(sc, 7, 5).full()
    assert np.allclose(m, m.T) and np.linalg.eigvalsh(m).min() > 0
    dense = solve_global_modes(sc, 7, 5, method="dense")
    auto = solve_global_modes(sc, 7, 5)
    assert np.allclose(dense.omega[:30], auto.omega[:30], rtol=1e-8)
    assert np.allclose(k @ dense.rigid_vectors, 0, atol=1e-9 * np.abs(k).max())
    assert auto.method == ("block" if angles[0] == angles[1] else "whole")


def test_unequal_angles_label_by_panel_and_equal_angles_keep_s_as(table2):
    """Different angles break the mirror symmetry (R/L/RL labels, the whole solver); equal ones keep S/AS."""
    assert table2.replace(drive_angle_deg=40.0).symmetric
    assert not table2.replace(drive_angle_deg=40.0, drive_angle_left_deg=10.0).symmetric
    assert table2.replace(drive_angle_deg=40.0, drive_angle_left_deg=40.0).drive_angle_left_deg is None
    modes = solve_global_modes(table2.replace(drive_angle_left_deg=60.0), 7, 5)
    assert all(lab.symmetry in ("R", "L", "RL") for lab in modes.labels)


def test_drive_rotation_and_the_mode_shape_normal_displacement(table2):
    """R_x(beta) turns the panel normal to (0, -sin beta, cos beta); ModeShape.displacement projects the
    rigid motion on it (n . (r + theta x p)), and beta = 0 is the paper's z_o + y theta_x - X theta_y."""
    beta = math.radians(35.0)
    assert np.allclose(drive_rotation(beta) @ [0, 0, 1], [0, -math.sin(beta), math.cos(beta)])
    assert np.array_equal(drive_rotation(0.0), np.eye(3))
    modes = solve_global_modes(table2.replace(drive_angle_deg=35.0), 7, 5)
    shape = modes.shape(1)
    x, y = np.array([3.0]), np.array([0.6])
    p = np.array([table2.hub.half_side + 3.0, 0.6 * math.cos(beta), 0.6 * math.sin(beta)])
    r, th = np.array(shape.rigid[:3]), np.array(shape.rigid[3:])
    n = drive_rotation(beta)[:, 2]
    expect = n @ (r + np.cross(th, p)) + shape(x, y, "right")
    assert shape.displacement(x, y, "right") == pytest.approx(expect, rel=1e-12)


@pytest.mark.parametrize("bad", [float("nan"), 400.0, "30", True])
def test_bad_drive_angle_is_a_parameter_error(table2, bad):
    with pytest.raises(ParameterError, match="drive_angle_deg"):
        table2.replace(drive_angle_deg=bad)


def test_single_wing_has_no_left_drive_angle(table2):
    with pytest.raises(ParameterError, match="drive_angle_left_deg"):
        table2.replace(panels="right", drive_angle_left_deg=10.0)
    assert solve_global_modes(table2.replace(panels="right", drive_angle_deg=20.0), 5, 3).omega.size == 15


def test_cli_modes_drive_angle_json_and_text(capsys):
    """`flexsat modes --drive-angle 30`: S(1,1) coupled with y and z, the angle echoed in the parameters."""
    from flexsat.cli.main import main

    assert main(["modes", "--drive-angle", "30", "--json", "--count", "2", "--mt", "7", "--nt", "5"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["spacecraft"]["drive_angle_deg"] == 30.0 and data["spacecraft"]["drive_angle_left_deg"] is None
    assert [r["coupled"] for r in data["modes"]] == [["y", "z"], ["theta_y", "theta_z"]]
    assert main(["modes", "--drive-angle", "30", "--drive-angle-left", "-20", "--count", "1", "--mt", "5",
                 "--nt", "3"]) == 0
    assert "drive angle beta = 30 (right), -20 (left) deg" in capsys.readouterr().out


@pytest.mark.parametrize("argv, needle", [
    (["modes", "--drive-angle", "400"], "drive_angle_deg"),
    (["modes", "--drive-angle", "nan"], "drive-angle"),
    (["modes", "--single-wing", "--drive-angle-left", "5"], "drive-angle-left"),
    (["sweep", "drive-angle", "--start", "0", "--stop", "90", "--log"], "--log"),
    (["sweep", "length", "--start", "-1", "--stop", "5"], "> 0"),
])
def test_cli_bad_drive_angle_one_line_exit_2(argv, needle, capsys):
    from flexsat.cli.main import main

    assert main(argv) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1


def test_sweep_drive_angle_tracks_by_mac_on_an_anisotropic_hub(table2):
    """Over beta the S curves (coupled with translation) stay put, AS(1,1) falls monotonically from its
    J_y value to its J_z value (beta = 0 with J_y and J_z exchanged), and every curve keeps its label."""
    from flexsat.structure.sweep import sweep

    sc = table2.replace(hub_inertia=ANISOTROPIC)
    r = sweep(sc, "drive-angle", np.linspace(0.0, 90.0, 10), count=4, mt=7, nt=5)
    i_s, i_as = r.labels.index("S(1,1)"), r.labels.index("AS(1,1)")
    assert np.allclose(r.frequency_hz[:, i_s], r.frequency_hz[0, i_s], rtol=1e-9)
    assert np.all(np.diff(r.frequency_hz[:, i_as]) < 0)
    swapped = solve_global_modes(table2.replace(hub_inertia=[100.0, 140.0, 60.0]), 7, 5)
    assert r.frequency_hz[-1, i_as] == pytest.approx(swapped.frequency_hz[1], rel=1e-9)
    left = sweep(sc, "drive-angle-left", np.linspace(-30.0, 30.0, 5), count=3, mt=5, nt=3)
    assert left.values[0] == -30.0 and left.frequency_hz.shape == (5, len(left.labels))


def test_cli_sweep_drive_angle_writes_json(tmp_path, capsys):
    from flexsat.cli.main import main

    out = tmp_path / "sw"
    assert main(["sweep", "drive-angle", "--start", "-45", "--stop", "45", "--points", "5", "--mt", "5", "--nt", "3",
                 "--count", "3", "--hub-inertia", "100,60,140", "--out", str(out)]) == 0
    data = json.loads((out / "sweep.json").read_text())
    assert data["parameter"] == "drive-angle" and data["unit"] == "deg" and data["values"][0] == -45.0
    assert (out / "sweep.png").exists()
