"""Attitude-control hardware against analytic answers: reaction wheels, sensors, MEKF, disturbances, delay."""

import dataclasses

import numpy as np
import pytest
from flexsat.controllers.lqr import LQR
from flexsat.controllers.pd import RigidPD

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
from flexsat.common.rotations import quat_from_rotvec, quat_multiply, quat_to_matrix, quat_to_rotvec
from flexsat.hardware.actuators import Actuators, ReactionWheels
from flexsat.hardware.disturbances import Disturbances
from flexsat.hardware.estimator import MEKF, Estimator
from flexsat.hardware.reaction_wheels import ReactionWheelEffector
from flexsat.hardware.sensors import Sensors
from flexsat.sim.plants import InitialState, NonlinearPlant

from .conftest import ZeroTorque


@pytest.fixture(scope="module")
def model4():
    return reduced_model(solve_global_modes(Spacecraft.table2(), 7, 3), 4)


@pytest.fixture(scope="module")
def rigid():
    """The Table 2 spacecraft with no flexible mode kept: a rigid body."""
    return reduced_model(solve_global_modes(Spacecraft.table2(), 7, 3), 0)


def test_distribution_minimum_norm_and_limits():
    rw = ReactionWheels()
    command = np.array([0.05, -0.1, 0.08])
    tau = rw.distribute(command, np.zeros(4))
    assert np.allclose(-rw.axes @ tau, command, atol=1e-14)  # the hub gets the command
    assert np.allclose(tau, -np.linalg.pinv(rw.axes) @ command)  # minimum norm
    big = rw.distribute(np.array([0.0, 5.0, 0.0]), np.zeros(4))
    assert np.abs(big).max() == pytest.approx(rw.max_torque)  # scaled to the wheel limit
    delivered = -rw.axes @ big
    assert np.allclose(delivered / np.linalg.norm(delivered), [0.0, 1.0, 0.0])  # direction kept


def test_wheel_at_speed_limit_takes_no_torque_that_would_spin_it_faster():
    rw = ReactionWheels()
    free = rw.distribute(np.array([0.02, 0.0, 0.0]), np.zeros(4))
    speed = np.zeros(4)
    i = int(np.argmax(np.abs(free)))
    speed[i] = np.sign(free[i]) * rw.max_speed  # wheel i at its limit, in the direction it would be pushed
    tau = rw.distribute(np.array([0.02, 0.0, 0.0]), speed)
    assert tau[i] == 0.0
    assert np.allclose(-rw.axes @ tau, [0.02, 0.0, 0.0], atol=1e-14)  # the other three still deliver it


def test_wheel_torque_step_equal_and_opposite_momentum(rigid):
    """A motor torque step on a rigid spacecraft at rest: the rotors gain A tau t of axial momentum and
    the body exactly the opposite; the total stays zero, and omega = -I_free^-1 A tau t."""
    rw = ReactionWheels()
    plant = NonlinearPlant(rigid, 0.1, rtol=1e-12, atol=1e-15, effectors=[ReactionWheelEffector(rw)])
    plant.reset(InitialState())
    command = np.array([0.0, 0.05, 0.0])
    for _ in range(20):
        plant.step(np.r_[command, np.zeros(3)])
    t = 2.0
    omega = plant.y[plant.layout.body_rate]
    rotor = rw.inertia * rw.axes @ (plant.speed + rw.axes.T @ omega)  # sum_i a_i J (Omega_i + a_i . omega)
    body = rigid.mass[3:6, 3:6] @ omega - rw.inertia * rw.axes @ (rw.axes.T @ omega)  # locked minus rotor spin
    assert np.allclose(rotor, -command * t, rtol=1e-9, atol=1e-12)  # A tau t, tau = -A^+ T
    assert np.allclose(body + rotor, 0.0, atol=1e-12)


def _relative_drift(h):
    return float(np.abs(h - h[0]).max() / np.linalg.norm(h[0]))


