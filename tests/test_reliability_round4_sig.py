"""Issue 34, round 4 (slice "sig"): a Ctrl-C at any instant of a command is one line and status 130; an
unusable --scheduler is one line; replay without a reachable display is one line; Spacecraft.from_parameters
names a bad ``params``.

The signal tests wait on events (a line the process prints, a row count reached, a hook that blocks until the
signal), never on wall time; where they sweep instants, every outcome must be a normal finish or the one line
and 130, whatever the machine's speed."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from flexsat.cli.main import main

ROOT = Path(__file__).resolve().parent.parent
#: A command that takes the console's imports and a short solve (~0.5 s).
MODES = ["modes", "--count", "2", "--mt", "4", "--nt", "2"]
LINE = "flexsat: interrupted\n"


def _as_from_a_terminal() -> None:  # pragma: no cover - runs in the child before exec
    """SIGINT at its default (a background job's inherited SIG_IGN undone), nothing blocked."""
    signal.pthread_sigmask(signal.SIG_SETMASK, [])
    signal.signal(signal.SIGINT, signal.SIG_DFL)


#: An import hook that writes the line "started" on stdout when the command begins to import numpy: inside
#: console(), so that no line of the test's program runs after it (a marker written by the program just before
#: console() let a Ctrl-C sent at once land on the program's own next line when the machine was busy).
MARKER = """
class Marker:
    def find_spec(self, name, path=None, target=None):
        if name == "numpy":
            sys.meta_path.remove(self)
            os.write(1, b"started\\n")
        return None
sys.meta_path.insert(0, Marker())
"""


def _console(prelude: str = "", marker: bool = False) -> str:
    """A ``python -c`` program that is the console script (``from flexsat.cli import console; console()``), with
    ``prelude`` run first and, with ``marker``, the line "started" on stdout as the command begins to import
    numpy (:data:`MARKER`)."""
    return (f"import os, signal, sys\n{prelude}\n{MARKER if marker else ''}\nfrom flexsat.cli import console\n"
            "sys.argv[0] = 'flexsat'\nconsole()\n")


def _run(code: str, *args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=timeout,
                          cwd=ROOT, preexec_fn=_as_from_a_terminal)


def _finished_or_interrupted(returncode: int, out: str, err: str) -> str:
    """The outcome of a command sent a Ctrl-C: "finished" (status 0, its table, nothing on stderr) or
    "interrupted" (the one line, status 130); anything else fails."""
    if returncode == 0 and err == "":
        assert "global modes" in out, out
        return "finished"
    assert returncode == 130 and err == LINE, (returncode, err[-2000:])
    return "interrupted"


# ------------------------------------------------------------------ 1. Ctrl-C at any instant


def test_a_ctrl_c_during_the_imports_is_one_line_and_130():
    """A SIGINT raised while numpy is being imported (from an import hook: an event, not a time) ended the
    command with a KeyboardInterrupt traceback from inside the import (7 of 10 Ctrl-Cs in the first 0.35 s)."""
    hook = """
class Hook:
    def find_spec(self, name, path=None, target=None):
        if name == "numpy":
            signal.raise_signal(signal.SIGINT)
        return None
sys.meta_path.insert(0, Hook())
"""
    proc = _run(_console(hook), *MODES)
    assert (proc.returncode, proc.stderr, proc.stdout) == (130, LINE, "")


def test_a_ctrl_c_just_after_the_command_returned_is_one_line_and_130():
    """A SIGINT landing after the command's last line, before the exit ignores it (once in 45 after a campaign's
    last row), raised its KeyboardInterrupt out of the console script: a traceback and death by the signal."""
    hook = """
import flexsat.cli.main as command
real = command.main
def main(*args, **kwargs):
    status = real(*args, **kwargs)
    signal.raise_signal(signal.SIGINT)
    return status
command.main = main
"""
    proc = _run(_console(hook), *MODES)
    assert (proc.returncode, proc.stderr) == (130, LINE)
    assert "global modes" in proc.stdout  # the command's own output is all there


def test_a_ctrl_c_at_any_instant_of_a_command_is_a_normal_finish_or_one_line_and_130():
    """SIGINT at a sweep of instants after the command has begun to import numpy (the event: the line "started"
    read from its stdout), through the imports of numpy and scipy, the solve and the exit: each run either
    finishes normally or prints the one line with status 130 (the sweep's delays decide only which)."""
    outcomes = []
    for delay in (0.0, 0.0005, 0.001, 0.002, 0.004, 0.008, 0.015, 0.03, 0.05, 0.08, 0.12, 0.17, 0.23, 0.3, 0.4,
                  0.55, 0.75, 1.0):
        proc = subprocess.Popen([sys.executable, "-c", _console(marker=True), *MODES], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, cwd=ROOT, preexec_fn=_as_from_a_terminal)
        assert proc.stdout.readline() == "started\n"
        time.sleep(delay)  # only which outcome: both are checked
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=120)
        outcomes.append(_finished_or_interrupted(proc.returncode, out, err))
    assert outcomes[0] == "interrupted"  # at once: inside the imports, whatever the machine


