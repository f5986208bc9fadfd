"""The compiled exponential-split stepper (integrator "exp-rk4") against the DOP853 reference."""

import numpy as np
import pytest
from flexsat.controllers.open_loop import OpenLoop

from flexsat import (
    ControlLoop,
    InitialState,
    RunOptions,
    SimulationOptions,
    Slew,
    reduced_model,
    simulate,
    solve_global_modes,
)
from flexsat.dynamics import stepper
from flexsat.dynamics.stepper import (
    H_OMEGA,
    RATE_REF,
    REST_RATE,
    IntervalStepper,
    _compiler,
    interval_rate,
    modal_rate,
    rate_bound,
    rest_substeps,
    substeps_for,
)
from flexsat.model.interface import ControlOutput

from .reference_dynamics import NonlinearDynamics


@pytest.fixture(scope="module")
def model12(modes_11x7):
    return reduced_model(modes_11x7, 12)


#: An open-loop bang-bang on every axis with hub forces, switching every 2.5 s: it excites every kept
#: mode (up to AS(4,1), 11.9 Hz) and the translation.
PROFILE = [[2.5 * k, 2.5 * (k + 1), *(s * np.array([0.3, 1.0, -0.5]))] for k, s in enumerate([1, -1, -1, 1])]


class _Forces:
    name = "forces"

    def reset(self, context):
        self.inner = OpenLoop(torque_profile=PROFILE)
        self.inner.reset(context)

    def __call__(self, t, meas, ref):
        out = self.inner(t, meas, ref)
        return ControlOutput(torque=out.torque, force=0.3 * out.torque[[1, 2, 0]])


def test_exp_rk4_matches_dop853_to_1e_6_of_the_peak_on_a_bang_bang_exciting_every_mode(model12):
    slew = Slew(angle_deg=1.0, duration=10.0)
    loop = ControlLoop(rate_hz=10.0, torque_limit=2.0)
    fast = simulate(model12, _Forces(), slew, RunOptions(simulation=SimulationOptions(t_final=20.0), loop=loop))
    ref = simulate(model12, _Forces(), slew, RunOptions(
        simulation=SimulationOptions(t_final=20.0, integrator="DOP853", rtol=1e-11, atol=1e-14), loop=loop))
    assert np.abs(ref.modal).max(axis=0).min() > 0  # every kept mode moves
    att = np.abs(fast.attitude - ref.attitude).max() / np.abs(ref.attitude).max()
    tip = np.abs(fast.tip_points - ref.tip_points).max() / np.abs(ref.tip_points).max()
    pos = np.abs(fast.position - ref.position).max() / np.abs(ref.position).max()
    assert att < 1e-6 and tip < 1e-6 and pos < 1e-6


def test_substeps_follow_the_highest_kept_mode_and_the_rate_bound(model12):
    """h omega_max <= H_OMEGA without a rate bound (9 substeps for the default 12 modes, 11.9 Hz, at 10 Hz);
    with one, h omega_max <= min(H_OMEGA_MAX, H_OMEGA sqrt(RATE_REF / rate)): 2 for a slow slew."""
    w = model12.omega.max() * 0.1
    assert substeps_for(model12, 0.1) == int(np.ceil(w / H_OMEGA))
    assert substeps_for(model12, 0.01) == 2
    assert substeps_for(model12, 0.1, rate=RATE_REF) == int(np.ceil(w / H_OMEGA))
    assert substeps_for(model12, 0.1, rate=RATE_REF / 4) == int(np.ceil(w / (2 * H_OMEGA)))
    assert substeps_for(model12, 0.1, rate=0.0) == substeps_for(model12, 0.1, rate=1e-9) == 2
    assert rate_bound((0.0, 0.3, 0.4), [[0.0, 0.0, 0.1], [0.0, 0.2, 0.0]]) == pytest.approx(0.7)


def test_rest_substeps_are_one_whatever_the_highest_kept_mode(model12):
    """One substep at rest (Krogstad's scheme takes the modes in the exact flow): at 10 Hz, 5 Hz and 1 kHz."""
    for dt in (0.1, 0.2, 0.001):
        assert rest_substeps(model12, dt) == 1


