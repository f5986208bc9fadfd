"""``flexsat campaign``: Monte Carlo on Dask, streamed, resumable, reproducible run by run (adapter)."""

from __future__ import annotations

import argparse
import csv
import io
import itertools
import json
import math
import os
import re
import sys
from pathlib import Path

__all__: list[str] = []

SPEC = "campaign-spec.json"
ROWS = "runs.csv"
VERIFICATION = "verification.md"
#: The files a campaign writes in its folder (the figures: :func:`flexsat.viz.plots.plot_campaign`).
CAMPAIGN_FILES = (SPEC, ROWS, "campaign.json", VERIFICATION, "histograms.png", "requirements.png", "sensitivity.png",
                  "wheel_speed.png")
#: Worst runs listed per requirement in verification.md.
WORST = 5


def _format(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _line(row: dict, columns) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow([_format(row.get(c)) for c in columns])
    return buf.getvalue()


def _csv_text(rows: list[dict], columns) -> str:
    """``runs.csv``: the header and the rows in order."""
    return "".join([_line(dict(zip(columns, columns, strict=True)), columns), *(_line(r, columns) for r in rows)])


#: The largest campaign accepted (its runs.csv is about 3 GB).
MAX_RUNS = 10_000_000
#: How many tasks are in flight per worker thread: enough to keep every worker busy, few enough that a
#: campaign of any size holds only a bounded window of futures.
WINDOW_PER_WORKER = 4
#: The most runs a task carries (:func:`batch_size`): the scheduler and the client cost ~10 ms a task on
#: 2 cores (a quarter of a run), paid once a batch.
BATCH_MAX = 16
#: Tasks per worker thread a campaign is cut into at least (load balance: the last tasks finish together).
TASKS_PER_THREAD = 8
#: Seconds to wait for a --scheduler to answer.
SCHEDULER_TIMEOUT_S = 5
#: Seconds to wait for the first worker of a --scheduler's cluster.
WORKERS_TIMEOUT_S = 60
#: Seconds a Ctrl-C'd client and local cluster get to close.
TEARDOWN_TIMEOUT_S = 10
#: Seconds a local worker process still alive after that close gets to end on SIGTERM before it is killed.
REAP_TIMEOUT_S = 2


def max_workers() -> int:
    """The most local worker processes accepted: four per core, at most 256 (more only add memory)."""
    return min(4 * (os.cpu_count() or 1), 256)


def _parse(value: str, column: str, where: str):
    if column in ("status", "error"):
        if column == "status" and value not in ("ok", "failed"):
            raise ValueError(f"{where}: status = {value!r}: must be ok or failed")
        return value
    if column == "run":
        if not value.isdigit():
            raise ValueError(f"{where}: run = {value!r}: must be a run number")
        return int(value)
    if value == "":
        return None
    if column.startswith("pass_"):
        if value not in ("0", "1"):
            raise ValueError(f"{where}: {column} = {value!r}: must be 0 or 1")
        return int(value)
    try:
        number = float(value)
    except ValueError:
        raise ValueError(f"{where}: {column} = {value!r}: not a number") from None
    if not math.isfinite(number):
        raise ValueError(f"{where}: {column} = {value!r}: not a finite number")
    return number


def _read_rows(path: Path, columns, runs: int) -> dict[int, dict]:
    """The complete rows of an existing runs.csv, each checked: its columns, a run number in
    0..runs-1 given once, a status, finite numbers. A torn last line (from an interrupt) is dropped;
    anything else wrong is a ``ValueError`` naming the file and line."""
    if not path.exists():
        return {}
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a runs.csv written by flexsat (not text); use --overwrite") from None
    lines = text.splitlines(keepends=True)
    if not lines:
        return {}
    if lines[0].rstrip("\n").split(",") != list(columns):
        raise ValueError(f"{path}: line 1: the header is not this campaign's columns; use --overwrite")
    rows: dict[int, dict] = {}
    for n, line in enumerate(lines[1:], start=2):
        if not line.endswith("\n"):
            break  # torn: written when the run was interrupted
        where = f"{path}: line {n}"
        fields = next(csv.reader([line]), [])
        if len(fields) != len(columns):
            raise ValueError(f"{where}: {len(fields)} fields, the header has {len(columns)}; use --overwrite")
        row = {c: _parse(v, c, where) for c, v in zip(columns, fields, strict=True)}
        k = row["run"]
        if k >= runs:
            raise ValueError(f"{where}: run = {k}: beyond the campaign's {runs} runs (--runs {runs}: 0..{runs - 1})")
        if k in rows:
            raise ValueError(f"{where}: run = {k} is given twice; use --overwrite")
        rows[k] = row
    return rows


def _read_spec(path: Path):
    try:
        return json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: not a campaign spec written by flexsat ({exc}); use --overwrite") from None


def _spec_difference(old, new) -> str:
    """What differs between two campaign specs, in words (the option or the scenario's sections)."""
    if not isinstance(old, dict) or set(old) != set(new):
        return "it is not a campaign spec of this flexsat"
    parts = [f"--{k} {old[k]} there, {new[k]} here" for k in ("runs", "seed") if old[k] != new[k]]
    scenario_old = old["scenario"] if isinstance(old["scenario"], dict) else {}
    changed = [k for k in new["scenario"] if scenario_old.get(k) != new["scenario"][k]]
    if changed:
        parts.append("the scenario's " + ", ".join(f"[{k}]" if k not in ("name", "description") else k
                                                    for k in changed))
    return "; ".join(parts) or "it differs"


#: The modules the fork server imports before it forks a local worker (:func:`start_worker_server`): SIGINT
#: ignored first (:mod:`flexsat.cli.worker_server`), then what a campaign run loads (Dask's worker, numpy,
#: casadi, flexsat's run and its compiled loop's stages, and what the first run imported then: scipy.linalg
#: and threadpoolctl, ~0.4 s of that run's ~0.5 s).
WORKER_PRELOAD = ("flexsat.cli.worker_server", "distributed", "numpy", "scipy.linalg", "threadpoolctl", "casadi",
                  "flexsat.app.campaign", "flexsat.app.run", "flexsat.dynamics.loop", "flexsat.controllers.stages",
                  "flexsat.hardware.stages")


#: Dask settings of the local cluster (its workers get them too). No dashboard is served, so nothing reads what
#: Dask samples for it, and on a campaign's cores every sample is taken from the runs: the workers' statistical
#: profiler off (it sampled each worker's stacks every 10 ms, ~20 ms of a run's ~120 ms then), the event loops'
#: health tick every 1 s instead of 20 ms, the system monitor (psutil: CPU, memory, disk and network counters)
#: every 10 s instead of 0.5 s, and each worker's memory checked (by its nanny and by itself) every 1 s instead
#: of 0.1 s (still spilled, paused and restarted at Dask's fractions of its limit). The command's own process
#: spent ~0.7 s less CPU in a 1000-run campaign of ~17 s on 2 cores (benchmarks/bench_campaign.py).
LOCAL_CLUSTER_CONFIG = {"distributed.worker.profile.enabled": False, "distributed.admin.tick.interval": "1s",
                        "distributed.admin.system-monitor.interval": "10s",
                        "distributed.worker.memory.monitor-interval": "1s"}


def worker_start_method() -> str:
    """How the local cluster starts its worker processes: ``forkserver`` on Linux unless Dask is configured
    otherwise (``distributed.worker.multiprocessing-method`` set to other than its default ``spawn``), else
    Dask's setting. macOS and Windows spawn. Not ``fork``: this process runs Dask's event loop and offload
    threads, and a child forked from it inherits their locks and executors without the threads (a worker a
    Ctrl-C reached mid-start hung in its asyncio shutdown, about 1 start in 30)."""
    import dask

    configured = dask.config.get("distributed.worker.multiprocessing-method", "spawn")
    return "forkserver" if sys.platform.startswith("linux") and configured == "spawn" else configured


def start_worker_server() -> None:
    """Start the fork server the local workers are forked from (:func:`worker_start_method` ``forkserver``), now,
    so that it imports :data:`WORKER_PRELOAD` on another core while this process reads the scenario and imports
    Dask: each worker then starts as a fork of a single-threaded process that has them, with none of this
    process's threads. A 2-worker cluster started ~1.3 s after its scheduler when spawned; see
    ``benchmarks/bench_campaign.py`` for the measured start.

    The server and its workers ignore SIGINT (:mod:`flexsat.cli.worker_server`): a Ctrl-C is this process's to
    handle. The server's stderr goes nowhere; it is started with the environment Dask gives a worker before
    it starts (``distributed.nanny.pre-spawn-environ``: one OpenMP and BLAS thread, glibc's trim threshold,
    the hash seed), which a forked worker could not take any more, and with one BLAS thread whoever calls
    (:func:`flexsat.common.blas.one_blas_thread`). It ends when this process does. Nothing is done for another
    start method, or if the server runs already (the first start's environment and modules stand)."""
    if worker_start_method() != "forkserver":
        return
    from multiprocessing import forkserver

    from ..common.blas import one_blas_thread

    _set_preload()
    with one_blas_thread(), _environ(pre_spawn_environ()), _stderr_to_devnull():
        forkserver.ensure_running()


def pre_spawn_environ() -> dict[str, str]:
    """The variables Dask sets for a worker process before it starts (``distributed.nanny.pre-spawn-environ``,
    this process's own value first, as Dask's nanny reads them; ``PYTHONHASHSEED`` 6640 unless set, as the
    nanny's)."""
    import dask

    config = dask.config.get("distributed.nanny.pre-spawn-environ", {}) or {}
    environ = {k: os.environ.get(k, str(v)) for k, v in config.items() if v is not None}
    if environ.get("PYTHONHASHSEED") in (None, "0"):
        environ["PYTHONHASHSEED"] = "6640"
    return environ


class _environ:
    """``os.environ`` updated with ``values`` for the block, as it was after."""

    def __init__(self, values: dict[str, str]) -> None:
        self._values = values

    def __enter__(self) -> None:
        self._saved = {k: os.environ.get(k) for k in self._values}
        os.environ.update(self._values)

    def __exit__(self, *exc) -> None:
        from ..common.blas import restore_environ

        restore_environ(self._saved)


def _stderr_to_devnull():
    """File descriptor 2 on ``/dev/null`` for the block (for the processes started in it), restored after."""
    from ..common.io import fd_redirected

    sys.stderr.flush()
    return fd_redirected(2)


def _client(args):
    import warnings

    import dask
    from dask.distributed import Client, LocalCluster

    if args.scheduler is not None:
        _probe_scheduler(args.scheduler)
        try:
            client = Client(args.scheduler, timeout=SCHEDULER_TIMEOUT_S)
        except Exception as exc:  # noqa: BLE001 - whatever answered is no scheduler we can use
            raise ValueError(f"--scheduler {args.scheduler}: no Dask scheduler answered within "
                             f"{SCHEDULER_TIMEOUT_S} s ({type(exc).__name__})") from None
        try:  # the scheduler answers; its workers may still be joining
            client.wait_for_workers(1, timeout=WORKERS_TIMEOUT_S)
        except (OSError, TimeoutError) as exc:
            client.close()
            raise ValueError(f"--scheduler {args.scheduler}: the scheduler has no worker (none joined within "
                             f"{WORKERS_TIMEOUT_S} s; {type(exc).__name__})") from None
        return client, None
    # The worker processes inherit a stderr that goes nowhere: a Ctrl-C reaches every process of the
    # terminal's group, and a starting worker that has SIGINT (any start method but the fork server's) would
    # print its KeyboardInterrupt traceback (29-67 lines); flexsat alone reports it, in one line. A worker's
    # failure comes back as a failed row.
    with _stderr_to_devnull():
        try:
            # on Linux the workers are forked from a fork server (:func:`worker_start_method`,
            # :func:`start_worker_server`)
            method = worker_start_method()
            config = {**LOCAL_CLUSTER_CONFIG, "distributed.worker.multiprocessing-method": method}
            with warnings.catch_warnings(), dask.config.set(config):
                warnings.simplefilter("ignore")  # "Port 8787 is already in use": no dashboard is served
                start_worker_server()  # started already by the command: a no-op then
                cluster = LocalCluster(n_workers=args.workers or os.cpu_count() or 1, threads_per_worker=1,
                                       processes=True, dashboard_address=None, silence_logs=50)
                if method == "forkserver":
                    _set_preload()
                client = Client(cluster)
        except KeyboardInterrupt:  # mid-start: stop what started (quietly), or Dask's atexit prints a traceback
            _abandon_clusters()
            raise
    return client, cluster


def _probe_scheduler(address: str) -> None:
    """A ``ValueError`` (one line) unless a Dask scheduler at ``address`` completes Dask's handshake within
    SCHEDULER_TIMEOUT_S: a port that refuses, a server that is not Dask's (an HTTP proxy's reply read as a
    message length asked numpy for 3 EiB), one that never answers (Dask's own handshake waits for ever), and a
    ``tls://`` address without Dask's TLS configuration (Dask's TypeError) were each a traceback or a hang."""
    import asyncio

    from distributed.comm import connect
    from distributed.security import Security

    connection_args = Security().get_connection_args("client")
    if address.startswith("tls://") and connection_args.get("ssl_context") is None:
        raise ValueError(f"--scheduler {address}: tls:// needs Dask's TLS configuration (distributed.comm.tls.ca-file, "
                         "distributed.comm.tls.client.cert and .key), which is not set; set it, or give tcp://HOST:PORT")

    async def handshake() -> None:
        comm = await connect(address, timeout=SCHEDULER_TIMEOUT_S, **connection_args)
        await comm.close()

    try:
        asyncio.run(asyncio.wait_for(handshake(), SCHEDULER_TIMEOUT_S))
    except Exception as exc:  # noqa: BLE001 - refused, timed out, or not Dask's protocol
        raise ValueError(f"--scheduler {address}: no Dask scheduler answered within {SCHEDULER_TIMEOUT_S} s "
                         f"({type(exc).__name__}); give the address of a running `dask scheduler`, "
                         "tcp://HOST:PORT or, with Dask's TLS configuration, tls://HOST:PORT") from None


def _abandon_clusters() -> None:
    """Close the local clusters a Ctrl-C caught half-started, and forget them (see :func:`_teardown`)."""
    from distributed.deploy.spec import SpecCluster

    for cluster in list(getattr(SpecCluster, "_instances", ())):
        _teardown(None, cluster)


def _close(client, cluster) -> None:
    """Close a client and its local cluster after the campaign's last row, whole: Dask's loggers off meanwhile,
    and a Ctrl-C or SIGTERM arriving during the close raised as a KeyboardInterrupt once it is done (raised
    inside it, it left the cluster half-closed and Dask logging its workers' closed connections). Each close
    has TEARDOWN_TIMEOUT_S; one that fails or times out, or a second signal, ends in :func:`_teardown` (a
    ``warning:`` line for a failed close: the rows are complete, the campaign goes on)."""
    deferred = _SignalsDeferred()
    try:
        with _loggers_off(), deferred:
            client.close(timeout=TEARDOWN_TIMEOUT_S)
            if cluster is not None:
                cluster.close(timeout=TEARDOWN_TIMEOUT_S)
    except KeyboardInterrupt:
        _teardown(client, cluster)
        raise
    except Exception as exc:  # noqa: BLE001 - any failure of the close: the workers are ended all the same
        _teardown(client, cluster)
        print(f"warning: the local cluster did not close ({type(exc).__name__}); its workers were ended",
              file=sys.stderr)
        if deferred.caught:
            raise KeyboardInterrupt from None


class _SignalsDeferred:
    """SIGINT and SIGTERM noted during the block (in the main thread) and raised as a KeyboardInterrupt when it
    ends normally; a second one raises it at once (a close that hangs still gives way). In another thread,
    nothing changes."""

    SIGNALS = ("SIGINT", "SIGTERM")

    def __enter__(self) -> None:
        import signal
        import threading

        self._caught, self._previous = [], {}
        if threading.current_thread() is threading.main_thread():
            for name in self.SIGNALS:
                number = getattr(signal, name)
                self._previous[number] = signal.signal(number, self._note)

    def _note(self, signum, frame) -> None:
        self._caught.append(signum)
        if len(self._caught) > 1:
            raise KeyboardInterrupt

    @property
    def caught(self) -> bool:
        """Whether a signal arrived during the block."""
        return bool(self._caught)

    def __exit__(self, kind, value, traceback) -> None:
        import signal

        for number, handler in self._previous.items():
            signal.signal(number, handler)
        if self._caught and kind is None:
            raise KeyboardInterrupt


class _loggers_off:
    """Dask's, asyncio's and tornado's loggers disabled for the block, with every child logger (a disabled
    parent still passes on a child's records: ``distributed.batched`` printed through ``distributed``'s
    handler), as they were after."""

    NAMES = ("asyncio", "distributed", "tornado")

    def __enter__(self) -> None:
        import logging

        known = list(logging.Logger.manager.loggerDict)
        names = {n for n in known if n.split(".", 1)[0] in self.NAMES} | set(self.NAMES)
        self._loggers = [logging.getLogger(n) for n in sorted(names)]
        self._was = [lg.disabled for lg in self._loggers]
        for lg in self._loggers:
            lg.disabled = True

    def __exit__(self, *exc) -> None:
        for lg, was in zip(self._loggers, self._was, strict=True):
            lg.disabled = was


def _teardown(client, cluster) -> None:
    """Stop a client and its local cluster after a Ctrl-C (or any failure) without a word: within
    TEARDOWN_TIMEOUT_S, a second Ctrl-C or a SIGTERM ignored meanwhile, and nothing logged.

    A worker process that the Ctrl-C ended mid-registration leaves Dask's cluster a "remove" message
    for an address it never added: its worker-status task ends in ``KeyError`` (distributed's
    ``Cluster._update_worker_status``), and asyncio logs "Task exception was never retrieved"
    whenever that task is collected, which may be long after the close. The cluster's event loop
    therefore gets an exception handler that drops everything, Dask's and asyncio's loggers are
    off during the close, and the cluster leaves Dask's registry (its atexit close would start over).
    """
    import contextlib
    import signal
    import threading

    main = threading.current_thread() is threading.main_thread()
    previous = {n: signal.signal(n, signal.SIG_IGN) for n in (signal.SIGINT, signal.SIGTERM)} if main else {}
    try:
        with _loggers_off():
            for owner in (client, cluster):
                with contextlib.suppress(Exception):  # a loop not started yet has nothing to log
                    owner.loop.asyncio_loop.set_exception_handler(lambda loop, context: None)
            for owner in (client, cluster):
                if owner is not None:
                    with contextlib.suppress(Exception, KeyboardInterrupt):  # a worker's own KeyboardInterrupt
                        owner.close(timeout=TEARDOWN_TIMEOUT_S)
            if cluster is not None:
                from distributed.deploy.spec import SpecCluster

                getattr(SpecCluster, "_instances", set()).discard(cluster)
                _reap_workers(REAP_TIMEOUT_S)
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)


