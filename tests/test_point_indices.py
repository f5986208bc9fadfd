"""The pointing-error indices (issue 38, ECSS-E-ST-60-10C): APE, RPE(window), PDE(interval) and AKE, each recomputed
here from the time series by its own short formula (windows as a reshape of whole windows of samples, the line of
sight turned by scipy's rotations), on synthetic signals with known answers and on runs."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from flexsat.app.scenario import ScenarioError, load_scenario
from flexsat.cli.main import main
from flexsat.common.params import ParameterError
from flexsat.sim.pointing import PointingSpec, pointing_indices, sight_angle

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
#: 20 s after the slew (201 samples at 10 Hz): 10 windows of 2 s, the drift 3 windows (6 s) apart.
POINTING = """
[pointing]
boresight = [1.0, 0.0, 1.0]
window_s = 2.0
drift_interval_s = 6.0
"""


def _windows(x: np.ndarray, per: int) -> np.ndarray:
    """x's whole windows of ``per`` samples, shape (K, per, d) (the last partial window dropped)."""
    k = x.shape[0] // per
    return x[: k * per].reshape(k, per, -1)


def _rpe(x: np.ndarray, per: int) -> np.ndarray:
    w = _windows(x, per)
    return (w - w.mean(axis=1, keepdims=True)).reshape(-1, x.shape[1])


def _pde(x: np.ndarray, per: int, j: int) -> np.ndarray:
    m = _windows(x, per).mean(axis=1)
    return m[j:] - m[:-j]


def _chord_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The angle between unit vectors a and b (rows), 2 asin(|a - b| / 2): exact and well conditioned."""
    return 2.0 * np.arcsin(np.linalg.norm(a - b, axis=-1) / 2.0)


# --- synthetic signals with known answers ------------------------------------------------------------

T = np.round(np.arange(0.0, 100.0 + 1e-9, 0.1), 10)


def _error(x=None, y=None, z=None) -> np.ndarray:
    e = np.zeros((T.size, 3))
    for i, v in enumerate((x, y, z)):
        if v is not None:
            e[:, i] = v
    return e


def test_sinusoid_over_whole_periods_has_rpe_equal_to_ape():
    """A sinusoid's mean over a window of whole periods is 0, so its RPE is the signal itself: RPE = APE = a."""
    a = 3e-6
    ind = pointing_indices(T, _error(y=a * np.sin(2 * np.pi * T / 2.0)), PointingSpec(window_s=10.0), 0.0)
    y = ind.axes["y"]
    assert y["rpe"]["max"] == pytest.approx(y["ape"]["max"], rel=1e-9)
    assert y["ape"]["max"] == pytest.approx(a, rel=1e-12)  # sin reaches 1 at t = 0.5 + 2 n s, on the samples
    assert y["rpe"]["sigma"] == pytest.approx(a / np.sqrt(2), rel=1e-9)  # RMS of a sine: a / sqrt 2
    # the boresight z sees the y rotation whole
    assert ind.boresight["rpe"]["max"] == pytest.approx(a, rel=1e-9)


def test_ramp_has_pde_equal_to_slope_times_interval():
    """A ramp's windowed means rise by slope x interval between windows drift_interval_s apart, whatever the start."""
    slope = 2e-7
    spec = PointingSpec(window_s=5.0, drift_interval_s=20.0)
    ind = pointing_indices(T, _error(x=slope * T + 1e-4), spec, 7.3)
    assert ind.axes["x"]["pde"]["max"] == pytest.approx(slope * 20.0, rel=1e-9)
    assert ind.axes["x"]["pde"]["sigma"] == pytest.approx(slope * 20.0, rel=1e-9)
    assert ind.metric("pde") == pytest.approx(np.rad2deg(slope * 20.0), rel=1e-9)
    # RPE of a ramp over a window of n samples 0.1 s apart: slope (n - 1) h / 2 at the window's ends
    assert ind.axes["x"]["rpe"]["max"] == pytest.approx(slope * 49 * 0.1 / 2, rel=1e-9)


