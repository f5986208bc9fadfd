"""Every metric in summary.json means what the README defines: recomputed here from timeseries.npz
alone; feasibility warnings against analytic torques; the translation-free export designs an LQR."""

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from flexsat import (
    ControlLoop,
    RunOptions,
    SimulationOptions,
    Slew,
    Spacecraft,
    reduced_model,
    simulate,
    solve_global_modes,
)
from flexsat.cli.main import main


def _run(tmp_path, *args):
    out = tmp_path / "run"
    assert main(["simulate", *args, "--out", str(out)]) == 0
    return json.loads((out / "summary.json").read_text()), np.load(out / "timeseries.npz")


def test_summary_metrics_recomputed_from_the_time_series(tmp_path):
    summary, ts = _run(tmp_path, "scenarios/slew_x_20m_pd.toml", "--method", "linear", "--t-final", "200")
    m, t = summary["metrics"], ts["t"]
    tol, end = m["pointing_tolerance_deg"], float(ts["maneuver_end"])
    # pointing error: angle between attitude and target, from the quaternions (scipy as the reference)
    err = np.rad2deg((Rotation.from_rotvec(ts["target"]).inv() * Rotation.from_quat(ts["quaternion"])).magnitude())
    assert np.allclose(err, ts["pointing_error_deg"], atol=1e-9)
    assert m["final_pointing_error_deg"] == pytest.approx(err[-1], abs=1e-12)
    outside = np.flatnonzero(err >= tol)
    settle_abs = t[outside[-1] + 1]  # first instant from which it stays within tolerance
    assert m["slew_settle_time_s"] == pytest.approx(settle_abs)
    assert m["settling_time_s"] == pytest.approx(max(0.0, settle_abs - end))
    assert m["settling_time_s"] > 5  # this baseline really settles after the slew (94 s: 0.033 rad/s, criteria-tuned)
    during = t <= end
    track = np.rad2deg(np.linalg.norm(ts["attitude_error"][during], axis=1)).max()
    assert m["max_tracking_error_deg"] == pytest.approx(track)
    after = t >= end
    assert m["residual_tip_amplitude_m"] == pytest.approx(np.abs(ts["tip_points"][after]).max())
    window = (t >= m["window_s"][0]) & (t <= m["window_s"][1])
    assert m["rms_pointing_error_deg"] == pytest.approx(np.sqrt(np.mean(err[window] ** 2)))
    at_limit = np.any(np.abs(ts["torque"][:-1]) >= 0.999 * ts["torque_limit"], axis=1)
    assert m["saturation_fraction"] == pytest.approx(at_limit.mean())
    assert m["max_torque_nm"] == pytest.approx(np.abs(ts["torque"][:-1]).max())
    names = list(ts["tip_point_names"])
    assert names[0] == "tip_right" and ts["tip_points"].shape[1] == len(names) == 6
    units = json.loads(str(ts["units"]))
    assert units["t"] == "s" and units["body_rate"].startswith("rad/s") and units["pointing_error_deg"] == "deg"


def test_saturation_counts_the_mpc_riding_its_limit(modes_11x7):
    """The MPC keeps its command inside the bound, so command = applied; the metric still counts the
    samples at the limit."""
    from flexsat.controllers.mpc import MPC

    model = reduced_model(modes_11x7, 12)
    res = simulate(model, MPC(), Slew(angle_deg=30.0, duration=40.0),
                   RunOptions(simulation=SimulationOptions(t_final=50.0, method="linear"),
                              loop=ControlLoop(rate_hz=10.0, torque_limit=0.3)))
    m = res.metrics()
    assert np.abs(res.torque_command - res.torque).max() < 1e-9
    assert m.saturation_fraction == pytest.approx(np.mean(np.any(np.abs(res.torque[:-1]) >= 0.2997, axis=1)))
    assert m.saturation_fraction > 0.2


def test_torque_warning_against_the_analytic_peak(tmp_path, capsys):
    """About a principal axis the reference needs I theta'' at most I 10 sqrt(3)/3 angle / T^2."""
    sc = Spacecraft.table2()
    model = reduced_model(solve_global_modes(sc, 11, 7), 12)
    inertia_y = model.attitude_matrices()[0][1, 1]
    angle, duration = np.deg2rad(30.0), 20.0
    peak = inertia_y * 10 * np.sqrt(3) / 3 * angle / duration**2
    path = tmp_path / "s.toml"
    path.write_text(f"[maneuver]\nangle_deg = 30.0\nduration = {duration}\n[controller]\ntorque_limit = 1.0\n"
                    "[simulation]\nt_final = 30.0\nmethod = 'linear'\n")
    summary, _ = _run(tmp_path, str(path))
    err = capsys.readouterr().err
    assert f"warning: peak reference torque {peak:.3g} N m about y exceeds the 1 N m limit" in err
    assert any(w.startswith(f"peak reference torque {peak:.3g} N m about y") for w in summary["warnings"])
    assert not any("about x" in w or "about z" in w for w in summary["warnings"])


