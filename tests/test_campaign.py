"""Monte Carlo campaigns on Dask (issue: campaigns): draws, design versus truth, local and remote
clusters row for row, resume, one run alone, failed runs."""

from __future__ import annotations

import csv
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from flexsat.app.campaign import Campaign, clopper_pearson_lower, statistics
from flexsat.app.scenario import ScenarioError, load_scenario
from flexsat.cli.main import main

ROOT = Path(__file__).resolve().parent.parent
pytest.importorskip("dask.distributed")

SCENARIO = """
name = "mc"
[model]
mt = 7
nt = 3
modes = 4
[maneuver]
angle_deg = 10.0
duration = 20.0
[simulation]
t_final = 30.0
method = "linear"
[[requirements]]
name = "tip"
metric = "residual_tip_amplitude_m"
max = 2.0e-3
[dispersions]
"spacecraft.youngs_modulus" = { dist = "normal", std = 0.05, relative = true }
"maneuver.angle_deg" = { dist = "uniform", low = 8.0, high = 12.0 }
"model.damping" = { dist = "uniform", low = 0.002, high = 0.01 }
"""


@pytest.fixture()
def scenario_file(tmp_path):
    path = tmp_path / "mc.toml"
    path.write_text(SCENARIO)
    return path


def _rows(folder: Path) -> list[dict]:
    with open(folder / "runs.csv") as fh:
        return list(csv.DictReader(fh))


def _same_rows(a: list[dict], b: list[dict], rtol: float = 1e-12) -> None:
    """The same runs, columns, statuses and draws (exactly), the metrics to ``rtol``: two processes'
    floating point may differ in the last digit (a BLAS kernel's path with its arrays' alignment)."""
    assert len(a) == len(b)
    for ra, rb in zip(a, b, strict=True):
        assert list(ra) == list(rb) and ra["run"] == rb["run"] and ra["status"] == rb["status"], (ra, rb)
        for key, va in ra.items():
            vb = rb[key]
            try:
                fa, fb = float(va), float(vb)
            except ValueError:
                assert va == vb, (key, va, vb)
                continue
            assert fa == fb or abs(fa - fb) <= rtol * max(abs(fa), abs(fb)), (ra["run"], key, va, vb)


def test_draws_have_the_declared_statistics_and_are_reproducible(scenario_file):
    """5 % relative normal on E: mean E0, std 0.05 E0 (4000 draws: within 4 standard errors); uniform in
    [8, 12] deg with mean 10; run k's draw does not depend on which runs are drawn before it."""
    camp = Campaign(load_scenario(scenario_file), runs=4000, seed=7)
    e0 = load_scenario(scenario_file).spacecraft.honeycomb.youngs_modulus
    draws = [camp.draw(k) for k in range(4000)]
    e = np.array([d["spacecraft.youngs_modulus"] for d in draws]) / e0
    a = np.array([d["maneuver.angle_deg"] for d in draws])
    assert abs(e.mean() - 1.0) < 4 * 0.05 / np.sqrt(4000) and abs(e.std() / 0.05 - 1) < 0.06
    assert a.min() >= 8.0 and a.max() <= 12.0 and abs(a.mean() - 10.0) < 4 * (4 / np.sqrt(12)) / np.sqrt(4000)
    assert Campaign(load_scenario(scenario_file), runs=4000, seed=7).draw(3999) == draws[3999]
    assert Campaign(load_scenario(scenario_file), runs=4000, seed=8).draw(0) != draws[0]
    spawned = np.random.SeedSequence(7).spawn(4000)[123]  # the documented definition
    assert camp.draw(123) == camp.scenario.dispersions.draw(np.random.default_rng(spawned), camp.scenario)


def test_controller_designs_on_the_nominal_model_and_the_truth_is_dispersed(scenario_file):
    camp = Campaign(load_scenario(scenario_file), runs=3, seed=1)
    run1 = camp.scenario_for(1)
    assert run1.design.spacecraft == camp.scenario.spacecraft  # nominal design
    assert run1.spacecraft != camp.scenario.spacecraft  # dispersed truth


