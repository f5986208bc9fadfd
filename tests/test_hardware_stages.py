"""The hardware's compiled-loop stages (flexsat.hardware.stages) against the numpy objects of the Python loop:
the same formulas (one definition on numpy and casadi) and the same pre-drawn noise give the same run."""

import dataclasses

import numpy as np
import pytest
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
from flexsat.app.requirements import Requirements
from flexsat.hardware.actuators import Actuators
from flexsat.hardware.estimator import Estimator
from flexsat.hardware.sensors import Sensors
from flexsat.hardware.stages import MekfStage, ModalSensorStage, WheelActuator
from flexsat.hardware.suite import Hardware

ca = pytest.importorskip("casadi")

SIZES = {"quaternion": 4, "body_rate": 3, "held_command": 3, "wheel_command": None, "modal": None, "modal_rate": None}


@pytest.fixture(scope="module")
def model3():
    return reduced_model(solve_global_modes(Spacecraft.table2(), 7, 3), 3)


def _function(stage, sizes):
    """The stage's symbolic step as a casadi Function (signals, memory, seq, *data) -> (written..., memory)."""
    signals = {name: ca.SX.sym(name, size) for name, size in sizes.items()}
    memory, seq = ca.SX.sym("m", stage.n_memory), ca.SX.sym("s", stage.n_sequence)
    data = [ca.SX.sym(f"d{i}", *np.atleast_2d(np.asarray(d).T).T.shape) for i, d in enumerate(stage.data)]
    written, nxt = stage.symbolic(ca, signals, memory, seq, data)
    names = list(stage.writes)
    fn = ca.Function("stage", [*signals.values(), memory, seq, *data], [*(written[n] for n in names), nxt])
    values = [np.atleast_2d(np.asarray(d, dtype=float).T).T for d in stage.data]

    def step(inputs, mem, row):
        out = fn(*[inputs[n] for n in sizes], mem, row, *values)
        return {n: np.array(o).ravel() for n, o in zip(names, out[:-1], strict=True)}, np.array(out[-1]).ravel()

    return step


def _options(**kw):
    sensors = Sensors(seed=7, star_tracker_rate_hz=5.0, star_tracker_delay_s=0.3,
                      gyro_scale_factor_ppm=(200.0, -100.0, 50.0),
                      star_tracker_misalignment_deg=(0.01, -0.02, 0.005), gyro_misalignment_deg=(0.05, 0.02, -0.03),
                      gyro_bias_deg_per_h=(3.0, -2.0, 1.0), **kw)
    return dict(loop=ControlLoop(rate_hz=10.0, torque_limit=0.3), sensors=sensors, estimator=Estimator(type="mekf"))


def _hardware(model, opts, dt=0.1):
    return Hardware.build(model, opts.simulation, opts.loop, opts.actuators, opts.sensors, opts.estimator,
                          opts.disturbances)


@pytest.mark.parametrize("delay_s", [0.0, 0.3])
def test_mekf_stage_equals_the_python_loop_on_a_recorded_run(model3, delay_s):
    """A 20 s slew through the Python loop (gyro scale factor and misalignment, a misaligned, delayed star
    tracker at 5 Hz): the stage, fed the run's true attitude and rate, reproduces every recorded estimate,
    the true bias and the 1 sigma to 1e-12 (relative), from the same seed."""
    kw = _options()
    kw["sensors"] = dataclasses.replace(kw["sensors"], star_tracker_delay_s=delay_s)
    opts = RunOptions(simulation=SimulationOptions(t_final=20.0, method="linear"), **kw)
    res = simulate(model3, RigidPD(bandwidth=0.3), Slew(axis=(0.0, 1.0, 0.0), angle_deg=5.0, duration=15.0), opts)
    stage = MekfStage(_hardware(model3, opts), 0.1)
    step = _function(stage, {"quaternion": 4, "body_rate": 3})
    seq, mem = stage.sequence(res.t), stage.memory0()
    assert np.count_nonzero(seq[:, 13]) == (100 if delay_s == 0.0 else 99)  # fixes at k = 2, 4, ..., 200 (k >= 3)
    for k in range(res.t.size):
        out, mem = step({"quaternion": res.quaternion[k], "body_rate": res.body_rate[k]}, mem, seq[k])
        for name in stage.records:
            want = getattr(res, name)[k]
            np.testing.assert_allclose(out[name], want, rtol=1e-12, atol=1e-12 * np.abs(want).max(), err_msg=name)
    assert np.ptp(res.gyro_bias_estimate, axis=0).min() > 1e-7  # the filter did move: the check can fail


