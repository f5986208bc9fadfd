"""Issue 35, the Kalman filter documented as built and the margins of the loop that flies.

1. The filter's gain rebuilt by a python-control user from ``flexsat statespace`` and the scenario's noise
   keys by the README's formulas (``control.dlqe``), to 1e-9: no hidden process-noise floor.
2. The truth loop with the MEKF, the star tracker's rate and the wheels (linearised), against the nonlinear
   simulation's loop gain measured by sine injection at the plant input.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from flexsat.app.run import designed_controller
from flexsat.app.scenario import ScenarioError, default_scenario, scenario_from_dict
from flexsat.cli.main import main


@pytest.fixture(autouse=True)
def _no_artefact_cache(monkeypatch):
    """Every design solved here, not read back from an earlier run's cache."""
    monkeypatch.setenv("FLEXSAT_CACHE", "off")


# ---------------------------------------------------------------- 1. the Kalman filter as built


def _dlqe_gain(export: dict, params, phi: np.ndarray | None = None) -> np.ndarray:
    """The README's recipe: the discrete model at the control interval from the export, H the attitude and
    rate rows, G = [Gamma, E] (E the modal coordinates' columns), QN = diag(torque_noise^2 I3,
    modal_process_noise^2 I_N), RN = diag(attitude_noise^2 I3, rate_noise^2 I3), control.dlqe's P, then the
    measurement-update gain L = P H' (H P H' + RN)^-1."""
    import control

    names = [str(s) for s in export["state_names"]]
    phi = export["A"] if phi is None else phi
    gamma = export["B"]
    measured = [names.index(s) for s in ("theta_x", "theta_y", "theta_z", "theta_x_dot", "theta_y_dot",
                                         "theta_z_dot")]
    modal = [i for i, s in enumerate(names) if s.startswith("eta_") and not s.endswith("_dot")]
    h = np.eye(len(names))[measured]
    e = np.eye(len(names))[:, modal]
    qn = np.diag([params.torque_noise**2] * 3 + [params.modal_process_noise**2] * len(modal))
    rn = np.diag([params.attitude_noise**2] * 3 + [params.rate_noise**2] * 3)
    _, p, _ = control.dlqe(phi, np.hstack([gamma, e]), h, qn, rn)
    return p @ h.T @ np.linalg.inv(h @ p @ h.T + rn)


@pytest.mark.parametrize("modal_process_noise", [None, 0.0, 3e-6])
def test_the_kalman_gain_rebuilt_from_the_statespace_export_with_dlqe(tmp_path, modal_process_noise):
    """The flown filter's gain is control.dlqe's from the discrete export (--dt 0.1, the default's control
    interval) and the scenario's noise keys: the default modal_process_noise, none (torque noise only: the old
    hidden 1e-12 I floor on every state made this differ by 1e-1) and another value. To 1e-9 of its largest entry
    or to the equation's own conditioning, whichever is larger: the filter's Riccati equation is ill-conditioned
    at these noise levels, and the spread of dlqe's gain over last-bit changes of Phi (~1e-6 of the largest
    entry, README) bounds what any rebuild from another computation of the same matrices can reach (x 10)."""
    out = tmp_path / "attitude_d.npz"
    assert main(["statespace", "--modes", "12", "--no-translation", "--outputs", "full-state", "--dt", "0.1",
                 "--out", str(out)]) == 0
    export = dict(np.load(out))
    sc = default_scenario() if modal_process_noise is None else scenario_from_dict(
        {"controller": {"type": "lqr", "modal_process_noise": modal_process_noise}})
    ctl, _, _ = designed_controller(sc)
    gain = _dlqe_gain(export, ctl.params)
    assert ctl.kf.gain.shape == gain.shape
    rng = np.random.default_rng(3)
    spread = max(np.abs(_dlqe_gain(export, ctl.params, export["A"] * (1 + 2.2e-16 * rng.choice([-1, 1], export[
        "A"].shape))) - gain).max() for _ in range(3))
    assert spread < 1e-4 * np.abs(gain).max()  # the conditioning bound is itself small
    assert np.abs(ctl.kf.gain - gain).max() <= max(1e-9 * np.abs(gain).max(), 10 * spread)


def test_the_process_noise_is_the_torques_and_the_modes_only():
    """Q = torque_noise^2 Gamma Gamma' + modal_process_noise^2 on each modal coordinate's diagonal: nothing on
    theta, omega or the modal rates beyond the torque's own (the 1e-12 floor exceeded sigma^2 Gamma Gamma' on
    theta_y by 1e4)."""
    from flexsat.controllers.design import kalman_process_noise

    ctl, _, _ = designed_controller(default_scenario())
    dm, p = ctl.dm, ctl.params
    q = kalman_process_noise(dm, p.torque_noise, p.modal_process_noise)
    torque = p.torque_noise**2 * dm.gamma @ dm.gamma.T
    rest = q - torque
    n = dm.n_modes
    assert np.allclose(np.diag(rest)[3 : 3 + n], p.modal_process_noise**2, rtol=1e-12)
    rest[np.arange(3, 3 + n), np.arange(3, 3 + n)] = 0.0
    assert not rest.any()
    assert q[1, 1] == torque[1, 1]


