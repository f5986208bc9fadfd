"""Turning solar arrays in the simulation (issue #25): the drive angle a state, momentum conserved, the
reduced model against the exact hybrid-coordinate equations of the Ritz model."""

import json
import math

import numpy as np
import pytest
import scipy.linalg
from scipy.integrate import solve_ivp

from flexsat import ControlLoop, RunOptions, SimulationOptions, Spacecraft, reduced_model, simulate, solve_global_modes
from flexsat.common.params import ParameterError
from flexsat.hardware.actuators import Actuators
from flexsat.model.reduced import deflection_matrix
from flexsat.sim.plants import InitialState
from flexsat.structure.assembly import drive_block

from .conftest import ZeroTorque
from .reference_dynamics import DriveDynamics, NonlinearDynamics

ANISOTROPIC = [100.0, 60.0, 140.0]


@pytest.fixture(scope="module")
def small():
    sc = Spacecraft.table2().replace(hub_inertia=ANISOTROPIC, drive_angle_deg=20.0)
    modes = solve_global_modes(sc, 5, 3)
    return modes, reduced_model(modes, 4)


def _state(rng, n, beta):
    return np.concatenate([rng.normal(size=12 + 2 * n) * 0.01, beta])


def test_still_arrays_give_the_constant_mass_equations(small):
    """beta' = 0: M(beta_0) is the reduced model's M and the right-hand side is NonlinearDynamics'."""
    modes, model = small
    dd = DriveDynamics.from_model(model, 0.0)
    beta = np.array(modes.matrices.drive_angles)
    assert np.allclose(dd.mass(beta), model.mass, rtol=0, atol=1e-12 * np.abs(model.mass).max())
    y = _state(np.random.default_rng(1), model.n_modes, beta)
    args = (np.eye(3), np.array([0.1, -0.2, 0.3]), np.array([0.5, 0.0, -0.1]))
    a = dd.rhs(0.0, y, *args)[:-2]
    b = NonlinearDynamics.from_model(model).rhs(0.0, y[:-2], *args)
    assert np.allclose(a, b, rtol=1e-10, atol=1e-13)


def test_all_modes_are_a_change_of_basis_of_the_exact_hybrid_coordinate_equations(small):
    """Keeping every global mode, A = Phi eta is invertible: the reduced right-hand side mapped by Phi
    equals the exact equations on the panels' own Ritz coefficients (any state, the arrays turning)."""
    modes, _ = small
    rate = math.radians(3.0)
    full = DriveDynamics.from_matrices(modes.matrices, rate)
    model = reduced_model(modes, modes.omega.size, damping=0.0)
    red = DriveDynamics.from_model(model, rate)
    phi = modes.vectors[6:]
    n = model.n_modes
    rng = np.random.default_rng(2)
    y_r = _state(rng, n, np.array([0.3, -0.4]))
    y_f = y_r.copy()
    y_f[6 : 6 + n], y_f[12 + n : 12 + 2 * n] = phi @ y_r[6 : 6 + n], phi @ y_r[12 + n : 12 + 2 * n]
    args = (np.eye(3), np.array([0.1, -0.2, 0.3]), np.zeros(3))
    d_r, d_f = red.rhs(0.0, y_r, *args), full.rhs(0.0, y_f, *args)
    assert np.allclose(d_f[:6], d_r[:6], rtol=1e-9, atol=1e-12)
    assert np.allclose(d_f[6 + n : 12 + n], d_r[6 + n : 12 + n], rtol=1e-8, atol=1e-10)
    assert np.allclose(d_f[12 + n : 12 + 2 * n], phi @ d_r[12 + n : 12 + 2 * n], rtol=1e-7,
                       atol=1e-8 * np.abs(d_f[12 + n :]).max())