def test_a_command_started_with_sigint_ignored_keeps_it_ignored():
    """A command started with SIGINT ignored (``nohup``, a background job) is not made interruptible by the
    console's early handler: a SIGINT during its imports (of numpy: the line "started") changes nothing."""
    def ignored():  # pragma: no cover - runs in the child before exec
        signal.pthread_sigmask(signal.SIG_SETMASK, [])
        signal.signal(signal.SIGINT, signal.SIG_IGN)

    proc = subprocess.Popen([sys.executable, "-c", _console(marker=True), *MODES], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=ROOT, preexec_fn=ignored)
    assert proc.stdout.readline() == "started\n"
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert (proc.returncode, err) == (0, "") and "global modes" in out


CAMPAIGN = """name = "mc"
[model]
mt = 4
nt = 2
modes = 2
[simulation]
t_final = 2.0
method = "linear"
[dispersions]
"maneuver.angle_deg" = { dist = "uniform", low = 8.0, high = 12.0 }
"""


@pytest.mark.slow  # Dask clusters
@pytest.mark.parametrize("delay", [0.0, 0.002, 0.01, 0.03, 0.1, 0.3])
def test_a_ctrl_c_just_after_a_campaigns_last_row_is_a_normal_finish_or_one_line_and_130(tmp_path, delay):
    """SIGINT to the process group (as a terminal sends it) at instants after the campaign's last row is written
    (the event: every row in runs.csv): a complete campaign and status 0, or the one line and 130, and no process
    of the group left."""
    path = tmp_path / "mc.toml"
    path.write_text(CAMPAIGN)
    out = tmp_path / "c"
    runs = 4
    proc = subprocess.Popen([sys.executable, "-m", "flexsat", "campaign", str(path), "--runs", str(runs),
                             "--workers", "1", "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, cwd=ROOT, start_new_session=True, preexec_fn=_as_from_a_terminal)
    rows = out / "runs.csv"
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and proc.poll() is None and (
            not rows.exists() or rows.read_text().count("\n") < runs + 1):
        time.sleep(0.001)  # polling for the event: the last row
    time.sleep(delay)
    try:
        os.killpg(proc.pid, signal.SIGINT)
    except ProcessLookupError:  # finished and reaped already
        pass
    stdout, err = proc.communicate(timeout=120)
    if proc.returncode == 0:
        assert err == "" and (out / "campaign.json").exists(), err
    else:
        assert (proc.returncode, err) == (130, LINE)
    assert rows.read_text().count("\n") == runs + 1  # the rows are whole either way
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.05)
    with pytest.raises(ProcessLookupError):
        os.killpg(proc.pid, 0)


# ------------------------------------------------------------------ 2. --scheduler


@pytest.fixture()
def campaign_file(tmp_path):
    path = tmp_path / "mc.toml"
    path.write_text(CAMPAIGN)
    return path


def _one_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


def test_a_tls_scheduler_without_dasks_tls_configuration_is_refused_in_one_line(campaign_file, tmp_path, capsys):
    """``--scheduler tls://...`` without certificates in Dask's configuration was Dask's TypeError traceback."""
    pytest.importorskip("dask.distributed")
    assert main(["campaign", str(campaign_file), "--runs", "2", "--scheduler", "tls://127.0.0.1:8786",
                 "--out", str(tmp_path / "o")]) == 2
    err = _one_line(capsys)
    assert "--scheduler tls://127.0.0.1:8786" in err and "distributed.comm.tls" in err and "tcp://HOST:PORT" in err


class _Server:
    """A TCP server on 127.0.0.1 that is no Dask scheduler: it answers each connection with ``reply`` (an HTTP
    proxy's), or says nothing and keeps it open (``reply=None``)."""

    def __init__(self, reply: bytes | None) -> None:
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(8)
        self.port = self.sock.getsockname()[1]
        self.reply, self.conns = reply, []
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            self.conns.append(conn)
            if self.reply is not None:
                conn.sendall(self.reply)
                conn.close()

    def close(self) -> None:
        self.sock.close()
        for conn in self.conns:
            conn.close()


@pytest.mark.parametrize("reply", [b"HTTP/1.1 400 Bad Request\r\nconnection: close\r\n\r\n", None],
                         ids=["http-reply", "silent"])
def test_a_scheduler_address_where_no_dask_scheduler_answers_is_one_line(campaign_file, tmp_path, capsys, reply):
    """A server that is not Dask's: its reply read as a message length (a numpy MemoryError traceback, "3.07 EiB"),
    or its silence (Dask's handshake waits for ever: the command hung)."""
    pytest.importorskip("dask.distributed")
    from flexsat.cli.campaign import SCHEDULER_TIMEOUT_S

    server = _Server(reply)
    try:
        start = time.monotonic()
        assert main(["campaign", str(campaign_file), "--runs", "2", "--scheduler", f"tcp://127.0.0.1:{server.port}",
                     "--out", str(tmp_path / "o")]) == 2
        assert time.monotonic() - start < 10 * SCHEDULER_TIMEOUT_S
    finally:
        server.close()
    err = _one_line(capsys)
    assert f"--scheduler tcp://127.0.0.1:{server.port}: no Dask scheduler answered" in err


def test_a_scheduler_port_that_refuses_is_one_line(campaign_file, tmp_path, capsys):
    pytest.importorskip("dask.distributed")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # closed again: nothing listens there
    assert main(["campaign", str(campaign_file), "--runs", "2", "--scheduler", f"tcp://127.0.0.1:{port}",
                 "--out", str(tmp_path / "o")]) == 2
    assert "no Dask scheduler answered" in _one_line(capsys)


# ------------------------------------------------------------------ 4. replay without a display


@pytest.fixture()
def recording(tmp_path):
    path = tmp_path / "m.rrd"
    assert main([*MODES, "--rerun", str(path)]) == 0
    return path


def test_replay_with_a_display_no_server_answers_is_one_line_exit_2(recording, capsys, monkeypatch, tmp_path):
    """DISPLAY set to a display no X server holds (and a WAYLAND_DISPLAY no compositor holds): the viewer
    printed four lines (its logs, then winit's "Failed to open connection to X server") and exit 1."""
    monkeypatch.setenv("DISPLAY", ":9999")
    monkeypatch.setenv("WAYLAND_DISPLAY", "wayland-none")
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path))
    capsys.readouterr()
    assert main(["replay", str(recording)]) == 2
    err = _one_line(capsys)
    assert "DISPLAY=:9999" in err and "--web" in err and "set DISPLAY" in err


