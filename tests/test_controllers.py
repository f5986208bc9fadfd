"""Controllers against analytic answers and on the default slew (issue: controllers)."""

import dataclasses
import re

import numpy as np
import pytest
from flexsat.controllers.design import design_model
from flexsat.controllers.lqr import LQR, LQRWeights, checked_dlqr, design_lqr
from flexsat.controllers.mpc import MPC
from flexsat.controllers.pd import RigidPD
from flexsat.controllers.shaping import ShapedPD, shaper

from flexsat.app.requirements import Requirements
from flexsat.app.run import run_scenario
from flexsat.app.scenario import load_scenario, replace_section
from flexsat.model.maneuver import Slew
from flexsat.model.reduced import reduced_model
from flexsat.sim.simulator import ControlLoop, InitialState, RunOptions, SimulationOptions, simulate

from .conftest import SCENARIOS


@pytest.fixture(scope="module")
def model12(modes_11x7):
    return reduced_model(modes_11x7, 12)


@pytest.fixture(scope="module")
def slew():
    return Slew.from_degrees([0, 1, 0], 30.0, 75.0)


def test_scalar_dlqr_matches_the_analytic_riccati_solution():
    """x+ = x + dt u: S = (Q dt^2 + sqrt(Q^2 dt^4 + 4 dt^2 Q R)) / (2 dt^2), K = dt S / (R + dt^2 S)."""
    dt, q, r = 0.1, 3.0, 0.5
    s = (q * dt**2 + np.sqrt(q**2 * dt**4 + 4 * dt**2 * q * r)) / (2 * dt**2)
    k_exact = dt * s / (r + dt**2 * s)
    k, riccati, poles = checked_dlqr(np.array([[1.0]]), np.array([[dt]]), np.array([[q]]), np.array([[r]]))
    assert riccati[0, 0] == pytest.approx(s, rel=1e-12)
    assert k[0, 0] == pytest.approx(k_exact, rel=1e-12)
    assert poles[0] == pytest.approx(1 - dt * k_exact, rel=1e-12)


def test_marginal_closed_loop_is_rejected(modes_11x7):
    """AS(1,2) couples with no rigid motion: torque cannot reach it. Nearly undamped and unweighted,
    dlqr 'succeeds' with |z| = 1 - 1e-10; the helper refuses that marginal loop. Exactly undamped,
    or with the attitude unweighted, there is no stabilising solution: a clear error too."""
    dm = design_model(reduced_model(modes_11x7, 12, damping=1e-9), 0.1)
    with pytest.raises(ValueError, match="marginal"):
        design_lqr(dm, LQRWeights(modal_weight=0.0, modal_rate_weight=0.0))
    dm0 = design_model(reduced_model(modes_11x7, 12, damping=0.0), 0.1)
    with pytest.raises(ValueError, match="no stabilising solution"):
        design_lqr(dm0, LQRWeights(modal_weight=0.0, modal_rate_weight=0.0))


def test_default_lqr_closed_loop_poles_stable_with_margin(model12):
    design = design_lqr(design_model(model12, 0.1))
    assert design.spectral_radius < 1 - 1e-4
    design_i = design_lqr(design_model(model12, 0.1), LQRWeights(integral_weight=1e2), integral=True)
    assert design_i.spectral_radius < 1 - 1e-5


def test_shapers_cancel_the_mode_they_are_tuned_on():
    """sum_i A_i exp((-zeta omega + j omega_d) t_i) = 0 for ZV and ZVD (and its derivative for ZVD)."""
    omega, zeta = 2 * np.pi * 0.91, 0.005
    wd = omega * np.sqrt(1 - zeta**2)
    for kind in ("ZV", "ZVD"):
        amp, times = shaper(kind, omega, zeta)
        assert amp.sum() == pytest.approx(1.0)
        residual = np.sum(amp * np.exp(zeta * omega * times) * np.exp(1j * wd * times))
        assert abs(residual) < 1e-12
    amp, times = shaper("ZVD", omega, zeta)
    deriv = np.sum(amp * times * np.exp(zeta * omega * times) * np.exp(1j * wd * times))
    assert abs(deriv) < 1e-12