def test_wheel_stage_equals_the_distribution_at_its_limits():
    """Random commands and wheel speeds, many at the speed limit or asking beyond the torque limit, with and
    without the null-space biasing: the stage's motor torques are ReactionWheels.distribute's to 1e-13."""
    rng = np.random.default_rng(5)
    for bias in (None, 500.0):
        wheels = Actuators(type="reaction_wheels", max_torque=0.2, max_speed_rpm=3000.0,
                           wheel_speed_bias_rpm=bias).wheels
        limit = np.array([0.5, 0.4, 0.3])
        step = _function(WheelActuator(wheels, limit), {"held_command": 3, "wheel_speed": 4})
        blocked = scaled = 0
        for _ in range(150):
            command = rng.normal(size=3) * rng.choice([0.01, 0.2, 1.0])
            speed = rng.choice([-1.0, 1.0], 4) * wheels.max_speed * rng.choice([0.5, 1.0, 1.01], 4)
            want = wheels.distribute(np.clip(command, -limit, limit), speed)
            out, _ = step({"held_command": command, "wheel_speed": speed}, np.zeros(0), np.zeros(0))
            np.testing.assert_allclose(out["wheel_torque"], want, rtol=0, atol=1e-13)
            np.testing.assert_allclose(out["delivered"], -wheels.axes @ want, rtol=0, atol=1e-13)
            np.testing.assert_array_equal(out["plant_input"][:6], 0.0)
            base = wheels.distribution(wheels, np.clip(command, -limit, limit), speed)
            blocked += bool(np.any((np.abs(speed) >= wheels.max_speed) & (np.abs(base) < 1e-15)))
            scaled += bool(np.isclose(np.abs(base).max(), wheels.max_torque))
        assert blocked > 10 and scaled > 10  # both limits were exercised


def test_wheel_stage_motor_commands_are_clipped_and_biased():
    wheels = Actuators(type="reaction_wheels", max_torque=0.1, wheel_speed_bias_rpm=300.0).wheels
    step = _function(WheelActuator(wheels, np.ones(3), motor_commands=True),
                     {"held_command": 3, "wheel_speed": 4, "wheel_command": 4})
    rng = np.random.default_rng(2)
    for _ in range(50):
        tau, speed = rng.normal(size=4) * 0.2, rng.normal(size=4) * 100.0
        out, _ = step({"held_command": np.zeros(3), "wheel_speed": speed, "wheel_command": tau}, np.zeros(0),
                      np.zeros(0))
        np.testing.assert_allclose(out["wheel_torque"], wheels.commanded(tau, speed), rtol=0, atol=1e-14)


