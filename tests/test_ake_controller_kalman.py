"""The knowledge error of the controller's own Kalman filter (issue 38): the LQG's and the MPC's estimate of the
attitude error is recorded on both loops (``controller_attitude_estimate``), and the AKE is the true attitude error
minus it where no MEKF flies."""

from __future__ import annotations

import json

import numpy as np
import pytest
from flexsat.controllers.lqr import LQR
from flexsat.controllers.mpc import MPC
from scipy.spatial.transform import Rotation

from flexsat import ControlLoop, RunOptions, SimulationOptions, Slew, reduced_model, simulate, solve_global_modes
from flexsat.cli.main import main
from flexsat.dynamics.stepper import _compiler
from flexsat.sim.pointing import PointingSpec

from .test_point_indices import SMALL

compiled = pytest.mark.skipif(_compiler() is None, reason="no C compiler on this machine")


@pytest.fixture(scope="module")
def model3(table2):
    return reduced_model(solve_global_modes(table2, 7, 3), 3)


def _run(model, make, compile, t_final=60.0, angle=10.0):
    opts = RunOptions(simulation=SimulationOptions(t_final=t_final, method="linear", compile=compile),
                      loop=ControlLoop(rate_hz=10.0, torque_limit=0.5))
    return simulate(model, make(), Slew(axis=(0.3, 1.0, 0.2), angle_deg=angle, duration=12.0), opts)


@compiled
@pytest.mark.parametrize("make", [lambda: LQR(noise_seed=5), lambda: MPC(horizon=15)], ids=["lqr-noise", "mpc"])
def test_the_compiled_and_the_python_loop_record_the_same_kalman_estimate(make, model3, loop_cache):
    fast, ref = (_run(model3, make, c) for c in ("auto", "never"))
    assert fast.loop == "compiled" and ref.loop == "python"
    a, b = fast.controller_attitude_estimate, ref.controller_attitude_estimate
    assert a.shape == b.shape == (fast.t.size, 3)
    assert np.max(np.abs(a - b)) <= 1e-10 * np.abs(b).max()
    assert np.abs(b).max() > 1e-3  # it follows the slew's tracking error, not zeros
    assert fast.metrics().extra["ake_deg"] == pytest.approx(ref.metrics().extra["ake_deg"], rel=1e-6, abs=1e-14)


def test_a_controller_without_a_kalman_filter_records_no_estimate(model3):
    run = _run(model3, lambda: LQR(modal_feedback="truth"), "never", t_final=15.0)
    assert run.controller_attitude_estimate is None and run.knowledge_error() is None
    assert "ake_deg" not in run.metrics().extra and "ake_deg" in run.metrics().pointing.missing


def test_the_knowledge_error_of_the_seeded_lqg_is_below_its_measurement_noise(model3):
    """At rest with the LQR's seeded measurement noise (attitude_noise 1e-5 rad 1 sigma per axis): the filter's
    knowledge error e - e_hat is zero-mean and its 1 sigma well under the noise's. A filter that did nothing
    (x_hat = the measurement) would have the noise's own 1 sigma, 1e-5 rad."""
    sigma = 1e-5
    run = _run(model3, lambda: LQR(noise_seed=11, attitude_noise=sigma), "never", t_final=300.0, angle=0.0)
    rest = run.t >= 50.0
    ke = (run.attitude_error - run.controller_attitude_estimate)[rest]
    one_sigma = np.sqrt(np.mean(ke**2, axis=0))
    assert np.all(one_sigma < 0.3 * sigma), one_sigma
    assert np.all(np.abs(ke.mean(axis=0)) < 4 * one_sigma / np.sqrt(rest.sum() / 50)), ke.mean(axis=0)
    # the measurement the filter saw is worse than its estimate: the noise is in the measurement, not the truth
    assert np.all(np.sqrt(np.mean(run.attitude_error[rest] ** 2, axis=0)) < sigma)


