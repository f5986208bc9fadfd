"""The web replay in a real browser: ``flexsat replay --web`` served, opened in headless Chromium.

Driven by Playwright with the system's Chromium (Debian's ``chromium``; ``.ci/run`` installs it),
skipped with the reason where either is missing. The page is the rerun web viewer (a WebAssembly
canvas); the test asks the viewer itself, through the handle its page exposes
(``window._handle``), whether it panicked and which blueprint it shows, and reads that blueprint
back with ``rerun.chunk.RrdReader``. With ``FLEXSAT_UPDATE_DOCS=1`` the screenshot is also saved as
``docs/replay_web.png`` for the README.
"""

import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flexsat.cli.main import main

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
playwright = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install playwright)")
pytestmark = [pytest.mark.skipif(CHROMIUM is None, reason="no system Chromium (Debian: apt-get install chromium)"),
              pytest.mark.slow]
rerun_chunk = pytest.importorskip("rerun.chunk")

ROOT = Path(__file__).resolve().parents[1]
#: Chromium on this closed, GPU-less machine: no sandbox (root), no background network, SwiftShader.
FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
         "--disable-component-update", "--disable-sync"]
EXPECTED_VIEWS = {"Pointing error (deg)", "Torque (N m)", "Tip deflection (mm)", "Body rates (deg/s)",
                  "Modal energy (J)", "Attitude and reference (deg)", "Controller (ms; 1 = active)",
                  "System momentum (N m s)"}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _listening(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def _view_names(blueprint: bytes, tmp_path: Path) -> set[str]:
    path = tmp_path / "active.rbl"
    path.write_bytes(blueprint)
    reader = rerun_chunk.RrdReader(str(path))
    names = set()
    for store in reader.blueprints():
        for chunk in reader.stream(store=store).to_chunks():
            table = chunk.to_record_batch()
            if "ViewBlueprint:display_name" in table.schema.names:
                names.update(v[0] for v in table.column("ViewBlueprint:display_name").to_pylist() if v)
    return names


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    out = tmp_path_factory.mktemp("web")
    rrd = out / "mpc.rrd"
    assert main(["simulate", str(ROOT / "scenarios" / "slew_y_mpc.toml"), "--method", "linear", "--out",
                 str(out / "run"), "--rerun", str(rrd)]) == 0
    web, grpc = _free_port(), _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "flexsat", "replay", str(rrd), "--web", "--port", str(web),
                             "--grpc-port", str(grpc)], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    line = proc.stdout.readline()
    url = re.search(r"open (\S+)", line)
    assert url is not None, line
    deadline = time.monotonic() + 30
    while not (_listening(web) and _listening(grpc)) and time.monotonic() < deadline:
        time.sleep(0.2)
    yield url.group(1), web, grpc, proc, out
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=20)


def test_replay_web_prints_a_local_webgl_url(served):
    url, web, grpc, proc, _ = served
    assert url == (f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}%2Fproxy&renderer=webgl")
    assert proc.poll() is None and _listening(web) and _listening(grpc)


def test_viewer_opens_without_crashing_and_shows_the_blueprint(served, tmp_path):
    url, _, _, _, _ = served
    with playwright.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        try:
            page = browser.new_page(viewport={"width": 1600, "height": 900})
            errors = []
            page.on("pageerror", lambda exc: errors.append(str(exc)))
            page.goto(url)
            page.wait_for_function("window._handle !== undefined", timeout=90_000)
            names: set[str] = set()
            deadline = time.monotonic() + 90
            while not EXPECTED_VIEWS <= names and time.monotonic() < deadline:
                time.sleep(1.0)
                blueprint = page.evaluate("() => { try { const b = window._handle.save_blueprint(); "
                                          "return b ? Array.from(b) : null; } catch (e) { return null; } }")
                if blueprint:
                    names = _view_names(bytes(blueprint), tmp_path)
            assert EXPECTED_VIEWS <= names, f"the viewer shows {sorted(names)}"
            assert any(n.startswith("Hub and panels (deflection x") for n in names)
            time.sleep(5.0)  # let the software rasteriser draw the plots
            assert page.evaluate("window._handle.has_panicked()") is False
            assert page.locator("#the_canvas_id").is_visible()
            assert not errors, errors
            shot = page.screenshot(path=str(tmp_path / "replay_web.png"))
            assert len(shot) > 20_000  # a drawn page, not a blank one
            if os.environ.get("FLEXSAT_UPDATE_DOCS") == "1":
                (ROOT / "docs" / "replay_web.png").write_bytes(shot)
        finally:
            browser.close()


def test_stopping_replay_stops_the_viewer(served):
    """SIGTERM to flexsat ends the viewer too: its ports close (no orphan servers)."""
    _, web, grpc, proc, _ = served
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=20) == 130
    deadline = time.monotonic() + 10
    while (_listening(web) or _listening(grpc)) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not _listening(web) and not _listening(grpc)