def test_modal_rate_covers_the_hub_rate_a_free_oscillation_drives(model12):
    """Momentum exchange (M_rr nu_r + delta eta' = const): a free, undamped spacecraft released with its hub
    at rest and its panels deflected or moving rotates its hub by G (eta'(0) - eta'(t)), G the rotation rows
    of M_rr^-1 delta; modal_rate of the initial modal state is at least the peak |omega| of the whole
    oscillation (DOP853): panels deflected, deflected and moving, and moving along G's strongest direction
    (the case the energy term alone misses by 1.9x); the rate bound adds it."""
    from .conftest import ZeroTorque

    model = reduced_model(model12.modes, 12, damping=0.0)
    rng = np.random.default_rng(3)
    gain = np.linalg.solve(model.mass[:6, :6], model.coupling)[3:6]
    strongest = np.linalg.svd(gain)[2][0]
    cases = [(0.02 * rng.standard_normal(12), np.zeros(12)),
             (0.02 * rng.standard_normal(12), 0.05 * rng.standard_normal(12)),
             (np.zeros(12), 0.05 * strongest)]
    for eta, eta_dot in cases:
        init = InitialState(modal=tuple(eta), modal_rate=tuple(eta_dot))
        res = simulate(model, ZeroTorque(), None, RunOptions(
            simulation=SimulationOptions(t_final=10.0, integrator="DOP853", rtol=1e-10, atol=1e-13),
            loop=ControlLoop(rate_hz=10.0, torque_limit=0.9), initial=init))
        peak = np.linalg.norm(res.body_rate, axis=1).max()
        assert 1e-3 < peak <= modal_rate(model, eta, eta_dot)
    assert rate_bound((0.0, 0.3, 0.4), [[0.0, 0.0, 0.1]], modal=0.25) == pytest.approx(0.85)
    assert modal_rate(model, np.zeros(12), np.zeros(12)) == 0.0
    assert interval_rate((0.0, 3e-5, 4e-5), np.zeros(12), np.zeros(12), model) == pytest.approx(5e-5)


def test_the_rest_switch_and_interval_rate_are_one_formula_the_docstring_s(model12):
    """The compiled step's switch to the rest set (casadi) and interval_rate (floats) evaluate one generic formula
    (rate_estimate_components): equal to rounding on random states, and equal to its definition
    |omega| + c (|eta'| + sqrt(eta'^T eta' + eta^T Omega^2 eta)), c = ||(M_rr^-1 delta)_theta||_2, written here with
    numpy's norms."""
    import casadi as ca

    from flexsat.dynamics.equations import Equations

    eq = Equations(model12)
    switch = stepper._rate_estimate(ca, eq)
    weights = stepper.modal_rate_weights(model12)
    c = np.linalg.norm(np.linalg.solve(model12.mass[:6, :6], model12.coupling)[3:6], 2)
    rng = np.random.default_rng(11)
    lay = eq.layout
    for scale in (1e-9, 1e-5, 1e-2):
        z = scale * rng.standard_normal(eq.n_states)
        omega, eta, eta_dot = z[lay.body_rate], z[lay.modal], z[lay.modal_rate]
        floats = interval_rate(omega, eta, eta_dot, model12)
        compiled = float(switch(z, weights))
        energy = np.sqrt(eta_dot @ eta_dot + eta @ (model12.omega**2 * eta))
        definition = np.linalg.norm(omega) + c * (np.linalg.norm(eta_dot) + energy)
        assert compiled == pytest.approx(floats, rel=1e-15, abs=0.0)
        assert floats == pytest.approx(definition, rel=1e-12)
        assert modal_rate(model12, eta, eta_dot) == pytest.approx(definition - np.linalg.norm(omega), rel=1e-12)


def test_an_initial_state_needing_more_than_max_substeps_is_refused(model12):
    """The rate bound counts the initial modal motion: panels deflected by 10 kg^1/2 m would need hundreds of
    exp-rk4 substeps per interval, so the run is refused in one line naming what to change."""
    from .conftest import ZeroTorque

    init = InitialState(modal=(0.0,) * 11 + (10.0,))
    with pytest.raises(ValueError, match=r"substeps per interval.*initial\.modal"):
        simulate(model12, ZeroTorque(), None, RunOptions(simulation=SimulationOptions(t_final=1.0),
                                                          loop=ControlLoop(rate_hz=10.0), initial=init))


