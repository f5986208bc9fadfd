"""Beyond the paper's spacecraft: unequal panels and a single wing, against physics and hand formulas."""

import numpy as np
import pytest
from flexsat.controllers.lqr import LQR

from flexsat import (
    ControlLoop,
    RunOptions,
    SimulationOptions,
    Slew,
    Spacecraft,
    reduced_model,
    simulate,
    solve_cantilever_modes,
    solve_global_modes,
)
from flexsat.cli.main import main
from flexsat.common.rotations import quat_to_matrix
from flexsat.sim.plants import InitialState
from flexsat.structure.assembly import system_matrices
from flexsat.structure.spacecraft import Panel

from .conftest import ZeroTorque, read_table


@pytest.fixture(scope="module")
def unequal():
    return Spacecraft.table2().replace(panel_length_left=4.0, panel_width_left=1.5)


@pytest.fixture(scope="module")
def single():
    return Spacecraft.table2().replace(panels="right")


def test_equal_panels_through_the_general_path_reproduce_table3(table2):
    """Each panel assembled in its own basis and the whole problem solved at once (no symmetry used)
    gives the symmetric block solver's frequencies to 1e-12 and Table 3's (11, 7) row."""
    general = Spacecraft(hub=table2.hub, panel=table2.panel, honeycomb=table2.honeycomb,
                         panel_left=Panel(8.0, 2.0))
    blocks = solve_global_modes(table2, 11, 7)
    whole = solve_global_modes(general, 11, 7, method="whole")
    assert np.allclose(whole.frequency_hz[:40], blocks.frequency_hz[:40], rtol=1e-12, atol=0)
    dense = solve_global_modes(general, 11, 7, method="dense")
    assert np.allclose(dense.frequency_hz, blocks.frequency_hz, rtol=1e-9)
    published = np.array([float(r["11x7"]) for r in read_table("table3.csv")])
    assert np.allclose(whole.frequency_hz[:8], published, atol=5.1e-4)  # printed to three decimals


def test_heavy_hub_gives_each_panels_cantilever_frequencies(table2):
    """Hub mass and inertia -> infinity: the 8 m and the 4 m panel vibrate as cantilevers, each with
    its own frequencies (Table 6's cantilever panel for 8 m; the 4 m panel's own)."""
    heavy = table2.replace(hub_mass=1e12, hub_inertia=1e12, panel_length_left=4.0)
    g = solve_global_modes(heavy, 11, 7).frequency_hz[:10]
    cant8 = solve_cantilever_modes(table2, 11, 7)
    c4 = solve_cantilever_modes(table2.replace(panel_length=4.0), 11, 7).frequency_hz
    assert np.allclose(g, np.sort(np.concatenate([cant8.frequency_hz, c4]))[:10], rtol=1e-8)
    table6 = {(int(r["m"]), int(r["n"])): float(r["antisymmetric"]) for r in read_table("table6_L8.csv")}
    k12 = int(np.flatnonzero((cant8.m == 1) & (cant8.n == 2))[0])
    assert cant8.frequency_hz[k12] == pytest.approx(table6[(1, 2)], abs=5.1e-4)  # AS(1,2) = cantilever (1,2)


def test_mass_center_of_mass_and_inertia_against_hand_formulas(unequal, single):
    """The assembled rigid block M_rr (quadrature over each panel) against plate formulas: total mass,
    first moment (the cross terms M[y, theta_z] = -M[z, theta_y] = M c_x) and the inertia about the centre
    of mass by the parallel-axis theorem."""
    for sc in (unequal, single):
        m_rr = system_matrices(sc, 11, 7).rigid_mass
        plate, r0 = sc.plate, sc.hub.half_side
        masses = [plate.areal_density * p.length * p.width for _, _, p in sc.wings]
        total = sc.hub.mass + sum(masses)
        first = sum(side * m * (r0 + p.length / 2) for (_, side, p), m in zip(sc.wings, masses, strict=True))
        assert m_rr[0, 0] == pytest.approx(total, rel=1e-12) == sc.total_mass
        assert m_rr[2, 4] == pytest.approx(-first, rel=1e-12) and m_rr[1, 5] == pytest.approx(first, rel=1e-12)
        c = np.array([first / total, 0.0, 0.0])
        assert np.allclose(sc.center_of_mass, c, rtol=1e-12)
        about_com = m_rr[3:, 3:] - total * (c @ c * np.eye(3) - np.outer(c, c))
        assert np.allclose(about_com, sc.inertia_about_center_of_mass, rtol=1e-12, atol=1e-9)
        assert np.allclose(np.diag(m_rr[3:, 3:]), sc.total_inertia, rtol=1e-12)


def test_six_zero_frequencies_and_positive_definite_mass(unequal, single):
    for sc in (unequal, single):
        mats = system_matrices(sc, 9, 5)
        k, m = mats.full()
        assert np.linalg.eigvalsh(m).min() > 0
        dense = solve_global_modes(sc, 9, 5, method="dense")  # raises unless exactly six rigid modes
        whole = solve_global_modes(sc, 9, 5)
        assert np.allclose(dense.frequency_hz[:20], whole.frequency_hz[:20], rtol=1e-9)
        assert np.allclose(k @ whole.rigid_vectors, 0.0)