def test_modal_sensor_stage_equals_the_python_loop(model3):
    """Tip accelerometers and strain gauges: the stage fed a recorded run's modal states gives
    Hardware.observe's outputs (same noise stream) to 1e-12."""
    opts = RunOptions(simulation=SimulationOptions(t_final=5.0, method="linear"), loop=ControlLoop(rate_hz=10.0),
                      sensors=Sensors(seed=3, tip_accelerometers=("tip_right", "tip_left"),
                                      strain_gauges=("root_right",)))
    res = simulate(model3, RigidPD(bandwidth=0.3), Slew(axis=(0.0, 1.0, 0.0), angle_deg=5.0, duration=4.0), opts)
    hw, ref = _hardware(model3, opts), _hardware(model3, opts)
    stage = ModalSensorStage(hw, 0.1)
    step = _function(stage, {"modal": 3, "modal_rate": 3})
    seq, mem = stage.sequence(res.t), stage.memory0()
    from flexsat.model.interface import Measurement

    for k in range(res.t.size):
        meas = Measurement(t=res.t[k], quaternion=res.quaternion[k], body_rate=res.body_rate[k],
                           position=res.position[k], velocity=res.velocity[k], modal=res.modal[k],
                           modal_rate=res.modal_rate[k], tip=res.tip_points[k])
        want = ref.observe(k, meas, 0.1)
        out, mem = step({"modal": res.modal[k], "modal_rate": res.modal_rate[k]}, mem, seq[k])
        np.testing.assert_allclose(out["acceleration"], want.acceleration, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(out["strain"], want.strain, rtol=1e-12, atol=1e-18)


@pytest.fixture(scope="session")
def loop_cache(tmp_path_factory):
    """A session-scoped compile cache (the compiled closed loop is built once per session)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("XDG_CACHE_HOME", str(tmp_path_factory.mktemp("cache")))
        yield


@pytest.mark.slow  # compiles one closed loop with the MEKF and the wheels per case (~30 s on 2 cores)
@pytest.mark.parametrize("tracker_delay_s, delay_steps", [(0.0, 0), (0.3, 2)])
def test_campaign_slew_y_on_the_compiled_loop_equals_the_python_loop(loop_cache, tracker_delay_s, delay_steps):
    """scenarios/campaign_slew_y.toml (four wheels with friction, star tracker and gyro through the MEKF, the LQR
    with its Kalman filter designed on a stiffer model with fewer modes) cut to 20 s on 3 modes, as shipped and
    with a 0.3 s old star tracker attitude and a two-interval computation delay: the compiled closed loop gives
    the Python loop's run, every series to 1e-10 of its scale, from the same seed."""
    pytest.importorskip("flexsat.dynamics.loop")  # the compiled loop's framework
    from pathlib import Path

    from flexsat.app.run import run_scenario
    from flexsat.app.scenario import load_scenario

    sc = load_scenario(Path(__file__).parent.parent / "scenarios" / "campaign_slew_y.toml")
    design = dataclasses.replace(sc.design, model=dataclasses.replace(sc.design.model, modes=2))
    sc = dataclasses.replace(sc, model=dataclasses.replace(sc.model, modes=3), design=design,
                             sensors=dataclasses.replace(sc.sensors, star_tracker_delay_s=tracker_delay_s))
    sc = dataclasses.replace(sc, controller=dataclasses.replace(
        sc.controller, loop=dataclasses.replace(sc.controller.loop, delay_steps=delay_steps)))
    runs = {}
    for compile in ("never", "always"):
        simulation = dataclasses.replace(sc.simulation, t_final=20.0, compile=compile)
        # 20 s: its requirements' windows (from 105 s) are left out, as a run that short refuses them
        runs[compile] = run_scenario(dataclasses.replace(sc, simulation=simulation, requirements=Requirements())).result
    python, compiled = runs["never"], runs["always"]
    assert (python.loop, compiled.loop) == ("python", "compiled")
    for name in ("quaternion", "body_rate", "modal", "torque_command", "torque", "wheel_speed", "wheel_torque",
                 "attitude_estimate", "gyro_bias", "gyro_bias_estimate", "estimate_sigma", "tip_points"):
        want = getattr(python, name)
        np.testing.assert_allclose(getattr(compiled, name), want, rtol=0, atol=1e-10 * np.abs(want).max(), err_msg=name)
    assert np.abs(python.wheel_torque).max() > 0.1 and np.ptp(python.gyro_bias_estimate) > 1e-7


@pytest.mark.slow  # compiles one closed loop with the wheels and the three disturbances (~30 s on 2 cores)
def test_disturbances_with_wheels_on_the_compiled_loop_equal_the_python_loop(model3, loop_cache):
    """A constant torque, a sinusoid and the gravity gradient (effectors inside the plant's step) on a wheeled
    spacecraft under the PD: the compiled loop's run and its recorded ``disturbance_torque`` are the Python
    loop's to 1e-10 of their scale."""
    pytest.importorskip("flexsat.dynamics.loop")
    from flexsat.hardware.disturbances import Disturbances
    from flexsat.sim.plants import InitialState

    runs = {}
    for compile in ("never", "always"):
        opts = RunOptions(simulation=SimulationOptions(t_final=20.0, compile=compile),
                          loop=ControlLoop(rate_hz=10.0, torque_limit=0.3),
                          actuators=Actuators(type="reaction_wheels", coulomb_friction=1e-3, viscous_friction=1e-5),
                          initial=InitialState(wheel_speed_rpm=(500.0, -500.0, 500.0, -500.0)),
                          disturbances=Disturbances(torque=(1e-3, -2e-3, 5e-4), orbit_altitude_km=500.0,
                                                    sinusoid_amplitude=(0.0, 2e-3, 1e-3), sinusoid_frequency_hz=0.5))
        runs[compile] = simulate(model3, RigidPD(bandwidth=0.3), Slew(axis=(1.0, 0.0, 0.0), angle_deg=20.0,
                                                                       duration=15.0), opts)
    python, compiled = runs["never"], runs["always"]
    assert (python.loop, compiled.loop) == ("python", "compiled")
    for name in ("quaternion", "body_rate", "modal", "torque", "wheel_speed", "wheel_torque", "disturbance_torque"):
        want = getattr(python, name)
        np.testing.assert_allclose(getattr(compiled, name), want, rtol=0, atol=1e-10 * np.abs(want).max(), err_msg=name)
    assert np.ptp(python.disturbance_torque[:, 1]) > 3e-3  # the sinusoid and the gravity gradient were flown


def test_the_library_name_changes_with_the_stages_formulas(monkeypatch):
    """The compiled library's name carries the text of every module the stages' formulas come from, as imported
    (flexsat.dynamics.stepper.generating_files: all of flexsat/hardware among them; one digest, not a second one
    in each stage's key): editing the estimator cannot load a library built from the old one."""
    from pathlib import Path

    import flexsat.dynamics.stepper as st

    names = {p.name for p in st.generating_files()}
    assert {"estimator.py", "sensors.py", "actuators.py", "arrays.py", "suite.py", "stages.py"} <= names
    wheels = Actuators(type="reaction_wheels").wheels
    assert "_" + st._code_tag() not in WheelActuator(wheels, np.ones(3)).key  # the name's digest, once
    before = st._host()
    real = Path.read_bytes
    monkeypatch.setattr(Path, "read_bytes", lambda self: real(self) + (b"#" if self.name == "estimator.py" else b""))
    st._files_tag.cache_clear()  # a new process, after the edit
    assert st._host() != before
    monkeypatch.undo()
    st._files_tag.cache_clear()