def _set_preload() -> None:
    """:data:`WORKER_PRELOAD` as the fork server's modules: before the server starts, and again after the
    cluster's start, since Dask's first nanny sets its own list (``distributed.utils.get_mp_context``), which a
    fork server started again (after the first one died) would import instead, without
    :mod:`flexsat.cli.worker_server`."""
    from multiprocessing import forkserver

    forkserver.set_forkserver_preload(list(WORKER_PRELOAD))


def _reap_workers(timeout: float) -> None:
    """End every local Dask worker process this process started (multiprocessing's children, a fork server's
    workers among them) still alive after its cluster's close: SIGTERM, then SIGKILL to those still alive
    ``timeout`` s later. A worker abandoned mid-start by a Ctrl-C is never closed by its nanny, and
    multiprocessing's exit handler would wait on it."""
    import multiprocessing
    import time

    workers = [p for p in multiprocessing.active_children() if p.name.startswith("Dask Worker")]
    for process in workers:
        process.terminate()
    deadline = time.monotonic() + timeout
    for process in workers:
        process.join(max(0.0, deadline - time.monotonic()))
        if process.is_alive():
            process.kill()
            process.join(timeout)


def _cmd_campaign(args: argparse.Namespace, usage_error, write_run) -> int:
    from .outputs import check_outputs
    from .simulate import RUN_FILES

    check_outputs("--out", args.out, RUN_FILES if args.run is not None else CAMPAIGN_FILES)
    if args.run is None and args.scheduler is None:
        start_worker_server()  # its imports beside this process's reading and design (no-op off Linux)
    from ..app.campaign import Campaign, run_rows
    from ..app.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    campaign = Campaign(scenario, args.runs, args.seed)
    if args.run is None and not scenario.dispersions.items:
        if not campaign.varies and args.runs > 1:
            raise usage_error(f"flexsat campaign: error: {scenario.source}: no [dispersions] and no sensor noise: the "
                              f"{args.runs} runs would be identical (and verification would count one run "
                              f"{args.runs} times); give the scenario a [dispersions] section, or run it once with "
                              "`flexsat simulate`")
        if campaign.varies:
            print(f"note: {scenario.source}: no [dispersions]: the runs differ only in their own sensor noise "
                  f"({', '.join(campaign.noise_seeds)})", file=sys.stderr)
    out = Path(args.out)
    if args.run is not None:  # one run alone, written as `flexsat simulate` writes it
        if not 0 <= args.run < args.runs:
            raise usage_error(f"flexsat campaign: error: --run={args.run}: must be in 0..{args.runs - 1}")
        if (out / SPEC).exists() or (out / ROWS).exists():
            raise usage_error(f"flexsat campaign: error: --run {args.run} --out {out}: that folder holds a campaign; "
                              "give the single run its own --out")
        from ..app.run import run_scenario

        run = run_scenario(campaign.scenario_for(args.run), warn=lambda t: print(f"warning: {t}", file=sys.stderr))
        write_run(run, out, None, {"campaign": {"run": args.run, "draws": campaign.draw(args.run)}})
        print(f"run {args.run} of {args.runs} (seed {args.seed}) -> {args.out}")
        return 0
    spec = json.loads(json.dumps(campaign.fingerprint()))
    if (out / SPEC).exists() and not args.overwrite:
        old = _read_spec(out / SPEC)
        if old != spec:
            raise usage_error(f"flexsat campaign: error: {out} holds another campaign ({_spec_difference(old, spec)});"
                              " use --overwrite to replace it, or another --out")
    elif out.exists() and any(out.iterdir()) and not args.overwrite and not (out / SPEC).exists():
        raise usage_error(f"flexsat campaign: error: {out} is not empty and holds no campaign; use --overwrite")
    # --overwrite: the new campaign runs in a private folder beside --out (made here, removed here, whatever
    # happens) and replaces the old one only when it is complete (an interrupted overwrite leaves the old
    # campaign as it was)
    if not args.overwrite:
        return _campaign_in(out, out, campaign, spec, args, run_rows)
    import shutil

    from ..common.io import private_folder, renamed

    out.parent.mkdir(parents=True, exist_ok=True)
    work = private_folder(out, "overwrite-")
    try:
        return _campaign_in(work, out, campaign, spec, args, run_rows)
    except Exception as exc:  # name --out, never the private folder
        better = renamed(exc, [(work, out)])
        if better is None:
            raise
        raise better from None
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _campaign_in(work: Path, out: Path, campaign, spec: dict, args, run_rows) -> int:
    """Run the campaign's missing runs with the spec and the rows in ``work`` (``out`` itself, or the private
    folder of an --overwrite), then write the results into ``out`` as one unit."""
    from ..app.campaign import verification
    from ..common.io import StagedOutputs, write_atomic, write_json

    scenario = campaign.scenario
    work.mkdir(parents=True, exist_ok=True)
    write_json(work / SPEC, spec)
    columns = campaign.columns
    done = _read_rows(work / ROWS, columns, args.runs)
    write_atomic(work / ROWS, lambda p: p.write_text(_csv_text([done[k] for k in sorted(done)], columns)))
    if len(done) < args.runs:
        _stream(campaign, done, work / ROWS, columns, args, run_rows)
    rows = [done[k] for k in sorted(done)]
    stats = _summary(campaign, rows)
    stats["verification"] = verification(rows, scenario.requirements.names, args.confidence, args.reliability)
    report = verification_report(campaign, rows, stats["verification"], args.scenario) if len(scenario.requirements) \
        else None
    with StagedOutputs(out) as staged:
        (staged / ROWS).write_text(_csv_text(rows, columns))
        write_json(staged / "campaign.json", stats)
        if report is not None:
            (staged / VERIFICATION).write_text(report)
        if work != out:
            write_json(staged / SPEC, spec)
        from ..viz.plots import plot_campaign

        figures = plot_campaign(rows, campaign, staged.dir)
    jitter = _jitter_metrics(campaign)
    _print(stats, out, figures, report is not None, jitter)
    _print_jitter_peak(campaign, rows)
    return 0


