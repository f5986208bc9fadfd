"""The compiled closed loop (flexsat.dynamics.loop, issue #23): every controller's stage gives the Python
loop's run to rounding on both plants, the default runs compiled, the first run compiles once with one
note on stderr, and a damaged cached library is rebuilt."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from flexsat.controllers.lqr import LQR
from flexsat.controllers.mpc import MPC
from flexsat.controllers.open_loop import OpenLoop
from flexsat.controllers.pd import RigidPD
from flexsat.controllers.shaping import ShapedPD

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
from flexsat.dynamics.stepper import _compiler
from flexsat.hardware.disturbances import Disturbances

from .reference_dynamics import system_momentum_energy

pytestmark = pytest.mark.skipif(_compiler() is None, reason="no C compiler on this machine")

SERIES = ("quaternion", "body_rate", "modal", "modal_rate", "torque", "torque_command", "tip_points", "position",
          "velocity", "attitude_error")


@pytest.fixture(scope="module")
def model3(table2):
    return reduced_model(solve_global_modes(table2, 7, 3), 3)


@pytest.fixture(scope="module")
def design3(table2):
    """A design model with a parameter error (E 7.5e10 Pa against the truth's) and fewer modes."""
    return reduced_model(solve_global_modes(table2.replace(youngs_modulus=7.5e10), 7, 3), 2)


def _pair(model, make, method="nonlinear", delay=0, disturbances=None, design=None, limit=0.5, t_final=20.0,
          slew=None, initial=None):
    """The same run on the compiled loop ("auto") and on the Python loop ("never")."""
    slew = slew or Slew(axis=(0.3, 1.0, 0.2), angle_deg=30.0, duration=12.0)
    out = []
    for compile in ("auto", "never"):
        opts = RunOptions(simulation=SimulationOptions(t_final=t_final, method=method, compile=compile),
                          loop=ControlLoop(rate_hz=10.0, torque_limit=limit, delay_steps=delay),
                          disturbances=disturbances or Disturbances(), initial=initial or InitialState())
        out.append(simulate(model, make(), slew, opts, design_model=design))
    return out


def _assert_same(fast, ref, tol=1e-10):
    assert fast.loop == "compiled" and ref.loop == "python"
    for name in SERIES:
        a, b = getattr(fast, name), getattr(ref, name)
        scale = max(np.abs(b).max(), 1e-300)
        assert np.max(np.abs(a - b)) <= tol * scale, (name, np.max(np.abs(a - b)) / scale)
    assert set(fast.info) == set(ref.info)


CASES = {
    "lqr-kalman": dict(make=LQR),
    "lqr-kalman-linear": dict(make=LQR, method="linear"),
    "lqr-truth-design-error": dict(make=lambda: LQR(modal_feedback="truth"), design="design"),
    "lqr-integral-delay-disturbance": dict(make=lambda: LQR(integral=True), delay=2,
                                           disturbances=Disturbances(torque=(0.01, 0.0, -0.02))),
    "lqr-smith-predictor": dict(make=LQR, delay=2),
    "lqr-noise-tip-sensors": dict(make=lambda: LQR(noise_seed=7, measure_tip=True)),
    "pd-sinusoid-gravity-gradient": dict(make=lambda: RigidPD(bandwidth=0.3),
                                         disturbances=Disturbances(sinusoid_amplitude=(0.0, 0.01, 0.0),
                                                                   sinusoid_frequency_hz=0.05,
                                                                   orbit_altitude_km=500.0)),
    "pd-linear-delay": dict(make=lambda: RigidPD(bandwidth=0.3), method="linear", delay=1,
                            disturbances=Disturbances(torque=(0.0, 0.01, 0.0))),
    "shaped-pd": dict(make=lambda: ShapedPD(bandwidth=0.3)),
    "open-loop": dict(make=OpenLoop),
}


@pytest.mark.slow  # each structure compiles once (~5 s) into the session's cache
@pytest.mark.parametrize("case", sorted(CASES))
def test_compiled_loop_equals_the_python_loop(case, model3, design3, loop_cache):
    """Every controller's compiled stage, with its estimator, delay, saturation and the plant's effectors,
    gives the Python loop's run to 1e-10 (relative to each series' peak), on skew slews that saturate."""
    kw = dict(CASES[case])
    if kw.get("design") == "design":
        kw["design"] = design3
    fast, ref = _pair(model3, **kw)
    if case.startswith(("lqr", "pd")):
        assert fast.metrics().saturation_fraction > 0  # the limit binds somewhere
    _assert_same(fast, ref)


def test_the_equations_functions_hold_no_number_of_their_model(table2, model3, monkeypatch):
    """Each casadi Function of the equations a process shares by structure (Equations.function, built once for
    the first model of a structure) and the stepper's interval step are the same for another model of it:
    every number of the model is an input (the energy's mass matrix once was not)."""
    import casadi as ca

    import flexsat.dynamics.equations as equations
    from flexsat.dynamics.stepper import _function

    other = reduced_model(solve_global_modes(table2.replace(hub_mass=300.0, youngs_modulus=8.0e10), 7, 3), 3)
    texts = []
    for truth in (model3, other):
        monkeypatch.setattr(equations, "_BY_STRUCTURE", {})
        eq = equations.Equations(truth)
        texts.append([eq.function(ca, name).serialize() for name in ("f", "rhs", "linear", "forces_linear", "system")]
                     + [_function(ca, eq, 4).serialize()])
    assert texts[0] == texts[1]


NO_NUMBER_CASES = {
    "lqg-tips": ("ideal", lambda: LQR(measure_tip=True), 0),
    "lqg-tips-wheels-mekf": ("wheels-mekf", lambda: LQR(measure_tip=True), 0),
    "lqr-truth-integral-delay": ("ideal", lambda: LQR(modal_feedback="truth", integral=True), 2),
    "pd": ("ideal", lambda: RigidPD(bandwidth=0.3), 1),
    "shaped-pd": ("ideal", lambda: ShapedPD(bandwidth=0.3), 0),
    "mpc": ("ideal", lambda: MPC(horizon=10), 0),
}
#: The control rates of the two runs, Hz: the interval is a number of the design too (the integral action's
#: z' = z + dt e once had it in the code).
NO_NUMBER_RATES = (10.0, 20.0)


@pytest.mark.parametrize("case", sorted(NO_NUMBER_CASES))
def test_the_compiled_loop_holds_no_number_of_its_model(table2, model3, case, monkeypatch):
    """The closed loop compiled for a model is the same code for any model and rate of its structure (the library
    is cached by structure): the interval Functions built for two truths (another hub mass, stiffness and so
    modes) at two control rates serialize alike, every number of the model and the design entering as data.
    (The truth's tip matrix, its mass matrix for the energy and the integral action's interval were once
    written into the code.)"""
    import flexsat.dynamics.equations as equations
    from flexsat.dynamics.loop import CompiledLoop
    from flexsat.hardware.actuators import Actuators
    from flexsat.hardware.estimator import Estimator
    from flexsat.hardware.sensors import Sensors

    other = reduced_model(solve_global_modes(table2.replace(hub_mass=300.0, youngs_modulus=8.0e10), 7, 3), 3)
    built = []

    def capture(self, compiler):
        built.append(self.function(__import__("casadi")).serialize())
        return False  # nothing compiled: the run goes on in the Python loop

    monkeypatch.setattr(CompiledLoop, "_load", lambda self: None)
    monkeypatch.setattr(CompiledLoop, "_build", capture)
    hardware, make, delay = NO_NUMBER_CASES[case]
    extra = {}
    if hardware == "wheels-mekf":
        extra = dict(actuators=Actuators(type="reaction_wheels"), sensors=Sensors(seed=3),
                     estimator=Estimator(type="mekf"))
    for truth, rate in zip((model3, other), NO_NUMBER_RATES, strict=True):
        monkeypatch.setattr(equations, "_BY_STRUCTURE", {})  # each truth builds its own shared Functions
        opts = RunOptions(simulation=SimulationOptions(t_final=25.0, compile="auto"),
                          loop=ControlLoop(rate_hz=rate, torque_limit=0.5, delay_steps=delay), **extra)
        simulate(truth, make(), Slew(axis=(0.3, 1.0, 0.2), angle_deg=30.0, duration=12.0), opts, design_model=model3)
    assert len(built) == 2 and built[0] == built[1]


def test_one_compiled_library_serves_every_truth_of_its_structure(table2, model3, loop_cache):
    """Design != truth across runs: the library compiled for one model (model3) runs another of the same
    structure (heavier hub, stiffer panels; a campaign's dispersed truth) as the Python loop runs it, the
    tip deflections the LQG measures and the recorded energy being that truth's own (both were the
    compiling model's numbers, written into the C), and the energy equals nu' M nu / 2 + eta' K eta / 2
    of the run's series."""
    other = reduced_model(solve_global_modes(table2.replace(hub_mass=300.0, youngs_modulus=8.0e10), 7, 3), 3)
    assert np.abs(other.mass - model3.mass)[6:, 6:].max() > 1e-2  # the two differ where the test looks
    assert np.abs(other.tip_matrix - model3.tip_matrix).max() > 1e-3
    make = lambda: LQR(measure_tip=True)  # noqa: E731
    ringing = InitialState(modal=(0.02, -0.01, 0.015), modal_rate=(0.01, 0.02, -0.01))  # every mode moving
    _pair(model3, make, initial=ringing)  # the structure's library, compiled for model3 (or loaded)
    fast, ref = _pair(other, make, initial=ringing)
    _assert_same(fast, ref)
    for run in (fast, ref):
        want = system_momentum_energy(other, run.quaternion, run.position, run.velocity, run.body_rate, run.modal,
                                      run.modal_rate)[1]
        assert np.max(np.abs(run.energy - want)) <= 1e-12 * np.abs(want).max()


@pytest.mark.slow
@pytest.mark.parametrize("kw", [dict(), dict(torque_rate_limit=0.2, tip_bound=2e-3)], ids=["limits", "rate-tip"])
def test_mpc_on_the_compiled_loop_equals_the_python_loop_mpc(kw, model3, loop_cache):
    """The MPC's unconstrained step runs compiled; where it would break a bound the chunk stops and the
    existing QP solves that instant in Python: the run equals the Python loop's MPC run, QPs included."""
    fast, ref = _pair(model3, lambda: MPC(horizon=15, **kw), limit=0.3)
    _assert_same(fast, ref, tol=1e-9)
    assert np.array_equal(fast.info["fallback"], ref.info["fallback"])
    if "tip_bound_active" in ref.info:
        assert np.array_equal(fast.info["tip_bound_active"][:-1], ref.info["tip_bound_active"][:-1])
    assert fast.metrics().saturation_fraction > 0  # so the QP was needed


def test_a_python_controller_runs_the_python_loop(model3, loop_cache):
    """A user's controller without a compiled stage still runs (on the Python loop)."""
    from tests.conftest import ZeroTorque

    opts = RunOptions(simulation=SimulationOptions(t_final=2.0), loop=ControlLoop(rate_hz=10.0, torque_limit=0.5))
    assert simulate(model3, ZeroTorque(), Slew(angle_deg=0.0, duration=1.0), opts).loop == "python"


def test_non_finite_state_raises_the_same_error(model3, loop_cache):
    """A compiled run whose state stops being finite raises the Python loop's RuntimeError, naming the time."""
    from flexsat.dynamics.loop import CompiledLoop, Stage, TruthSensor
    from flexsat.model.maneuver import Slew as _Slew

    class NaNActuator(Stage):  # delivers NaN from t = 1 s on
        n_sequence = 1
        reads = ("command",)
        writes = {"plant_input": 6, "delivered": 3}
        key = "nan"

        def sequence(self, t):
            return np.where(t >= 1.0, np.nan, 0.0)[:, None]

        def symbolic(self, ca, signals, memory, seq, data):
            torque = ca.repmat(seq[0], 3, 1)
            return {"plant_input": ca.vertcat(torque, ca.SX.zeros(3)), "delivered": torque}, memory

    class Zero(Stage):
        writes = {"command": 3}
        key = "zero"

        def symbolic(self, ca, signals, memory, seq, data):
            return {"command": ca.SX.zeros(3)}, memory

    loop = CompiledLoop(model3, "nonlinear", 0.1, [TruthSensor(), Zero(), NaNActuator()])
    t = np.arange(31) * 0.1
    with pytest.raises(RuntimeError, match=r"near t = 1.1 s: the state is no longer finite"):
        loop.run(t, _Slew(angle_deg=0.0, duration=1.0).references(t), np.zeros(loop.ns), np.array([0, 0, 0, 1.0]))


def _small_run(compile="auto"):
    from flexsat import Spacecraft

    model = reduced_model(solve_global_modes(Spacecraft.table2(), 5, 3), 2)
    opts = RunOptions(simulation=SimulationOptions(t_final=25.0, compile=compile),
                      loop=ControlLoop(rate_hz=10.0, torque_limit=0.5))
    return simulate(model, RigidPD(bandwidth=0.2), Slew(angle_deg=5.0, duration=2.0), opts)


SCRIPT = """
import tests.test_compiled_loop as t
print(t._small_run().loop)
"""


@pytest.mark.slow  # three fresh interpreters and two compiles
def test_first_run_compiles_with_one_note_the_second_loads_silently_a_damaged_library_is_rebuilt(tmp_path):
    """The first run of a structure compiles, saying so in one line; the next run loads the library
    silently; a truncated library in the cache is detected on loading, removed and compiled again (each
    run in its own interpreter: a process never reloads a library it has mapped)."""
    env = dict(os.environ, XDG_CACHE_HOME=str(tmp_path))
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

    def run():
        r = subprocess.run([sys.executable, "-c", SCRIPT], env=env, cwd=root, capture_output=True, text=True,
                           timeout=300)
        assert r.returncode == 0, r.stderr
        assert r.stdout.strip() == "compiled"
        return [line for line in r.stderr.splitlines() if line.startswith("note:")]

    first, second = run(), run()
    assert len(first) == 1 and first[0].startswith("note: compiling the closed loop (pd, 2 modes, nonlinear) "
                                                    "for this machine, once: ")
    assert "cached in" in first[0]
    assert second == []
    libs = list((tmp_path / "flexsat").glob("loop_v1_*.so"))
    assert len(libs) == 1
    libs[0].write_bytes(libs[0].read_bytes()[:1000])  # truncated
    third = run()  # why it compiles again, then the compile
    assert len(third) == 2 and third[0].startswith("note: the cached library ") and "is damaged (its bytes do not " \
        "match its digest): removed" in third[0] and third[1].startswith("note: compiling the closed loop")
    assert libs[0].stat().st_size > 1000


def test_a_loaded_library_is_verified_once_per_process_and_again_when_its_file_changes(loop_cache, monkeypatch):
    """CompiledLoop._load: a campaign's later runs reuse the library the first verified and mapped (its bytes
    were read and hashed each run); a file whose modification time changed (rebuilt, replaced) is verified
    again; the compiler is looked up once per ($CC, $PATH)."""
    import flexsat.dynamics.build as build
    import flexsat.dynamics.stepper as st

    calls = []

    def counting(library, verify=build.verified):
        calls.append(library)
        return verify(library)

    assert _small_run(compile="always").loop == "compiled"
    monkeypatch.setattr(build, "verified", counting)
    assert _small_run().loop == "compiled"
    assert [p for p in calls if p.name.startswith("loop_")] == []
    for library in loop_cache.rglob("loop_v1_*.so"):  # this run's among them
        os.utime(library, ns=(library.stat().st_atime_ns, library.stat().st_mtime_ns + 1_000_000))
    assert _small_run().loop == "compiled"
    assert len([p for p in calls if p.name.startswith("loop_")]) == 1
    st._find_compiler.cache_clear()
    assert st._compiler() == st._compiler() is not None and st._find_compiler.cache_info().misses == 1
    monkeypatch.setenv("PATH", "")
    monkeypatch.delenv("CC", raising=False)
    assert st._compiler() is None  # another $PATH: looked up again


def test_compile_never_is_the_python_loop(loop_cache):
    assert _small_run("never").loop == "python"


def test_a_short_run_compiles_nothing_but_loads_a_compiled_library(table2, loop_cache, capsys):
    """Under "auto" a run shorter than COMPILE_FROM_STEPS intervals runs the Python loop, silently, unless
    its structure is compiled already (then it loads it)."""
    from flexsat.dynamics.loop import COMPILE_FROM_STEPS

    model1 = reduced_model(solve_global_modes(table2, 5, 3), 1)  # a size no other test compiles

    def run(t_final, bandwidth):
        opts = RunOptions(simulation=SimulationOptions(t_final=t_final),
                          loop=ControlLoop(rate_hz=10.0, torque_limit=(0.5, 0.5, 0.4)))
        return simulate(model1, ShapedPD(bandwidth=bandwidth, shaper="ZV"), Slew(angle_deg=5.0, duration=2.0),
                        opts).loop

    short = (COMPILE_FROM_STEPS - 1) / 10.0
    assert run(short, 0.2) == "python" and "note:" not in capsys.readouterr().err
    assert run(COMPILE_FROM_STEPS / 10.0, 0.2) == "compiled"
    assert run(short, 0.25) == "compiled"  # the same structure, another design: loaded


def test_no_compiler_runs_the_python_loop_and_says_so_once(loop_cache, monkeypatch, capsys):
    """With no C compiler the run falls back to the Python loop with one note per process."""
    import flexsat.dynamics.loop as lp
    import flexsat.dynamics.stepper as st

    monkeypatch.setattr(st, "_compiler", lambda: None)
    monkeypatch.setattr(lp, "_SAID", set())
    assert _small_run().loop == "python" and _small_run().loop == "python"
    err = capsys.readouterr().err
    assert err.count("note: no C compiler found ($CC, cc, gcc, clang): running interpreted") == 1