def test_unconstrained_mpc_equals_lqr(model12):
    """Terminal weight = Riccati solution: the unconstrained MPC's moves are the LQR's."""
    hold = Slew.from_degrees([0, 1, 0], 0.0, 10.0)  # regulation about the initial attitude
    init = InitialState(body_rate=(0.002, -0.003, 0.001), modal=tuple(0.01 * np.sin(np.arange(1, 13))))
    big = 1e3  # torque limit that never binds (the largest accepted)
    lqr = simulate(model12, LQR(), hold, RunOptions(simulation=SimulationOptions(t_final=20.0, method="linear"),
                                                    loop=ControlLoop(rate_hz=10.0, torque_limit=big), initial=init))
    mpc = simulate(model12, MPC(horizon=60), hold,
                   RunOptions(simulation=SimulationOptions(t_final=20.0, method="linear"),
                              loop=ControlLoop(rate_hz=10.0, torque_limit=big), initial=init))
    assert np.abs(mpc.torque).max() > 1e-3
    assert np.allclose(mpc.torque, lqr.torque, rtol=1e-6, atol=1e-9 * np.abs(lqr.torque).max())


def test_mpc_commands_never_exceed_the_torque_limit(model12, slew):
    res = simulate(model12, MPC(), slew, RunOptions(simulation=SimulationOptions(t_final=90.0, method="linear"),
                                                    loop=ControlLoop(rate_hz=10.0, torque_limit=0.6)))
    assert np.abs(res.torque_command).max() <= 0.6 + 1e-9  # the QP's own command, not just the clip
    assert res.metrics().max_torque_nm == pytest.approx(0.6, abs=1e-6)  # the limit is active
    assert res.metrics().extra["fallback_steps"] == 0


def test_mpc_torque_rate_limit_holds(model12, slew):
    res = simulate(model12, MPC(torque_rate_limit=0.2), slew,
                   RunOptions(simulation=SimulationOptions(t_final=90.0, method="linear"),
                              loop=ControlLoop(rate_hz=10.0, torque_limit=1.0)))
    rate = np.abs(np.diff(res.torque[:-1], axis=0)).max() / 0.1
    assert rate <= 0.2 * (1 + 1e-6)


def test_mpc_tip_deflection_bound_holds_in_simulation():
    path = [p for p in SCENARIOS if p.stem == "slew_y_mpc_tip_bound"][0]
    scenario = replace_section(load_scenario(path), "simulation", method="linear")
    bound = scenario.controller.params.tip_bound
    run = run_scenario(scenario)
    tips = np.abs(run.result.tip_points).max()
    assert tips <= bound * (1 + 1e-4)  # enforced on the Kalman estimate: the truth within 1e-4 of it
    assert tips > 0.9 * bound  # the bound is active
    assert run.metrics.settling_time_s is not None and run.metrics.extra["fallback_steps"] == 0


def test_infeasible_qp_falls_back_to_saturated_lqr_and_is_counted(model12, slew):
    """A 1 um tip bound cannot hold against an initial 1 mm vibration: every QP is infeasible."""
    init = InitialState(modal=(0.0, 0.01) + (0.0,) * 10)
    ctrl = MPC(tip_bound=1e-6)
    res = simulate(model12, ctrl, slew, RunOptions(simulation=SimulationOptions(t_final=5.0, method="linear"),
                                                   loop=ControlLoop(rate_hz=10.0, torque_limit=1.0), initial=init))
    m = res.metrics()
    # the metric counts the applied steps: the controller's last call (at t_final) is recorded, not applied
    assert m.extra["fallback_steps"] > 0 and ctrl.fallbacks == int(np.nansum(res.info["fallback"]))
    assert m.extra["fallback_steps"] == int(np.nansum(res.info["fallback"][:-1]))
    assert np.abs(res.torque_command).max() <= 1.0 + 1e-12


@pytest.fixture(scope="module")
def default_slew_runs(model12, slew):
    """The default slew (30 deg about y, 1 N m) on the large-angle plant for LQR, MPC and PD, as the
    shipped scenarios define it; the Kalman and shaped variants on the exact linear plant."""
    out = {}
    for name in ("lqr", "mpc", "pd"):
        path = [p for p in SCENARIOS if p.stem == f"slew_y_{name}"][0]
        out[name] = run_scenario(load_scenario(path)).metrics
    for name, ctrl in (("kalman", LQR()), ("truth", LQR(modal_feedback="truth")),
                       ("shaped", ShapedPD(shaper="ZVD", bandwidth=0.3))):
        out[name] = simulate(model12, ctrl, slew,
                             RunOptions(simulation=SimulationOptions(t_final=135.0, method="linear"),
                                        loop=ControlLoop(rate_hz=10.0, torque_limit=1.0))).metrics()
    return out