def test_design_on_6_modes_simulated_on_20_changes_the_result(tmp_path):
    """Truncation spillover: the LQR designed on 6 modes cannot damp modes 7..20 it does not know;
    designed on all 20 it does. The design model is recorded in summary.json."""
    base = "[model]\nmodes = 20\n[controller]\nmodal_weight = 1e3\nmodal_rate_weight = 1e4\n" \
           "[simulation]\nt_final = 100.0\nmethod = 'linear'\n"
    (tmp_path / "d6.toml").write_text(base + "[design]\nmodes = 6\n")
    (tmp_path / "d20.toml").write_text(base)
    out = {}
    for name in ("d6", "d20"):
        assert main(["simulate", str(tmp_path / f"{name}.toml"), "--out", str(tmp_path / name)]) == 0
        out[name] = json.loads((tmp_path / name / "summary.json").read_text())
    assert out["d6"]["design_model"]["modes"] == 6 and out["d6"]["model"]["modes"] == 20
    assert out["d20"]["design_model"] is None
    r6, r20 = (out[n]["metrics"]["residual_tip_amplitude_m"] for n in ("d6", "d20"))
    assert r6 != pytest.approx(r20, rel=1e-6)


@pytest.mark.slow  # a Dask cluster
def test_local_campaign_streams_rows_summarises_and_reruns_one(scenario_file, tmp_path, capsys):
    out = tmp_path / "c"
    args = ["campaign", str(scenario_file), "--runs", "6", "--seed", "3", "--out", str(out)]
    assert main([*args, "--workers", "2"]) == 0
    rows = _rows(out)
    assert [int(r["run"]) for r in rows] == list(range(6)) and {r["status"] for r in rows} == {"ok"}
    stats = json.loads((out / "campaign.json").read_text())
    tips = np.array([float(r["residual_tip_amplitude_m"]) for r in rows])
    m = stats["metrics"]["residual_tip_amplitude_m"]
    assert m["mean"] == pytest.approx(tips.mean()) and m["max"] == pytest.approx(tips.max())
    assert m["p95"] == pytest.approx(np.percentile(tips, 95)) and stats["counts"] == {"ok": 6, "failed": 0}
    # campaign.json carries full precision: equal to the API's statistics of runs.csv to 1e-15
    columns = list(rows[0])
    parsed = [{c: (r[c] if c in ("status", "error") else int(r[c]) if c == "run" else
                   (None if r[c] == "" else float(r[c]))) for c in columns} for r in rows]
    api = statistics(parsed, tuple(c for c in columns if c in stats["metrics"]))
    for name, entry in api.items():
        for key, value in entry.items():
            assert stats["metrics"][name][key] == pytest.approx(value, rel=1e-15, abs=0.0), (name, key)
    for name in ("histograms.png", "sensitivity.png", "requirements.png"):
        assert (out / name).read_bytes()[:4] == b"\x89PNG"
    # verification: the pass column recomputed from the metric and the truth loop's stability (a run whose truth
    # loop is unstable, max |z| >= 1, fails whatever its series), the bound from the pass count
    radius = [float(r["truth_spectral_radius"]) for r in rows]
    assert [int(r["pass_tip"]) for r in rows] == [int(float(r["residual_tip_amplitude_m"]) <= 2.0e-3 and rho < 1.0)
                                                   for r, rho in zip(rows, radius, strict=True)]
    v = stats["verification"]["tip"]
    passed, unstable = sum(int(r["pass_tip"]) for r in rows), sum(rho >= 1.0 for rho in radius)
    assert (v["passed"], v["unstable"], v["runs"], v["runs_needed"]) == (passed, unstable, 6, 299) and 0 < passed < 6
    assert v["lower_bound"] == pytest.approx(clopper_pearson_lower(passed, 6, 0.95))
    assert stats["unstable_truth"]["runs"] == unstable
    report = (out / "verification.md").read_text()
    worst = max(range(6), key=lambda k: float(rows[k]["residual_tip_amplitude_m"]))
    assert f"| tip | residual_tip_amplitude_m | max 0.002 | {passed} | {unstable} | 6 |" in report
    assert f"## Unstable truth: {unstable} of 6 runs" in report
    assert f"--run {worst} --out run{worst}" in report
    # --run K alone writes what simulate writes; its metrics equal row K
    assert main(["campaign", str(scenario_file), "--runs", "6", "--seed", "3", "--run", "4",
                 "--out", str(tmp_path / "r4")]) == 0
    single = json.loads((tmp_path / "r4" / "summary.json").read_text())["metrics"]
    for key in ("residual_tip_amplitude_m", "final_pointing_error_deg", "max_torque_nm"):
        assert single[key] == pytest.approx(float(rows[4][key]), rel=1e-12)
    # resume: a torn campaign (two rows and half a line) completes to the same rows
    lines = (out / "runs.csv").read_text().splitlines(keepends=True)
    (out / "runs.csv").write_text("".join(lines[:3]) + lines[3][:20])
    assert main([*args, "--workers", "1"]) == 0
    assert _rows(out) == rows
    # another seed in the same folder is refused unless --overwrite
    capsys.readouterr()
    assert main(["campaign", str(scenario_file), "--runs", "6", "--seed", "4", "--out", str(out)]) == 2
    assert "--overwrite" in capsys.readouterr().err