def _one_substep(monkeypatch):
    """Every stepper built after it takes one substep a run (so no rest set)."""
    monkeypatch.setattr(stepper, "substeps_for", lambda model, dt, rate=None, frequency=None, forcing=0.0: 1)
    monkeypatch.setenv("FLEXSAT_CACHE", "off")  # the plant data of one substep must not be kept


def test_an_interval_at_rest_takes_the_rest_set(model12, monkeypatch):
    """A stepper built for a fast slew (4 substeps) steps an interval whose rate estimate (|omega| + the modal
    motion's share) starts at or below REST_RATE as a one-substep stepper does (to rounding), and one above it
    (the same small |omega| with the panels ringing) as its own 4 substeps (different by more than 1e-10)."""
    fast = IntervalStepper(model12, 0.1, compile="never", rate=0.02)
    _one_substep(monkeypatch)
    one = IntervalStepper(model12, 0.1, compile="never", rate=0.0)
    assert (fast.substeps, one.substeps, rest_substeps(model12, 0.1)) == (4, 1, 1)
    q, u = np.array([0.1, 0.2, -0.1, 0.97]) / np.linalg.norm([0.1, 0.2, -0.1, 0.97]), np.full(6, 0.3)
    direction = np.array([0.48, 0.6, 0.64])
    for rate, eta, same in ((0.99 * REST_RATE, 0.0, True), (1.01 * REST_RATE, 0.0, False),
                            (0.5 * REST_RATE, 1e-4, False)):
        y = np.zeros(fast.n_states)
        y[fast.layout.body_rate] = rate * direction
        y[fast.layout.modal] = eta
        at_rest = interval_rate(y[fast.layout.body_rate], y[fast.layout.modal], y[fast.layout.modal_rate],
                                model12) <= REST_RATE
        assert at_rest == same
        a, b = fast.step(y, q, u, 0.0)[0], one.step(y, q, u, 0.0)[0]
        # the rest set's flow is the fast set's to the 4th power (e^{4 A tau} = (e^{A tau})^4), the
        # one-substep stepper's its own expm: equal to rounding
        assert (np.abs(a - b).max() <= 1e-13 * np.abs(a).max()) == same
        if not same:
            assert np.abs(a - b).max() > 1e-10 * np.abs(a).max()


def _bang_bang(model12, scale: float, **sim):
    """The bang-bang of PROFILE with its torques and forces scaled by ``scale``, 20 s."""
    profile = [[t0, t1, *(scale * np.array(v))] for t0, t1, *v in PROFILE]

    class Scaled(_Forces):
        def reset(self, context):
            self.inner = OpenLoop(torque_profile=profile)
            self.inner.reset(context)

    return simulate(model12, Scaled(), Slew(angle_deg=1.0, duration=10.0), RunOptions(
        simulation=SimulationOptions(t_final=20.0, **sim), loop=ControlLoop(rate_hz=10.0, torque_limit=2.0)))


@pytest.mark.slow
@pytest.mark.parametrize("modes", [12, 48])
def test_one_substep_at_rest_is_off_by_under_2e_3_of_the_peak_per_rad_s(model12, monkeypatch, modes):
    """The evidence for the rest set (rest_substeps, REST_RATE): the all-axis bang-bang exciting every mode,
    every interval at one substep (h omega_max = 7.47 at 12 modes, 52 at 48 on their resolving (17, 13) basis:
    measured 1.99e-3 there, and 1.98e-3 at 96 modes, h omega_max = 117), against DOP853 at rtol 1e-11, at peak rates
    1.4e-3 and 3.5e-4 rad/s: attitude, tip, position, modal coordinates and body rate off by under 2e-3 of each
    signal's peak per rad/s of the peak rate (the error is linear in the rate), so a run at REST_RATE is within 1e-7."""
    from flexsat.structure.spacecraft import Spacecraft

    model = model12 if modes == 12 else reduced_model(solve_global_modes(Spacecraft.table2(), 17, 13), modes)
    _one_substep(monkeypatch)
    for scale in (0.2, 0.05):
        fast = _bang_bang(model, scale, compile="never")
        ref = _bang_bang(model, scale, integrator="DOP853", rtol=1e-11, atol=1e-14)
        rate = np.linalg.norm(ref.body_rate, axis=1).max()
        assert 3e-4 < rate < 1.5e-3 and np.abs(ref.modal).max(axis=0).min() > 0
        for key in ("attitude", "tip_points", "position", "modal", "body_rate"):
            a, b = getattr(fast, key), getattr(ref, key)
            assert np.abs(a - b).max() < 2e-3 * rate * np.abs(b).max(), key
    assert 2e-3 * REST_RATE < 1.001e-7  # REST_RATE may rise only with new evidence: 1e-7 at it


