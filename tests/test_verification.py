"""Requirement verification (issue #24): requirements judged on runs, Clopper–Pearson bounds and the
success-run theorem against their definitions and published values, vector and tensor dispersions
against their declared statistics over 10,000 draws, dispersions that cannot take effect refused."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.stats import binom

from flexsat.app.campaign import Campaign, clopper_pearson_lower, success_runs, verification
from flexsat.app.dispersions import draw_inertia_tensor, tilt_axis
from flexsat.app.scenario import ScenarioError, load_scenario
from flexsat.cli.main import main
from flexsat.common.rotations import error_rotvec, quat_from_rotvec
from flexsat.hardware.sensors import Sensors, SensorSuite

SMALL = """
[model]
mt = 7
nt = 3
modes = 4
[maneuver]
angle_deg = 10.0
duration = 20.0
[simulation]
t_final = 40.0
method = "linear"
"""


def _load(tmp_path, text, name="s.toml"):
    path = tmp_path / name
    path.write_text(text)
    return load_scenario(path)


# --- statistics ------------------------------------------------------------------------------------

def test_clopper_pearson_200_of_200_at_95_percent_is_0_98513():
    """The issue's number: 200 zero-failure runs support 98.5 % at 95 % confidence, (0.05)^(1/200)."""
    assert clopper_pearson_lower(200, 200, 0.95) == pytest.approx(0.98513, abs=5e-6)
    assert clopper_pearson_lower(10, 10, 0.90) == pytest.approx(0.1 ** 0.1, rel=1e-12)
    assert clopper_pearson_lower(0, 50, 0.95) == 0.0


@pytest.mark.parametrize("passed,runs,conf", [(95, 100, 0.95), (180, 200, 0.9), (3, 7, 0.99), (999, 1000, 0.95)])
def test_clopper_pearson_is_the_p_where_the_binomial_tail_is_1_minus_c(passed, runs, conf):
    """Definition: P(X >= passed | p_L) = 1 - C, X ~ Binomial(runs, p_L) (the exact binomial sum)."""
    p = clopper_pearson_lower(passed, runs, conf)
    assert binom.sf(passed - 1, runs, p) == pytest.approx(1.0 - conf, rel=1e-8)


def test_clopper_pearson_covers_the_true_probability_at_least_c():
    """Coverage theorem: for any true p, P(p_L(X) <= p) >= C (exact enumeration over X, n = 60)."""
    n, conf = 60, 0.9
    bounds = np.array([clopper_pearson_lower(k, n, conf) for k in range(n + 1)])
    for p in (0.5, 0.8, 0.93, 0.97, 0.995):
        assert binom.pmf(np.arange(n + 1), n, p)[bounds <= p].sum() >= conf - 1e-12


def test_success_run_theorem_299_runs_for_99_percent_at_95():
    """n = ln(1 - C) / ln R rounded up: 299 for 99 %/95 % (the issue's), 22 for 90 %/90 %, 2995 for 99.9 %/95 %;
    n zero-failure runs give a Clopper–Pearson bound >= R, n - 1 do not."""
    assert success_runs(0.99, 0.95) == 299 and success_runs(0.9, 0.9) == 22 and success_runs(0.999, 0.95) == 2995
    for r, c in ((0.99, 0.95), (0.9, 0.9), (0.95, 0.99)):
        n = success_runs(r, c)
        assert clopper_pearson_lower(n, n, c) >= r > clopper_pearson_lower(n - 1, n - 1, c)
    with pytest.raises(ValueError, match="reliability"):
        success_runs(1.0, 0.95)


def test_verification_counts_failed_runs_as_not_passing():
    rows = ([{"run": k, "status": "ok", "pass_a": 1} for k in range(8)] + [{"run": 8, "status": "ok", "pass_a": 0}]
            + [{"run": 9, "status": "failed", "pass_a": None}])
    v = verification(rows, ("a",), 0.95, 0.99)["a"]
    assert (v["passed"], v["runs"], v["fraction"]) == (8, 10, 0.8) and v["runs_needed"] == 299
    assert v["lower_bound"] == pytest.approx(clopper_pearson_lower(8, 10, 0.95)) and not v["demonstrated"]