def test_constant_offset_has_no_relative_or_drift_error():
    """A constant error: RPE = 0, PDE = 0, APE = the offset (the boresight's exact angle for a rotation across it)."""
    off = 1e-3
    ind = pointing_indices(T, _error(x=np.full(T.size, off)), PointingSpec(), 0.0)
    assert ind.axes["x"]["ape"]["max"] == pytest.approx(off, rel=1e-12)
    assert ind.axes["x"]["rpe"]["max"] < 1e-18 and ind.axes["x"]["pde"]["max"] < 1e-18
    assert ind.boresight["ape"]["max"] == pytest.approx(off, rel=1e-12)
    assert ind.boresight["rpe"]["max"] < 1e-18 and ind.missing.keys() == {"ake_deg"}


def test_rotation_about_the_boresight_moves_no_line_of_sight():
    ind = pointing_indices(T, _error(z=np.full(T.size, 1e-3)), PointingSpec(boresight=(0.0, 0.0, 2.0)), 0.0)
    assert ind.boresight["ape"]["max"] < 1e-15 and ind.axes["z"]["ape"]["max"] == pytest.approx(1e-3)


def test_sight_angle_is_the_angle_between_r_b_and_b_by_hand():
    """Large rotations too: the exact angle between b and R b, R from scipy's rotation vectors."""
    rng = np.random.default_rng(3)
    phi = rng.normal(size=(50, 3)) * np.array([[1e-6], [1e-3], [0.5], [2.0], [3.0]]).repeat(10, axis=0)
    b = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
    hand = _chord_angle(Rotation.from_rotvec(phi).apply(b), b)
    assert np.allclose(sight_angle(phi, b), hand, rtol=1e-12, atol=1e-15)