def test_exp_rk4_matches_dop853_to_1e_6_of_the_peak_where_the_substeps_follow_the_rate(model12):
    """An LQR slew of 10 deg in 20 s on 12 modes, then 60 s at rest: 2 substeps (h rate <= H_ANGLE; 4 by the
    omega_max rule) while the rate estimate is above REST_RATE, one at rest (both occur, each over more than 100
    intervals); attitude, body rate, tip deflection and the modal coordinates within 1e-6 of each signal's peak
    against DOP853 at rtol 1e-12.
    The default LQR's residual vibration keeps the rate estimate above REST_RATE until 56.4 s since the
    retune of issue 35 (45 s before it, on modal rate weight 1e2 rather than 1): 80 s leaves 24 s at rest."""
    from flexsat.controllers.lqr import LQR

    slew = Slew(axis=(0.0, 1.0, 0.0), angle_deg=10.0, duration=20.0)

    def run(**sim):
        return simulate(model12, LQR(), slew, RunOptions(simulation=SimulationOptions(t_final=80.0, **sim),
                                                         loop=ControlLoop(rate_hz=10.0, torque_limit=2.0)))

    fast, ref = run(compile="never"), run(integrator="DOP853", rtol=1e-12, atol=1e-14)
    rates = np.array([interval_rate(w, e, ed, model12) for w, e, ed in
                      zip(fast.body_rate, fast.modal, fast.modal_rate, strict=True)])[:-1]
    ref_rate = slew.references(np.linspace(0.0, 20.0, 201))[1]
    assert substeps_for(model12, 0.1, rate=rate_bound((0, 0, 0), ref_rate)) == 4
    assert (rates > REST_RATE).sum() > 150 and (rates <= REST_RATE).sum() > 100  # both sets of substeps ran
    for key in ("attitude", "body_rate", "tip_points", "modal"):
        a, b = getattr(fast, key), getattr(ref, key)
        assert np.abs(a - b).max() < 1e-6 * np.abs(b).max(), key


def test_free_tumble_keeps_momentum_and_energy_to_its_measured_accuracy(table2):
    """No torque, 0.1 rad/s with large modal motion (a far harsher case than a slew): H and T + U
    within 2e-5 (measured 5e-6; DOP853 at rtol 1e-12 keeps 1e-9, tested in test_simulator)."""
    model = reduced_model(solve_global_modes(table2, 7, 5), 6, damping=0.0)
    dyn = NonlinearDynamics.from_model(model)
    init = InitialState(body_rate=(0.05, -0.08, 0.06), velocity=(0.01, 0.0, -0.02),
                        modal=(0.01, -0.02, 0.0, 0.005, 0.0, 0.0))
    res = simulate(model, OpenLoop(torque_profile=[[0.0, 0.1, 0.0, 0.0, 0.0]]), Slew(angle_deg=1.0, duration=10.0),
                   RunOptions(simulation=SimulationOptions(t_final=20.0),
                              loop=ControlLoop(rate_hz=5.0, torque_limit=1.0), initial=init))
    h, e = [], []
    for k in range(res.t.size):
        y = np.concatenate([res.position[k], np.zeros(3), res.modal[k], res.velocity[k], res.body_rate[k],
                            res.modal_rate[k]])
        h.append(dyn.inertial_momenta(y, res.quaternion[k])[1])
        e.append(dyn.energy(y))
    h = np.array(h)
    assert np.abs(h - h[0]).max() < 2e-5 * np.linalg.norm(h[0])
    assert np.ptp(e) < 2e-5 * e[0]


