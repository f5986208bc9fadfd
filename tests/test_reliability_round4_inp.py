"""Issue 34, "trust no file we did not write; a cache that cannot be used is a note": every input file (a
scenario, a table profile, a cache entry, a compiled library) is read only when it is a regular file of
bounded size; a table's columns and its rate steps are checked; a local NAME.toml wins over a shipped name;
refusals name the file and the key the user wrote; a cache that cannot be used is one ``note:`` line and the
run goes on; the record says which loop ran."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flexsat.app.scenario import ScenarioError, load_scenario
from flexsat.cli.main import main

FAST = "[model]\nmt = 4\nnt = 2\nmodes = 2\n[simulation]\nt_final = 1\nmethod = 'linear'\n"
#: A hang guard: a child that waits on a FIFO or reads /dev/zero is killed after this long, s.
GUARD_S = 60


def _cli(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    """``python -m flexsat ARGS`` in a child with a timeout and a 2 GB address-space limit: a regression that
    waits for a FIFO's writer or reads /dev/zero to the end fails the test instead of hanging the suite."""
    limit = "import resource; resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30)); "
    code = limit + "import sys; sys.argv = ['flexsat', *sys.argv[1:]]; from flexsat.cli import console; console()"
    return subprocess.run([sys.executable, "-c", code, *args], cwd=cwd, capture_output=True, text=True,
                          timeout=GUARD_S)


def _refused(proc: subprocess.CompletedProcess, *needles: str) -> str:
    """The child's one stderr line (exit 2, no traceback), holding every needle."""
    err = proc.stderr
    assert proc.returncode == 2, (proc.returncode, err)
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for needle in needles:
        assert needle in err, (needle, err)
    return err


def _quaternions(angle_deg: np.ndarray) -> np.ndarray:
    half = np.deg2rad(angle_deg) / 2
    return np.column_stack([0 * half, np.sin(half), 0 * half, np.cos(half)])


# ------------------------------------------------------------------ 1. input files: regular and bounded


def test_a_fifo_as_the_scenario_is_refused_in_one_line_without_waiting(tmp_path):
    os.mkfifo(tmp_path / "pipe.toml")
    _refused(_cli(["simulate", "pipe.toml", "--out", "o"], tmp_path), "pipe.toml", "not a regular file (a FIFO)")


def test_dev_zero_as_the_scenario_is_refused_in_one_line(tmp_path):
    _refused(_cli(["simulate", "/dev/zero", "--out", "o"], tmp_path), "/dev/zero", "a character device")


def test_a_scenario_larger_than_the_bound_is_refused_unread(tmp_path):
    from flexsat.common.inputs import MAX_SCENARIO_BYTES

    (tmp_path / "big.toml").write_text("# " + "x" * MAX_SCENARIO_BYTES + "\n")
    with pytest.raises(ScenarioError, match=r"big\.toml: \d+ bytes: larger than the 1048576 bytes read"):
        load_scenario(tmp_path / "big.toml")


@pytest.mark.parametrize("name", ["pipe.csv", "pipe.npz"])
def test_a_fifo_as_the_table_profile_is_refused_naming_the_key_and_the_file(name, tmp_path):
    os.mkfifo(tmp_path / name)
    (tmp_path / "s.toml").write_text(FAST + f"[maneuver]\nprofile = 'table'\ntable = '{name}'\n")
    _refused(_cli(["simulate", "s.toml", "--out", "o"], tmp_path), "s.toml: [maneuver] table = ", name,
             "not a regular file (a FIFO)")


def test_dev_zero_as_the_table_profile_is_refused_naming_the_key_and_the_file(tmp_path):
    (tmp_path / "zero.csv").symlink_to("/dev/zero")
    (tmp_path / "s.toml").write_text(FAST + "[maneuver]\nprofile = 'table'\ntable = 'zero.csv'\n")
    _refused(_cli(["simulate", "s.toml", "--out", "o"], tmp_path), "[maneuver] table = 'zero.csv'",
             "a character device")


def _good_npz(path: Path) -> bytes:
    np.savez(path, t=np.array([0.0, 20.0, 40.0]), quaternion=_quaternions(np.array([0.0, 1.0, 2.0])))
    return path.read_bytes()