def test_gyroscopic_feedforward_carries_the_cross_axis_torque():
    """Stiff panels (the rigid limit), a [1, 1, 0] slew: Euler's equation needs w x I w about z; the
    LQR's feed-forward supplies it, so the applied T_z matches it and the tracking error stays small."""
    from flexsat.controllers.lqr import LQR

    sc = Spacecraft.table2().replace(youngs_modulus=6.89e12, hub_inertia=[100.0, 300.0, 350.0])
    model = reduced_model(solve_global_modes(sc, 7, 3), 4)
    slew = Slew(axis=(1.0, 1.0, 0.0), angle_deg=60.0, duration=60.0)
    res = simulate(model, LQR(), slew, RunOptions(simulation=SimulationOptions(t_final=60.0, method="nonlinear"),
                                                  loop=ControlLoop(rate_hz=10.0, torque_limit=50.0)))
    need = slew.required_torque(model.attitude_matrices()[0][:3, :3], res.t)
    assert np.abs(need[:, 2]).max() > 0.05  # a real cross-axis demand, N m
    assert np.abs(res.torque[:-1, 2] - need[:-1, 2]).max() < 0.05 * np.abs(need[:, 2]).max()
    assert np.rad2deg(np.linalg.norm(res.attitude_error, axis=1)).max() < 0.01


def test_tip_bound_that_binds_is_reported(tmp_path, capsys):
    summary, _ = _run(tmp_path, "scenarios/slew_y_mpc_tip_bound.toml", "--method", "linear", "--t-final", "140")
    text = " ".join(summary["warnings"])
    assert "tip bound 0.5 mm active at" in text and summary["metrics"]["tip_bound_active_steps"] > 0
    assert "warning: slew_y_mpc_tip_bound" not in capsys.readouterr().err  # simulate names no scenario


def test_open_loop_profile_without_maneuver_reports_no_pointing(tmp_path, capsys):
    path = tmp_path / "ol.toml"
    path.write_text("[controller]\ntype = 'open-loop'\ntorque_profile = [[0, 2, 0, 1, 0], [2, 4, 0, -1, 0]]\n"
                    "[simulation]\nt_final = 10.0\nmethod = 'linear'\n")
    summary, ts = _run(tmp_path, str(path))
    m = summary["metrics"]
    assert m["final_pointing_error_deg"] is None and m["settling_time_s"] is None
    assert summary["scenario"]["maneuver"] is None and summary["warnings"] == []
    assert "no maneuver" in capsys.readouterr().out
    assert np.abs(ts["attitude"][-1, 1]) > 0  # the profile did turn the spacecraft


def test_translation_free_export_designs_a_stable_lqr(tmp_path):
    """control.lqr fails on the full model's torque inputs (translation is uncontrollable); on the
    exported translation-free model it succeeds and the closed loop is stable."""
    import control

    path = tmp_path / "att.npz"
    assert main(["statespace", "--modes", "6", "--no-translation", "--out", str(path)]) == 0
    data = np.load(path)
    a, b = data["A"], data["B"]
    assert a.shape == (18, 18) and list(data["input_names"]) == ["T_x", "T_y", "T_z"]
    assert json.loads(str(data["units"]))["eta_1_dot"] == "kg^1/2 m/s" and int(data["mt"]) == 11
    k, _, poles = control.lqr(a, b, np.eye(18), np.eye(3))
    assert np.max(poles.real) < 0
    assert np.max(np.linalg.eigvals(a - b @ k).real) < 0


def test_named_subsystem_keeps_state_names(modes_11x7):
    g = reduced_model(modes_11x7, 4).to_statespace(inputs=["T_y"], outputs=["theta_y", "tip_right"])
    assert g.state_labels[:4] == ["x", "y", "z", "theta_x"] and g.output_labels == ["theta_y", "tip_right"]
    with pytest.raises(ValueError, match="not signals of this model"):
        reduced_model(modes_11x7, 4).to_statespace(inputs=["T_q"])
