"""``flexsat noise`` (flexsat.app.noise): the prediction against a long seeded simulation, each source's share
adding up to the total, and what it refuses (issue 38)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
NOISE = ROOT / "scenarios" / "slew_y_noise.toml"


def _windowed(e: np.ndarray, dt: float, window_s: float) -> np.ndarray:
    """RPE(Dt) samples: e minus the mean of e over its window (consecutive, non-overlapping windows of Dt from the
    first sample; a last partial window left out), shape (n, 3)."""
    n = int(round(window_s / dt))
    k = e.shape[0] // n * n
    w = e[:k].reshape(-1, n, 3)
    return (w - w.mean(axis=1, keepdims=True)).reshape(-1, 3)


def test_prediction_matches_a_long_seeded_simulation_within_15_percent():
    """slew_y_noise (the LQG, attitude_noise 1e-5 rad, rate_noise 1e-6 rad/s, 12 modes, nonlinear plant, 2000 s at
    rest): the 1 sigma attitude error and the RPE over 10 s per axis, from the run's time series after [pointing]
    start_after_s, against flexsat noise."""
    from flexsat.app.noise import predict_noise
    from flexsat.app.run import run_scenario
    from flexsat.app.scenario import load_scenario

    sc = load_scenario(NOISE)
    pred = predict_noise(sc)
    res = run_scenario(sc).result
    start = sc.maneuver.duration + sc.pointing.start_after_s
    e = res.attitude_error[res.t >= start - 1e-9]
    dt = float(res.t[1] - res.t[0])
    assert dt == pytest.approx(pred.dt)
    assert e.shape[0] * dt > 1800.0
    sigma = np.sqrt(np.mean(e**2, axis=0))
    rpe = np.sqrt(np.mean(_windowed(e, dt, sc.pointing.window_s) ** 2, axis=0))
    np.testing.assert_allclose(sigma, pred.sigma_rad, rtol=0.15)
    np.testing.assert_allclose(rpe, pred.rpe_rad, rtol=0.15)
    assert np.all(pred.rpe_rad < 0.7 * pred.sigma_rad)  # the window removes the low frequencies: a real cut


def test_mekf_sources_match_a_long_seeded_run_within_15_percent(tmp_path):
    """slew_x_mekf at rest (its gravity gradient and initial offset taken out, linear plant, 2060 s): the star
    tracker's and the gyro's noise through the MEKF and the PD, sigma (about the run's mean: the MEKF's bias
    offset is no jitter) and RPE over 10 s per axis from 300 s, against flexsat noise."""
    from flexsat.app.noise import predict_noise
    from flexsat.app.run import run_scenario
    from flexsat.app.scenario import load_scenario

    text = (ROOT / "scenarios" / "slew_x_mekf.toml").read_text()
    edits = (("orbit_altitude_km = 700.0", ""), ("attitude_deg = [0.05, -0.03, 0.02]", "attitude_deg = [0, 0, 0]"),
             ("t_final = 600.0", "t_final = 2060.0"), ('method = "nonlinear"', 'method = "linear"'))
    for old, new in edits:
        assert old in text
        text = text.replace(old, new)
    path = tmp_path / "mekf_rest.toml"
    path.write_text(text)
    sc = load_scenario(path)
    pred = predict_noise(sc)
    assert set(pred.sources) == {"star tracker", "gyro angle random walk", "gyro rate random walk"}
    res = run_scenario(sc).result
    e = res.attitude_error[res.t >= 300.0]
    e = e - e.mean(axis=0)
    dt = float(res.t[1] - res.t[0])
    np.testing.assert_allclose(e.std(axis=0), pred.sigma_rad, rtol=0.15)
    np.testing.assert_allclose(np.sqrt(np.mean(_windowed(e, dt, 10.0) ** 2, axis=0)), pred.rpe_rad, rtol=0.15)


def test_tip_accelerometer_noise_matches_a_seeded_run():
    """[sensors] tip_accelerometers (tip_right, tip_left, 1e-3 m/s^2) into the LQG's Kalman filter, 4 modes, linear
    plant: the pitch jitter they cause (the only source), predicted against 775 s at rest of a seeded run, 15 %."""
    from flexsat.app.noise import predict_noise
    from flexsat.app.run import run_scenario
    from flexsat.app.scenario import scenario_from_dict

    sc = scenario_from_dict({"model": {"modes": 4},
                             "sensors": {"tip_accelerometers": ["tip_right", "tip_left"], "accelerometer_noise": 1e-3,
                                         "seed": 3},
                             "simulation": {"method": "linear", "t_final": 1075.0}})
    pred = predict_noise(sc)
    assert list(pred.sources) == ["tip accelerometers"]
    res = run_scenario(sc).result
    e = res.attitude_error[res.t >= 300.0]
    assert np.sqrt(np.mean(e[:, 1] ** 2)) == pytest.approx(pred.sigma_rad[1], rel=0.15)


@pytest.fixture(scope="module")
def mekf_with_sinusoid(tmp_path_factory):
    """slew_x_mekf (star tracker, gyro ARW and RRW into an MEKF, PD) with a sinusoidal torque added."""
    text = (ROOT / "scenarios" / "slew_x_mekf.toml").read_text()
    text = text.replace("orbit_altitude_km = 700.0", "sinusoid_amplitude = [2e-4, 0.0, 1e-4]\n"
                        "sinusoid_frequency_hz = 0.05")
    path = tmp_path_factory.mktemp("noise") / "mekf_sin.toml"
    path.write_text(text)
    from flexsat.app.noise import predict_noise
    from flexsat.app.scenario import load_scenario

    return predict_noise(load_scenario(path))


def test_source_shares_add_up_to_the_total(mekf_with_sinusoid):
    pred = mekf_with_sinusoid
    assert set(pred.sources) == {"star tracker", "gyro angle random walk", "gyro rate random walk", "sinusoid"}
    var = sum(s["variance_rad2"] for s in pred.sources.values())
    rvar = sum(s["rpe_variance_rad2"] for s in pred.sources.values())
    np.testing.assert_allclose(var, pred.sigma_rad**2, rtol=1e-12)
    np.testing.assert_allclose(rvar, pred.rpe_rad**2, rtol=1e-12)
    out = pred.to_dict()
    for axis in "xyz":
        shares = [s["axes"][axis]["share"] for s in out["sources"].values()]
        assert math.isclose(sum(shares), 1.0, rel_tol=1e-12)
        assert all(0.0 < s < 1.0 for s in shares)
    # the white sources' PSD integrates to their Lyapunov variance (the grid resolves the loop's poles)
    for axis in "xyz":
        assert out["psd_integral_rad2"][axis] == pytest.approx(out["white_variance_rad2"][axis], rel=1e-3)
    line = pred.sources["sinusoid"]
    assert line["variance_rad2"][1] < 1e-6 * line["variance_rad2"][0]  # no torque about y: no line there


def test_sinusoid_line_against_a_nonlinear_run(tmp_path):
    """A sinusoidal torque (1e-4, 2e-4, 0) N m at 0.37 Hz on the LQG at rest, no noise: the line's 1 sigma
    |Y| / sqrt(2) per axis against the nonlinear run's (the attitude error's standard deviation once the slew's
    transient is gone, t >= 400 s) to 2 %; its RPE the line's (1 - sinc^2(pi f Dt)) share."""
    from flexsat.app.noise import predict_noise
    from flexsat.app.run import run_scenario
    from flexsat.app.scenario import load_scenario

    text = (ROOT / "scenarios" / "slew_y_lqr_kalman.toml").read_text()
    text = text.replace("noise_seed = 1 ", "# ").replace("t_final = 135.0", "t_final = 600.0")
    path = tmp_path / "sin.toml"
    path.write_text(text + "\n[disturbances]\nsinusoid_amplitude = [1e-4, 2e-4, 0.0]\nsinusoid_frequency_hz = 0.37\n")
    sc = load_scenario(path)
    pred = predict_noise(sc)
    assert list(pred.sources) == ["sinusoid"]
    res = run_scenario(sc).result
    e = res.attitude_error[res.t >= 400.0]
    sim = e.std(axis=0)
    np.testing.assert_allclose(sim[:2], pred.sigma_rad[:2], rtol=0.02)
    assert sim[2] < 1e-3 * sim[0] and pred.sigma_rad[2] < 1e-6 * pred.sigma_rad[0]
    src = pred.sources["sinusoid"]
    kept = (np.sinc(0.37 * 10.0) / np.sinc(0.37 * pred.dt)) ** 2  # the mean of 10 s / dt samples
    np.testing.assert_allclose(src["rpe_variance_rad2"], src["variance_rad2"] * (1 - kept), rtol=1e-12)