def test_modal_process_noise_is_a_scenario_key_refused_out_of_range_and_where_it_cannot_act():
    with pytest.raises(ScenarioError, match=r"modal_process_noise = -1"):
        scenario_from_dict({"controller": {"type": "lqr", "modal_process_noise": -1.0}})
    with pytest.raises(ScenarioError, match=r"modal_process_noise.*no effect|modal_process_noise.*has no"):
        scenario_from_dict({"controller": {"type": "lqr", "modal_feedback": "truth", "modal_process_noise": 1e-6}})
    sc = scenario_from_dict({"controller": {"type": "mpc", "modal_process_noise": 2e-6}})
    assert sc.controller.params.modal_process_noise == 2e-6


def test_a_filter_without_a_stabilising_riccati_solution_is_refused_naming_its_noise_keys():
    """Exactly undamped modes that neither the torque nor the attitude and rate sensors reach stay on |z| = 1:
    the filter's Riccati equation has no stabilising solution whatever the noise (no floor hides it), refused
    in one line naming modal_process_noise and [model] damping (the LQR's own refusal comes first in a run)."""
    from flexsat.controllers.design import design_model
    from flexsat.controllers.lqr import design_kalman

    from flexsat.app.run import build_model

    model = build_model(scenario_from_dict({"model": {"mt": 3, "nt": 2, "modes": 3, "damping": 0.0}}))[1]
    with pytest.raises(ValueError) as info:
        design_kalman(design_model(model, 0.1), 1e-5, 1e-6, 1e-2, modal_process_noise=0.0)
    text = str(info.value)
    assert text.startswith("Kalman filter: ") and "\n" not in text
    assert "modal_process_noise" in text and "[model] damping" in text


# ---------------------------------------------------------------- 2. margins of the loop that flies

AT_REST_ON_HARDWARE = {
    "maneuver": {"angle_deg": 0.0, "duration": 10.0},
    "controller": {"type": "lqr", "rate_hz": 10.0, "torque_limit": 0.9},
    "actuators": {"type": "reaction_wheels", "wheel_inertia": 0.08, "max_torque": 0.6, "max_speed_rpm": 6000.0,
                  "viscous_friction": 1e-5, "coulomb_friction": 2e-3, "wheel_speed_bias_rpm": 2000.0},
    "initial": {"wheel_speed_rpm": [2000.0, -2000.0, 2000.0, -2000.0]},
    "sensors": {"star_tracker_rate_hz": 10.0, "gyro_bias_deg_per_h": [0.0, 0.0, 0.0]},
    "estimator": {"type": "mekf"},
    "simulation": {"t_final": 100.0, "method": "nonlinear"},
}


def test_margins_include_the_mekf_and_the_wheels_that_fly():
    """slew_y_wheels' and slew_x_mekf's truth margins were the ideal loop's (truth = design): now the truth loop
    is the flown one, and says what it includes."""
    from flexsat.app.run import scenario_margins
    from flexsat.app.scenario import load_scenario

    wheels = scenario_margins(load_scenario("slew_y_wheels"))
    assert wheels["truth"] is not wheels["design"] and wheels["truth"]["flown"]["wheels"]
    mekf = scenario_margins(load_scenario("slew_x_mekf"))["truth"]["flown"]
    assert mekf["estimator"] == "mekf" and mekf["star_tracker_period"] == 2
    assert any("K / 2" in a for a in mekf["approximations"])