def test_frozen_subspace_frequencies_are_rayleigh_ritz_upper_bounds_at_other_angles(small):
    """The kept modes of beta_0 = 20 deg, frozen at beta = 80 deg, give Ritz upper bounds of the 80 deg
    global modes that fall towards them as more modes are kept (Rayleigh–Ritz monotonicity)."""
    modes, _ = small
    exact = solve_global_modes(modes.spacecraft.replace(drive_angle_deg=80.0), 5, 3).omega[:4]
    errors = []
    for n in (4, 8, 16):
        dd = DriveDynamics.from_model(reduced_model(modes, n), 0.0)
        m = dd.mass(np.radians([80.0, 80.0]))
        k = scipy.linalg.block_diag(np.zeros((6, 6)), dd.stiffness)
        w2 = scipy.linalg.eigh(k, m, eigvals_only=True)[6:10]
        assert np.all(np.sqrt(w2) >= exact * (1 - 1e-10))
        errors.append(np.sqrt(w2) / exact - 1)
    assert np.all(np.diff(np.array(errors), axis=0) <= 1e-12)
    assert errors[-1].max() < 1e-3


def test_free_motion_with_the_arrays_turning_conserves_angular_momentum(small):
    """No torque, the arrays at 5 deg/s from 20 deg: the inertial momentum R h + r x R p (the arrays' spin
    in h) stays constant to 1e-10 while the drive angle advances as a state, and the energy does not
    (the drive does work)."""
    _, model = small
    res = simulate(model, ZeroTorque(), None,
                   RunOptions(simulation=SimulationOptions(t_final=5.0, integrator="DOP853", rtol=1e-12, atol=1e-14),
                              loop=ControlLoop(rate_hz=10.0),
                              initial=InitialState(body_rate=(0.01, -0.02, 0.015), modal=(0.01, 0.0, 0.0, 0.02)),
                              actuators=Actuators(array_drive_rate_deg_s=5.0)))
    h = res.angular_momentum_inertial
    assert np.abs(h - h[0]).max() <= 1e-10 * np.linalg.norm(h[0])
    assert np.allclose(np.degrees(res.drive_angle[-1]), [45.0, 45.0], rtol=1e-12)
    assert np.allclose(np.degrees(res.drive_angle[:, 0]), 20.0 + 5.0 * res.t, rtol=1e-12)
    assert abs(res.energy[-1] - res.energy[0]) > 1e-3 * res.energy[0]
    assert "drive_angle" in res.arrays()


def test_the_arrays_spin_momentum_is_in_the_hub_balance(small):
    """Hub at rest, arrays turning at beta': the angular momentum is the panels' spin about x, hand
    formula beta' sum_i m_i (b^2 + H^2) / 3 (about the x axis through the roots); it is conserved, so the
    drive's reaction torque acts on the hub."""
    modes, model = small
    rate = math.radians(2.0)
    dd = DriveDynamics.from_model(model, rate)
    y = np.concatenate([np.zeros(12 + 2 * model.n_modes), modes.matrices.drive_angles])
    sc = modes.spacecraft
    spin = rate * sum(sc.mass_of(p) * (p.half_width**2 + sc.plate.half_thickness**2) / 3.0 for _, _, p in sc.wings)
    p, h, _ = dd.momenta(y)
    assert np.allclose(h, [spin, 0.0, 0.0], rtol=1e-12, atol=1e-15) and np.allclose(p, 0.0, atol=1e-15)


def test_turning_needs_the_nonlinear_plant(small):
    _, model = small
    with pytest.raises(ParameterError, match="array_drive_rate_deg_s"):
        simulate(model, ZeroTorque(), None, RunOptions(simulation=SimulationOptions(t_final=1.0, method="linear"),
                                                       actuators=Actuators(array_drive_rate_deg_s=1.0)))
    with pytest.raises(ParameterError, match="array_drive_rate_deg_s"):
        Actuators(array_drive_rate_deg_s=float("nan"))