def test_default_slew_comparison_is_what_the_readme_reports(default_slew_runs):
    """On the gentle 75 s slew every stable design settles at the slew's end without saturating; the
    residual vibration is set by the reference and its feed-forward more than by the feedback: the rigid PD held
    to the design criteria (0.197 rad/s behind its 0.12 Hz roll-off, issue 35) leaves 0.050 mm against the
    LQR's 0.036 mm (the 0.3 rad/s PD without roll-off left what the LQR leaves, within 10 %), and the MPC (whose
    predictions include the reference) clearly less (by more than 10 %: 0.029 against 0.036 mm). How much less
    depends on the LQR weights the MPC inherits: on the pre-retune weights of issue 35
    (tests/data/issue35_default_before.toml: rate 1e5, modal rate 1e2) it left about half (0.019 mm), as the
    README says."""
    import tomllib
    from pathlib import Path

    lqr, mpc, pd = default_slew_runs["lqr"], default_slew_runs["mpc"], default_slew_runs["pd"]
    for m in (lqr, mpc, pd):
        assert m.settling_time_s is not None and m.settling_time_s < 1.0
        assert m.final_pointing_error_deg < 0.01 and m.saturation_fraction == 0.0
        assert m.max_torque_nm <= 1.0 + 1e-9
    assert 1.2 < pd.residual_tip_amplitude_m / lqr.residual_tip_amplitude_m < 1.6
    assert mpc.residual_tip_amplitude_m < 0.9 * lqr.residual_tip_amplitude_m

    with open(Path(__file__).parent / "data" / "issue35_default_before.toml", "rb") as f:
        weights = tomllib.load(f)["controller"]
    weights = {k: weights[k] for k in ("attitude_weight", "rate_weight", "modal_weight", "modal_rate_weight",
                                       "torque_weight")}
    before = {}
    for name in ("lqr", "mpc"):
        scenario = load_scenario([p for p in SCENARIOS if p.stem == f"slew_y_{name}"][0])
        params = dataclasses.replace(scenario.controller.params, **weights)
        before[name] = run_scenario(replace_section(scenario, "controller", params=params)).metrics
    assert before["mpc"].settling_time_s is not None and before["mpc"].saturation_fraction == 0.0
    assert 0.4 < before["mpc"].residual_tip_amplitude_m / before["lqr"].residual_tip_amplitude_m < 0.6


def test_every_shipped_feedback_design_is_a_stable_sampled_loop():
    """Each shipped scenario's controller, designed at its rate on its model, has max |z| < 1."""
    for path in SCENARIOS:
        scenario = load_scenario(path)
        if scenario.controller.type == "open-loop":
            continue
        method = "linear" if scenario.actuators.wheels is None else "nonlinear"  # the wheels need the full model
        # 0.3 s: past the 5 Hz star tracker's first attitude (a shorter MEKF run is refused, RunOptions.check);
        # the requirements' windows (after the maneuver) would start after it ends, refused too
        scenario = dataclasses.replace(scenario, requirements=Requirements())
        run = run_scenario(replace_section(scenario, "simulation", t_final=0.3, method=method))
        design = run.controller.design_summary()
        assert design["spectral_radius"] < 1.0 and design["slowest_controllable_time_constant_s"] > 0, path.stem


def test_unstable_rigid_pd_is_refused_naming_rate_mode_and_a_fix(model12, slew):
    """0.5 rad/s at 10 Hz: the sampled loop has max |z| = 1.0156, driven by AS(3,1) (6.26 Hz, above
    the 5 Hz Nyquist rate); the suggested rate and bandwidth do give stable loops."""
    with pytest.raises(ValueError) as info:
        simulate(model12, RigidPD(bandwidth=0.5), slew,
                 RunOptions(simulation=SimulationOptions(t_final=1.0, method="linear"),
                            loop=ControlLoop(rate_hz=10.0, torque_limit=1.0)))
    text = str(info.value)
    assert "10 Hz is unstable (max |z| = 1.0156)" in text and "AS(3,1) (6.26 Hz, above the 5 Hz Nyquist" in text
    rate = float(re.search(r"rate_hz >= ([\d.]+)", text).group(1))
    bandwidth = float(re.search(r"bandwidth <= ([\d.]+)", text).group(1))
    assert 10 < rate < 20 and 0.25 < bandwidth < 0.5
    for kwargs, hz in (({"bandwidth": 0.5}, rate * 1.01), ({"bandwidth": bandwidth * 0.99}, 10.0)):
        ctrl = RigidPD(**kwargs)
        simulate(model12, ctrl, slew, RunOptions(simulation=SimulationOptions(t_final=1.0, method="linear"),
                                                 loop=ControlLoop(rate_hz=hz, torque_limit=1.0)))  # accepted
        assert ctrl.design["spectral_radius"] < 1.0