# --- requirements in a run -------------------------------------------------------------------------

REQS = """
[[requirements]]
name = "pointing"
metric = "pointing_error_deg"
max = 0.05
after_maneuver_s = 5.0
[[requirements]]
name = "tip"
metric = "residual_tip_amplitude_m"
max = 1e-9
[[requirements]]
name = "rate"
metric = "body_rate_deg_s"
min = 0.0
"""


def test_requirements_are_judged_from_the_time_series(tmp_path, capsys):
    """Each value is recomputed from timeseries.npz: the max of the pointing error from T + 5 s, the
    summary metric as reported; margins max - value / value - min; the summary line counts them."""
    path = tmp_path / "r.toml"
    path.write_text(SMALL + REQS)
    assert main(["simulate", str(path), "--out", str(tmp_path / "o")]) == 0
    line = capsys.readouterr().out
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    ts = np.load(tmp_path / "o" / "timeseries.npz")
    reqs = {r["name"]: r for r in summary["requirements"]}
    after = ts["t"] >= float(ts["maneuver_end"]) + 5.0 - 1e-9
    assert reqs["pointing"]["value"] == pytest.approx(ts["pointing_error_deg"][after].max(), rel=1e-12)
    assert reqs["pointing"]["margin"] == pytest.approx(0.05 - reqs["pointing"]["value"], rel=1e-12)
    assert reqs["tip"]["value"] == summary["metrics"]["residual_tip_amplitude_m"] and not reqs["tip"]["pass"]
    rate = np.rad2deg(np.linalg.norm(ts["body_rate"], axis=1)).min()
    assert reqs["rate"]["value"] == pytest.approx(rate) and reqs["rate"]["pass"]
    passed = sum(r["pass"] for r in summary["requirements"])
    assert f"requirements {passed} of 3 pass (failed: " in line and "tip" in line
    # the settling tolerance comes from the pointing requirement
    assert summary["metrics"]["pointing_tolerance_deg"] == 0.05 and "(to 0.05 deg)" in line


def test_settling_tolerance_default_stays_and_an_explicit_one_wins(tmp_path):
    assert _load(tmp_path, SMALL).output.pointing_tolerance_deg == 0.01
    sc = _load(tmp_path, SMALL + "[output]\npointing_tolerance_deg = 0.2\n" + REQS)
    assert sc.output.pointing_tolerance_deg == 0.2


@pytest.mark.parametrize("table,needles", [
    ('name = "p"\nmetric = "pointing_eror_deg"\nmax = 1.0', ("pointing_eror_deg", "unknown metric")),
    ('name = "p"\nmetric = "estimation_error_deg"\nmax = 1.0', ("estimation_error_deg", "mekf")),
    ('name = "p"\nmetric = "settling_time_s"\nmax = 1.0\nafter_maneuver_s = 1.0', ("after_maneuver_s",)),
    ('name = "p"\nmetric = "settling_time_s"', ("exactly one of max or min",)),
    ('name = "p"\nmetric = "pointing_error_deg"\nmax = 1.0\nafter_maneuver_s = 100.0', ("after the run ends",)),
    ('name = "p"\nmetric = "pointing_error_deg"\nmax = 1.0\nlimit = 2', ("limit", "unknown key")),
])
def test_bad_requirements_are_refused_naming_them(tmp_path, table, needles):
    with pytest.raises(ScenarioError, match=r"\[\[requirements\]\]") as info:
        _load(tmp_path, SMALL + "[[requirements]]\n" + table + "\n")
    for needle in needles:
        assert needle in str(info.value)


# --- dispersion statistics (10,000 draws) ----------------------------------------------------------

N = 10_000