def test_momentum_conserved_with_wheels_friction_and_tumble(model4):
    """Motor torques and bearing friction are internal: with no external torque the whole system's
    inertial angular momentum is constant (to 1e-10 relative) while the body tumbles and the wheels spin."""
    act = Actuators(type="reaction_wheels", viscous_friction=2e-4, coulomb_friction=3e-3)
    init = InitialState(body_rate=(0.02, -0.015, 0.01), wheel_speed_rpm=(1500.0, -800.0, 400.0, 2500.0),
                        modal=(0.02, 0.0, 0.01, 0.0))
    res = simulate(model4, RigidPD(), Slew(angle_deg=10.0, duration=20.0),
                   RunOptions(simulation=SimulationOptions(t_final=30.0, integrator="DOP853", rtol=1e-12, atol=1e-14),
                              loop=ControlLoop(rate_hz=10.0, torque_limit=0.2), initial=init, actuators=act))
    assert np.abs(res.wheel_torque).max() > 0.01 and np.ptp(res.wheel_speed) > 10.0  # the wheels did work
    assert _relative_drift(res.angular_momentum_inertial) < 1e-10


def test_energy_conserved_free_wheels_and_dissipated_by_friction(model4):
    init = InitialState(body_rate=(0.01, 0.02, -0.01), wheel_speed_rpm=(1000.0, 0.0, -1000.0, 500.0))
    options = RunOptions(simulation=SimulationOptions(t_final=20.0, integrator="DOP853", rtol=1e-12, atol=1e-14),
                         loop=ControlLoop(rate_hz=5.0), initial=init, actuators=Actuators(type="reaction_wheels"))
    free = simulate(model4, ZeroTorque(), None, options)
    assert np.abs(free.energy - free.energy[0]).max() < 1e-9 * free.energy[0]
    lossy = simulate(model4, ZeroTorque(), None, dataclasses.replace(
        options, actuators=Actuators(type="reaction_wheels", viscous_friction=1e-3)))
    assert np.all(np.diff(lossy.energy) < 0.0)
    assert _relative_drift(lossy.angular_momentum_inertial) < 1e-10


def test_free_motion_momentum_without_wheels(model4):
    """The whole-system momentum series of a wheel-less run: constant in a free tumble."""
    init = InitialState(body_rate=(0.03, -0.02, 0.01), modal=(0.05, 0.0, 0.0, 0.02))
    res = simulate(model4, ZeroTorque(), None,
                   RunOptions(simulation=SimulationOptions(t_final=20.0, integrator="DOP853", rtol=1e-12, atol=1e-14),
                              loop=ControlLoop(rate_hz=5.0), initial=init))
    assert _relative_drift(res.angular_momentum_inertial) < 1e-10


def test_initial_attitude_is_the_first_sample(model4):
    init = InitialState(attitude_deg=(5.0, -3.0, 2.0))
    res = simulate(model4, RigidPD(), Slew(angle_deg=0.0, duration=10.0),
                   RunOptions(simulation=SimulationOptions(t_final=60.0), loop=ControlLoop(rate_hz=10.0), initial=init))
    assert np.allclose(np.rad2deg(res.attitude[0]), (5.0, -3.0, 2.0))
    assert res.metrics(0.05).final_pointing_error_deg < 0.05  # the controller removes the initial error


def test_gravity_gradient_pitch_libration_frequency(model4):
    """Wertz Eq. 17-52: a spacecraft held in the orbit frame librates in pitch at
    n sqrt(3 (I_a - I_c) / I_b) (a along-track, b orbit normal, c nadir) -- sqrt(3) n for a thin rod
    to nadir. Here the panels (x) point to nadir and body y is the orbit normal."""
    dist = Disturbances(orbit_altitude_km=500.0)
    n = dist.orbit_rate
    inertia = np.diag(model4.attitude_matrices()[0][:3, :3])
    expected = n * np.sqrt(3.0 * (inertia[2] - inertia[0]) / inertia[1])
    offset = 1.0
    init = InitialState(attitude_deg=(0.0, -90.0 + offset, 0.0), body_rate=(0.0, -n, 0.0))
    t_final = 2.2 * 2 * np.pi / expected
    res = simulate(model4, ZeroTorque(), None, RunOptions(simulation=SimulationOptions(t_final=t_final),
                                                          loop=ControlLoop(rate_hz=1.0), initial=init,
                                                          disturbances=dist))
    lvlh = quat_from_rotvec(np.outer(-n * res.t, [0.0, 1.0, 0.0]))
    rel = quat_multiply(lvlh * np.array([-1.0, -1.0, -1.0, 1.0]), res.quaternion)
    pitch = np.rad2deg(quat_to_rotvec(rel)[:, 1]) + 90.0
    assert np.abs(pitch).max() == pytest.approx(offset, rel=0.02)  # a libration, not a tumble
    up = np.flatnonzero((pitch[:-1] < 0.0) & (pitch[1:] >= 0.0))
    crossings = res.t[up] - pitch[up] * (res.t[up + 1] - res.t[up]) / (pitch[up + 1] - pitch[up])
    measured = 2 * np.pi / np.mean(np.diff(crossings))
    assert measured == pytest.approx(expected, rel=0.01)
    assert 1.6 < expected / n < np.sqrt(3.0)  # near the thin-rod sqrt(3) n