def test_the_simulated_loop_gain_by_sine_injection_matches_margins_loop():
    """Sine injection at the plant input (Skogestad & Postlethwaite 2005, Sect. 2.4: the loop broken at the input,
    l = -u_c / (u_c + d) with the others closed), in the nonlinear simulation at rest on wheels, gyro, star tracker
    and MEKF with the LQG: two tones d_k = A sin(2 pi f t_k) added to the y command (held, as the command is; the
    controller does not know them), one at the crossover, one at the first flexible crossing (AS(1,1)'s, 0.90 Hz on
    the default LQG since issue 35's retune, 0.83 Hz before it), each an integer number of cycles in a window of
    whole samples after 30 s; the DFT of u_c and u_c + d at each f. Within 0.5 dB and 3 deg of margins' truth loop
    (the flown plant) at that frequency."""
    from flexsat.controllers.design import design_model
    from flexsat.controllers.flown import flown_plant
    from flexsat.controllers.lqr import LQR
    from flexsat.controllers.margins import axis_loops, design_and_truth_margins, loop_response
    from scipy.optimize import brentq

    from flexsat.model.interface import ControlOutput
    from flexsat.sim.simulator import simulate

    sc = scenario_from_dict(AT_REST_ON_HARDWARE)
    ctl, design, truth = designed_controller(sc)
    dt = sc.controller.loop.dt
    margins = design_and_truth_margins(ctl, design, truth, dt, 0, sc)["truth"]
    assert margins["flown"]["wheels"] and margins["flown"]["estimator"] == "mekf"
    dm, fb = design_model(truth, dt), ctl.feedback()
    fp = flown_plant(dm, fb, truth, None, sc.actuators, sc.sensors, sc.estimator, sc.t_final)

    def l_y(f_hz):
        return axis_loops(loop_response(dm, fb, np.array([2 * np.pi * f_hz]), 0, None, (fp.phi, fp.gamma, fp.h)))[0, 1]

    f_c = margins["axes"]["y"]["crossover_hz"]
    flexible = [c for c in margins["axes"]["y"]["gain_crossings_hz"] if c["mode"] is not None]
    assert flexible and flexible[0]["mode"] == "AS(1,1)" and 0.85 < flexible[0]["mode_hz"] < 0.95
    # the first crossing above the rigid one, found afresh on l_y below the AS(1,1) resonance (|l_y| > 1 there)
    f_flex = brentq(lambda f: abs(l_y(f)) - 1.0, 2.0 * f_c, flexible[0]["mode_hz"])
    assert f_flex == pytest.approx(flexible[0]["frequency_hz"], abs=1e-3) and 0.8 < f_flex < 0.95
    settle, window = 30.0, round(4 / f_c / dt) * dt  # whole samples, ~4 cycles of the crossover
    tones = [(0.2, 4 / window), (0.05, round(f_flex * window) / window)]

    class Injected(LQR):
        def compiled_stage(self, run):
            return None  # the Python loop: the injection is added here

        def __call__(self, t, meas, ref):
            u = super().__call__(t, meas, ref).torque
            d = sum(a * np.sin(2 * np.pi * f * t) for a, f in tones)
            self.log.append((t, u[1], d))
            return ControlOutput(torque=u + np.array([0.0, d, 0.0]))

    inj = Injected(ctl.params)
    inj.log = []
    opts = sc.options
    opts = replace(opts, simulation=replace(opts.simulation, t_final=settle + window + 0.2))
    simulate(truth, inj, sc.maneuver, opts)
    t, uc, d = np.array(inj.log).T
    keep = (t >= settle - 1e-6) & (t < settle + window - dt / 2)
    assert keep.sum() == round(window / dt)
    for (_, f), near in zip(tones, (f_c, f_flex), strict=True):
        assert abs(f - near) < 0.5 / window + 1e-3 * near
        e = np.exp(-2j * np.pi * f * t[keep])
        u_c, u_d = (uc[keep] * e).sum(), (d[keep] * e).sum()
        measured, model = -u_c / (u_c + u_d), l_y(f)
        assert abs(20 * np.log10(abs(measured) / abs(model))) < 0.5
        assert abs(np.degrees(np.angle(measured / model))) < 3.0


@pytest.mark.parametrize("name", ["campaign_slew_y", "slew_x_mekf"])
def test_mekf_gain_on_2x2_equals_the_6x6_joseph_recursion(name):
    """The flown loop's MEKF gain runs its covariance recursion on the 2 x 2 per-axis block (P = P2 (x) I3): it
    equals the 6 x 6 recursion of mekf_propagate / mekf_update (Joseph's form), written out here, to 1e-12."""
    from flexsat.controllers.flown import mekf_gain

    from flexsat.app.scenario import load_scenario
    from flexsat.hardware.sensors import star_tracker_period, star_tracker_samples

    sc = load_scenario(name)
    sensors, estimator, dt = sc.sensors, sc.estimator, sc.controller.loop.dt
    period = star_tracker_period(sensors.star_tracker_rate_hz, 1.0 / dt)
    delay = int(round(sensors.star_tracker_delay_s / dt))
    sv2, su2, r = sensors.arw**2, sensors.rrw**2, sensors.star_tracker_sigma**2
    eye, zero = np.eye(3), np.zeros((3, 3))
    phi = np.block([[eye, -dt * eye], [zero, eye]])
    qa, qb, qc = (sv2 * dt + su2 * dt**3 / 3.0) * eye, -(su2 * dt**2 / 2.0) * eye, su2 * dt * eye
    q = np.block([[qa, qb], [qb, qc]])
    p = np.diag([r] * 3 + [estimator.sigma_bias0**2] * 3)
    want = np.zeros((6, 3))
    for k in range(1, int(round(sc.t_final / dt)) + 1):
        p = phi @ p @ phi.T + q
        if star_tracker_samples(k, period, delay):
            want = np.linalg.solve(p[:3, :3] + r * eye, p[:3, :]).T
            ikh = np.eye(6) - np.hstack([want, np.zeros((6, 3))])
            p = ikh @ p @ ikh.T + r * want @ want.T
    got = mekf_gain(sensors, estimator, dt, sc.t_final)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