def test_inertia_tensor_draws_are_physical_with_the_declared_statistics():
    """J = R V diag(j) V' R': every draw symmetric positive definite with principal moments obeying the
    triangle inequality; the moments' mean j0 and spread 5 % j0; the rms rotation angle 3 deg."""
    rng = np.random.default_rng(4)
    j0 = np.array([80.0, 100.0, 150.0])
    draws = [draw_inertia_tensor(rng, np.diag(j0), 0.05, 3.0) for _ in range(N)]
    tensors = np.array([d[0] for d in draws])
    moments = np.linalg.eigvalsh(tensors)
    assert np.allclose(tensors, np.swapaxes(tensors, 1, 2)) and moments.min() > 0
    assert np.all(moments[:, 2] <= moments[:, 0] + moments[:, 1])
    j = np.array([d[1] for d in draws])
    assert np.allclose(np.sort(j, axis=1), moments, rtol=1e-10)  # the drawn moments are the tensor's
    se = 0.05 * j0 / math.sqrt(N)
    assert np.all(np.abs(j.mean(axis=0) - j0) < 4 * se)
    assert np.allclose(j.std(axis=0) / (0.05 * j0), 1.0, atol=0.04)
    angle = np.rad2deg(np.linalg.norm([d[2] for d in draws], axis=1))
    assert math.sqrt(np.mean(angle**2)) == pytest.approx(3.0, rel=0.03)
    # the principal axes are the nominal ones rotated: the largest moment's axis tilts off z by ~ the angle
    _, vecs = np.linalg.eigh(tensors)
    tilt = np.rad2deg(np.arccos(np.clip(np.abs(vecs[:, 2, 2]), 0, 1)))
    assert 0.5 < np.median(tilt) < 4.0


def test_inertia_tensor_draw_of_a_thin_body_stays_physical():
    """A flat body (Jz = Jx + Jy) with 20 % moments: rejection keeps every draw within the triangle."""
    rng = np.random.default_rng(5)
    for _ in range(2000):
        tensor = draw_inertia_tensor(rng, np.diag([50.0, 50.0, 99.0]), 0.2, 5.0)[0]
        m = np.linalg.eigvalsh(tensor)
        assert m[0] > 0 and m[2] <= m[0] + m[1] + 1e-9


def test_wheel_axis_tilt_is_perpendicular_random_with_the_rms_angle():
    rng = np.random.default_rng(6)
    a = np.array([0.6, 0.0, 0.8])
    tilted = tilt_axis(rng, np.tile(a, (N, 1)), 0.5)
    assert np.allclose(tilt_axis(np.random.default_rng(1), a, 0.5), tilt_axis(np.random.default_rng(1), a[None], 0.5))
    assert np.allclose(np.linalg.norm(tilted, axis=1), 1.0)
    angle = np.rad2deg(np.arccos(np.clip(tilted @ a, -1, 1)))
    assert math.sqrt(np.mean(angle**2)) == pytest.approx(0.5, rel=0.03)
    offset = tilted - a  # random direction: no mean offset, beyond 4 standard errors
    assert np.all(np.abs(offset.mean(axis=0)) < 4 * math.radians(0.5) / math.sqrt(N))


DISPERSED = SMALL + """
[actuators]
type = "reaction_wheels"
[estimator]
type = "mekf"
[dispersions]
"spacecraft.hub_inertia" = { dist = "normal", std = [0.02, 0.05, 0.1], relative = true }
"actuators.axes" = { dist = "misalignment", angle_deg = 0.2 }
"sensors.star_tracker_misalignment_deg" = { dist = "misalignment", angle_deg = 0.01 }
"sensors.gyro_misalignment_deg" = { dist = "normal", std = 0.05 }
"model.modes" = { dist = "uniform", low = 2.0, high = 6.0 }
"""