@pytest.mark.skipif(_compiler() is None, reason="no C compiler on this machine")
def test_compiled_and_interpreted_steps_agree(model12, tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    compiled = IntervalStepper(model12, 0.1, compile="always")
    interpreted = IntervalStepper(model12, 0.1, compile="never")
    assert compiled.compiled and not interpreted.compiled
    assert list(tmp_path.rglob("step_*.so"))  # cached for the next run
    y = np.random.default_rng(1).normal(size=model12.n_states) * 1e-3
    q = np.array([0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)])  # 90 deg about z
    u = np.array([0.1, -0.2, 0.3, 0.0, 0.1, 0.0])
    (y1, q1), (y2, q2) = compiled.step(y, q, u), interpreted.step(y, q, u)
    assert np.allclose(y1, y2, rtol=1e-13, atol=1e-16) and np.allclose(q1, q2, rtol=1e-13, atol=1e-16)
    assert np.all(y1[3:6] == 0) and abs(np.linalg.norm(q1) - 1) < 1e-15


def test_a_model_too_stiff_for_the_stepper_is_refused(table2):
    """Where the substeps follow omega_max (turning arrays: the bound-free count), a model too stiff for 64 is
    refused naming how many modes would run; a slew from rest on the same model runs (test_scale_stepper)."""
    from flexsat.hardware.actuators import Actuators

    stiff = reduced_model(solve_global_modes(table2.replace(youngs_modulus=1e17), 11, 7), 12)
    with pytest.raises(ValueError, match=r"too stiff.*; 0 modes would run"):
        simulate(stiff, OpenLoop(), Slew(), RunOptions(simulation=SimulationOptions(t_final=1.0),
                                                       loop=ControlLoop(rate_hz=10.0, torque_limit=1.0),
                                                       actuators=Actuators(array_drive_rate_deg_s=0.1)))


@pytest.mark.skipif(_compiler() is None, reason="no C compiler on this machine")
@pytest.mark.parametrize("method", ["nonlinear", "linear"])
@pytest.mark.parametrize("controller", ["lqr", "pd"])
def test_compiled_closed_loop_equals_the_python_loop(table2, method, controller):
    """The fast path (one compiled closed-loop step per interval) gives the Python loop's run to
    rounding, on a skew slew with a disturbance torque and saturation."""
    from flexsat.controllers.lqr import LQR
    from flexsat.controllers.pd import RigidPD

    model = reduced_model(solve_global_modes(table2, 7, 3), 4)
    make = {"lqr": LQR, "pd": RigidPD}[controller]
    slew = Slew(axis=(0.3, 1.0, 0.2), angle_deg=40.0, duration=30.0)
    from flexsat.hardware.disturbances import Disturbances

    def options(compile):
        return RunOptions(simulation=SimulationOptions(t_final=40.0, method=method, compile=compile),
                          loop=ControlLoop(rate_hz=10.0, torque_limit=0.5),
                          disturbances=Disturbances(torque=(0.01, 0.0, -0.02)))

    design = reduced_model(solve_global_modes(table2.replace(youngs_modulus=7.5e10), 7, 3), 4)  # parameter error
    fast = simulate(model, make(), slew, options("always"), design_model=design)
    ref = simulate(model, make(), slew, options("never"), design_model=design)
    assert fast.metrics().saturation_fraction > 0  # the limit is active
    for name in ("attitude", "body_rate", "torque", "torque_command", "modal", "tip_points", "position"):
        a, b = getattr(fast, name), getattr(ref, name)
        assert np.allclose(a, b, rtol=1e-10, atol=1e-12 * max(np.abs(b).max(), 1e-30)), name


