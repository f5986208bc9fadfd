"""The artefact cache (flexsat.common.cache): a hit is the fresh computation bit for bit, a changed
input or a damaged entry is a miss, concurrent writers leave one whole entry, and a warm default
``flexsat simulate`` imports none of the heavy libraries and writes the same numbers (issue 23)."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from flexsat.common import cache

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture
def tmp_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.delenv("FLEXSAT_CACHE", raising=False)
    return tmp_path / "flexsat" / "artefacts"


def _counted(values):
    calls = []

    def compute():
        calls.append(1)
        return values

    return compute, calls


def _entries(root: Path, kind: str) -> list[Path]:
    return sorted((root / kind).iterdir()) if (root / kind).exists() else []


def test_zoh_hit_equals_a_fresh_expm_bit_for_bit(tmp_cache):
    import scipy.linalg

    from flexsat.model.reduced import zoh_matrices

    rng = np.random.default_rng(1)
    a, b, dt = rng.normal(size=(6, 6)), rng.normal(size=(6, 3)), 0.1
    aug = np.zeros((9, 9))
    aug[:6, :6], aug[:6, 6:] = a * dt, b * dt
    fresh = scipy.linalg.expm(aug)  # the definition, computed here
    miss = zoh_matrices(a, b, dt)
    assert len(_entries(tmp_cache, "zoh")) == 1
    hit = zoh_matrices(a, b, dt)
    for got in (miss, hit):
        assert got[0].tobytes() == np.ascontiguousarray(fresh[:6, :6]).tobytes()
        assert got[1].tobytes() == np.ascontiguousarray(fresh[:6, 6:]).tobytes()


def test_eigh_hit_equals_scipy_and_the_modes_are_unchanged(tmp_cache, monkeypatch):
    """The global modes from a warm cache equal those solved with the cache off, to the bit."""
    from flexsat.structure.modes import solve_global_modes
    from flexsat.structure.spacecraft import Spacecraft

    sc = Spacecraft.table2()
    plain = solve_global_modes(sc, 5, 3)  # no cache (the default: sweeps and studies)
    assert not tmp_cache.exists()
    monkeypatch.setenv("FLEXSAT_CACHE", "off")
    off = solve_global_modes(sc, 5, 3, cache=True)
    monkeypatch.delenv("FLEXSAT_CACHE")
    assert not tmp_cache.exists()  # off: nothing written
    cold = solve_global_modes(sc, 5, 3, cache=True)
    warm = solve_global_modes(sc, 5, 3, cache=True)
    assert len(_entries(tmp_cache, "modes")) == 1
    for got in (off, cold, warm):
        for name in ("omega", "vectors", "rigid_vectors"):
            assert getattr(got, name).tobytes() == np.ascontiguousarray(getattr(plain, name)).tobytes()
    solve_global_modes(sc.replace(hub_mass=151.0), 5, 3, cache=True)  # another spacecraft: another entry
    assert len(_entries(tmp_cache, "modes")) == 2


def test_a_changed_input_misses(tmp_cache):
    a = np.eye(3)
    compute, calls = _counted({"x": np.arange(3.0), "s": 1.5})
    first = cache.memoized("t", (a, 0.1), compute, (__file__,))
    cache.memoized("t", (a, 0.1), compute, (__file__,))
    assert len(calls) == 1 and first["s"] == 1.5 and np.array_equal(first["x"], np.arange(3.0))
    for changed in ((a * (1 + 2**-52), 0.1), (a, 0.1 + 2**-55), (a.astype(np.float32), 0.1), (a.reshape(1, 9), 0.1),
                    (a, np.float64(0.1))):
        cache.memoized("t", changed, compute, (__file__,))
    assert len(calls) == 6
    cache.memoized("other", (a, 0.1), compute, (__file__,))  # another kind
    assert len(calls) == 7


def test_a_changed_code_tag_misses(tmp_cache, tmp_path):
    src = tmp_path / "mod.py"
    src.write_text("x = 1\n")
    compute, calls = _counted({"v": 1})
    cache.memoized("t", (1,), compute, (str(src),))
    src.write_text("x = 2\n")
    cache.code_tag.cache_clear()
    cache.memoized("t", (1,), compute, (str(src),))
    assert len(calls) == 2


@pytest.mark.parametrize("damage", ["truncate", "garbage", "empty", "other_key"])
def test_a_damaged_entry_is_a_miss_and_is_rewritten(tmp_cache, damage):
    compute, calls = _counted({"x": np.linspace(0, 1, 1000), "n": 3})
    cache.memoized("t", (7,), compute, (__file__,))
    (path,) = _entries(tmp_cache, "t")
    data = path.read_bytes()
    if damage == "truncate":
        path.write_bytes(data[: len(data) // 2])
    elif damage == "garbage":
        path.write_bytes(b"\x00not an npz" * 50)
    elif damage == "empty":
        path.write_bytes(b"")
    else:  # a whole entry of another key under this name
        compute2, _ = _counted({"x": np.zeros(2), "n": 0})
        cache.memoized("t", (8,), compute2, (__file__,))
        other = next(p for p in _entries(tmp_cache, "t") if p != path)
        path.write_bytes(other.read_bytes())
    got = cache.memoized("t", (7,), compute, (__file__,))
    assert len(calls) == 2 and got["n"] == 3 and np.array_equal(got["x"], np.linspace(0, 1, 1000))
    cache.memoized("t", (7,), compute, (__file__,))
    assert len(calls) == 2  # rewritten whole: the next call hits


def test_an_unwritable_cache_is_skipped(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker))  # a file where the folder should be
    compute, calls = _counted({"v": 2.5})
    assert cache.memoized("t", (1,), compute, (__file__,))["v"] == 2.5
    assert cache.memoized("t", (1,), compute, (__file__,))["v"] == 2.5
    assert len(calls) == 2


def test_values_round_trip_exactly(tmp_cache):
    values = {"f": 0.1 + 0.2, "tiny": 5e-324, "neg0": -0.0, "big": 1.7976931348623157e308, "i": 2**62, "b": True,
              "none": None, "nested": {"a": [1.0 / 3.0, None, "x"]}, "np": np.float64(2.0) / 3.0,
              "c": np.array([1 + 2j, 3.5 - 1e-300j]), "fortran": np.asfortranarray(np.arange(6.0).reshape(2, 3)),
              "view": np.arange(10.0)[::-3]}
    compute, _ = _counted(values)
    miss = cache.memoized("t", (0,), compute, (__file__,))  # as it would decode, without reading it
    hit = cache.memoized("t", (0,), compute, (__file__,))  # from this process's memory
    cache._RECENT.clear()
    disk = cache.memoized("t", (0,), compute, (__file__,))  # read from the .npz
    (path,) = _entries(tmp_cache, "t")
    with np.load(path) as stored:  # the layout np.load gives (Fortran order kept), which every path returns
        layout = {k: (stored[k].flags.f_contiguous, stored[k].flags.c_contiguous) for k in ("c", "fortran", "view")}
    assert layout["fortran"] == (True, False)
    for got in (miss, hit, disk):
        assert repr(got["f"]) == repr(values["f"]) and got["tiny"] == 5e-324 and str(got["neg0"]) == "-0.0"
        assert got["big"] == values["big"] and got["i"] == 2**62 and got["b"] is True and got["none"] is None
        assert got["nested"] == {"a": [1.0 / 3.0, None, "x"]} and got["np"] == 2.0 / 3.0
        assert type(got["np"]) is float
        for k in ("c", "fortran", "view"):
            assert got[k].dtype == values[k].dtype and np.array_equal(got[k], values[k])
            assert (got[k].flags.f_contiguous, got[k].flags.c_contiguous) == layout[k]
    assert list(miss) == list(hit) == list(disk)


def test_cache_off_recomputes_and_writes_nothing(tmp_cache, monkeypatch):
    monkeypatch.setenv("FLEXSAT_CACHE", "off")
    compute, calls = _counted({"v": 1})
    cache.memoized("t", (1,), compute, (__file__,))
    cache.memoized("t", (1,), compute, (__file__,))
    assert len(calls) == 2 and not tmp_cache.exists()


def test_unsaved_reads_but_writes_nothing_and_returns_the_written_values(tmp_cache):
    """Inside cache.unsaved() a hit is read, a miss computed and not written; the values equal what a written
    entry decodes to (Fortran order kept, numbers through the same JSON text), and the block is this context's
    alone (a thread outside it writes)."""
    import threading

    value = {"a": np.asfortranarray(np.arange(6.0).reshape(2, 3)), "n": 3, "x": [0.1, None]}
    compute, calls = _counted(value)
    written = cache.memoized("u", (1,), compute, (__file__,))  # written
    with cache.unsaved():
        hit = cache.memoized("u", (1,), compute, (__file__,))
        miss = cache.memoized("u", (2,), compute, (__file__,))
        elsewhere = threading.Thread(target=cache.memoized, args=("u", (3,), compute, (__file__,)))
        elsewhere.start()
        elsewhere.join()
    assert len(calls) == 3  # (1,) written, (2,) unsaved, (3,) in the other thread
    files = sorted(p.name for p in (tmp_cache / "u").iterdir())
    assert len(files) == 2  # (1,) and (3,), not (2,)
    for got in (hit, miss):
        assert got.keys() == written.keys() and got["n"] == 3 and got["x"] == [0.1, None]
        assert np.array_equal(got["a"], value["a"]) and got["a"].flags.f_contiguous
    with cache.unsaved():
        cache.memoized("u", (4,), compute, (__file__,))
    cache.memoized("u", (4,), compute, (__file__,))  # after the block: written again
    assert len(list((tmp_cache / "u").iterdir())) == 3


def test_unsaved_kinds_keeps_only_those_kinds_from_the_disk(tmp_cache):
    compute, calls = _counted({"v": np.arange(3.0)})
    with cache.unsaved(("a",)):
        cache.memoized("a", (1,), compute, (__file__,))
        cache.memoized("b", (1,), compute, (__file__,))
        with cache.unsaved(("c",)):  # nested: both blocks' kinds
            cache.memoized("a", (2,), compute, (__file__,))
            cache.memoized("c", (1,), compute, (__file__,))
        cache.memoized("c", (2,), compute, (__file__,))
    assert len(calls) == 5
    assert [len(_entries(tmp_cache, k)) for k in "abc"] == [0, 1, 1]


def test_a_campaign_run_writes_no_entry_of_its_own(tmp_cache):
    """A campaign row's dispersed modes and plant data are not written (no other run reads them): two rows of
    a warm campaign add no entry. The nominal design's entries (LQR, Kalman filter) are written by the first,
    so a later campaign's workers read them instead of importing python-control."""
    from flexsat.app.campaign import Campaign
    from flexsat.app.scenario import load_scenario

    scenario = load_scenario(Path(__file__).parent.parent / "benchmarks" / "campaign_slew_y_light.toml")
    scenario = dataclasses.replace(scenario, simulation=dataclasses.replace(scenario.simulation, t_final=10.0),
                                   model=dataclasses.replace(scenario.model, damping=0.00419))  # a design new here
    campaign = Campaign(scenario, runs=3, seed=4)
    assert campaign.row(0)["status"] == "ok"

    def entries():
        return sorted(str(p) for p in tmp_cache.rglob("*.npz"))

    before = entries()
    assert _entries(tmp_cache, "dlqr") and _entries(tmp_cache, "dare")  # the nominal design, written
    assert not _entries(tmp_cache, "plant_parameters")  # the truth's, not
    rows = [campaign.row(k) for k in (1, 2)]
    assert all(r["status"] == "ok" for r in rows) and entries() == before