def test_gravity_gradient_torque_formula():
    """T = 3 n^2 c x I c: zero with a principal axis to nadir; 3 n^2 (I_z - I_y) sin(th) cos(th) about x
    for a roll th (Wertz Eq. 17-52: restoring when I_y > I_z, so the minimum axis points to nadir)."""
    from flexsat.hardware.disturbances import gravity_gradient

    inertia = np.diag([100.0, 200.0, 300.0])
    n = 1e-3
    assert np.allclose(gravity_gradient(n, 0.0, np.array([0.0, 0.0, 0.0, 1.0]), inertia), 0.0)
    th = 0.1
    torque = gravity_gradient(n, 0.0, quat_from_rotvec(np.array([th, 0.0, 0.0])), inertia)
    assert torque[0] == pytest.approx(3 * n * n * (300.0 - 200.0) * np.sin(th) * np.cos(th))
    assert np.allclose(torque[1:], 0.0)


def _mekf_hold(model, seed, t_final=400.0):
    sensors = Sensors(seed=seed, gyro_bias_deg_per_h=(3.0, -2.0, 1.5))
    return simulate(model, RigidPD(), Slew(axis=(1.0, 0.0, 0.0), angle_deg=10.0, duration=60.0),
                    RunOptions(simulation=SimulationOptions(t_final=t_final, method="linear"),
                               loop=ControlLoop(rate_hz=10.0, torque_limit=1.0), sensors=sensors,
                               estimator=Estimator(type="mekf")))


def test_mekf_bias_converges_and_pointing_stays_within_star_tracker_sigma(model4):
    res = _mekf_hold(model4, seed=4)
    bias_err = res.gyro_bias_estimate[-1] - res.gyro_bias[-1]
    sigma_bias = res.estimate_sigma[-1, 3:]
    assert np.all(np.abs(bias_err) < 3.0 * sigma_bias)
    assert np.linalg.norm(bias_err) < 0.05 * np.linalg.norm(res.gyro_bias[0])  # from 0 to within 5 % of 4 deg/h
    after = res.t >= 100.0
    sigma_st = np.deg2rad(Sensors().star_tracker_noise_deg)
    true_error = np.linalg.norm(res.attitude_error[after], axis=1)
    assert true_error.max() < 3.0 * sigma_st * np.sqrt(3.0)  # the true pointing, not just the estimate


def test_mekf_consistent_normalised_error_within_three_sigma(model4):
    """The normalised estimation error e_i / sigma_i is unit-variance: its mean square per axis lies
    in [0.6, 1.6] and more than 98 % of samples lie within 3 sigma (Bar-Shalom's consistency test)."""
    res = _mekf_hold(model4, seed=11)
    z = res.estimation_error[50:] / res.estimate_sigma[50:, :3]
    assert np.all((0.6 < np.mean(z**2, axis=0)) & (np.mean(z**2, axis=0) < 1.6))
    assert np.mean(np.abs(z) < 3.0) > 0.98