def test_labels_say_where_the_deflection_lives(unequal, single):
    labels = [lab.name for lab in solve_global_modes(single, 11, 7).labels[:6]]
    assert labels == ["R(1,1)", "R(2,1)", "R(1,2)", "R(3,1)", "R(2,2)", "R(4,1)"]
    first = solve_global_modes(single, 11, 7).labels[0]
    assert first.coupled == ("z", "theta_y")  # a single wing's first bending moves the hub in z and theta_y
    unequal_labels = solve_global_modes(unequal, 11, 7).labels
    assert {lab.symmetry for lab in unequal_labels[:12]} <= {"R", "L", "RL"}
    assert any(lab.symmetry == "L" for lab in unequal_labels[:12])


def test_single_wing_slew_translates_the_hub_about_the_fixed_centre_of_mass(single, table2):
    """Torques cannot move the centre of mass: the hub centre of a single wing swings around it,
    r_o = c - R c (c the centre of mass in body axes), while the symmetric spacecraft's does not move."""
    slew = Slew(angle_deg=10.0, duration=40.0)
    res = {}
    for name, sc in (("single", single), ("both", table2)):
        model = reduced_model(solve_global_modes(sc, 9, 5), 6)
        res[name] = simulate(model, LQR(), slew, RunOptions(simulation=SimulationOptions(t_final=50.0),
                                                            loop=ControlLoop(rate_hz=10.0, torque_limit=2.0)))
    assert np.abs(res["both"].position).max() < 1e-9
    c = single.center_of_mass
    expected = c - np.einsum("nij,j->ni", quat_to_matrix(res["single"].quaternion), c)
    assert np.abs(res["single"].position[:, 2]).max() > 0.1  # metres: the hub swings about the mass centre
    assert np.abs(res["single"].position - expected).max() < 0.005 * np.abs(expected).max()


def test_single_wing_free_motion_conserves_momentum(single):
    model = reduced_model(solve_global_modes(single, 9, 5), 6)
    init = InitialState(body_rate=(0.02, -0.03, 0.01), velocity=(0.01, 0.0, -0.02), modal=(0.05, 0, 0.02, 0, 0, 0))
    res = simulate(model, ZeroTorque(), None,
                   RunOptions(simulation=SimulationOptions(t_final=20.0, integrator="DOP853", rtol=1e-12, atol=1e-14),
                              loop=ControlLoop(rate_hz=5.0), initial=init))
    h = res.angular_momentum_inertial
    assert np.abs(h - h[0]).max() < 1e-10 * np.linalg.norm(h[0])


def test_cli_modes_for_unequal_panels_and_a_single_wing(capsys):
    import json

    assert main(["modes", "--length-left", "4", "--width-left", "1.5", "--count", "3", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["spacecraft"]["panel_length_left"] == 4.0 and out["modes"][0]["label"].startswith(("R", "L"))
    assert main(["modes", "--single-wing", "--count", "2"]) == 0
    text = capsys.readouterr().out
    assert "no left panel (single wing)" in text and "R(1,1)    z, theta_y" in text
    assert main(["modes", "--single-wing", "--length-left", "3"]) == 2
    assert "--single-wing has no left panel" in capsys.readouterr().err


def test_scenario_and_sweep_take_the_left_panel(tmp_path, capsys):
    from flexsat.app.run import run_scenario
    from flexsat.app.scenario import ScenarioError, scenario_from_dict

    sc = scenario_from_dict({"spacecraft": {"panels": "right"}, "model": {"mt": 7, "nt": 3, "modes": 4},
                             "simulation": {"t_final": 2.0, "method": "linear"}})
    assert sc.spacecraft.left_panel is None
    run = run_scenario(sc)
    assert np.all(run.result.tip_points[:, 3:] == 0.0)  # no left panel, no left tip deflection
    with pytest.raises(ScenarioError, match="panels"):
        scenario_from_dict({"spacecraft": {"panels": "left"}})
    with pytest.raises(ScenarioError, match="panel_length_left"):
        scenario_from_dict({"spacecraft": {"panels": "right", "panel_length_left": 3.0}})
    assert main(["sweep", "length-left", "--start", "3", "--stop", "6", "--points", "4", "--mt", "7", "--nt", "3",
                 "--count", "3", "--out", str(tmp_path / "sw")]) == 0
    assert "swept length-left" in capsys.readouterr().out


@pytest.mark.parametrize("which", ["equal", "unequal", "single"])
def test_the_lowest_modes_labels_alone_are_the_whole_labellings_prefix(which, table2, unequal, single):
    """A label depends on its own mode and on the modes below it (the order m counts its family in
    ascending frequency): labelling only the lowest k modes (a reduced model's) gives the first k labels
    of the whole labelling, for every k, with equal panels, unequal panels and a single wing (the same
    names, orders and couplings; the energy shares to rounding, summed over arrays of another size)."""
    craft = {"equal": table2, "unequal": unequal, "single": single}[which]
    whole = solve_global_modes(craft, 7, 3).labels
    for k in (0, 1, 5, 12, len(whole) - 1, len(whole), len(whole) + 2):
        fresh = solve_global_modes(craft, 7, 3)  # a new object: nothing labelled yet
        assert "labels" not in fresh.__dict__
        got = fresh.labels_upto(k)
        assert len(got) == min(k, len(whole))
        for a, b in zip(got, whole[:k], strict=True):
            assert (a.name, a.coupled) == (b.name, b.coupled)
            assert np.allclose([a.symmetric_share, *a.rigid_share], [b.symmetric_share, *b.rigid_share],
                               rtol=1e-13, atol=1e-300)