@pytest.mark.slow
def test_reduced_model_follows_beta_to_1e4_against_the_exact_hybrid_coordinate_equations():
    """A slew (torque about y and z, sin^2 profile out and back) with both arrays turning 20 deg: 20 of the 30 global
    modes of the start angle at (5, 3) against all the panels' Ritz coefficients with the beta-dependent coupling,
    within 1e-4 of the peak in tip deflection and attitude (measured: 1.9e-5 and 1.1e-7; 16 modes: 1.2e-4)."""
    sc = Spacecraft.table2().replace(hub_inertia=ANISOTROPIC, drive_angle_deg=10.0)
    modes = solve_global_modes(sc, 5, 3)
    mats, rate, duration = modes.matrices, math.radians(2.0), 10.0

    def torque(t):
        s = math.sin(math.pi * t / 5.0) ** 2 * (1.0 if t < 5.0 else -1.0)
        return np.array([0.0, 0.5 * s, 0.3 * s])

    def run(dd):
        y0 = np.concatenate([np.zeros(12 + 2 * dd.n_modes), mats.drive_angles])
        sol = solve_ivp(lambda t, y: dd.rhs(t, y, np.eye(3), torque(t), np.zeros(3)), (0, duration), y0,
                        method="DOP853", rtol=1e-10, atol=1e-12, t_eval=np.linspace(0, duration, 21))
        return sol.y

    full = DriveDynamics.from_matrices(mats, rate)
    yf = run(full)
    coef = np.stack(mats.split(np.eye(mats.size)[:, 6:]))
    tip_full = np.vstack([deflection_matrix(modes, coef, np.array([x]), np.array([0.0]), panel)
                          for x, panel in ((8.0, "right"), (-8.0, "left"))]) @ yf[6 : 6 + full.n_modes]
    model = reduced_model(modes, 20, damping=0.0)
    yr = run(DriveDynamics.from_model(model, rate))
    tip_red = model.tip_matrix[[0, 3]] @ yr[6 : 6 + 20]
    assert np.abs(tip_red - tip_full).max() <= 1e-4 * np.abs(tip_full).max()
    assert np.abs(yr[3:6] - yf[3:6]).max() <= 1e-4 * np.abs(yf[3:6]).max()
    assert np.allclose(yr[-2:], yf[-2:], rtol=1e-12)
    assert np.abs(tip_full).max() > 1e-4  # the arrays do deflect
    assert np.allclose(drive_block(float(yf[-1, -1])) @ drive_block(-float(yf[-1, -1])), np.eye(6))


@pytest.fixture(scope="module")
def small_scenario():
    import dataclasses

    from flexsat.app.scenario import default_scenario
    from flexsat.model.reduced import ModelSpec

    s = default_scenario()
    return dataclasses.replace(s, spacecraft=s.spacecraft.replace(hub_inertia=ANISOTROPIC),
                               model=ModelSpec(mt=5, nt=3, modes=4))


def test_robustness_at_the_design_angle_is_the_designs_own_closed_loop(small_scenario):
    """At beta = design angle the truth frozen there is the design model: max |z| equals the LQR's own
    closed-loop poles (computed by the controller on its design model), and 360 deg is 0 deg."""
    from flexsat.app.robustness import drive_angle_robustness
    from flexsat.app.run import build_model

    r = drive_angle_robustness(small_scenario, [30.0, 390.0 - 360.0, 150.0], design_at_deg=30.0)
    at = small_scenario.spacecraft.replace(drive_angle_deg=30.0)
    _, model = build_model(type(small_scenario)(**{**small_scenario.__dict__, "spacecraft": at}))
    from flexsat.controllers.lqr import LQR, LQRParams

    from flexsat.model.interface import ControlContext
    from flexsat.model.maneuver import Slew

    lqr = LQR(LQRParams())
    lqr.reset(ControlContext(model=model, dt=0.1, torque_limit=np.ones(3), maneuver=Slew(), delay_steps=0))
    assert r.spectral_radius[0] == pytest.approx(np.max(np.abs(lqr.design.poles)), rel=1e-9)
    assert r.spectral_radius[1] == r.spectral_radius[0]
    from flexsat.app.robustness import closed_loop_at

    z30, z150 = (np.sort_complex(np.linalg.eigvals(closed_loop_at(model, lqr.design.gain, 4, b, 0.1)[0]))
                 for b in (30.0, 150.0))
    assert np.allclose(z30, np.sort_complex(lqr.design.poles), atol=1e-9)
    assert np.abs(z150 - z30).max() > 1e-3  # the angle moves the flexible poles
    assert r.stable[0] and r.to_dict()["design_at_deg"] == 30.0


