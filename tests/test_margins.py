"""Loop margins against closed forms and theorems, and the LQG law against the separation principle
(issue #22)."""

import numpy as np
import pytest
from flexsat.controllers.design import DesignModel, Feedback
from flexsat.controllers.lqr import LQR
from flexsat.controllers.margins import closed_loop_matrix, loop_margins
from scipy.optimize import brentq

from flexsat import Spacecraft, solve_global_modes
from flexsat.dynamics.equations import zoh_matrices
from flexsat.model.interface import ControlContext
from flexsat.model.maneuver import Slew
from flexsat.model.reduced import reduced_model

INERTIA = np.diag([120.0, 250.0, 310.0])
WN, ZETA = 0.3, 0.7


def rigid_design(dt: float) -> DesignModel:
    """theta'' = J^-1 T (no modes), exactly ZOH-sampled."""
    a = np.zeros((6, 6))
    a[0:3, 3:6] = np.eye(3)
    b = np.vstack([np.zeros((3, 3)), np.linalg.inv(INERTIA)])
    phi, gamma = zoh_matrices(a, b, dt)
    return DesignModel(a, b, phi, gamma, np.zeros((6, 6)), INERTIA, dt, 0, np.zeros(0), np.zeros((3, 0)))


def pd_feedback(wn: float = WN, zeta: float = ZETA) -> Feedback:
    d = -np.hstack([INERTIA * wn**2, INERTIA * 2 * zeta * wn])
    return Feedback(np.zeros((0, 0)), np.zeros((0, 6)), np.zeros((3, 0)), d, "sensors")


def sampled_pd_loop(w: float, dt: float) -> complex:
    """The exact sampled loop of PD on a ZOH double integrator (J cancels), from the pulse transfer
    functions T^2 (z + 1) / (2 (z - 1)^2) (angle) and T / (z - 1) (rate) at z = exp(2 j h), h = w T / 2:
    l = exp(-j h) [-w_n^2 (T/2)^2 cos h / sin^2 h + 2 zeta w_n (T/2) / (j sin h)]."""
    h = w * dt / 2
    pos = -(dt / 2) ** 2 * np.cos(h) / np.sin(h) ** 2
    rate = (dt / 2) / (1j * np.sin(h))
    return np.exp(-1j * h) * (WN**2 * pos + 2 * ZETA * WN * rate)


def test_double_integrator_pd_phase_margin_matches_the_closed_form():
    """Continuous: w_c^2 = w_n^2 (2 zeta^2 + sqrt(4 zeta^4 + 1)), PM = atan(2 zeta w_c / w_n); sampled with a
    ZOH the loop is the closed form above (PM lower by about the half-sample lag w_c T / 2), and its
    phase crossover is the Nyquist rate, where l = -zeta w_n T: GM = -20 log10(zeta w_n T)."""
    dt = 0.1
    res = loop_margins(rigid_design(dt), pd_feedback())
    wc_exact = brentq(lambda w: abs(sampled_pd_loop(w, dt)) - 1.0, 0.05, 3.0, xtol=1e-14)
    pm_exact = 180.0 + np.degrees(np.angle(sampled_pd_loop(wc_exact, dt)))
    wc_cont = WN * np.sqrt(2 * ZETA**2 + np.sqrt(4 * ZETA**4 + 1))
    pm_cont = np.degrees(np.arctan(2 * ZETA * wc_cont / WN))
    for axis in "xyz":
        m = res["axes"][axis]
        assert m["phase_margin_deg"] == pytest.approx(pm_exact, abs=1e-7)
        assert m["crossover_hz"] * 2 * np.pi == pytest.approx(wc_exact, rel=1e-9)
        assert m["phase_margin_deg"] == pytest.approx(pm_cont - np.degrees(wc_cont * dt / 2), abs=0.01)
        assert m["gain_margin_db"] == pytest.approx(-20 * np.log10(ZETA * WN * dt), abs=1e-9)
        assert m["gain_margin_hz"] == pytest.approx(0.5 / dt, rel=1e-12)
    assert res["closed_loop_stable"]


@pytest.mark.parametrize("delay", [1, 3])
def test_a_delay_lowers_the_phase_margin_by_wc_tau(delay):
    """z^-d has unit gain and phase -w d T: the crossover stays, the PM drops by w_c tau exactly."""
    dt = 0.1
    dm = rigid_design(dt)
    base = loop_margins(dm, pd_feedback())["axes"]["y"]
    late = loop_margins(dm, pd_feedback(), delay=delay)["axes"]["y"]
    wc = 2 * np.pi * base["crossover_hz"]
    assert late["crossover_hz"] == pytest.approx(base["crossover_hz"], rel=1e-9)
    assert late["phase_margin_deg"] == pytest.approx(base["phase_margin_deg"] - np.degrees(wc * delay * dt), abs=1e-7)