WRITER = textwrap.dedent("""
    import sys
    import numpy as np
    from flexsat.common import cache
    big = np.random.default_rng(0).normal(size=(400, 400))  # 1.3 MB: a write takes a while
    for _ in range(int(sys.argv[1])):
        path = cache.entry_path("race", cache.digest("race", cache.code_tag((), ()), (1,)))
        cache._write(path, cache._encode(cache.digest("race", cache.code_tag((), ()), (1,)), {"big": big}))
    print(path)
""")


def test_two_processes_writing_one_entry_leave_one_good_entry(tmp_cache):
    env = dict(os.environ, XDG_CACHE_HOME=str(tmp_cache.parent.parent))
    procs = [subprocess.Popen([sys.executable, "-c", WRITER, "15"], env=env, stdout=subprocess.PIPE, text=True)
             for _ in range(2)]
    paths = {p.communicate(timeout=60)[0].strip() for p in procs}
    assert all(p.returncode == 0 for p in procs) and len(paths) == 1
    files = sorted((tmp_cache / "race").iterdir())
    assert [f.name for f in files] == [Path(paths.pop()).name]  # one entry, no temporary file left
    key = files[0].stem
    got = cache._decode(files[0], key)
    assert got is not None
    assert np.array_equal(got["big"], np.random.default_rng(0).normal(size=(400, 400)))