def test_cli_sweep_design_at_reports_the_closed_loop_over_beta(tmp_path, capsys, small_scenario):
    from flexsat.cli.main import main

    out = tmp_path / "sw"
    path = tmp_path / "s.toml"
    path.write_text('[spacecraft]\nhub_inertia = [100.0, 60.0, 140.0]\n[model]\nmt = 5\nnt = 3\nmodes = 4\n')
    assert main(["sweep", "drive-angle", "--start", "0", "--stop", "180", "--points", "5", "--mt", "5", "--nt", "3",
                 "--count", "2", "--design-at", "0", "--scenario", str(path), "--out", str(out)]) == 0
    data = json.loads((out / "sweep.json").read_text())
    rob = data["robustness"]
    assert rob["angles_deg"] == [0.0, 45.0, 90.0, 135.0, 180.0] and rob["stable"][0] is True
    assert "designed at beta = 0 deg" in capsys.readouterr().out
    assert main(["sweep", "length", "--start", "4", "--stop", "5", "--design-at", "0"]) == 2


@pytest.mark.slow
def test_lqr_slew_while_the_arrays_turn_through_a_scenario(tmp_path):
    """At the seams: a scenario file with [spacecraft] drive_angle_deg and [actuators] array_drive_rate_deg_s
    runs end to end (LQR designed at the start angle, the arrays turning during the slew), the drive angle
    advances as recorded, the slew settles and the run's momentum bookkeeping uses the turning equations."""
    from flexsat.app.run import run_scenario
    from flexsat.app.scenario import load_scenario

    path = tmp_path / "turning.toml"
    path.write_text("[spacecraft]\ndrive_angle_deg = 30.0\nhub_inertia = [100.0, 60.0, 140.0]\n"
                    "[model]\nmt = 5\nnt = 3\nmodes = 4\n[maneuver]\nangle_deg = 2.0\nduration = 40.0\n"
                    "[actuators]\narray_drive_rate_deg_s = 1.0\n"
                    "[simulation]\nt_final = 60.0\nintegrator = \"DOP853\"\n")
    out = run_scenario(load_scenario(path))
    res = out.result
    assert np.allclose(np.degrees(res.drive_angle[:, 1]), 30.0 + res.t, rtol=1e-12)
    assert out.metrics.final_pointing_error_deg < 0.05
    assert res.angular_momentum_inertial is not None and np.all(np.isfinite(res.angular_momentum_inertial))


def test_a_campaign_disperses_the_drive_angle(small_scenario):
    """`[dispersions] "spacecraft.drive_angle_deg"` draws each run's array angle (and the drive rate)."""
    from flexsat.app.dispersions import Dispersions, apply

    d = Dispersions.from_table({"spacecraft.drive_angle_deg": {"dist": "uniform", "low": 0.0, "high": 90.0},
                                "actuators.array_drive_rate_deg_s": {"dist": "uniform", "low": 0.0, "high": 0.1}},
                               small_scenario)
    draws = [d.draw(np.random.default_rng(seed), small_scenario) for seed in range(20)]
    angles = np.array([v["spacecraft.drive_angle_deg"] for v in draws])
    assert 0.0 <= angles.min() and angles.max() <= 90.0 and angles.std() > 10.0
    s = apply(small_scenario, draws[0])
    assert s.spacecraft.drive_angle_deg == draws[0]["spacecraft.drive_angle_deg"]
    assert s.actuators.array_drive_rate_deg_s == draws[0]["actuators.array_drive_rate_deg_s"]


def test_drive_torque_does_the_work_the_energy_gains(small):
    """Free, undamped motion with the arrays turning: E(t) - E(0) equals the drive motors' work
    int sum_i tau_i beta_i' dt (power balance; tau from Lagrange's equation for beta_i), to quadrature error."""
    from scipy.integrate import simpson

    _, model = small
    dd = DriveDynamics.from_model(reduced_model(model.modes, 4, damping=0.0), math.radians(5.0))
    y0 = _state(np.random.default_rng(3), 4, np.radians([20.0, 20.0]))
    y0[:6] = 0.0
    args = (np.eye(3), np.zeros(3), np.zeros(3))
    ts = np.linspace(0.0, 2.0, 2001)
    sol = solve_ivp(dd.rhs, (0.0, 2.0), y0, method="DOP853", rtol=1e-12, atol=1e-14, t_eval=ts, args=args)
    energy = np.array([dd.energy(y) for y in sol.y.T])
    power = np.array([dd.drive_torque(y, dd.rhs(0.0, y, *args)) @ dd.rates for y in sol.y.T])
    gained = energy[-1] - energy[0]
    assert abs(gained) > 1e-5
    assert simpson(power, x=ts) == pytest.approx(gained, rel=1e-6)