def test_drift_interval_must_be_a_whole_multiple_of_the_window(tmp_path, capsys):
    with pytest.raises(ParameterError, match=r"drift_interval_s = 25.*whole multiple.*window_s = 10 s"):
        PointingSpec(drift_interval_s=25.0)
    path = tmp_path / "s.toml"
    path.write_text(SMALL + "[pointing]\nwindow_s = 7.0\n")
    with pytest.raises(ScenarioError, match=r"\[pointing\] drift_interval_s = 60"):
        load_scenario(path)
    assert main(["simulate", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "drift_interval_s" in err and "Traceback" not in err


# --- on runs --------------------------------------------------------------------------------------------

def _simulate(tmp_path, text, capsys, *extra):
    path = tmp_path / "s.toml"
    path.write_text(text)
    assert main(["simulate", str(path), "--out", str(tmp_path / "o"), *extra]) == 0
    err = capsys.readouterr().err
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    return summary, np.load(tmp_path / "o" / "timeseries.npz"), err


def test_indices_of_a_run_recomputed_from_its_time_series(tmp_path, capsys):
    """e(t) from the quaternions and the target; the boresight's APE as the angle between R b and R_target b, its
    RPE and PDE on e's part across b; per axis on e's components; all from t = T (the maneuver's end)."""
    summary, ts, err = _simulate(tmp_path, SMALL + POINTING, capsys)
    b = np.array([1.0, 0.0, 1.0]) / np.sqrt(2.0)
    after = ts["t"] >= float(ts["maneuver_end"]) - 1e-9
    truth, target = Rotation.from_quat(ts["quaternion"][after]), Rotation.from_rotvec(ts["target"])
    e = (target.inv() * truth).as_rotvec()
    ape = _chord_angle(truth.apply(b), target.apply(b))
    perp = e - np.outer(e @ b, b)
    per, j = 20, 3  # 2 s at 10 Hz; 6 s / 2 s
    m, p = summary["metrics"], summary["pointing"]
    assert after.sum() == 201 and p["windows"] == 10 and p["samples"] == 201
    assert m["ape_deg"] == pytest.approx(np.rad2deg(ape.max()), rel=1e-9)
    assert m["rpe_deg"] == pytest.approx(np.rad2deg(np.linalg.norm(_rpe(perp, per), axis=1).max()), rel=1e-9)
    assert m["pde_deg"] == pytest.approx(np.rad2deg(np.linalg.norm(_pde(perp, per, j), axis=1).max()), rel=1e-9)
    assert p["boresight"]["ape_sigma_deg"] == pytest.approx(np.rad2deg(np.sqrt(np.mean(ape**2))), rel=1e-9)
    for i, axis in enumerate("xyz"):
        got = p["axes"][axis]
        assert got["ape_max_deg"] == pytest.approx(np.rad2deg(np.abs(e[:, i]).max()), rel=1e-9, abs=1e-14)
        assert got["ape_sigma_deg"] == pytest.approx(np.rad2deg(np.sqrt(np.mean(e[:, i] ** 2))), rel=1e-9, abs=1e-14)
        rpe = _rpe(e[:, [i]], per)
        assert got["rpe_max_deg"] == pytest.approx(np.rad2deg(np.abs(rpe).max()), rel=1e-9, abs=1e-14)
        assert got["rpe_sigma_deg"] == pytest.approx(np.rad2deg(np.sqrt(np.mean(rpe**2))), rel=1e-9, abs=1e-14)
        assert got["pde_max_deg"] == pytest.approx(np.rad2deg(np.abs(_pde(e[:, [i]], per, j)).max()), rel=1e-9,
                                                   abs=1e-14)
    assert m["ape_deg"] > 0 and m["rpe_deg"] > 0 and m["pde_deg"] > 0
    # the LQG's Kalman filter flies: its knowledge error (tests/test_ake_controller_kalman.py recomputes it)
    assert m["ake_deg"] >= 0 and p["axes"]["y"]["ake_max_deg"] is not None and "ake_deg" not in p["missing"]
    assert "has no value" not in err


def test_knowledge_error_of_an_mekf_run_is_estimate_against_truth(tmp_path, capsys):
    """AKE: the angle between the true line of sight R b and the MEKF's R_est b, from the maneuver's end."""
    assert main(["simulate", "slew_x_mekf", "--t-final", "200", "--out", str(tmp_path / "o")]) == 0
    capsys.readouterr()
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    ts = np.load(tmp_path / "o" / "timeseries.npz")
    after = ts["t"] >= float(ts["maneuver_end"]) - 1e-9
    b = np.array([0.0, 0.0, 1.0])
    truth, est = Rotation.from_quat(ts["quaternion"][after]), Rotation.from_quat(ts["attitude_estimate"][after])
    ake = _chord_angle(truth.apply(b), est.apply(b))
    assert summary["metrics"]["ake_deg"] == pytest.approx(np.rad2deg(ake.max()), rel=1e-9)
    known = (est.inv() * truth).as_rotvec()
    for i, axis in enumerate("xyz"):
        assert summary["pointing"]["axes"][axis]["ake_max_deg"] == pytest.approx(
            np.rad2deg(np.abs(known[:, i]).max()), rel=1e-9)
    assert "ake_deg" not in summary["pointing"]["missing"]


def test_an_index_the_span_is_too_short_for_is_none_with_a_warning_naming_the_span(tmp_path, capsys):
    """20.1 s after the slew: no 30 s window (RPE, PDE none, a warning each, naming the span they need)."""
    summary, _, err = _simulate(tmp_path, SMALL + "[pointing]\nwindow_s = 30.0\ndrift_interval_s = 30.0\n", capsys)
    assert summary["metrics"]["rpe_deg"] is None and summary["metrics"]["pde_deg"] is None
    assert summary["metrics"]["ape_deg"] > 0
    lines = [x for x in err.splitlines() if "has no value" in x]
    assert len(lines) == 2 and all(x.startswith("warning: ") for x in lines)
    assert "rpe_deg" in lines[0] and "covers 20.1 s" in lines[0] and "it needs 30 s" in lines[0]
    assert "pde_deg" in lines[1] and "need 60 s" in lines[1]
    assert set(summary["pointing"]["missing"]) == {"rpe_deg", "pde_deg"}


def test_the_defaults_ask_for_no_index_so_a_missing_drift_is_said_in_the_summary_only(tmp_path, capsys):
    """The default [pointing] on a 20.1 s span: PDE none, the reason in summary.json, no warning; a requirement on
    it asks for it: refused in a file that runs 40 s (tests/test_rev38_index_requirements.py), and a file that runs
    100 s flown for 40 s (--t-final) gives the warning."""
    summary, _, err = _simulate(tmp_path, SMALL, capsys)
    assert summary["metrics"]["pde_deg"] is None and "need 70 s" in summary["pointing"]["missing"]["pde_deg"]
    assert "has no value" not in err
    req = '[[requirements]]\nname = "drift"\nmetric = "pde_deg"\nmax = 1.0\n'
    summary, _, err = _simulate(tmp_path, SMALL.replace("t_final = 40.0", "t_final = 100.0") + req, capsys,
                                "--t-final", "40")
    assert "warning: pde_deg has no value" in err
    judged = summary["requirements"][0]
    assert judged["value"] is None and judged["pass"] is False


def test_rpe_requirement_is_judged_and_verified_in_a_campaign(tmp_path, capsys):
    """`metric = "rpe_deg"`: the run's value, its margin, and in a campaign the runs.csv column, the statistics and
    the verification at the campaign's confidence."""
    req = '[[requirements]]\nname = "jitter"\nmetric = "rpe_deg"\nmax = 1.0\n'
    summary, _, _ = _simulate(tmp_path, SMALL + POINTING + req, capsys)
    judged = summary["requirements"][0]
    assert judged["value"] == summary["metrics"]["rpe_deg"] and judged["pass"]
    assert judged["margin"] == pytest.approx(1.0 - judged["value"], rel=1e-12)
    path = tmp_path / "c.toml"
    path.write_text(SMALL + POINTING + req + '[dispersions]\n"model.damping" = { dist = "uniform", low = 0.002, '
                    'high = 0.01 }\n')
    assert main(["campaign", str(path), "--runs", "3", "--confidence", "0.9", "--out", str(tmp_path / "c")]) == 0
    capsys.readouterr()
    import csv

    rows = list(csv.DictReader((tmp_path / "c" / "runs.csv").open()))
    values = np.array([float(r["rpe_deg"]) for r in rows])
    assert all(float(r["req_jitter"]) == float(r["rpe_deg"]) and r["pass_jitter"] == "1" for r in rows)
    assert np.ptp(values) > 0  # the damping's draws move it
    stats = json.loads((tmp_path / "c" / "campaign.json").read_text())
    assert stats["metrics"]["rpe_deg"]["max"] == pytest.approx(values.max(), rel=1e-9)
    assert stats["metrics"]["ape_deg"]["count"] == 3 and stats["metrics"]["pde_deg"]["count"] == 3
    v = stats["verification"]["jitter"]
    assert v["confidence"] == 0.9 and v["passed"] == 3 and v["lower_bound"] == pytest.approx(0.1 ** (1 / 3))


def test_knowledge_error_requirement_needs_an_estimator(tmp_path):
    """No MEKF and an LQR on the truth's state (no Kalman filter): nothing estimates, an AKE requirement is refused."""
    path = tmp_path / "s.toml"
    path.write_text(SMALL + '[controller]\nmodal_feedback = "truth"\n'
                    '[[requirements]]\nname = "know"\nmetric = "ake_deg"\nmax = 1.0\n')
    with pytest.raises(ScenarioError, match="ake_deg.*does not report it"):
        load_scenario(path)


def test_a_span_after_the_run_leaves_every_index_none_and_plots_nothing_with_warnings(tmp_path, capsys):
    """[pointing] start_after_s past the run's end: APE, RPE, PDE none, each a warning; --plots says it cannot."""
    summary, _, err = _simulate(tmp_path, SMALL + "[pointing]\nstart_after_s = 50.0\n", capsys, "--plots")
    assert [summary["metrics"][k] for k in ("ape_deg", "rpe_deg", "pde_deg")] == [None, None, None]
    assert "warning: ape_deg has no value" in err and "needs the run to reach t = 70 s" in err
    assert "warning: --plots:" in err and "pointing.png not written" in err
    assert not (tmp_path / "o" / "pointing.png").exists() and (tmp_path / "o" / "summary.json").exists()


def test_a_window_shorter_than_two_control_periods_is_refused_before_the_run(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text(SMALL + "[pointing]\nwindow_s = 0.15\ndrift_interval_s = 0.15\n")
    assert main(["simulate", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "[pointing] window_s = 0.15" in err and "0.2 s" in err
    assert not (tmp_path / "o").exists()