def test_mekf_large_angle_propagation_exact():
    """Propagation composes body rotations: 90 deg about z at a constant rate ends at 90 deg."""
    f = MEKF(sigma_v=1e-6, sigma_u=1e-9, sigma_st=1e-5, sigma_bias0=1e-6)
    f.start(np.array([0.0, 0.0, 0.0, 1.0]))
    for _ in range(100):
        f.propagate(np.array([0.0, 0.0, np.pi / 2 / 10.0]), 0.1)
    assert np.allclose(quat_to_matrix(f.quaternion), [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)


def test_sensors_reproducible_with_seed(model4):
    a, b = _mekf_hold(model4, seed=3, t_final=20.0), _mekf_hold(model4, seed=3, t_final=20.0)
    assert np.array_equal(a.attitude_estimate, b.attitude_estimate)
    c = _mekf_hold(model4, seed=5, t_final=20.0)
    assert not np.array_equal(a.attitude_estimate, c.attitude_estimate)


def test_delay_applies_the_command_late(rigid):
    slew = Slew(angle_deg=5.0, duration=30.0)
    res = simulate(rigid, RigidPD(), slew, RunOptions(simulation=SimulationOptions(t_final=40.0, method="linear"),
                                                      loop=ControlLoop(rate_hz=10.0, delay_steps=2)))
    assert np.allclose(res.torque[2:-1], np.clip(res.torque_command[:-3], -1.0, 1.0))
    assert np.all(res.torque[:2] == 0.0)


def test_delay_that_breaks_the_loop_is_refused(model4, rigid):
    """One interval of delay destabilises the lightly damped panel mode the PD's rate feedback damps
    (max |z| 0.9989 -> 1.077 on the four-mode model): the check refuses it, naming delay_steps. The
    rigid body keeps its margin. The uncompensated LQR (and the MPC, whose unconstrained loop is the LQR's) keeps
    its loop up to three intervals since issue 35's retune (delay margin 3.2 intervals) and is refused at four."""
    with pytest.raises(ValueError, match=r"delay_steps = 1 .*stable up to delay_steps = 0"):
        simulate(model4, RigidPD(), Slew(angle_deg=5.0, duration=30.0),
                 RunOptions(simulation=SimulationOptions(t_final=40.0), loop=ControlLoop(rate_hz=10.0, delay_steps=1)))
    with pytest.raises(ValueError, match="delay_steps = 4 .*stable up to delay_steps = 3"):
        simulate(model4, LQR(delay_compensation=False), Slew(angle_deg=5.0, duration=30.0),
                 RunOptions(simulation=SimulationOptions(t_final=40.0), loop=ControlLoop(rate_hz=10.0, delay_steps=4)))
    simulate(rigid, LQR(), Slew(angle_deg=5.0, duration=30.0),
             RunOptions(simulation=SimulationOptions(t_final=1.0), loop=ControlLoop(rate_hz=10.0, delay_steps=3)))
    from flexsat.controllers.mpc import MPC

    with pytest.raises(ValueError, match="mpc: with delay_steps = 4"):  # its unconstrained loop is the LQR's
        simulate(model4, MPC(delay_compensation=False), Slew(angle_deg=5.0, duration=30.0),
                 RunOptions(simulation=SimulationOptions(t_final=1.0), loop=ControlLoop(rate_hz=10.0, delay_steps=4)))


def test_bad_hardware_input_names_the_parameter(model4):
    with pytest.raises(ValueError, match="wheel_speed_rpm"):
        simulate(model4, ZeroTorque(), None, RunOptions(simulation=SimulationOptions(t_final=1.0),
                                                        initial=InitialState(wheel_speed_rpm=(1.0, 2.0)),
                                                        actuators=Actuators(type="reaction_wheels")))
    with pytest.raises(ValueError, match="axes"):
        Actuators(type="reaction_wheels", axes=((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (1.0, 0.0, 0.0)))
    with pytest.raises(ValueError, match="method = 'nonlinear'"):
        simulate(model4, ZeroTorque(), None, RunOptions(simulation=SimulationOptions(t_final=1.0, method="linear"),
                                                        actuators=Actuators(type="reaction_wheels")))
    with pytest.raises(ValueError, match="star_tracker_rate_hz"):
        simulate(model4, ZeroTorque(), None, RunOptions(simulation=SimulationOptions(t_final=1.0),
                                                        loop=ControlLoop(rate_hz=2.0),
                                                        sensors=Sensors(star_tracker_rate_hz=10.0),
                                                        estimator=Estimator(type="mekf")))


def test_scenario_sections_and_the_old_disturbance_key(tmp_path, model4):
    from flexsat.app.scenario import ScenarioError, load_scenario, scenario_from_dict

    sc = load_scenario("scenarios/slew_y_wheels.toml")
    assert sc.actuators.wheels is not None and sc.initial.wheel_speed_rpm == (2000.0, -2000.0, 2000.0, -2000.0)
    mekf = load_scenario("scenarios/slew_x_mekf.toml")
    assert mekf.estimator.type == "mekf" and mekf.disturbances.orbit_altitude_km == 700.0
    old = scenario_from_dict({"simulation": {"disturbance_torque": [0.0, 0.02, 0.0]}})
    assert old.disturbances.torque == (0.0, 0.02, 0.0) and "disturbance_torque" not in old.to_dict()["simulation"]
    with pytest.raises(ScenarioError, match="both set"):
        scenario_from_dict({"simulation": {"disturbance_torque": [0.0, 0.02, 0.0]},
                            "disturbances": {"torque": [0.01, 0.0, 0.0]}})
    with pytest.raises(ScenarioError, match=r"\[sensors\] .*: \[estimator\] type = 'truth' would ignore it"):
        scenario_from_dict({"sensors": {"seed": 1}})
    with pytest.raises(ScenarioError, match=r"\[actuators\] max_speed_rpm = -1"):
        scenario_from_dict({"actuators": {"type": "reaction_wheels", "max_speed_rpm": -1}})
    with pytest.raises(ScenarioError, match=r"\[controller\] delay_steps = 1000"):
        scenario_from_dict({"controller": {"delay_steps": 1000}})
    with pytest.raises(ScenarioError, match=r"\[initial\] wheel_speed_rpm = \[1.0, 2.0\]: need 4 values"):
        scenario_from_dict({"actuators": {"type": "reaction_wheels"}, "initial": {"wheel_speed_rpm": [1, 2]}})
    with pytest.raises(ScenarioError, match=r"\[sensors\] star_tracker_rate_hz = 20: must be <= the \[controller\]"):
        scenario_from_dict({"estimator": {"type": "mekf"}, "sensors": {"star_tracker_rate_hz": 20}})
    with pytest.raises(ValueError, match=r"modal = \(0.1, 0.2\): need 4 values \(one per kept mode\)"):
        simulate(model4, LQR(), None, RunOptions(simulation=SimulationOptions(t_final=1.0),
                                                 initial=InitialState(modal=(0.1, 0.2))))


def test_wheel_authority_warnings():
    """A slew needing more torque or momentum than the wheels have is a warning before the run."""
    from flexsat.app.run import build_model, preflight_warnings
    from flexsat.app.scenario import scenario_from_dict

    sc = scenario_from_dict({"actuators": {"type": "reaction_wheels", "max_torque": 0.1, "max_speed_rpm": 100.0},
                             "model": {"modes": 4}})
    text = " | ".join(preflight_warnings(sc, build_model(sc)[1]))
    assert "about y exceeds the wheels' 0.163 N m" in text  # 4 x 0.1 N m x cos(54.74 deg) sin(45 deg)
    assert "peak momentum" in text


def test_compiled_wheel_stepper_matches_dop853(model4):
    """exp-rk4 with the wheel states (the free-wheel linear flow exact, gyroscopic and friction terms
    by RK4) matches the DOP853 reference to 3e-6 of each series' peak; a Coulomb zero crossing, sharper
    than a substep (0.01 rad/s smoothing), is resolved only to 1e-3."""
    slew = Slew(axis=(0.0, 1.0, 0.0), angle_deg=20.0, duration=40.0)
    init = InitialState(wheel_speed_rpm=(300.0, -300.0, 300.0, -300.0))
    for coulomb, tol in ((0.0, 3e-6), (2e-3, 1e-3)):  # RK4 error (h omega)^4 at h = 0.05 s; the crossing
        act = Actuators(type="reaction_wheels", viscous_friction=1e-4, coulomb_friction=coulomb, max_torque=0.6)
        fast = simulate(model4, LQR(), slew, RunOptions(simulation=SimulationOptions(t_final=50.0, compile="never"),
                                                        loop=ControlLoop(rate_hz=10.0, torque_limit=0.9), initial=init,
                                                        actuators=act))
        ref = simulate(model4, LQR(), slew,
            RunOptions(simulation=SimulationOptions(t_final=50.0, integrator="DOP853", rtol=1e-11, atol=1e-13),
                       loop=ControlLoop(rate_hz=10.0, torque_limit=0.9), initial=init, actuators=act))
        assert np.any(np.diff(np.sign(ref.wheel_speed), axis=0) != 0)  # some wheel crosses zero
        for key in ("attitude", "body_rate", "modal", "wheel_speed"):
            a, b = getattr(fast, key), getattr(ref, key)
            assert np.abs(a - b).max() < tol * np.abs(b).max(), (coulomb, key)
        h = fast.angular_momentum_inertial
        assert np.abs(h - h[0]).max() < 1e-9  # N m s: internal torques, exactly (the slew starts at rest)


def test_campaign_runs_draw_their_own_sensor_noise():
    """In a campaign each MEKF run has its own star tracker and gyro noise, the same on every rerun."""
    from flexsat.app.campaign import Campaign
    from flexsat.app.scenario import load_scenario

    campaign = Campaign(load_scenario("scenarios/slew_x_mekf.toml"), runs=4, seed=9)
    seeds = [campaign.scenario_for(k).sensors.seed for k in range(4)]
    assert len(set(seeds)) == 4
    assert seeds == [Campaign(load_scenario("scenarios/slew_x_mekf.toml"), runs=4, seed=9).scenario_for(k).sensors.seed
                     for k in range(4)]


@pytest.mark.slow  # an MEKF run with wheels, ~5 s
def test_campaign_disperses_hardware_keys_and_reports_their_metrics():
    from flexsat.app.campaign import Campaign
    from flexsat.app.scenario import scenario_from_dict

    sc = scenario_from_dict({
        "estimator": {"type": "mekf"}, "actuators": {"type": "reaction_wheels"},
        "model": {"mt": 7, "nt": 3, "modes": 4},
        "maneuver": {"angle_deg": 2.0, "duration": 10.0}, "simulation": {"t_final": 12.0},
        "dispersions": {"sensors.star_tracker_noise_deg": {"dist": "uniform", "low": 0.001, "high": 0.004},
                        "actuators.wheel_inertia": {"dist": "normal", "mean": 0.05, "std": 0.005}}})
    campaign = Campaign(sc, runs=2, seed=3)
    row = campaign.row(1)
    assert row["status"] == "ok", row["error"]
    assert campaign.scenario_for(1).sensors.star_tracker_noise_deg == row["sensors.star_tracker_noise_deg"]
    for key in ("peak_wheel_speed_fraction", "estimation_error_max_deg", "final_bias_error_deg_per_h"):
        assert key in campaign.columns and row[key] is not None and row[key] > 0


def test_mekf_delayed_star_tracker_is_compared_with_the_estimate_of_its_time(model4):
    """A 0.4 s old star tracker attitude during a 10 deg slew: folded in as if current it would pull
    the estimate back by the rotation made meanwhile (omega x delay, up to 0.13 deg here); compared with
    the estimate of its own time the error stays at the delay-free level and the filter consistent."""
    slew = Slew(axis=(1.0, 0.0, 0.0), angle_deg=10.0, duration=60.0)
    err = {}
    for delay in (0.0, 0.4):
        res = simulate(model4, RigidPD(), slew, RunOptions(simulation=SimulationOptions(t_final=200.0, method="linear"),
                                                           loop=ControlLoop(rate_hz=10.0, torque_limit=1.0),
                                                           sensors=Sensors(seed=4, star_tracker_delay_s=delay),
                                                           estimator=Estimator(type="mekf")))
        e = np.linalg.norm(res.estimation_error[50:], axis=1)
        err[delay] = np.sqrt(np.mean(e**2))
        z = res.estimation_error[50:] / res.estimate_sigma[50:, :3]
        assert np.all((0.5 < np.mean(z**2, axis=0)) & (np.mean(z**2, axis=0) < 2.0)), delay
    peak_rate = np.abs(res.body_rate[:, 0]).max()
    assert err[0.4] < 1.5 * err[0.0] < 0.05 * peak_rate * 0.4


def test_sinusoidal_disturbance_is_an_impulse_the_momentum_integrates(rigid):
    """A wheel-imbalance torque A sin(2 pi f t), continuous inside the integrator, changes the inertial
    angular momentum by its impulse, the integral of R(t) T(t) (Simpson's rule on the recorded samples,
    error (2 pi f dt)^4 / 180 ~ 5e-9 of it)."""
    dist = Disturbances(sinusoid_amplitude=(0.0, 0.01, 0.004), sinusoid_frequency_hz=0.05)
    res = simulate(rigid, ZeroTorque(), None,
                   RunOptions(simulation=SimulationOptions(t_final=40.0, integrator="DOP853", rtol=1e-12, atol=1e-15),
                              loop=ControlLoop(rate_hz=10.0), disturbances=dist))
    expected = np.outer(np.sin(2 * np.pi * 0.05 * res.t), [0.0, 0.01, 0.004])
    assert np.allclose(res.disturbance_torque, expected, atol=1e-15)
    inertial = np.einsum("nij,nj->ni", quat_to_matrix(res.quaternion), res.disturbance_torque)
    simpson = (inertial[0:-2:2] + 4 * inertial[1:-1:2] + inertial[2::2]) * (0.1 / 3.0)
    impulse = np.cumsum(simpson, axis=0)
    assert np.abs(res.attitude).max() < 1e-3
    assert np.abs(res.angular_momentum_inertial[2::2] - impulse).max() < 1e-6 * np.abs(impulse).max()


@pytest.mark.parametrize("controller", ["lqr", "mpc", "lqr-truth"])
def test_mekf_feeds_any_controller(model4, controller):
    """The MEKF's attitude and gyro rate drive the LQR, the MPC and the LQR with its modal Kalman filter:
    each holds the true pointing within a few star-tracker sigma after a slew."""
    from flexsat.controllers.mpc import MPC

    ctrl = {"lqr": LQR, "mpc": MPC, "lqr-truth": lambda: LQR(modal_feedback="truth")}[controller]()
    res = simulate(model4, ctrl, Slew(axis=(0.0, 1.0, 0.0), angle_deg=5.0, duration=40.0),
                   RunOptions(simulation=SimulationOptions(t_final=100.0, method="linear"),
                              loop=ControlLoop(rate_hz=10.0, torque_limit=1.0), sensors=Sensors(seed=5),
                              estimator=Estimator(type="mekf")))
    sigma = np.deg2rad(Sensors().star_tracker_noise_deg)
    after = res.t >= 60.0
    assert np.linalg.norm(res.attitude_error[after], axis=1).max() < 5.0 * sigma


def test_lqr_smith_predictor_keeps_the_undelayed_poles_and_tracks(model4):
    """With the prediction x_k+d = Phi^d x_k + sum Phi^(d-1-j) Gamma v_k-d+j the delayed loop's poles
    are the undelayed ones plus d m at zero (the same spectral radius), and the slew the plain LQR
    cannot fly with two intervals of delay is flown, tracking within twice the undelayed error."""
    slew = Slew(axis=(0.0, 1.0, 0.0), angle_deg=10.0, duration=40.0)
    base = LQR()
    undelayed = simulate(model4, base, slew, RunOptions(simulation=SimulationOptions(t_final=80.0, method="linear"),
                                                        loop=ControlLoop(rate_hz=10.0))).metrics()
    ctrl = LQR()
    delayed = simulate(model4, ctrl, slew, RunOptions(simulation=SimulationOptions(t_final=80.0, method="linear"),
                                                      loop=ControlLoop(rate_hz=10.0, delay_steps=2)))
    assert ctrl.delayed_radius == pytest.approx(base.design.spectral_radius, abs=1e-9)
    m = delayed.metrics()
    assert m.max_tracking_error_deg < 2.0 * undelayed.max_tracking_error_deg
    assert m.settling_time_s == 0.0 and m.final_pointing_error_deg < 2.0 * undelayed.final_pointing_error_deg
    assert np.allclose(delayed.torque[2:-1], delayed.torque_command[:-3])  # really applied two intervals late


def test_mpc_plans_from_the_predicted_state_under_delay(model4):
    """The MPC with two intervals of delay solves from the state the command will meet: it flies the
    slew like the undelayed MPC (tracking within twice its error) and its loop keeps the LQR's poles."""
    from flexsat.controllers.mpc import MPC

    slew = Slew(axis=(0.0, 1.0, 0.0), angle_deg=10.0, duration=40.0)
    base = simulate(model4, MPC(), slew, RunOptions(simulation=SimulationOptions(t_final=80.0, method="linear"),
                                                    loop=ControlLoop(rate_hz=10.0))).metrics()
    ctrl = MPC()
    m = simulate(model4, ctrl, slew, RunOptions(simulation=SimulationOptions(t_final=80.0, method="linear"),
                                                loop=ControlLoop(rate_hz=10.0, delay_steps=2))).metrics()
    assert ctrl.delayed_radius == pytest.approx(ctrl.lqr.spectral_radius, abs=1e-9)
    assert m.max_tracking_error_deg < 2.0 * base.max_tracking_error_deg
    assert m.settling_time_s == 0.0 and m.extra["fallback_steps"] == 0