def test_digest_of_dataclasses_and_containers():
    from flexsat.structure.spacecraft import Spacecraft

    a, b = Spacecraft.table2(), Spacecraft.table2()
    assert cache.digest(a) == cache.digest(b)
    assert cache.digest(a) != cache.digest(a.replace(hub_mass=151.0))
    assert cache.digest((1, 2)) != cache.digest([1, 2]) != cache.digest((1.0, 2.0))
    assert cache.digest({"a": 1, "b": 2}) == cache.digest({"b": 2, "a": 1})
    with pytest.raises(TypeError, match="cannot hash"):
        cache.digest(object())


HEAVY = ("scipy", "control", "matplotlib", "rerun", "dask", "distributed", "tqdm", "rich")

CLI_RUN = textwrap.dedent("""
    import json, sys
    from flexsat.cli.main import main
    status = main(["simulate", "--t-final", "15", "--out", sys.argv[1]])
    print(json.dumps({"status": status, "modules": sorted(sys.modules)}))
""")


@pytest.mark.slow
def test_warm_default_simulate_imports_no_heavy_library_and_writes_the_same_numbers(tmp_path):
    """The issue's check: `flexsat simulate --t-final 15` twice on a fresh XDG_CACHE_HOME; the second
    run imports none of scipy, control, matplotlib, rerun, dask, tqdm, rich, and its summary.json and
    timeseries.npz equal the first's (the wall time aside) to the last digit."""
    env = dict(os.environ, XDG_CACHE_HOME=str(tmp_path / "cache"))
    env.pop("FLEXSAT_CACHE", None)
    runs = []
    for name in ("cold", "warm"):
        proc = subprocess.run([sys.executable, "-c", CLI_RUN, str(tmp_path / name)], env=env, capture_output=True,
                              text=True, cwd=tmp_path, timeout=300)
        assert proc.returncode == 0, proc.stderr
        runs.append(json.loads(proc.stdout.strip().splitlines()[-1]))
    assert [r["status"] for r in runs] == [0, 0]
    assert "scipy" in {m.split(".")[0] for m in runs[0]["modules"]}  # the cold run did compute
    loaded = {m.split(".")[0] for m in runs[1]["modules"]}
    assert loaded & set(HEAVY) == set()
    summaries = [json.loads((tmp_path / name / "summary.json").read_text()) for name in ("cold", "warm")]
    for s in summaries:
        s.pop("wall_time_s")
    assert summaries[0] == summaries[1]
    assert (tmp_path / "cold/timeseries.npz").read_bytes() == (tmp_path / "warm/timeseries.npz").read_bytes()
    assert sorted(p.name for p in (tmp_path / "warm").iterdir()) == ["summary.json", "timeseries.npz"]