def test_kalman_estimator_settles_like_full_state(default_slew_runs):
    kal, lqr = default_slew_runs["kalman"], default_slew_runs["truth"]
    assert kal.settling_time_s is not None and kal.settling_time_s < 80.0
    assert kal.final_pointing_error_deg < 0.01
    assert kal.residual_tip_amplitude_m < 2 * lqr.residual_tip_amplitude_m


def test_mpc_reports_solve_times(default_slew_runs):
    extra = default_slew_runs["mpc"].extra
    assert 0 < extra["solve_time_median_s"] <= extra["solve_time_max_s"] < 1.0


@pytest.mark.parametrize("kwargs,needle", [({"horizon": 0}, "horizon"), ({"solver": "gurobi"}, "solver"),
                                           ({"tip_bound": -1.0}, "tip_bound")])
def test_bad_mpc_parameters(kwargs, needle):
    with pytest.raises(ValueError, match=needle):
        MPC(**kwargs)


def test_shaped_baseline_completes_the_slew(default_slew_runs):
    shaped = default_slew_runs["shaped"]
    assert shaped.final_pointing_error_deg < 0.01 and shaped.settling_time_s is not None
    assert shaped.max_torque_nm <= 1.0 + 1e-9


def test_integral_action_removes_the_steady_error_of_a_constant_disturbance(model12, slew):
    """Type-1 loop: without integral action a constant torque leaves e = K_att^-1 T_d; with it, zero."""
    from flexsat.hardware.disturbances import Disturbances

    options = RunOptions(simulation=SimulationOptions(t_final=200.0, method="linear"),
                         loop=ControlLoop(rate_hz=10.0, torque_limit=1.0),
                         disturbances=Disturbances(torque=(0.0, 0.02, 0.0)))
    plain = simulate(model12, LQR(), slew, options).metrics()
    integ = simulate(model12, LQR(integral_weight=1e2, integral=True), slew, options).metrics()
    assert plain.final_pointing_error_deg > 0.01 and plain.settling_time_s is None
    assert integ.final_pointing_error_deg < 1e-5 and integ.settling_time_s < 80.0


def test_three_axis_slew_on_the_large_angle_plant(model12):
    slew3 = Slew.from_degrees([1.0, 1.0, 0.5], 40.0, 90.0)
    m = simulate(model12, LQR(), slew3, RunOptions(simulation=SimulationOptions(t_final=150.0, method="nonlinear"),
                                                   loop=ControlLoop(rate_hz=10.0, torque_limit=1.0))).metrics()
    assert m.final_pointing_error_deg < 1e-4 and m.settling_time_s < 95.0


def test_kalman_lqr_with_sensor_noise_still_points_to_the_tolerance(model12, slew):
    """10 urad attitude and 1 urad/s rate noise (5.7e-4 deg): the estimate keeps 0.01 deg pointing."""
    ctrl = LQR(noise_seed=1)
    res = simulate(model12, ctrl, slew, RunOptions(simulation=SimulationOptions(t_final=135.0, method="linear"),
                                                   loop=ControlLoop(rate_hz=10.0, torque_limit=1.0)))
    err = res.pointing_error_deg()[res.t > 80.0]
    assert err.max() < 0.01
    assert err.std() > 0  # the noise really reaches the loop
    again = simulate(model12, LQR(noise_seed=1), slew,
                     RunOptions(simulation=SimulationOptions(t_final=135.0, method="linear"),
                                loop=ControlLoop(rate_hz=10.0, torque_limit=1.0)))
    assert np.array_equal(again.torque, res.torque)  # seeded: reproducible


def test_qpoases_prints_no_banner(model12, slew, capfd):
    simulate(model12, MPC(solver="qpoases", horizon=5), slew,
             RunOptions(simulation=SimulationOptions(t_final=0.3, method="linear"),
                        loop=ControlLoop(rate_hz=10.0, torque_limit=1.0)))
    assert capfd.readouterr().out == ""