def test_display_problem_finds_a_display_that_answers(tmp_path):
    """simulate.display_problem: None when the X11 socket (local or TCP), or the Wayland socket, accepts."""
    from flexsat.cli.simulate import display_problem

    assert "unset" in display_problem({})
    wayland = tmp_path / "wayland-1"
    with socket.socket(socket.AF_UNIX) as server:
        server.bind(str(wayland))
        server.listen(1)
        assert display_problem({"WAYLAND_DISPLAY": "wayland-1", "XDG_RUNTIME_DIR": str(tmp_path)}) is None
        assert display_problem({"WAYLAND_DISPLAY": str(wayland)}) is None
    assert display_problem({"WAYLAND_DISPLAY": str(wayland)}) == f"WAYLAND_DISPLAY={wayland}: no display server answers"
    with socket.socket() as server:  # an X server on TCP port 6000 + N
        for number in range(100, 200):
            try:
                server.bind(("127.0.0.1", 6000 + number))
                break
            except OSError:
                continue
        server.listen(1)
        assert display_problem({"DISPLAY": f"127.0.0.1:{number}.0"}) is None
    assert "no display server answers" in display_problem({"DISPLAY": f"127.0.0.1:{number}"})
    assert "no display server answers" in display_problem({"DISPLAY": "not a display"})


# ------------------------------------------------------------------ 5. Spacecraft.from_parameters


@pytest.mark.parametrize("params", [None, 3.0, "panel_length", [("panel_length", 2.0)]])
def test_spacecraft_from_parameters_names_a_params_that_is_no_mapping(params):
    """Spacecraft.from_parameters(None) was "'NoneType' object is not iterable"; now a ParameterError (a
    ValueError) naming params, its value and what is allowed, as Spacecraft(hub=None) does."""
    from flexsat import ParameterError, Spacecraft

    with pytest.raises(ParameterError) as info:
        Spacecraft.from_parameters(params)
    text = str(info.value)
    assert text.startswith(f"params = {params!r}: must be a mapping") and "panel_length" in text
    assert type(params).__name__ in text