def test_vector_dispersions_per_axis_with_the_declared_statistics(tmp_path):
    """Per-axis relative sigmas 2/5/10 % about J = 100 and a sensor misalignment's rms angle (10,000 draws)."""
    text = DISPERSED.replace('method = "linear"', 'method = "nonlinear"')
    text = text[: text.index('"actuators.axes"')] + text[text.index('"sensors.star'):text.index('"sensors.gyro')]
    camp = Campaign(_load(tmp_path, text), runs=N, seed=3)
    draws = [camp.draw(k) for k in range(N)]
    j = np.array([d["spacecraft.hub_inertia"] for d in draws])
    assert np.all(np.abs(j.mean(axis=0) - 100.0) < 4 * np.array([2.0, 5.0, 10.0]) / math.sqrt(N))
    assert np.allclose(j.std(axis=0), [2.0, 5.0, 10.0], rtol=0.04)
    st = np.linalg.norm([d["sensors.star_tracker_misalignment_deg"] for d in draws], axis=1)
    assert math.sqrt(np.mean(st**2)) == pytest.approx(0.01, rel=0.03)


def test_dispersed_values_are_recorded_and_flown_integer_keys_rounded(tmp_path):
    """model.modes drawn as an integer, recorded (runs.csv columns) and flown as that integer; the wheel
    axes and sensor misalignments flown as drawn."""
    sc = _load(tmp_path, DISPERSED.replace('method = "linear"', 'method = "nonlinear"'))
    camp = Campaign(sc, runs=300, seed=3)
    draws = [camp.draw(k) for k in range(300)]
    modes = [d["model.modes"] for d in draws]
    assert all(isinstance(m, int) for m in modes) and set(modes) == {2, 3, 4, 5, 6}
    flat = sc.dispersions.flat(draws[7])
    assert list(flat) == list(sc.dispersions.columns) and flat["model.modes"] == draws[7]["model.modes"]
    assert len([c for c in sc.dispersions.columns if c.startswith("actuators.axes.")]) == 12
    run = camp.scenario_for(7)
    assert run.model.modes == draws[7]["model.modes"]
    assert np.allclose(run.actuators.axes, draws[7]["actuators.axes"])
    assert run.sensors.gyro_misalignment_deg == draws[7]["sensors.gyro_misalignment_deg"]


def test_inertia_tensor_dispersion_flies_as_moments_and_products(tmp_path):
    sc = _load(tmp_path, SMALL + '[dispersions]\n"spacecraft.hub_inertia" = { dist = "inertia_tensor", std = 0.05, '
               'misalignment_deg = 10.0 }\n')
    camp = Campaign(sc, runs=3, seed=1)
    drawn = np.array(camp.draw(2)["spacecraft.hub_inertia"])
    hub = camp.scenario_for(2).spacecraft.hub
    assert np.allclose(hub.tensor, drawn) and any(hub.products)
    flat = sc.dispersions.flat(camp.draw(2))
    assert flat["spacecraft.hub_inertia.xy"] == pytest.approx(drawn[0, 1])
    assert sc.dispersions.columns[-6:] == tuple(f"spacecraft.hub_inertia.{c}" for c in ("xx", "yy", "zz", "xy", "xz",
                                                                                        "yz"))


@pytest.mark.parametrize("extra,table,needle", [
    ("", '"sensors.star_tracker_noise_deg" = { dist = "normal", std = 0.001 }', "[sensors] has no effect"),
    ("", '"estimator.initial_bias_sigma_deg_per_h" = { dist = "normal", std = 1.0 }', "[estimator]"),
    ("", '"actuators.wheel_inertia" = { dist = "normal", std = 0.01 }', "[actuators] wheel settings"),
    ("[estimator]\ntype = 'mekf'\n", '"sensors.seed" = { dist = "uniform", low = 0.0, high = 9.0 }', "noise seed"),
    ("", '"maneuver.duration" = { dist = "inertia_tensor", std = 0.1 }', "spacecraft.hub_inertia"),
    ("", '"spacecraft.hub_mass" = { dist = "normal", std = [1.0, 2.0, 3.0] }', "is a number"),
])
def test_dispersions_that_cannot_take_effect_are_refused(tmp_path, extra, table, needle):
    with pytest.raises(ScenarioError, match="dispersions") as info:
        _load(tmp_path, SMALL + extra + "[dispersions]\n" + table + "\n")
    assert needle in str(info.value)