def test_a_loop_with_no_gain_crossover_reports_null_with_a_note():
    """A body held by a spring, theta'' = -w0^2 theta - 2 zeta0 w0 theta' + T / J, under the attitude feedback
    T = -J g theta: l = g / (w0^2 - w^2 + 2 j zeta0 w0 w) (continuous), |l| <= g / (2 zeta0 w0 sqrt(w0^2 -
    zeta0^2 w0^2)) ~ 0.05 everywhere (the ZOH changes it by ~(w dt)^2), so there is no gain crossover at any
    frequency: the phase margin is null, with a note. (A PD on the rigid body at w_n = 1e-5 rad/s, this test
    before, does cross over, at 1.5e-5 rad/s: tests/test_reliability_round4_ctl.py.)"""
    w0, zeta0, g, dt = 1.0, 0.5, 0.05, 0.1
    a = np.zeros((6, 6))
    a[0:3, 3:6] = np.eye(3)
    a[3:6, 0:3], a[3:6, 3:6] = -w0**2 * np.eye(3), -2 * zeta0 * w0 * np.eye(3)
    b = np.vstack([np.zeros((3, 3)), np.linalg.inv(INERTIA)])
    phi, gamma = zoh_matrices(a, b, dt)
    dm = DesignModel(a, b, phi, gamma, np.zeros((6, 6)), INERTIA, dt, 0, np.zeros(0), np.zeros((3, 0)))
    d = -np.hstack([INERTIA * g, np.zeros((3, 3))])
    res = loop_margins(dm, Feedback(np.zeros((0, 0)), np.zeros((0, 6)), np.zeros((3, 0)), d, "sensors"))
    m = res["axes"]["x"]
    assert res["closed_loop_stable"] and m["phase_margin_deg"] is None and "phase margin infinite" in m["note"]


def test_an_unstable_loop_has_no_margins():
    """Rate feedback alone leaves the rigid attitude at z = 1: not strictly stable, so no margins."""
    d = -np.hstack([np.zeros((3, 3)), INERTIA * 0.1])
    res = loop_margins(rigid_design(0.1), Feedback(np.zeros((0, 0)), np.zeros((0, 6)), np.zeros((3, 0)), d))
    assert not res["closed_loop_stable"] and "axes" not in res and "undefined" in res["note"]


@pytest.fixture(scope="module")
def model4():
    return reduced_model(solve_global_modes(Spacecraft.table2(), 7, 3), 4)


def _designed(model, **kw):
    ctrl = LQR(**kw)
    ctrl.reset(ControlContext(model, 0.1, np.ones(3), Slew.from_degrees([0, 1, 0], 10.0, 40.0)))
    return ctrl


def test_lqg_closed_loop_poles_are_the_regulator_and_estimator_poles(model4):
    """Separation principle: the LQG loop's eigenvalues are eig(Phi - Gamma K) and eig((I - L H) Phi)
    (plus zeros for the history slots)."""
    ctrl = _designed(model4)
    dm = ctrl.dm
    cl = np.linalg.eigvals(closed_loop_matrix(dm, ctrl.feedback()))
    reg = np.linalg.eigvals(dm.phi - dm.gamma @ ctrl.design.gain)
    est = np.linalg.eigvals((np.eye(dm.n_states) - ctrl.kf.gain @ ctrl.kf.h) @ dm.phi)
    expected = np.concatenate([reg, est])
    nonzero = cl[np.abs(cl) > 1e-8]
    assert nonzero.size == expected.size
    for z in expected:
        assert np.min(np.abs(nonzero - z)) < 1e-6


def test_the_runtime_law_is_its_linear_feedback(model4):
    """The LQG controller's torques about the feed-forward equal its Feedback state-space law fed the
    same measurements, to rounding (no saturation). At rest the feed-forward is the gyroscopic
    omega x I omega of the measured rate (second order: zero in the linear law)."""
    from flexsat.controllers.lqr import measurement_vector

    from flexsat.common.rotations import quat_from_rotvec
    from flexsat.model.interface import Measurement
    from flexsat.model.maneuver import ReferenceSample

    ctrl = _designed(model4, attitude_weight=1e3)
    ctrl.limit = np.full(3, 1e9)
    ctrl.slew = Slew(angle_deg=0.0, duration=40.0)  # the reference at rest: no exogenous reference step
    fb = ctrl.feedback()
    rng = np.random.default_rng(3)
    ref = ReferenceSample(np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(3), np.zeros(3))
    xc = np.zeros(fb.a.shape[0])
    nan = np.full(4, np.nan)
    for k in range(20):
        meas = Measurement(0.1 * k, quat_from_rotvec(1e-3 * rng.standard_normal(3)), 1e-4 * rng.standard_normal(3),
                           np.zeros(3), np.zeros(3), nan, nan, np.zeros(6))
        y = measurement_vector(ctrl.dm, ctrl.observer.layout, meas, ref)
        v = ctrl(0.1 * k, meas, ref).torque - ctrl.dm.feedforward(ref, meas)
        v_law = fb.c @ xc + fb.d @ y
        xc = fb.a @ xc + fb.b @ y
        assert np.allclose(v, v_law, rtol=1e-9, atol=1e-12)