def test_ake_recomputed_from_the_series_by_an_independent_formula(model3):
    """AKE after ECSS-E-ST-60-10C with the LQG's estimate: e_k = e - e_hat, e the true attitude error to the
    reference recomputed from the quaternions (scipy's rotations); the boresight's AKE the angle between b and
    exp(e_k) b, per axis max and RMS of |e_k|, from the maneuver's end."""
    run = _run(model3, lambda: LQR(noise_seed=2), "never", t_final=60.0)
    spec = PointingSpec(boresight=(1.0, 0.0, 1.0))
    m = run.metrics(pointing=spec)
    after = run.t >= run.maneuver_end - 1e-9
    b = np.array([1.0, 0.0, 1.0]) / np.sqrt(2.0)
    truth = Rotation.from_quat(run.quaternion[after])
    e = (Rotation.from_rotvec(run.reference[after]).inv() * truth).as_rotvec()
    d = e - run.controller_attitude_estimate[after]
    u = Rotation.from_rotvec(d).apply(b)
    angle = np.arctan2(np.linalg.norm(np.cross(b, u), axis=1), u @ b)
    assert m.extra["ake_deg"] == pytest.approx(np.rad2deg(angle.max()), rel=1e-7)
    assert m.pointing.boresight["ake"]["sigma"] == pytest.approx(np.sqrt(np.mean(angle**2)), rel=1e-7)
    for i, axis in enumerate("xyz"):
        assert m.pointing.axes[axis]["ake"]["max"] == pytest.approx(np.abs(d[:, i]).max(), rel=1e-7)
        assert m.pointing.axes[axis]["ake"]["sigma"] == pytest.approx(np.sqrt(np.mean(d[:, i] ** 2)), rel=1e-7)


def test_the_default_controllers_run_reports_ake_in_the_summary_and_the_series(tmp_path, capsys):
    """The CLI: the LQG's run has ake_deg in summary.json's metrics, the estimate in timeseries.npz with its unit,
    and a requirement on ake_deg is accepted (it was refused: "does not report it")."""
    path = tmp_path / "s.toml"
    path.write_text(SMALL + '[[requirements]]\nname = "know"\nmetric = "ake_deg"\nmax = 1.0\n')
    assert main(["simulate", str(path), "--out", str(tmp_path / "o")]) == 0
    capsys.readouterr()
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    ts = np.load(tmp_path / "o" / "timeseries.npz")
    after = ts["t"] >= float(ts["maneuver_end"]) - 1e-9
    d = (ts["attitude_error"] - ts["controller_attitude_estimate"])[after]
    b = np.array([0.0, 0.0, 1.0])
    across = np.linalg.norm(d - np.outer(d @ b, b), axis=1)  # small angles: the line of sight's error
    assert summary["metrics"]["ake_deg"] == pytest.approx(np.rad2deg(across.max()), rel=1e-6)
    assert "ake_deg" not in summary["pointing"]["missing"]
    assert summary["requirements"][0]["value"] == summary["metrics"]["ake_deg"]
    assert json.loads(str(ts["units"]))["controller_attitude_estimate"].startswith("rad")


def test_the_mekf_takes_precedence_over_the_controllers_kalman_filter(model3):
    """An LQG behind an MEKF: both estimates are recorded, the AKE is the MEKF's (the attitude the controller is
    shown), and the controller's own knowledge error is still there to read."""
    from flexsat.hardware.estimator import Estimator
    from flexsat.hardware.sensors import Sensors

    opts = RunOptions(simulation=SimulationOptions(t_final=30.0, method="linear", compile="never"),
                      loop=ControlLoop(rate_hz=10.0, torque_limit=0.5), sensors=Sensors(seed=3),
                      estimator=Estimator(type="mekf"))
    run = simulate(model3, LQR(), Slew(axis=(0.0, 1.0, 0.0), angle_deg=2.0, duration=12.0), opts)
    assert run.attitude_estimate is not None and run.controller_attitude_estimate is not None
    assert np.array_equal(run.knowledge_error(), run.estimation_error)
    after = run.t >= run.maneuver_end - 1e-9
    mekf = np.abs(run.estimation_error[after]).max(axis=0)
    assert run.metrics().pointing.axes["y"]["ake"]["max"] == pytest.approx(mekf[1], rel=1e-12)
    assert not np.allclose(run.controller_knowledge_error[after], run.estimation_error[after])