# --- sensor misalignment ---------------------------------------------------------------------------

def test_star_tracker_and_gyro_misalignment_rotate_their_measurements():
    """Tracker: q_m = q exp(phi_st) (noise ~0); gyro without noise or bias: R(phi_g)' omega."""
    spec = Sensors(star_tracker_noise_deg=1e-9, star_tracker_misalignment_deg=(0.0, 0.02, 0.01),
                   gyro_misalignment_deg=(0.0, 0.0, 1.0), gyro_bias_deg_per_h=(0.0, 0.0, 0.0),
                   gyro_arw_deg_per_sqrt_h=0.0, gyro_rrw_deg_per_h_per_sqrt_h=0.0)
    suite = SensorSuite(spec, dt=0.1)
    q = quat_from_rotvec(np.array([0.3, -0.2, 0.1]))
    offset = np.rad2deg(error_rotvec(q, suite.acquire(q)))
    assert np.allclose(offset, [0.0, 0.02, 0.01], atol=1e-8)
    rate = suite.gyro(np.array([1.0, 0.0, 0.0]))
    c = math.cos(math.radians(1.0))
    assert np.allclose(rate, [c, -math.sin(math.radians(1.0)), 0.0], atol=1e-12)


@pytest.mark.parametrize("flag,value", [("--confidence", "1.5"), ("--reliability", "0"), ("--confidence", "1")])
def test_campaign_refuses_a_confidence_or_reliability_outside_0_1(tmp_path, capsys, flag, value):
    path = tmp_path / "s.toml"
    path.write_text(SMALL)
    assert main(["campaign", str(path), "--runs", "2", flag, value, "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert f"{flag}=" in err and "(0, 1)" in err and not (tmp_path / "c").exists()


# --- the hub's products of inertia (what an inertia-tensor draw flies) ----------------------------

def test_hub_products_of_inertia_enter_the_rigid_block_and_vanishing_products_give_the_paper_modes():
    """M_rr's rotation block is the hub tensor plus the panels' (diagonal) moments; the condensed
    attitude inertia is the inertia about the centre of mass (parallel axes); products -> 0 give the
    symmetric spacecraft's frequencies (solved whole instead of by symmetry blocks)."""
    from flexsat.model.reduced import reduced_model
    from flexsat.structure.assembly import system_matrices
    from flexsat.structure.modes import solve_global_modes
    from flexsat.structure.spacecraft import Spacecraft

    base = Spacecraft.table2()
    sc = base.replace(hub_products_of_inertia=[3.0, -2.0, 1.0])
    m_rr = system_matrices(sc, 7, 3).rigid_mass
    expected = np.diag(sc.total_inertia) + (sc.hub.tensor - np.diag(sc.hub.inertia))
    assert np.allclose(m_rr[3:, 3:], expected, rtol=1e-12) and not sc.symmetric
    model = reduced_model(solve_global_modes(sc, 7, 3), 4)
    assert np.allclose(model.attitude_matrices()[0][:3, :3], sc.inertia_about_center_of_mass, rtol=1e-9)
    tiny = solve_global_modes(base.replace(hub_products_of_inertia=[1e-9, 0.0, 0.0]), 7, 3)
    paper = solve_global_modes(base, 7, 3)
    assert tiny.method == "whole" and paper.method == "block"
    assert np.allclose(tiny.omega[:8], paper.omega[:8], rtol=1e-8)
    with pytest.raises(ValueError, match="triangle inequality"):
        base.replace(hub_products_of_inertia=[90.0, 0.0, 0.0])