def test_gain_margin_is_where_the_loop_goes_unstable(model4):
    """Nyquist: scaling input y by 10^(GM/20) (the other axes closed) puts the loop on the stability
    boundary: 0.2 % below it stable, 0.2 % above unstable."""
    ctrl = _designed(model4)
    fb = ctrl.feedback()
    res = loop_margins(ctrl.dm, fb)
    gm = res["axes"]["y"]["gain_margin_db"]

    def radius(k):
        scale = np.diag([1.0, k, 1.0])
        scaled = Feedback(fb.a, fb.b, scale @ fb.c, scale @ fb.d, fb.measures, fb.tip, fb.accelerometers)
        return np.max(np.abs(np.linalg.eigvals(closed_loop_matrix(ctrl.dm, scaled))))

    k = 10 ** (gm / 20)
    assert radius(0.998 * k) < 1.0 < radius(1.002 * k)


def test_disk_margin_is_within_every_loop_at_a_time_margin(model4):
    """A disk margin tolerates simultaneous variations in every channel, so its gain and phase bounds
    cannot exceed any one channel's own margins."""
    ctrl = _designed(model4)
    res = loop_margins(ctrl.dm, ctrl.feedback())
    disk = res["disk_margin"]
    for m in res["axes"].values():
        if m["phase_margin_deg"] is not None:
            assert disk["phase_deg"] <= abs(m["phase_margin_deg"]) + 1e-9
        if m["gain_margin_db"] is not None:
            assert disk["gain_db"] <= m["gain_margin_db"] + 1e-9


def test_flexsat_margins_json_and_plot_and_the_summary(tmp_path, capsys):
    """`flexsat margins SCENARIO --json --plot`: the issue's layout for design and truth (a [design]
    model that is not the truth), the PNG written; summary.json carries the same margins."""
    import json

    from flexsat.app.run import run_scenario
    from flexsat.app.scenario import load_scenario
    from flexsat.cli.main import main

    path = tmp_path / "s.toml"
    path.write_text('[model]\nmt = 7\nnt = 3\nmodes = 2\n[design]\nhub_inertia = 160.0\n'
                    '[simulation]\nmethod = "linear"\nt_final = 1.0\n')
    png = tmp_path / "loop.png"
    assert main(["margins", str(path), "--json", "--plot", str(png)]) == 0
    out = json.loads(capsys.readouterr().out)
    for which in ("design", "truth"):
        assert set(out[which]["axes"]) == {"x", "y", "z"}
        for axis in out[which]["axes"].values():
            assert {"gain_margin_db", "gain_margin_hz", "phase_margin_deg", "crossover_hz",
                    "peak_sensitivity_db"} <= set(axis)
        assert {"alpha", "gain_db", "phase_deg"} <= set(out[which]["disk_margin"])
    # a different inertia, a different loop (the hub mass alone would not do: the symmetric
    # spacecraft's attitude loops do not see it)
    assert abs(out["design"]["axes"]["y"]["crossover_hz"] - out["truth"]["axes"]["y"]["crossover_hz"]) > 1e-3
    assert png.stat().st_size > 10_000
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):  # as the command line runs it (ulp-equal results)
        summary = run_scenario(load_scenario(path)).summary()
    assert summary["controller_design"]["margins"]["truth"]["axes"]["y"]["phase_margin_deg"] == pytest.approx(
        out["truth"]["axes"]["y"]["phase_margin_deg"], abs=1e-9)


def test_noise_free_lqg_flies_exactly_the_full_state_loop_on_its_own_linear_model(model4):
    """With the prior exact along the reference (x^- = Phi x + Gamma u_applied + Phi x_ref,k-1 - x_ref,k)
    and the spacecraft at rest at the start, the estimation error starts at zero and obeys
    homogeneous dynamics: on the design model's own exact linear plant the LQG's torques are the
    full-state LQR's, to rounding, with and without delay."""
    from flexsat.sim.simulator import ControlLoop, RunOptions, SimulationOptions, simulate

    slew = Slew.from_degrees([0, 1, 0], 10.0, 40.0)
    for delay in (0, 2):
        runs = [simulate(model4, LQR(modal_feedback=mf), slew,
                         RunOptions(simulation=SimulationOptions(t_final=60.0, method="linear", compile="never"),
                                    loop=ControlLoop(rate_hz=10.0, delay_steps=delay))) for mf in ("kalman", "truth")]
        scale = np.abs(runs[1].torque).max()
        assert np.abs(runs[0].torque - runs[1].torque).max() < 1e-9 * scale