def test_cli_json_and_plot(tmp_path, capsys):
    from flexsat.cli.main import main

    png = tmp_path / "noise.png"
    assert main(["noise", str(NOISE), "--json", "--plot", str(png)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert png.stat().st_size > 10_000
    assert out["window_s"] == 10.0 and out["dt_s"] == pytest.approx(0.1)
    for axis in "xyz":
        assert 0 < out["axes"][axis]["rpe_rad"] < out["axes"][axis]["sigma_rad"] < 1e-5
    assert list(out["sources"]) == ["controller measurement"]
    assert main(["noise", str(NOISE)]) == 0
    text = capsys.readouterr().out
    assert "controller measurement" in text and "total" in text


@pytest.mark.parametrize(("name", "edit", "words"), [
    ("slew_y_open_loop.toml", None, ("[controller] type = 'open-loop'", "no linear feedback law")),
    ("slew_y_lqr.toml", None, ("no noise source", "noise_seed")),
    ("slew_y_lqr_kalman.toml", ("[simulation]", "[actuators]\ntransport_delay_s = 0.4\n[simulation]"),
     ("[controller]", "as flown on the truth is not stable", "max |z|")),
])
def test_refuses_what_it_cannot_predict(tmp_path, capsys, name, edit, words):
    from flexsat.cli.main import main

    text = (ROOT / "scenarios" / name).read_text()
    if edit:
        assert edit[0] in text
        text = text.replace(*edit)
    path = tmp_path / name
    path.write_text(text)
    assert main(["noise", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert str(path) in err
    for w in words:
        assert w in err, err