@pytest.mark.skipif(_compiler() is None, reason="no C compiler on this machine")
def test_the_compiled_path_runs_when_a_compiler_exists(table2, tmp_path, monkeypatch):
    """"auto" on a run long enough to repay the compile: the stepper is the compiled library."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    model = reduced_model(solve_global_modes(table2, 5, 3), 2)
    stepper = IntervalStepper(model, 0.1, expected_steps=10**6)
    assert stepper.compiled is True
    assert type(stepper.function).__name__ == "Function" and list(tmp_path.rglob("step_v6_*.so"))


def test_the_cache_key_covers_every_file_that_generates_the_compiled_code(monkeypatch):
    """The library name's digest reads the equations, the effector contract, the layout, the rotations,
    the stepper and closed loop, and each effector's own module; editing any of them changes it for the
    next process (a process reads them once)."""
    from pathlib import Path

    import flexsat.dynamics.stepper as st
    from flexsat.hardware.actuators import ReactionWheels
    from flexsat.hardware.disturbances import GravityGradient
    from flexsat.hardware.reaction_wheels import ReactionWheelEffector

    effs = [ReactionWheelEffector(ReactionWheels()), GravityGradient(1e-3, np.eye(3))]
    names = {p.name for p in st.generating_files(effs)}
    assert {"equations.py", "effector.py", "layout.py", "rotations.py", "stepper.py", "loop.py",
            "reaction_wheels.py", "disturbances.py"} <= names
    before = st._code_tag(effs)
    real = Path.read_bytes
    monkeypatch.setattr(Path, "read_bytes", lambda p: real(p) + (b"#" if p.name == "reaction_wheels.py" else b""))
    assert st._code_tag(effs) == before  # read once per process: the code as this process imported it
    st._files_tag.cache_clear()  # a new process, after the edit
    assert st._code_tag(effs) != before
    monkeypatch.undo()
    st._files_tag.cache_clear()


def test_the_cache_key_covers_the_modules_a_stage_reaches_only_through_others(monkeypatch):
    """The compiled closed loop's stages generate formulas of modules they import (the structural filter's step,
    the sensors', the estimator's, the feed-forward): a fixed list of files left controllers/filters.py out, so a
    library generated by older code was loaded. Every module of the layers below the application (and of
    flexsat.controllers) is in the key, none of the application's, CLI's, structure's or viewer's."""
    from pathlib import Path

    import flexsat.controllers

    import flexsat
    import flexsat.dynamics.stepper as st

    root = Path(flexsat.__file__).resolve().parent
    files = set(st.generating_files())
    lower = [f for d in ("common", "dynamics", "hardware", "model", "sim") for f in (root / d).rglob("*.py")]
    lower += list(Path(flexsat.controllers.__file__).resolve().parent.rglob("*.py"))
    assert set(lower) <= files and len(lower) == len(files)
    assert not [f for f in files if f.parent.name in ("app", "cli", "structure", "viz")]
    before = st._code_tag()
    real = Path.read_bytes
    monkeypatch.setattr(Path, "read_bytes", lambda p: real(p) + (b"#" if p.name == "filters.py" else b""))
    st._files_tag.cache_clear()
    assert st._code_tag() != before  # an edited structural filter recompiles
    monkeypatch.undo()
    st._files_tag.cache_clear()


def _tumble(modes, n_modes, t_final, **sim):
    """A free tumble at 0.11 rad/s with large modal motion and four wheels spun up (no ideal torque, the
    motors idle: the wheels' friction is internal), undamped."""
    from flexsat.hardware.actuators import Actuators

    from .conftest import ZeroTorque

    model = reduced_model(modes, n_modes, damping=0.0)
    init = InitialState(body_rate=(0.05, -0.08, 0.06), modal=tuple([0.02, -0.03, 0.01, 0.02] + [0.0] * (n_modes - 4)),
                        wheel_speed_rpm=(1000.0, -800.0, 600.0, -400.0))
    act = Actuators(type="reaction_wheels", viscous_friction=1e-4, coulomb_friction=0.0, max_torque=0.6)
    return simulate(model, ZeroTorque(), None, RunOptions(simulation=SimulationOptions(t_final=t_final, **sim),
                    loop=ControlLoop(rate_hz=10.0, torque_limit=0.9), initial=init, actuators=act))


@pytest.mark.slow
def test_free_motion_conserves_angular_momentum_1e10(modes_11x7):
    """Noether: with no external torque the inertial angular momentum (hub, panels, wheels, about the
    inertial origin; Equations.momentum_energy) is constant. The projection keeps it to rounding over a
    120 s tumble with the wheels spun up and large modal motion (measured 5e-15 relative; 4.2e-7 before)."""
    res = _tumble(modes_11x7, 6, 120.0, compile="never")
    assert np.abs(res.modal).max() > 0.01 and np.abs(res.wheel_speed).min() > 10.0  # large motion, wheels spinning
    h = res.angular_momentum_inertial
    assert np.abs(h - h[0]).max() < 1e-10 * np.linalg.norm(h[0])


@pytest.mark.slow
def test_exp_rk4_matches_dop853_to_1e_6_of_the_peak_on_a_slow_tumble_with_ringing_panels(modes_11x7):
    """A tumble started at 1e-4 rad/s with the panels deflected (every mode) and the wheels spun up: the modes
    drive the hub to ~0.04 rad/s. Within 1e-6 of each signal's peak against DOP853 at rtol 1e-12: the rate
    bound counts the modal motion's share (modal_rate; without it the run took the substeps of 1e-4 rad/s and
    the rest set at each rate zero crossing, and was off by 2e-5)."""
    from flexsat.hardware.actuators import Actuators

    from .conftest import ZeroTorque

    model = reduced_model(modes_11x7, 12, damping=0.0)
    direction = np.array([0.05, -0.08, 0.06]) / np.linalg.norm([0.05, -0.08, 0.06])
    init = InitialState(body_rate=tuple(1e-4 * direction),
                        modal=(0.02, -0.03, 0.01, 0.02, 0.01, -0.01, 0.005, 0.005, -0.003, 0.003, 0.002, -0.002),
                        wheel_speed_rpm=(1000.0, -800.0, 600.0, -400.0))
    act = Actuators(type="reaction_wheels", viscous_friction=1e-4, coulomb_friction=0.0, max_torque=0.6)

    def run(**sim):
        return simulate(model, ZeroTorque(), None, RunOptions(simulation=SimulationOptions(t_final=10.0, **sim),
                        loop=ControlLoop(rate_hz=10.0, torque_limit=0.9), initial=init, actuators=act))

    fast, ref = run(compile="never"), run(integrator="DOP853", rtol=1e-12, atol=1e-14)
    assert np.linalg.norm(ref.body_rate, axis=1).max() > 0.02
    for key in ("attitude", "tip_points", "wheel_speed", "modal", "body_rate"):
        a, b = getattr(fast, key), getattr(ref, key)
        assert np.abs(a - b).max() < 1e-6 * np.abs(b).max(), key


@pytest.mark.slow
def test_exp_rk4_matches_dop853_to_1e_6_of_the_peak_on_a_large_modal_motion_free_tumble(modes_11x7):
    """12 modes, 20 s, the wheels spun up: attitude, tip deflection, wheel speed and the modal coordinates
    within 1e-6 of each signal's peak against DOP853 at rtol 1e-12 (9 substeps from the 0.11 rad/s
    initial rate: h omega_max = 0.83)."""
    fast = _tumble(modes_11x7, 12, 20.0, compile="never")
    ref = _tumble(modes_11x7, 12, 20.0, integrator="DOP853", rtol=1e-12, atol=1e-14)
    for key in ("attitude", "tip_points", "wheel_speed", "modal", "body_rate"):
        a, b = getattr(fast, key), getattr(ref, key)
        assert np.abs(a - b).max() < 1e-6 * np.abs(b).max(), key


def test_forced_motion_is_not_biased_by_the_projection(model12):
    """With a torque and a force the momentum changes by the external impulse: the stepper's H follows
    the DOP853 reference's to 1e-7 of its range (the projection's target carries dH/dt through the same
    Lawson RK4)."""
    slew = Slew(angle_deg=1.0, duration=10.0)
    loop = ControlLoop(rate_hz=10.0, torque_limit=2.0)
    fast = simulate(model12, _Forces(), slew, RunOptions(simulation=SimulationOptions(t_final=10.0), loop=loop))
    ref = simulate(model12, _Forces(), slew, RunOptions(
        simulation=SimulationOptions(t_final=10.0, integrator="DOP853", rtol=1e-11, atol=1e-14), loop=loop))
    a, b = fast.angular_momentum_inertial, ref.angular_momentum_inertial
    assert np.ptp(b, axis=0).max() > 1.0  # N m s: forced
    assert np.abs(a - b).max() < 1e-7 * np.ptp(b, axis=0).max()


@pytest.mark.slow
def test_exp_rk4_matches_dop853_to_1e_6_of_the_peak_on_a_wheel_slew(table2):
    """A 20 deg LQR slew on four wheels spun up to +-300 rpm with viscous friction (4 modes, 10 Hz, the
    substeps from the rate bound): attitude, tip deflection and wheel speeds within 1e-6 of each
    signal's peak against DOP853 at rtol 1e-12 (the Coulomb zero crossing is test_hardware's)."""
    from flexsat.controllers.lqr import LQR

    from flexsat.hardware.actuators import Actuators

    model = reduced_model(solve_global_modes(table2, 7, 3), 4)
    slew = Slew(axis=(0.0, 1.0, 0.0), angle_deg=20.0, duration=40.0)
    act = Actuators(type="reaction_wheels", viscous_friction=1e-4, coulomb_friction=0.0, max_torque=0.6)

    def run(**sim):
        return simulate(model, LQR(), slew, RunOptions(simulation=SimulationOptions(t_final=50.0, **sim),
                        loop=ControlLoop(rate_hz=10.0, torque_limit=0.9), actuators=act,
                        initial=InitialState(wheel_speed_rpm=(300.0, -300.0, 300.0, -300.0))))

    fast, ref = run(compile="never"), run(integrator="DOP853", rtol=1e-12, atol=1e-14)
    for key in ("attitude", "tip_points", "wheel_speed"):
        a, b = getattr(fast, key), getattr(ref, key)
        assert np.abs(a - b).max() < 1e-6 * np.abs(b).max(), key


@pytest.mark.skipif(_compiler() is None, reason="no C compiler on this machine")
def test_one_compiled_step_serves_every_substep_count_up_to_its_capacity(model12, tmp_path, monkeypatch):
    """The substep count is data: 9 substeps (rate RATE_REF) and 12 (2 RATE_REF) share the capacity 16,
    so the second stepper loads the first one's library; each equals the interpreted step with its own
    count to rounding, and the two counts give different steps (the count is used, not the capacity)."""
    from flexsat.dynamics.stepper import capacity_for

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert [substeps_for(model12, 0.1, rate=r) for r in (RATE_REF, 2 * RATE_REF)] == [9, 12]
    assert capacity_for(9) == capacity_for(12) == 16
    rng = np.random.default_rng(3)
    steps = {}
    for rate in (RATE_REF, 2 * RATE_REF):
        fast = IntervalStepper(model12, 0.1, compile="always", rate=rate)
        slow = IntervalStepper(model12, 0.1, compile="never", rate=rate)
        assert fast.compiled and not slow.compiled
        y = np.zeros(fast.n_states)
        y[fast.layout.body_rate] = [0.05, -0.02, 0.03]
        y[fast.layout.modal] = 1e-3 * rng.standard_normal(model12.n_modes)
        q, u = np.array([0.1, 0.2, -0.1, 0.97]) / np.linalg.norm([0.1, 0.2, -0.1, 0.97]), np.full(6, 0.3)
        a, b = fast.step(y, q, u, 0.0), slow.step(y, q, u, 0.0)
        for x, z in zip(a, b, strict=True):
            assert np.allclose(x, z, rtol=1e-12, atol=1e-15)
        steps[rate] = a[0]
    assert len(list(tmp_path.rglob("step_v6_*.so"))) == 1
    assert not np.allclose(steps[RATE_REF], steps[2 * RATE_REF], rtol=1e-12, atol=0)


def test_evaluate_equals_a_casadi_call_with_sparse_outputs_filled_in():
    """equations.evaluate (Function.buffer) gives what a numpy call of the Function gives, structural zeros
    included, and refuses arguments of the wrong number or size."""
    import casadi as ca

    from flexsat.dynamics.equations import evaluate

    a, x = ca.SX.sym("a", 3, 2), ca.SX.sym("x", 2)
    product = ca.mtimes(a, x)
    fn = ca.Function("f", [a, x], [ca.jacobian(product, x), ca.jacobian(product, a), product])
    assert not fn.sparsity_out(1).is_dense()  # the case filled in
    rng = np.random.default_rng(3)
    av, xv = rng.standard_normal((3, 2)), rng.standard_normal(2)
    got = evaluate(fn, av, xv)
    want = [np.array(v) for v in fn(av, xv)]
    assert [g.shape for g in got] == [(3, 2), (3, 6), (3, 1)]
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, w)
    np.testing.assert_array_equal(got[0], av)  # d(a x)/dx = a
    with pytest.raises(ValueError, match=r"argument 1 has shape \(3,\)"):
        evaluate(fn, av, np.zeros(3))
    with pytest.raises(ValueError, match=r"argument 0 has shape \(2, 3\)"):  # a transposed matrix of the same size
        evaluate(fn, av.T, xv)
    np.testing.assert_array_equal(evaluate(fn, av, xv.reshape(2, 1))[2], got[2])  # a column as (2, 1)
    with pytest.raises(ValueError, match="1 arguments for 2 inputs"):
        evaluate(fn, av)