@pytest.mark.parametrize("cut", ["empty", "half", "header", "garbage", "npy"])
def test_an_empty_or_truncated_npz_table_is_refused_in_one_line(cut, tmp_path, capsys):
    data = _good_npz(tmp_path / "good.npz")
    table = tmp_path / "t.npz"
    if cut == "npy":  # a lone array saved as .npz: np.load gives an array, not an archive
        np.save(tmp_path / "a.npy", np.zeros(3))
        table.write_bytes((tmp_path / "a.npy").read_bytes())
    else:
        table.write_bytes({"empty": b"", "half": data[: len(data) // 2], "header": data[:30],
                           "garbage": b"PK\x03\x04" + os.urandom(200)}[cut])
    (tmp_path / "s.toml").write_text(FAST + "[maneuver]\nprofile = 'table'\ntable = 't.npz'\n")
    assert main(["simulate", str(tmp_path / "s.toml"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err and "[maneuver] table = 't.npz'" in err, err


def test_an_npz_table_whose_arrays_unpack_past_the_bound_is_refused(tmp_path, monkeypatch):
    import flexsat.common.inputs as inputs
    from flexsat.model.maneuver import Slew

    t = np.arange(10_000.0)  # compresses ~10x: a small file of large arrays
    np.savez_compressed(tmp_path / "t.npz", t=t, quaternion=_quaternions(0 * t))
    real = inputs.MAX_TABLE_BYTES
    monkeypatch.setattr(inputs, "MAX_TABLE_BYTES", (tmp_path / "t.npz").stat().st_size)  # the file fits, not more
    assert (tmp_path / "t.npz").stat().st_size < real
    with pytest.raises(ValueError, match="uncompressed: larger than"):
        Slew(profile="table", table=str(tmp_path / "t.npz"))


# ------------------------------------------------------------------ 2. table profiles: columns and torque


@pytest.mark.parametrize(("header", "row"), [("t,qx,qy,qz,qw", "{t},0,{s},0,{c},0,0.01,0"),
                                             ("t,qx,qy,qz,qw,wx,wy,wz", "{t},0,{s},0,{c}"),
                                             ("t,qx,qy,qz,qw", "{t},0,{s},0,{c},0")])
def test_csv_rows_that_do_not_match_the_header_are_refused_naming_both(header, row, tmp_path):
    from flexsat.model.maneuver import Slew

    q = _quaternions(np.array([0.0, 1.0]))
    lines = [header] + [row.format(t=t, s=qk[1], c=qk[3]) for t, qk in zip((0.0, 10.0), q, strict=True)]
    (tmp_path / "t.csv").write_text("\n".join(lines) + "\n")
    columns = len(header.split(","))
    found = len(lines[1].split(","))
    with pytest.raises(ValueError, match=rf"the header names {columns} columns \({header}\) but the rows have "
                                         rf"{found}"):
        Slew(profile="table", table=str(tmp_path / "t.csv"))


def test_an_npz_table_with_an_array_it_does_not_read_is_refused_naming_what_it_holds(tmp_path):
    from flexsat.model.maneuver import Slew

    np.savez(tmp_path / "t.npz", t=np.array([0.0, 10.0]), quaternion=_quaternions(np.array([0.0, 1.0])),
             omega=np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"holds arrays t, quaternion, omega; it needs t and quaternion, and "
                                         r"optionally rate \(not omega\)"):
        Slew(profile="table", table=str(tmp_path / "t.npz"))


def test_a_csv_table_with_a_header_and_no_rows_is_refused(tmp_path):
    from flexsat.model.maneuver import Slew

    (tmp_path / "t.csv").write_text("t,qx,qy,qz,qw\n")
    with pytest.raises(ValueError, match="has a header and no rows of numbers"):
        Slew(profile="table", table=str(tmp_path / "t.csv"))


def test_a_table_whose_rate_steps_from_rest_is_checked_against_the_torque_limit(tmp_path, capsys):
    """Two samples 10 s apart, 15 deg about y: the rate steps from rest to 1.5 deg/s at t = 0 and back at
    t = 10 s (its own samples' acceleration is zero): the loop needs I d omega / dt, far above 1 N m."""
    from flexsat.app.run import build_model, preflight_warnings

    np.savez(tmp_path / "t.npz", t=np.array([0.0, 10.0]), quaternion=_quaternions(np.array([0.0, 15.0])))
    (tmp_path / "s.toml").write_text("[model]\nmt = 4\nnt = 2\nmodes = 2\n[maneuver]\nprofile = 'table'\n"
                                     "table = 't.npz'\n")
    scenario = load_scenario(tmp_path / "s.toml")
    warnings = preflight_warnings(scenario, build_model(scenario)[1])
    assert any("peak reference torque" in w and "about y exceeds the 1 N m limit" in w and "table" in w
               for w in warnings), warnings


def test_a_table_at_rest_at_both_ends_within_the_limit_gives_no_torque_warning(tmp_path):
    """The same 15 deg over 300 s sampled from a quintic (rest at both ends): no warning."""
    from flexsat.app.run import build_model, preflight_warnings

    t = np.linspace(0.0, 300.0, 301)
    tau = t / 300.0
    angle = 15.0 * tau**3 * (10 - 15 * tau + 6 * tau**2)
    np.savez(tmp_path / "t.npz", t=t, quaternion=_quaternions(angle))
    (tmp_path / "s.toml").write_text("[model]\nmt = 4\nnt = 2\nmodes = 2\n[maneuver]\nprofile = 'table'\n"
                                     "table = 't.npz'\n")
    scenario = load_scenario(tmp_path / "s.toml")
    assert not [w for w in preflight_warnings(scenario, build_model(scenario)[1]) if "torque" in w]


# ------------------------------------------------------------------ 3. a local NAME.toml wins


def test_a_local_name_toml_wins_over_the_shipped_scenario_of_that_name(tmp_path, monkeypatch):
    """The README: "a file of that name in the working folder comes first"; ``slew_y_wheels`` ran the shipped
    one although ``slew_y_wheels.toml`` was here."""
    from flexsat.app.scenario import scenario_path, shipped_scenarios

    assert "slew_y_wheels" in shipped_scenarios()
    monkeypatch.chdir(tmp_path)
    (tmp_path / "slew_y_wheels.toml").write_text('name = "mine"\ndescription = "the local one"\n' + FAST)
    assert scenario_path("slew_y_wheels") == Path("slew_y_wheels.toml")
    assert load_scenario("slew_y_wheels").description == "the local one"
    assert load_scenario("slew_y_wheels.toml").description == "the local one"
    assert load_scenario("slew_y_pd").source == str(shipped_scenarios()["slew_y_pd"])  # no local file: shipped


# ------------------------------------------------------------------ 5. a cache that cannot be used is a note


def _small_run(compile: str = "auto"):
    """A 2-mode nonlinear run of 250 intervals on a compiled PD stage (as tests/test_compiled_loop.py's)."""
    from flexsat.controllers.pd import RigidPD

    from flexsat import Spacecraft, reduced_model, solve_global_modes
    from flexsat.model.maneuver import Slew
    from flexsat.sim.simulator import ControlLoop, RunOptions, SimulationOptions, simulate

    model = reduced_model(solve_global_modes(Spacecraft.table2(), 5, 3), 2)
    opts = RunOptions(simulation=SimulationOptions(t_final=25.0, compile=compile),
                      loop=ControlLoop(rate_hz=10.0, torque_limit=0.5))
    return simulate(model, RigidPD(bandwidth=0.2), Slew(angle_deg=5.0, duration=2.0), opts)


@pytest.fixture(scope="module")
def compiled_cache(tmp_path_factory):
    """A compile cache holding the small run's closed loop (compiled once for the module)."""
    from flexsat.dynamics.stepper import _compiler

    if not _compiler():
        pytest.skip("no C compiler")
    root = tmp_path_factory.mktemp("compiled")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("XDG_CACHE_HOME", str(root))
        assert _small_run().loop == "compiled"
    return root


@pytest.fixture
def own_cache(compiled_cache, tmp_path, monkeypatch):
    """A copy of the compiled cache for one test (its library may be damaged), as $XDG_CACHE_HOME, with the
    once-per-process notes forgotten; returns the closed loop's library."""
    import shutil

    import flexsat.common.inputs as inputs
    import flexsat.dynamics.loop as lp

    root = tmp_path / "cache"
    shutil.copytree(compiled_cache, root)
    monkeypatch.setenv("XDG_CACHE_HOME", str(root))
    monkeypatch.setattr(lp, "_SAID", set())
    monkeypatch.setattr(inputs, "_SAID", set())
    lp._loaded.cache_clear()
    (library,) = (root / "flexsat").glob("loop_v1_*.so")
    return library


def _notes(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.startswith("note:")]


@pytest.mark.parametrize("compile", ["auto", "always"])
def test_a_read_only_compile_cache_runs_the_python_loop_with_one_note(compile, tmp_path, monkeypatch, capsys):
    import errno

    import flexsat.common.inputs as inputs
    import flexsat.dynamics.build as build
    import flexsat.dynamics.loop as lp

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setattr(lp, "_SAID", set())
    monkeypatch.setattr(inputs, "_SAID", set())

    def read_only(*args, **kwargs):
        raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(tmp_path / "flexsat"))

    monkeypatch.setattr(build.tempfile, "TemporaryDirectory", read_only)
    assert _small_run(compile).loop == "python"
    notes = _notes(capsys.readouterr().err)
    assert notes == [f"note: the compile cache {tmp_path / 'flexsat'} cannot be used (Read-only file system): "
                     "running the Python loop, interpreted"], notes


def test_a_full_compile_cache_runs_the_python_loop_with_one_note(tmp_path, monkeypatch, capsys):
    import errno
    import pathlib

    import flexsat.common.inputs as inputs
    import flexsat.dynamics.loop as lp

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setattr(lp, "_SAID", set())
    monkeypatch.setattr(inputs, "_SAID", set())

    def full(self, *args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(self))

    monkeypatch.setattr(pathlib.Path, "write_text", full)  # the generated source and the digest
    assert _small_run("always").loop == "python"
    notes = _notes(capsys.readouterr().err)
    assert len(notes) == 1, notes
    assert "cannot be used (No space left on device): running the Python loop, interpreted" in notes[0]


@pytest.mark.parametrize("damage", ["truncated", "garbage_with_its_digest", "wrong_digest", "no_digest"])
def test_a_damaged_compiled_library_is_noted_removed_and_the_run_goes_on(damage, own_cache, monkeypatch, capsys):
    import hashlib

    import flexsat.dynamics.loop as lp
    from flexsat.dynamics.build import digest_path

    data = own_cache.read_bytes()
    if damage == "truncated":
        own_cache.write_bytes(data[: len(data) // 3])
    elif damage == "garbage_with_its_digest":  # passes the digest check, does not load
        own_cache.write_bytes(b"\x7fELF" + os.urandom(4000))
        digest_path(own_cache).write_text(hashlib.sha256(own_cache.read_bytes()).hexdigest())
    elif damage == "wrong_digest":
        digest_path(own_cache).write_text("0" * 64)
    else:
        digest_path(own_cache).unlink()
    builds = []
    monkeypatch.setattr(lp.CompiledLoop, "_build", lambda self, compiler: builds.append(1) and False)
    assert _small_run().loop == "python"  # rebuilding it failed (here): the Python loop
    notes = _notes(capsys.readouterr().err)
    assert builds == [1] and not own_cache.exists()
    assert len(notes) == 2 and notes[0].startswith(f"note: the cached library {own_cache} is damaged ("), notes
    assert notes[0].endswith("): removed, rebuilt when compiled")


def test_a_damaged_compiled_library_is_rebuilt(own_cache, capsys):
    own_cache.write_bytes(own_cache.read_bytes()[:1000])
    assert _small_run().loop == "compiled"
    notes = _notes(capsys.readouterr().err)
    assert "its bytes do not match its digest" in notes[0] and "compiling the closed loop" in notes[1], notes


def test_a_damaged_library_in_a_read_only_cache_runs_the_python_loop(own_cache, monkeypatch, capsys):
    import errno
    import pathlib

    import flexsat.dynamics.build as build

    own_cache.write_bytes(own_cache.read_bytes()[:1000])

    def read_only(*args, **kwargs):
        raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(own_cache.parent))

    monkeypatch.setattr(pathlib.Path, "unlink", read_only)
    monkeypatch.setattr(build.tempfile, "TemporaryDirectory", read_only)
    assert _small_run("always").loop == "python"
    notes = _notes(capsys.readouterr().err)
    assert notes[0] == (f"note: the cached library {own_cache} is damaged (its bytes do not match its digest) and "
                        "cannot be removed (Read-only file system): not used"), notes
    assert len(notes) == 2 and notes[1].endswith("cannot be used (Read-only file system): running the Python loop, "
                                                 "interpreted")


@pytest.fixture
def hang_guard():
    """SIGALRM after GUARD_S: a read that blocks (a FIFO without a writer) fails the test instead of hanging."""
    import signal

    def expired(signum, frame):
        raise TimeoutError(f"blocked for {GUARD_S} s")

    old = signal.signal(signal.SIGALRM, expired)
    signal.alarm(GUARD_S)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


def test_a_fifo_as_the_compiled_library_is_not_read(own_cache, hang_guard, capsys):
    own_cache.unlink()
    os.mkfifo(own_cache)
    from flexsat.dynamics.build import verified

    assert not verified(own_cache) and not own_cache.exists()
    assert "not a regular file (a FIFO)" in capsys.readouterr().err


def test_an_artefact_cache_that_cannot_be_written_is_one_note(tmp_path, monkeypatch, capsys):
    import errno

    import flexsat.common.cache as cache
    import flexsat.common.inputs as inputs

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.delenv("FLEXSAT_CACHE", raising=False)
    monkeypatch.setattr(inputs, "_SAID", set())
    real = os.fdopen

    class Full:
        def __init__(self, fd, mode):
            self.f = real(fd, mode)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.f.close()

        def write(self, data):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(cache.os, "fdopen", Full)
    for key in range(3):
        assert cache.memoized("t", (key,), lambda: {"v": 2.5}, (__file__,))["v"] == 2.5
    notes = _notes(capsys.readouterr().err)
    assert notes == [f"note: the artefact cache {tmp_path / 'flexsat' / 'artefacts'} cannot be written (No space "
                     "left on device): computing without it"], notes
    assert not list((tmp_path / "flexsat" / "artefacts" / "t").iterdir())  # no temporary file left


def test_a_damaged_artefact_entry_is_one_note_and_recomputed(tmp_path, monkeypatch, capsys):
    import flexsat.common.cache as cache
    import flexsat.common.inputs as inputs

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.delenv("FLEXSAT_CACHE", raising=False)
    monkeypatch.setattr(inputs, "_SAID", set())
    cache.memoized("t", (1,), lambda: {"v": np.arange(100.0)}, (__file__,))
    (entry,) = (tmp_path / "flexsat" / "artefacts" / "t").iterdir()
    entry.write_bytes(entry.read_bytes()[:50])
    assert np.array_equal(cache.memoized("t", (1,), lambda: {"v": np.arange(100.0)}, (__file__,))["v"],
                          np.arange(100.0))
    notes = _notes(capsys.readouterr().err)
    assert len(notes) == 1 and notes[0].startswith(f"note: the artefact cache entry {entry} cannot be read"), notes


# ------------------------------------------------------------------ 6. what is recorded is what flew

DRIVE = ("[model]\nmt = 4\nnt = 2\nmodes = 2\n[maneuver]\nangle_deg = 1.0\nduration = 2.0\n[simulation]\n"
         "t_final = 2\n{compile}[actuators]\narray_drive_rate_deg_s = 1.0\n[controller]\ntype = 'pd'\n")


@pytest.mark.parametrize("compile", ["always", "auto", "never"])
def test_compile_with_turning_arrays_is_taken(compile, tmp_path):
    """Turning arrays fly the exp-rk4 stepper and the compiled loop (issue 36): compile has an effect (it was refused,
    "nothing of it is compiled")."""
    (tmp_path / "s.toml").write_text(DRIVE.format(compile=f"compile = '{compile}'\n"))
    assert load_scenario(tmp_path / "s.toml").simulation.compile == compile


def test_summary_records_the_loop_and_the_integrator_that_ran(tmp_path, capsys):
    (tmp_path / "s.toml").write_text(DRIVE.format(compile=""))
    assert main(["simulate", str(tmp_path / "s.toml"), "--out", str(tmp_path / "o")]) == 0
    run = json.loads((tmp_path / "o" / "summary.json").read_text())["run"]
    assert run["integrator"] == "exp-rk4" and "turning arrays" not in (run["reason"] or "")
    (tmp_path / "l.toml").write_text(FAST)
    assert main(["simulate", str(tmp_path / "l.toml"), "--out", str(tmp_path / "l")]) == 0
    run = json.loads((tmp_path / "l" / "summary.json").read_text())["run"]
    assert run["integrator"] == "exact" and run["loop"] in ("compiled", "python")


# ------------------------------------------------------------------ 4. refusals name what the file holds


@pytest.mark.parametrize(("text", "needle"), [
    ("[maneuver]\nmax_accel_deg_s2 = 0.1\n", "[maneuver] max_accel_deg_s2 = 0.1: the rate and acceleration limits "
                                             "belong to profile = 'bang-coast-bang', not 'quintic'"),
    ("[maneuver]\nprofile = 'bang-coast-bang'\nmax_rate_deg_s = 1.0\n",
     "[maneuver] max_accel_deg_s2 = None (the default, not in the file): profile = 'bang-coast-bang' needs"),
    ("[sensors]\nseed = 2\n", "[sensors] seed = 2: has no effect: only an MEKF reads the star tracker"),
    ("[simulation]\nt_final = 0.1\n[estimator]\ntype = 'mekf'\n",
     "[sensors] star_tracker_rate_hz = 5 (the default, not in the file): its first attitude"),
])
def test_a_refusal_names_the_key_the_file_gives_or_says_it_is_a_default(text, needle, tmp_path):
    (tmp_path / "s.toml").write_text("[model]\nmt = 4\nnt = 2\nmodes = 2\n" + text)
    with pytest.raises(ScenarioError) as caught:
        load_scenario(tmp_path / "s.toml")
    assert str(caught.value).startswith(f"{tmp_path / 's.toml'}: ") and needle in str(caught.value), caught.value


hypothesis = pytest.importorskip("hypothesis")
from .test_fuzz_scenarios import _toml, scenarios  # noqa: E402 - after the skip without hypothesis

SMALL = {"mt": 4, "nt": 2, "modes": 2}


@hypothesis.settings(max_examples=25, deadline=None, derandomize=True, database=None,
                     suppress_health_check=[hypothesis.HealthCheck.function_scoped_fixture,
                                            hypothesis.HealthCheck.too_slow])
@hypothesis.given(drawn=scenarios())
@hypothesis.example(drawn={"model": dict(SMALL), "controller": {"type": "shaped"}, "sensors": {"seed": 2}})
@hypothesis.example(drawn={"model": dict(SMALL), "controller": {"type": "pd"}, "maneuver": {"max_accel_deg_s2": 5.0}})
@hypothesis.example(drawn={"model": dict(SMALL), "controller": {"type": "pd"}, "simulation": {"t_final": 1e-140},
                           "estimator": {"type": "mekf"}})
def test_fuzzed_refusals_name_the_file_and_a_key_it_gives_or_say_it_is_a_default(drawn, tmp_path_factory, capsys):
    """Over the fuzzed scenarios of tests/test_fuzz_scenarios.py: a refusal ``[section] key = value: ...`` names
    the file, and a key of that section the file gives, or says the value is the default."""
    import re

    root = tmp_path_factory.mktemp("fuzz")
    path = root / "s.toml"
    path.write_text(_toml(drawn))
    code = main(["simulate", str(path), "--out", str(root / "out"), "--t-final", "1"])
    err = capsys.readouterr().err
    if code == 0:
        return
    line = err.strip().removeprefix("flexsat: error: ")
    assert line.startswith(f"{path}: "), err  # the file
    named = re.match(r"\[(\w+)\] (\w+) = (.*?): ", line.removeprefix(f"{path}: "))
    if named:
        section, key = named.group(1), named.group(2)
        assert key in drawn.get(section, {}) or "(the default, not in the file)" in line or (
            section, key) == ("controller", "type"), (err, drawn)