def test_lqr_rebuilt_from_the_statespace_export_by_a_python_control_user(model12):
    """The README's recipe: c2d (ZOH) of ``to_statespace(translation=False)``, ``control.dlqr`` with
    Q = diag(attitude I3, modal I_N, rate I3, modal_rate I_N), R = torque I3, the reference state
    x_ref = [0, -K_eta^-1 M_eta,theta alpha_ref, omega_ref, 0] and the feed-forward
    M_theta,theta alpha_ref + omega x M_theta,theta omega (omega measured; no wheels): the same gain and torque
    to 1e-9. The weights are the controller's own defaults (LQRWeights, read from its params, so the recipe
    follows a retune such as issue 35's), and they are checked to be LQRWeights' defaults."""
    import control

    from flexsat.common.rotations import error_rotvec, quat_from_rotvec
    from flexsat.model.interface import ControlContext, Measurement
    from flexsat.model.maneuver import ReferenceSample

    dt, nm = 0.1, model12.n_modes
    ctrl = LQR(modal_feedback="truth")
    p = ctrl.params
    defaults = {f.name: f.default for f in dataclasses.fields(LQRWeights)}
    assert all(getattr(p, name) == value for name, value in defaults.items())
    sysd = control.c2d(model12.to_statespace(translation=False), dt, method="zoh")
    q = np.diag([p.attitude_weight] * 3 + [p.modal_weight] * nm + [p.rate_weight] * 3 + [p.modal_rate_weight] * nm)
    k_user, _, _ = control.dlqr(sysd.A, sysd.B, q, p.torque_weight * np.eye(3))
    ctrl.reset(ControlContext(model12, dt, np.full(3, 1e3), Slew.from_degrees([0, 1, 0], 30.0, 75.0)))
    assert np.abs(k_user - ctrl.design.gain).max() <= 1e-9 * np.abs(k_user).max()

    export = model12.export(translation=False)
    m, k = export["M"], export["K"]
    rng = np.random.default_rng(7)
    ref = ReferenceSample(quat_from_rotvec([0.0, 0.2, 0.0]), np.array([0.0, 0.01, 0.0]), np.array([0.0, 2e-4, 0.0]))
    meas = Measurement(3.0, quat_from_rotvec([1e-3, 0.201, -2e-3]), ref.rate + 1e-4 * rng.standard_normal(3),
                       np.zeros(3), np.zeros(3), 1e-3 * rng.standard_normal(nm), 1e-3 * rng.standard_normal(nm),
                       np.zeros(6))
    eta_qs = -np.linalg.solve(k[3:, 3:], m[3:, :3] @ ref.acceleration)
    x = np.concatenate([error_rotvec(ref.quaternion, meas.quaternion), meas.modal, meas.body_rate, meas.modal_rate])
    x_ref = np.concatenate([np.zeros(3), eta_qs, ref.rate, np.zeros(nm)])
    inertia = m[:3, :3]
    w = meas.body_rate
    torque = inertia @ ref.acceleration + np.cross(w, inertia @ w) - k_user @ (x - x_ref)
    assert np.allclose(ctrl(3.0, meas, ref).torque, torque, rtol=0, atol=1e-9 * np.abs(torque).max())


@pytest.mark.parametrize("profile", ["quintic", "bang-coast-bang", "step"])
def test_reference_steps_are_the_observers_step_at_each_instant(model12, profile):
    """The compiled stages' vectorised Kalman reference step (only the moving rows computed) is
    Observer.reference_step at every instant, to rounding, and exactly zero where the reference rests."""
    from types import SimpleNamespace

    from flexsat.controllers.design import Observer
    from flexsat.controllers.stages import reference_steps

    dm = design_model(model12, 0.1)
    slew = {"quintic": Slew(axis=(0.0, 1.0, 0.0), angle_deg=30.0, duration=2.6),
            "bang-coast-bang": Slew(axis=(1.0, 0.0, 0.0), angle_deg=-10.0, profile="bang-coast-bang",
                                    max_rate_deg_s=5.0, max_accel_deg_s2=8.0),
            "step": Slew(axis=(0.0, 0.0, 1.0), angle_deg=5.0, profile="step")}[profile]
    t = np.arange(-5, 80) * 0.1
    got = reference_steps(slew, dm, t)
    want = np.array([Observer.reference_step(SimpleNamespace(dm=dm), slew, float(tk)) for tk in t])
    scale = np.abs(want).max()
    assert scale > 0 and np.allclose(got, want, rtol=0, atol=1e-13 * scale)
    rest = (t < 0) | (t - 0.1 >= slew.duration)
    assert rest.sum() > 10 and not got[rest].any() and np.all(np.abs(want[rest]) <= 1e-13 * scale)