@pytest.mark.slow  # a Dask cluster
def test_failed_runs_are_rows_and_the_campaign_goes_on(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(SCENARIO.replace('"model.damping" = { dist = "uniform", low = 0.002, high = 0.01 }',
                                     '"spacecraft.panel_length" = { dist = "normal", mean = 1.0, std = 4.0 }'))
    out = tmp_path / "c"
    assert main(["campaign", str(path), "--runs", "8", "--seed", "2", "--workers", "1", "--out", str(out)]) == 0
    rows = _rows(out)
    failed = [r for r in rows if r["status"] == "failed"]
    assert failed and all("panel_length" in r["error"] for r in failed) and len(rows) == 8
    assert json.loads((out / "campaign.json").read_text())["counts"]["failed"] == len(failed)


@pytest.mark.parametrize("table,needle", [
    ('"spacecraft.panel_lenght" = { dist = "normal", std = 1.0 }', "did you mean 'panel_length'"),
    ('"initial.modal" = { dist = "normal", std = 1.0 }', "is not a number or a three-vector"),
    ('"maneuver.angle_deg" = { dist = "gauss", std = 1.0 }', "must be one of normal, uniform"),
    ('"maneuver.angle_deg" = { dist = "uniform", low = 2.0, high = 1.0 }', "low < high"),
    ('"maneuver.angle_deg" = { dist = "normal", sigma = 1.0 }', "unknown key"),
])
def test_bad_dispersions_name_the_key(tmp_path, table, needle):
    path = tmp_path / "d.toml"
    path.write_text(f"[dispersions]\n{table}\n")
    with pytest.raises(ScenarioError, match="dispersions") as info:
        load_scenario(path)
    assert needle in str(info.value)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow  # a Dask cluster
def test_campaign_on_a_dask_scheduler_equals_the_local_one_row_for_row(scenario_file, tmp_path):
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    bindir = Path(sys.executable).parent
    sched = subprocess.Popen([str(bindir / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                              "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT)
    worker = None
    try:
        deadline = time.monotonic() + 60  # flexsat gives a scheduler 5 s to answer: wait until it listens
        while time.monotonic() < deadline:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.2)
        worker = subprocess.Popen([str(bindir / "dask"), "worker", address, "--nthreads", "1", "--nworkers", "2",
                                   "--no-dashboard", "--host", "127.0.0.1"],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT)
        assert main(["campaign", str(scenario_file), "--runs", "5", "--seed", "9", "--scheduler", address,
                     "--out", str(tmp_path / "remote")]) == 0
    finally:
        for proc in (worker, sched):
            if proc is not None:
                proc.terminate()
                proc.wait(timeout=30)
    assert main(["campaign", str(scenario_file), "--runs", "5", "--seed", "9", "--workers", "2",
                 "--out", str(tmp_path / "local")]) == 0
    _same_rows(_rows(tmp_path / "remote"), _rows(tmp_path / "local"))


#: The console command with a hook (a ``python -c`` program): once the campaign has written ``sys.argv[1]`` rows,
#: the main process prints "rows written" and waits for the Ctrl-C, so that the signal lands mid-campaign
#: whatever the machine's speed (the 16 runs used to finish before a signal sent after 4 rows on a busy machine).
CTRL_C_AFTER_ROWS = """if True:
    import sys, time
    import flexsat.cli.campaign as campaign
    after = int(sys.argv.pop(1))
    class Bar:
        rows = 0
        def update(self, n=1):
            self.rows += n
            if self.rows >= after:
                print("rows written", flush=True)
                while True:
                    time.sleep(1)  # until the Ctrl-C
        def close(self):
            pass
    campaign._bar = lambda total, initial: Bar()
    from flexsat.cli import console
    sys.argv[0] = "flexsat"
    console()
"""


@pytest.mark.slow  # a Dask cluster
def test_ctrl_c_leaves_whole_rows_and_the_resumed_campaign_equals_an_uninterrupted_one(scenario_file, tmp_path):
    import signal

    out = tmp_path / "c"
    args = ["campaign", str(scenario_file), "--runs", "16", "--seed", "5", "--out", str(out)]
    proc = subprocess.Popen([sys.executable, "-c", CTRL_C_AFTER_ROWS, "4", *args, "--workers", "1"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout.readline() == "rows written\n"  # the event: 4 rows in runs.csv, no more to come
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130 and err == "flexsat: interrupted\n", err
    text = (out / "runs.csv").read_text()
    assert text.endswith("\n") and 4 <= len(text.splitlines()) - 1 < 16  # whole rows only, some missing
    assert not (out / "campaign.json").exists()
    assert main([*args, "--workers", "2"]) == 0
    assert main([*args[:-1], str(tmp_path / "clean"), "--workers", "2"]) == 0
    _same_rows(_rows(out), _rows(tmp_path / "clean"))


def test_shipped_campaign_has_wheels_mekf_a_design_unlike_truth_and_requirements():
    """scenarios/campaign_slew_y.toml: wheels, star tracker and gyro through the MEKF, a design model
    unlike the truth, requirements, hardware dispersions."""
    sc = load_scenario(ROOT / "scenarios" / "campaign_slew_y.toml")
    assert sc.actuators.type == "reaction_wheels" and sc.estimator.type == "mekf" and len(sc.requirements) >= 3
    assert sc.design is not None and sc.design.model.modes != sc.model.modes
    assert sc.design.spacecraft != sc.spacecraft
    assert {"actuators.axes", "sensors.star_tracker_misalignment_deg", "spacecraft.hub_inertia"} <= set(
        sc.dispersions.keys)


@pytest.mark.slow
def test_one_short_run_of_the_shipped_campaign_is_a_complete_row():
    """One run of campaign_slew_y cut to 106 s: every column, the tensor and misalignments flown."""
    import dataclasses

    sc = load_scenario(ROOT / "scenarios" / "campaign_slew_y.toml")
    short = dataclasses.replace(sc, simulation=dataclasses.replace(sc.simulation, t_final=106.0))
    camp = Campaign(short, runs=100, seed=1)
    row = camp.row(3)
    assert row["status"] == "ok", row["error"]
    assert set(camp.columns) == set(row) and all(row[f"pass_{n}"] in (0, 1) for n in sc.requirements.names)
    assert row["spacecraft.hub_inertia.xy"] != 0.0 and row["estimation_error_max_deg"] > 0
    run = camp.scenario_for(3)
    assert run.spacecraft.hub.tensor[0, 1] == row["spacecraft.hub_inertia.xy"]
    assert run.sensors.star_tracker_misalignment_deg != (0.0, 0.0, 0.0)


def test_local_workers_come_from_a_fork_server_on_linux_unless_dask_says_otherwise(monkeypatch):
    """worker_start_method: forkserver on Linux when Dask's multiprocessing-method is its default (spawn), Dask's
    own setting when configured otherwise, spawn off Linux."""
    import dask

    from flexsat.cli import campaign as cli

    monkeypatch.setattr(sys, "platform", "linux")
    assert cli.worker_start_method() == "forkserver"
    with dask.config.set({"distributed.worker.multiprocessing-method": "fork"}):
        assert cli.worker_start_method() == "fork"
    monkeypatch.setattr(sys, "platform", "darwin")
    assert cli.worker_start_method() == "spawn"


def _worker_view(queue) -> None:
    """In a process started by the fork server: its parent, the preloaded modules it has, its SIGINT handler, its
    collector's thresholds, two of its environment variables."""
    import gc
    import signal

    from flexsat.cli.campaign import WORKER_PRELOAD

    environ = {k: os.environ.get(k) for k in ("OPENBLAS_NUM_THREADS", "MALLOC_TRIM_THRESHOLD_")}
    queue.put((os.getppid(), [m for m in WORKER_PRELOAD if m in sys.modules], signal.getsignal(signal.SIGINT),
               gc.get_threshold(), environ))


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the fork server is Linux's start method here")
def test_the_fork_server_is_single_threaded_and_its_workers_have_the_run_modules():
    """start_worker_server: the process the local workers are forked from has one thread (a fork of this
    process would copy Dask's threads' locks without the threads) and has imported WORKER_PRELOAD, which
    a worker started from it then has without importing them; SIGINT is ignored there (a Ctrl-C is the
    command's to handle), the command's collector thresholds set, and this process's SIGINT untouched."""
    import multiprocessing
    from multiprocessing import forkserver

    from flexsat.cli import campaign as cli

    cli.start_worker_server()
    ctx = multiprocessing.get_context("forkserver")
    queue = ctx.Queue()
    worker = ctx.Process(target=_worker_view, args=(queue,), name="probe")
    worker.start()
    import signal

    from flexsat.cli import GC_THRESHOLDS

    handler = signal.getsignal(signal.SIGINT)
    parent, modules, sigint, thresholds, environ = queue.get(timeout=60)
    worker.join(10)
    server = forkserver._forkserver._forkserver_pid
    assert parent == server != os.getpid()
    assert modules == list(cli.WORKER_PRELOAD)
    assert sigint == signal.SIG_IGN and thresholds == GC_THRESHOLDS and signal.getsignal(signal.SIGINT) is handler
    assert len(os.listdir(f"/proc/{server}/task")) == 1  # one BLAS thread, whoever started the server
    # Dask's pre-spawn environment, which a forked worker could not take any more
    trim = cli.pre_spawn_environ()["MALLOC_TRIM_THRESHOLD_"]
    assert environ == {"OPENBLAS_NUM_THREADS": "1", "MALLOC_TRIM_THRESHOLD_": trim}


def _dask_settings(keys):
    """In a worker: its Dask settings for ``keys``."""
    import dask

    return [dask.config.get(k) for k in keys]


@pytest.mark.slow
def test_the_local_cluster_and_its_workers_run_with_the_campaign_settings():
    """_client: the workers of the local cluster get LOCAL_CLUSTER_CONFIG (a worker process is started with the
    nanny's copy of the settings; set after, they would reach only the command's process), one thread each,
    and this process's settings are as they were after it."""
    import argparse

    import dask

    from flexsat.cli import campaign as cli

    keys = list(cli.LOCAL_CLUSTER_CONFIG)
    before = [dask.config.get(k, None) for k in keys]
    client, cluster = cli._client(argparse.Namespace(workers=2, scheduler=None))
    try:
        seen = client.run(_dask_settings, keys)
        threads = client.nthreads()
    finally:
        cli._close(client, cluster)
    assert len(seen) == 2 and all(v == list(cli.LOCAL_CLUSTER_CONFIG.values()) for v in seen.values()), seen
    assert sorted(threads.values()) == [1, 1]
    assert [dask.config.get(k, None) for k in keys] == before


def _stuck(ready) -> None:
    """A child that outlives a polite end: SIGTERM ignored, asleep."""
    import signal

    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    ready.set()
    time.sleep(60)


class _Closing:
    """A client or cluster whose close logs on Dask's logger, then sends this process SIGINT (``interrupt``) or
    fails (``fail``)."""

    def __init__(self, calls, name, interrupt, fail=False):
        self.calls, self.name, self.interrupt, self.fail = calls, name, interrupt, fail

    def close(self, timeout=None):
        import logging
        import signal

        from flexsat.cli.campaign import TEARDOWN_TIMEOUT_S

        assert timeout == TEARDOWN_TIMEOUT_S
        if self.interrupt:
            signal.raise_signal(signal.SIGINT)  # to this thread: the handler has run when it returns
        logging.getLogger("distributed.batched").error("Batched Comm Closed")
        self.calls.append(self.name)
        if self.fail:
            self.fail = False  # the teardown's second close succeeds
            raise TimeoutError("the close timed out")


def test_a_ctrl_c_during_the_last_close_is_raised_after_it_and_dask_logs_nothing(caplog):
    """_close (the campaign's close after its last row): a Ctrl-C arriving inside the client's close lets the
    cluster's close run too and is raised once both are done; Dask's loggers say nothing meanwhile (CI saw
    "Batched Comm Closed" and its traceback after a Ctrl-C cut the close short); the handlers are restored."""
    import logging
    import signal

    from flexsat.cli import campaign as cli

    before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    calls = []
    with caplog.at_level(logging.INFO), pytest.raises(KeyboardInterrupt):
        cli._close(_Closing(calls, "client", True), _Closing(calls, "cluster", False))
    assert calls[:2] == ["client", "cluster"] and caplog.records == []  # both closed (then the teardown's)
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == before
    assert not logging.getLogger("distributed").disabled
    calls.clear()
    with caplog.at_level(logging.INFO):
        cli._close(_Closing(calls, "client", False), None)  # no signal: nothing raised
    assert calls == ["client"] and caplog.records == []


def test_a_close_that_fails_after_the_last_row_is_a_warning_and_a_ctrl_c_during_it_still_interrupts(capsys):
    """_close: a close that fails or times out ends in the teardown with one warning line (the rows are all
    written: the campaign goes on); a Ctrl-C noted before that failure is raised after the teardown."""
    import signal

    from flexsat.cli import campaign as cli

    before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    calls = []
    cli._close(_Closing(calls, "client", False, fail=True), _Closing(calls, "cluster", False))
    err = capsys.readouterr().err
    assert err == "warning: the local cluster did not close (TimeoutError); its workers were ended\n"
    assert calls[:2] == ["client", "client"]  # the close, then the teardown's
    calls.clear()
    with pytest.raises(KeyboardInterrupt):
        cli._close(_Closing(calls, "client", True, fail=True), None)
    assert capsys.readouterr().err.startswith("warning: the local cluster did not close (TimeoutError)")
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == before


def test_signals_deferred_raise_at_a_second_signal_and_never_mask_an_error():
    """_SignalsDeferred: one SIGTERM waits for the block's end; a second signal raises at once (a close that
    hangs still gives way to Ctrl-C); an exception of the block's own goes through unchanged."""
    import signal

    from flexsat.cli.campaign import _SignalsDeferred

    reached = []
    # signal.raise_signal: to this thread, its handler run before it returns (os.kill and a 50 ms sleep let the
    # handler run late, in another thread's delivery, on a busy machine)
    with pytest.raises(KeyboardInterrupt), _SignalsDeferred():
        signal.raise_signal(signal.SIGTERM)
        reached.append("after one")
        signal.raise_signal(signal.SIGINT)
        reached.append("after two")
    assert reached == ["after one"]
    with pytest.raises(ValueError, match="its own"), _SignalsDeferred():
        signal.raise_signal(signal.SIGINT)
        raise ValueError("its own")


def test_reap_workers_kills_a_stuck_dask_worker_and_leaves_other_children():
    """_reap_workers: a local worker still alive after the cluster's close gets SIGTERM, and SIGKILL after the
    timeout if it ignores that (multiprocessing's exit handler would wait on it for ever); one that ends on
    SIGTERM is not waited for; a child not named as Dask's is not touched."""
    import multiprocessing

    from flexsat.cli import campaign as cli

    ctx = multiprocessing.get_context("spawn")
    ready = [ctx.Event(), ctx.Event()]
    worker = ctx.Process(target=_stuck, args=(ready[0],), name="Dask Worker process (from Nanny)")
    other = ctx.Process(target=_stuck, args=(ready[1],), name="not-a-worker")
    polite = ctx.Process(target=time.sleep, args=(60,), name="Dask Worker process (from Nanny)")
    for p in (worker, other, polite):
        p.start()
    assert all(r.wait(60) for r in ready)  # SIGTERM ignored by now
    try:
        start = time.monotonic()
        cli._reap_workers(0.5)
        assert not worker.is_alive() and worker.exitcode == -9
        assert not polite.is_alive() and polite.exitcode == -15
        assert 0.5 <= time.monotonic() - start < 10
        assert other.is_alive()
    finally:
        other.kill()
        other.join(10)