def test_import_flexsat_and_the_cli_import_no_heavy_library():
    code = ("import sys, json; import flexsat; import flexsat.cli.main; from flexsat.cli.main import build_parser; "
            "build_parser(); print(json.dumps(sorted(sys.modules)))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    loaded = {m.split(".")[0] for m in json.loads(proc.stdout)}
    assert loaded & set(HEAVY) == set()


def test_lqr_kalman_and_margins_hits_equal_fresh_designs(tmp_cache):
    """checked_dlqr, the Kalman filter's Riccati solution and the loop margins, read back from the
    cache, equal python-control's and scipy's answers and the uncached margins exactly."""
    import control
    import scipy.linalg
    from flexsat.controllers.design import design_model, discrete_are
    from flexsat.controllers.lqr import LQR, checked_dlqr
    from flexsat.controllers.margins import _loop_margins, loop_margins

    from flexsat.model.interface import ControlContext
    from flexsat.model.maneuver import Slew
    from flexsat.model.reduced import ModelSpec
    from flexsat.structure.spacecraft import Spacecraft

    _, model = ModelSpec(mt=5, nt=3, modes=2).build(Spacecraft.table2())
    dm = design_model(model, 0.1)
    q, r = np.eye(dm.n_states), 0.1 * np.eye(3)
    k0, s0, _ = control.dlqr(dm.phi, dm.gamma, q, r)
    for _ in range(2):  # miss, then hit
        k, s, poles = checked_dlqr(dm.phi, dm.gamma, q, r)
        assert k.tobytes() == np.ascontiguousarray(k0).tobytes() and s.tobytes() == np.ascontiguousarray(s0).tobytes()
        assert np.array_equal(poles, np.linalg.eigvals(dm.phi - dm.gamma @ k0))
    h = np.eye(dm.n_states)[:6]
    qn, rn = dm.gamma @ dm.gamma.T + 1e-12 * np.eye(dm.n_states), 1e-6 * np.eye(6)
    x0 = scipy.linalg.solve_discrete_are(dm.phi.T, h.T, qn, rn)
    for _ in range(2):
        assert discrete_are(dm.phi.T, h.T, qn, rn).tobytes() == np.ascontiguousarray(x0).tobytes()
    lqr = LQR()
    lqr.reset(ControlContext(model=model, dt=0.1, torque_limit=np.full(3, 1.0), maneuver=Slew(angle_deg=1.0)))
    fresh = _loop_margins(lqr.dm, lqr.feedback(), 0, None, None)
    assert loop_margins(lqr.dm, lqr.feedback()) == fresh == loop_margins(lqr.dm, lqr.feedback())
    assert {p.parent.name for p in tmp_cache.glob("*/*.npz")} == {"dlqr", "dare", "margins", "zoh"}


def test_assignment_hit_equals_linear_sum_assignment(tmp_cache):
    from scipy.optimize import linear_sum_assignment

    from flexsat.model.reduced import assignment

    cost = np.random.default_rng(3).random((7, 9))
    rows0, cols0 = linear_sum_assignment(cost)
    for _ in range(2):  # miss, then hit
        rows, cols = assignment(cost)
        assert np.array_equal(rows, rows0) and np.array_equal(cols, cols0) and cols.dtype == cols0.dtype
    assert len(_entries(tmp_cache, "assignment")) == 1


def test_prune_keeps_the_most_recently_used(tmp_cache):
    for i in range(6):
        compute, _ = _counted({"i": i})
        cache.memoized("p", (i,), compute, (__file__,))
    paths = {i: cache.entry_path("p", cache.digest("p", cache.code_tag((__file__,), ()), (i,))) for i in range(6)}
    for i, path in paths.items():
        os.utime(path, (1000.0 + i, 1000.0 + i))  # written in order 0..5
    compute, calls = _counted({"i": 0})
    cache.memoized("p", (0,), compute, (__file__,))  # a hit refreshes entry 0
    assert calls == [] and cache.prune("p", keep=3) == 3
    assert sorted(i for i, p in paths.items() if p.exists()) == [0, 4, 5]
    assert cache.prune("p", keep=3) == 0 and cache.prune("absent") == 0


def test_flexsat_profile_phases_add_up_to_the_command(tmp_path, monkeypatch, capsys):
    """FLEXSAT_PROFILE=1: one ``profile:`` line after the summary line, its phases summing to the
    command's time (they partition it) and the intervals those of the run (1 s at 10 Hz)."""
    from flexsat.cli.main import main

    monkeypatch.setenv("FLEXSAT_PROFILE", "1")
    assert main(["simulate", "--t-final", "1", "--method", "linear", "--out", str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    line = err[-1]
    assert line.startswith("profile: ") and line.endswith("(10 intervals)")
    phases = {p.split()[0]: float(p.split()[1]) for p in line.removeprefix("profile: ").split(" (")[0].split(", ")}
    assert list(phases) == ["scenario", "setup", "stepping", "after_run", "outputs", "in_command"]
    assert all(v >= 0 for k, v in phases.items() if k != "setup")
    total = sum(v for k, v in phases.items() if k != "in_command")
    assert abs(total - phases["in_command"]) <= 6e-4  # five values rounded to 1e-4 s
    monkeypatch.setenv("FLEXSAT_PROFILE", "0")
    assert main(["simulate", "--t-final", "1", "--method", "linear", "--out", str(tmp_path / "out")]) == 0
    assert "profile:" not in capsys.readouterr().err


def test_campaign_bar_off_a_terminal_imports_no_tqdm():
    code = ("import sys; from flexsat.cli.campaign import _bar, _NoBar; b = _bar(10, 0); b.update(1); b.close(); "
            "print(isinstance(b, _NoBar), 'tqdm' in sys.modules)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert proc.stdout.split() == ["True", "False"]


def test_a_repeated_hit_is_served_from_memory_as_a_copy(tmp_cache, monkeypatch):
    """A process reads an unchanged entry once: later hits are copies of the decoded values (a caller's
    change does not reach the next hit), also after another process's hit touched the file; a file
    changed on disk is read again."""
    compute, calls = _counted({"x": np.linspace(0, 1, 50), "info": {"a": [1, 2]}})
    first = cache.memoized("t", (1,), compute, (__file__,))
    reads = []
    decode = cache._decode
    monkeypatch.setattr(cache, "_decode", lambda data, key: reads.append(1) or decode(data, key))
    second = cache.memoized("t", (1,), compute, (__file__,))
    second["x"][:] = -1.0
    second["info"]["a"].append(3)
    third = cache.memoized("t", (1,), compute, (__file__,))
    assert len(calls) == 1 and not reads  # neither recomputed nor read from disk
    (path,) = _entries(tmp_cache, "t")
    os.utime(path, ns=(1, 1))  # another process's hit changes the file's times only: still from memory
    cache.memoized("t", (1,), compute, (__file__,))
    assert not reads
    for got in (first, third):
        assert np.array_equal(got["x"], np.linspace(0, 1, 50)) and got["info"] == {"a": [1, 2]}
    path.write_bytes(path.read_bytes()[:40])  # damaged behind the process's back: read, a miss, recomputed
    fourth = cache.memoized("t", (1,), compute, (__file__,))
    assert reads and len(calls) == 2 and np.array_equal(fourth["x"], np.linspace(0, 1, 50))


def test_remembered_computes_once_per_owner_and_key_and_forgets_a_dead_owner():
    """remembered: one computation per (owner, key) while the owner lives, shared read-only; another key
    or owner computes again; an exception keeps nothing; a collected owner's entries go."""
    import gc
    from dataclasses import dataclass

    @dataclass(frozen=True)
    class Owner:
        a: np.ndarray

    calls = []

    def compute(tag):
        def run():
            calls.append(tag)
            return Owner(np.arange(3.0))
        return run

    first, second = Owner(np.zeros(2)), Owner(np.zeros(2))  # equal, not the same: known by identity
    x = cache.remembered(first, "k", compute("a"))
    assert cache.remembered(first, "k", compute("b")) is x and calls == ["a"]
    assert not x.a.flags.writeable
    assert cache.remembered(first, "other", compute("c")) is not x
    assert cache.remembered(second, "k", compute("d")) is not x and calls == ["a", "c", "d"]

    def fail():
        calls.append("fail")
        raise ValueError("refused")

    for _ in range(2):
        with pytest.raises(ValueError, match="refused"):
            cache.remembered(first, "bad", fail)
    assert calls.count("fail") == 2
    gone, kept = id(first), id(second)
    del first
    gc.collect()
    assert gone not in cache._OWNED and kept in cache._OWNED


def test_a_campaign_designs_once_on_its_nominal_model(tmp_cache, monkeypatch):
    """Runs of one campaign in one process design the LQR and its Kalman filter once (the nominal design
    model is one object), and a run's row is the same whether it designed or reused the design."""
    import flexsat.controllers.lqr as lqr

    from flexsat.app.campaign import Campaign
    from flexsat.app.scenario import load_scenario

    counts = {"lqr": 0, "kalman": 0}
    for name, fn in (("lqr", lqr._design_lqr), ("kalman", lqr._design_kalman)):
        def counted(*args, fn=fn, name=name, **kw):
            counts[name] += 1
            return fn(*args, **kw)
        monkeypatch.setattr(lqr, f"_design_{name}", counted)
    scenario = load_scenario(Path(__file__).parent.parent / "benchmarks" / "campaign_slew_y_light.toml")
    scenario = dataclasses.replace(scenario, simulation=dataclasses.replace(scenario.simulation, t_final=20.0),
                                   model=dataclasses.replace(scenario.model, damping=0.00731))  # a model new here
    campaign = Campaign(scenario, runs=3, seed=4)
    rows = [campaign.row(k) for k in (0, 1, 2, 0)]
    assert all(r["status"] == "ok" for r in rows)
    assert counts == {"lqr": 1, "kalman": 1}
    assert rows[3] == rows[0]


def test_remembered_survives_a_value_that_is_an_owner_dropped_under_its_lock():
    """Two callers computing one key (here nested): the first one's value is kept and returned to both, and
    the second's, itself an owner of entries, is dropped without deadlocking on its weakref callback."""
    import threading
    from dataclasses import dataclass

    @dataclass(frozen=True)
    class Owner:
        x: int

    model, results = Owner(1), []

    def inner():
        design = Owner(2)
        cache.remembered(design, "gain", lambda: np.zeros(3))
        return design

    def outer():
        results.append(cache.remembered(model, "design", inner))  # another caller stores it meanwhile
        return Owner(3)

    worker = threading.Thread(target=lambda: results.append(cache.remembered(model, "design", outer)), daemon=True)
    worker.start()
    worker.join(timeout=20)
    assert not worker.is_alive(), "remembered deadlocked"
    assert len(results) == 2 and results[0] is results[1] and results[0].x == 2


def test_design_lqr_is_kept_across_parameters_that_do_not_change_it(tmp_cache):
    """An LQR's noise seed, modal feedback and the like do not enter its gain: one design for them all."""
    from flexsat.controllers.design import design_model
    from flexsat.controllers.lqr import LQRParams, design_lqr

    from flexsat.model.reduced import ModelSpec
    from flexsat.structure.spacecraft import Spacecraft

    _, model = ModelSpec(mt=5, nt=3, modes=2).build(Spacecraft.table2())
    dm = design_model(model, 0.1)
    a = design_lqr(dm, LQRParams(noise_seed=1))
    assert design_lqr(dm, LQRParams(noise_seed=2)) is design_lqr(dm, LQRParams(modal_feedback="truth")) is a
    assert design_lqr(dm, LQRParams(attitude_weight=2e4)) is not a