class _NoBar:
    """The progress bar where none is shown (stderr not a terminal)."""

    def update(self, n: int = 1) -> None:
        pass

    def close(self) -> None:
        pass


def _bar(total: int, initial: int):
    """A tqdm bar on stderr when it is a terminal (tqdm imported only then), else a :class:`_NoBar`."""
    if not sys.stderr.isatty():
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="run", file=sys.stderr, leave=False)


def _preload_figures() -> None:
    """Import the figures' library (matplotlib, ~0.8 s) in a thread while the runs go on, so the main process,
    which only waits for rows then (and imports nothing), does not pay it after the last run (an import error
    is raised again, and reported, where the figures are drawn)."""
    import threading

    def load() -> None:
        try:
            from ..viz import plots  # noqa: F401
        except Exception:  # noqa: BLE001 - the plotting step imports it again and reports the error
            pass

    threading.Thread(target=load, name="flexsat-preload-figures", daemon=True).start()


def batch_size(runs: int, threads: int) -> int:
    """Runs per task: at most ``BATCH_MAX``, and few enough that ``runs`` make ``TASKS_PER_THREAD`` tasks per
    worker thread.

    Parameters
    ----------
    runs : int
        The runs to do.
    threads : int
        The cluster's worker threads.

    >>> batch_size(1000, 2), batch_size(100, 2), batch_size(6, 2)
    (16, 6, 1)
    """
    return max(1, min(BATCH_MAX, runs // (TASKS_PER_THREAD * max(threads, 1))))


def _batches(runs: int, done, size: int):
    """The runs of 0..runs-1 not in ``done``, in lists of ``size`` (the last shorter), lazily."""
    todo = (k for k in range(runs) if k not in done)
    while batch := list(itertools.islice(todo, size)):
        yield batch


def _stream(campaign, done, path: Path, columns, args, run_rows) -> None:
    """Run the campaign's missing runs on Dask in batches (:func:`batch_size`), appending each row as its
    batch finishes; at most a window of WINDOW_PER_WORKER tasks per worker thread is submitted at a time
    (any --runs in bounded memory)."""
    from dask.distributed import as_completed

    client, cluster = _client(args)
    finished, bar = False, None
    try:
        bar = _bar(campaign.runs, len(done))
        _preload_figures()  # after Dask's and tqdm's imports: the two threads never import at once
        shared = client.scatter(campaign, broadcast=True)
        threads = sum(client.nthreads().values()) or (args.workers or 1)
        todo = _batches(campaign.runs, done, batch_size(campaign.runs - len(done), threads))
        window = [client.submit(run_rows, shared, ks, pure=False) for ks in itertools.islice(todo, WINDOW_PER_WORKER
                                                                                             * threads)]
        queue = as_completed(window)
        del window
        with path.open("a") as fh:
            for future in queue:
                rows = future.result()
                future.release()
                ks = next(todo, None)
                if ks is not None:
                    queue.add(client.submit(run_rows, shared, ks, pure=False))
                for row in rows:
                    try:
                        fh.write(_line(row, columns))  # one whole line per write: an interrupt tears nothing
                        fh.flush()
                    except OSError as exc:  # e.g. a full disk: name the file
                        raise OSError(exc.errno, exc.strerror, str(path)) from None
                    done[row["run"]] = row
                bar.update(len(rows))
        finished = True
    finally:
        if bar is not None:
            bar.close()
        if finished:
            _close(client, cluster)
        else:  # Ctrl-C, SIGTERM or a failure: the rows so far are in the file; stop quietly
            _teardown(client, cluster)


def _summary(campaign, rows) -> dict:
    from ..app.campaign import metric_columns, statistics, unstable_truths

    failed = [{"run": r["run"], "error": r["error"]} for r in rows if r["status"] != "ok"]
    return {"scenario": campaign.fingerprint()["scenario"], "dispersions": campaign.scenario.dispersions.to_dict(),
            "seed": campaign.seed, "runs": campaign.runs,
            "counts": {"ok": len(rows) - len(failed), "failed": len(failed)},
            "unstable_truth": unstable_truths(rows, campaign.scenario.requirements),
            "metrics": statistics(rows, metric_columns(campaign.scenario)), "failures": failed}


def _print(stats: dict, out: Path, figures, report: bool, extra: tuple[str, ...] = ()) -> None:
    from ..app.campaign import MAIN_METRICS

    counts = stats["counts"]
    print(f"{stats['runs']} runs (seed {stats['seed']}): {counts['ok']} ok, {counts['failed']} failed")
    bad = stats["unstable_truth"]
    if bad["runs"]:
        print(f"warning: {bad['runs']} runs have an unstable truth loop (max |z| up to "
              f"{bad['max_spectral_radius']:.6g}; "
              f"{bad['passing_series']} of them within every bound over the run): each fails every requirement",
              file=sys.stderr)
    print(f"{'metric':<28} {'mean':>11} {'p50':>11} {'p95':>11} {'p99':>11} {'max':>11}")
    for name in MAIN_METRICS + tuple(m for m in extra if m not in MAIN_METRICS):
        s = stats["metrics"].get(name, {})
        if s.get("count"):
            print(f"{name:<28} " + " ".join(f"{s[k]:>11.4g}" for k in ("mean", "p50", "p95", "p99", "max")))
    for name, v in stats["verification"].items():
        print(f"requirement {name}: {v['passed']} of {v['runs']} pass ({100 * v['fraction']:.1f} %), "
              f"{100 * v['confidence']:g} % lower bound {100 * v['lower_bound']:.2f} %; "
              f"{100 * v['reliability']:g} % needs {v['runs_needed']} zero-failure runs")
    written = [out / ROWS, out / "campaign.json"] + ([out / VERIFICATION] if report else [])
    print("wrote " + ", ".join(str(p) for p in written) + ", " + ", ".join(Path(f).name for f in figures))


def _jitter_metrics(campaign) -> tuple[str, ...]:
    """The jitter metrics the summary prints beside the main ones: where an imbalanced wheel's speed is dispersed."""
    from ..app.campaign import JITTER_METRICS, imbalanced_speed_columns

    return JITTER_METRICS if imbalanced_speed_columns(campaign.scenario) else ()


def _print_jitter_peak(campaign, rows: list[dict]) -> None:
    """Where an imbalanced wheel's speed is dispersed: the run of the largest RPE, its wheel speed and harmonic
    |Omega| / 2 pi, and the nominal truth model's modes within the band of harmonics flown (the modes
    ``wheel_speed.png`` marks)."""
    from ..app.campaign import imbalanced_speed_columns, mode_frequencies

    ok = [r for r in rows if r["status"] == "ok" and r.get("rpe_deg") is not None]
    for col in imbalanced_speed_columns(campaign.scenario):
        speeds = [abs(float(r[col])) for r in ok if r.get(col) is not None]
        if len(set(speeds)) < 2:
            continue
        peak = max(ok, key=lambda r: float(r["rpe_deg"]))
        lo, hi = min(speeds) / 60.0, max(speeds) / 60.0
        modes, labels = mode_frequencies(campaign.scenario)
        inside = [f"{label} {hz:.4g} Hz" for hz, label in zip(modes, labels, strict=True) if lo <= hz <= hi]
        print(f"jitter peak: rpe_deg {float(peak['rpe_deg']):.4g} deg at run {peak['run']}, {col} = "
              f"{float(peak[col]):.4g} rpm (harmonic {abs(float(peak[col])) / 60.0:.4g} Hz); harmonics flown "
              f"{lo:.4g}-{hi:.4g} Hz, the model's modes there: {', '.join(inside) or 'none'}")


def _fmt(value) -> str:
    if value is None or value == "":
        return "-"
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def verification_report(campaign, rows: list[dict], stats: dict, source: str) -> str:
    """``verification.md``: per requirement the pass count and fraction, its one-sided
    Clopper–Pearson lower bound, the zero-failure runs the reliability needs, and the worst runs
    with their draws (each reproducible with ``--run K``)."""
    sc = campaign.scenario
    reqs = {r.name: r for r in sc.requirements.items}
    conf = next(iter(stats.values()))["confidence"]
    rel = next(iter(stats.values()))["reliability"]
    from ..app.campaign import TRUTH_RADIUS, unstable, unstable_truths

    lines = [f"# Verification: {sc.name}", "",
             f"{campaign.runs} runs, seed {campaign.seed}; dispersed: {', '.join(sc.dispersions.keys) or 'nothing'}. "
             "A run that failed to run counts as not passing; so does a run whose truth loop is unstable "
             f"({TRUTH_RADIUS} >= 1: the flown loop linearised grows, whatever its time series show).", ""]
    bad = unstable_truths(rows, sc.requirements)
    columns = sc.dispersions.columns
    lines += [f"## Unstable truth: {bad['runs']} of {len(rows)} runs", ""]
    if bad["runs"]:
        by_run = {row["run"]: row for row in rows}
        lines += [f"{bad['passing_series']} of them are within every requirement's bound over the run (the growth is "
                  "too slow to show in it); each fails every requirement with the reason `unstable`.", "",
                  f"| run | {TRUTH_RADIUS} | within every bound | " + " | ".join(columns) + " |",
                  "|---" * (3 + len(columns)) + "|"]
        lines += [f"| {x['run']} | {x[TRUTH_RADIUS]:.6g} | {'yes' if x['passing_series'] else 'no'} | "
                  + " | ".join(_fmt(by_run[x["run"]].get(c)) for c in columns) + " |" for x in bad["list"]]
        lines.append("")
    lines += [f"Lower bound: one-sided Clopper–Pearson at {100 * conf:g} % confidence. Runs needed: zero-failure runs "
              f"that demonstrate {100 * rel:g} % reliability at that confidence, n = ln(1 - C) / ln R.", "",
              "| requirement | metric | bound | passed | unstable | runs | fraction | lower bound | demonstrated | "
              "runs needed |", "|---|---|---|---|---|---|---|---|---|---|"]
    for name, v in stats.items():
        r = reqs[name]
        window = f", from {r.after_maneuver_s:g} s after the maneuver" if r.after_maneuver_s is not None else ""
        lines.append(f"| {name} | {r.metric}{window} | {r.kind} {r.bound:g} | {v['passed']} | {v['unstable']} | "
                     f"{v['runs']} | {100 * v['fraction']:.2f} % | {100 * v['lower_bound']:.2f} % | "
                     f"{'yes' if v['demonstrated'] else 'no'} | {v['runs_needed']} |")
    for name in stats:
        r = reqs[name]

        def badness(row, r=r, name=name):  # (unstable truth or not run first, then by the value's excess)
            value = row.get(f"req_{name}")
            if row["status"] != "ok" or value is None:
                return (1, float("inf"))
            return (int(unstable(row)), value - r.bound if r.kind == "max" else r.bound - value)

        worst = sorted(rows, key=lambda row: (-badness(row)[0], -badness(row)[1], row["run"]))[:WORST]
        lines += ["", f"## Worst runs: {name} ({r.metric}, {r.kind} {r.bound:g})", "",
                  "| run | value | pass | " + " | ".join(columns) + " |", "|---" * (3 + len(columns)) + "|"]
        for row in worst:
            status = "failed to run" if row["status"] != "ok" else "no (unstable truth)" if unstable(row) else (
                "yes" if row.get(f"pass_{name}") == 1 else "no")
            lines.append(f"| {row['run']} | {_fmt(row.get(f'req_{name}'))} | {status} | "
                         + " | ".join(_fmt(row.get(c)) for c in columns) + " |")
        k = worst[0]["run"] if worst else 0
        lines += ["", f"Reproduce run {k}: `flexsat campaign {source} --runs {campaign.runs} --seed {campaign.seed} "
                  f"--run {k} --out run{k}`"]
    return "\n".join(lines) + "\n"


def register(sub, usage_error, write_run) -> None:
    from .outputs import output_folder

    p = sub.add_parser("campaign", help="Monte Carlo over the scenario's [dispersions], on Dask")
    p.add_argument("scenario", help="scenario TOML file with a [dispersions] section")
    p.add_argument("--runs", type=int, required=True, help="N runs")
    p.add_argument("--seed", type=int, default=0, help="S: run k draws from SeedSequence(S).spawn(N)[k] (0)")
    p.add_argument("--out", required=True, type=output_folder, help="folder for runs.csv, campaign.json and figures "
                   "(or, with --run, for the run's summary.json and timeseries.npz)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, default=None, help="local Dask worker processes (the cores)")
    g.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run on an existing Dask cluster")
    p.add_argument("--run", type=int, default=None, metavar="K", help="re-run run K alone")
    p.add_argument("--overwrite", action="store_true", help="replace a campaign of another scenario or seed")
    p.add_argument("--confidence", type=float, default=0.95, help="confidence C of the pass-fraction lower bound "
                   "and of the runs needed (0.95)")
    p.add_argument("--reliability", type=float, default=0.99, help="reliability R the runs needed demonstrate (0.99)")
    p.set_defaults(func=lambda a: _check(a, usage_error) or _cmd_campaign(a, usage_error, write_run))


def _check(args, usage_error) -> None:
    """The options alone and together, before the scenario is read or anything is started."""
    def refuse(text: str) -> None:
        raise usage_error(f"flexsat campaign: error: {text}")

    if not 1 <= args.runs <= MAX_RUNS:
        refuse(f"--runs={args.runs}: must be in 1..{MAX_RUNS}")
    if args.seed < 0:
        refuse(f"--seed={args.seed}: must be >= 0")
    for name in ("confidence", "reliability"):
        value = getattr(args, name)
        if not 0.0 < value < 1.0:
            refuse(f"--{name}={value!r}: must be in (0, 1), e.g. 0.95")
    if args.confidence < 0.5:
        print(f"warning: --confidence={args.confidence!r}: a lower bound at under 50 % confidence lies above the true "
              "pass probability in more than half of the campaigns (its runs needed: at least 1); 0.9 to 0.99 is usual",
              file=sys.stderr)
    if args.workers is not None and not 1 <= args.workers <= max_workers():
        refuse(f"--workers={args.workers}: must be in 1..{max_workers()} (four per core)")
    if args.scheduler is not None and not (_SCHEDULER.fullmatch(args.scheduler)
                                           and 1 <= int(args.scheduler.rsplit(":", 1)[1]) <= 65535):
        refuse(f"--scheduler={args.scheduler!r}: give a Dask scheduler address, tcp://HOST:PORT")
    if args.run is not None:
        given = [o for o, v in (("--workers", args.workers), ("--scheduler", args.scheduler),
                                ("--overwrite", args.overwrite or None)) if v is not None]
        if given:
            refuse(f"--run {args.run} runs in this process and writes its own folder: {', '.join(given)} would "
                   "have no effect; drop it")


_SCHEDULER = re.compile(r"(tcp|tls)://[A-Za-z0-9.\-]+:\d{1,5}|(tcp|tls)://\[[0-9A-Fa-f:.]+\]:\d{1,5}")
