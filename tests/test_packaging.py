"""The package as a user installs it (issue: a fresh install that works today and next year): the
controllers under flexsat's own name, shipped scenarios found by name, a real wheel run from outside
the checkout."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
HOSTILE = "raise ImportError('a user module called controllers was imported instead of flexsat.controllers')\n"


def _hostile_folder(path: Path) -> Path:
    """A working folder like a GNC engineer's: their own controllers.py and controllers/ package."""
    path.mkdir(parents=True, exist_ok=True)
    (path / "controllers.py").write_text(HOSTILE)
    (path / "controllers").mkdir(exist_ok=True)
    (path / "controllers" / "__init__.py").write_text(HOSTILE)
    return path


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env["MPLBACKEND"] = "Agg"
    return env


def test_a_users_own_controllers_module_does_not_shadow_flexsats(tmp_path):
    work = _hostile_folder(tmp_path / "work")
    code = ("import sys; sys.path.insert(0, ''); from flexsat.cli.main import main; "
            "raise SystemExit(main(['simulate', 'slew_y_lqr', '--t-final', '3', '--method', 'linear', "
            "'--out', 'out']))")
    proc = subprocess.run([sys.executable, "-c", code], cwd=work, env=_env(), capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert json.loads((work / "out" / "summary.json").read_text())["scenario"]["name"] == "slew_y_lqr"
    # the hostile module really is first on the path: importing it by its bare name fails
    proc = subprocess.run([sys.executable, "-c", "import controllers"], cwd=work, env=_env(),
                          capture_output=True, text=True)
    assert proc.returncode != 0 and "flexsat.controllers" in proc.stderr


def test_controllers_import_as_flexsat_controllers():
    import flexsat.controllers.lqr
    import flexsat.controllers.pd

    assert Path(flexsat.controllers.lqr.__file__).parent == ROOT / "controllers"
    assert flexsat.controllers.pd.RigidPD.__module__ == "flexsat.controllers.pd"


def test_shipped_scenarios_are_listed_with_their_descriptions(capsys):
    from flexsat.app.scenario import load_scenario, shipped_scenarios
    from flexsat.cli.main import main

    shipped = shipped_scenarios()
    assert set(shipped) == {p.stem for p in (ROOT / "scenarios").glob("*.toml")}
    assert main(["scenarios", "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert [e["name"] for e in listed] == sorted(shipped)
    for entry in listed:
        assert entry["description"] == load_scenario(entry["file"]).description != ""
    assert main(["scenarios"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == len(shipped) and lines[0].split()[0] == sorted(shipped)[0]


def test_a_shipped_scenario_loads_by_name_and_a_local_file_wins(tmp_path, monkeypatch):
    from flexsat.app.scenario import ScenarioError, load_scenario

    assert load_scenario("slew_y_wheels").actuators.type == "reaction_wheels"
    assert load_scenario("slew_y_wheels.toml").name == "slew_y_wheels"
    monkeypatch.chdir(tmp_path)
    (tmp_path / "slew_y_wheels.toml").write_text('name = "mine"\n')
    assert load_scenario("slew_y_wheels.toml").name == "mine"
    with pytest.raises(ScenarioError, match="no_such_scenario"):
        load_scenario("no_such_scenario")


@pytest.mark.slow
def test_the_wheel_installs_and_runs_outside_the_checkout(tmp_path):
    """``python -m build --wheel``, installed (not editable) into a fresh venv whose dependencies are
    this environment's, run from a folder outside the checkout that holds a hostile controllers.py."""
    dist = tmp_path / "dist"
    subprocess.run([sys.executable, "-m", "build", "--wheel", "--outdir", str(dist), str(ROOT)], check=True,
                   capture_output=True, env=_env())
    (wheel,) = dist.glob("flexsat-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert "flexsat/controllers/lqr.py" in names and "flexsat/scenarios/slew_y_wheels.toml" in names
    assert not any(n.startswith(("controllers/", "scenarios/", "tests/")) for n in names)

    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    site = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               check=True, capture_output=True, text=True).stdout.strip())
    deps = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    (site / "_flexsat_test_deps.pth").write_text("\n".join(sorted(deps)) + "\n")  # numpy, scipy, ... already here
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "--quiet", "--no-deps",
                    str(wheel)], check=True, capture_output=True, env=_env())

    work = _hostile_folder(tmp_path / "work")
    flexsat = str(venv / "bin" / "flexsat")

    def run(*args: str) -> str:
        proc = subprocess.run([flexsat, *args], cwd=work, env=_env(), capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, f"flexsat {' '.join(args)}: {proc.stderr}"
        return proc.stdout

    where = subprocess.run([str(python), "-c", "import flexsat, flexsat.controllers as c; print(flexsat.__file__, "
                            "c.__file__)"], cwd=work, env=_env(), capture_output=True, text=True, check=True)
    assert all(Path(p).is_relative_to(venv) for p in where.stdout.split())
    assert "0.36324" in run("modes")
    assert "default: lqr" in run("simulate", "--out", "default-out")
    assert "slew_y_wheels" in run("scenarios")
    assert "slew_y_wheels: lqr" in run("simulate", "slew_y_wheels", "--out", "wheels-out")
    assert json.loads((work / "wheels-out" / "summary.json").read_text())["metrics"]["peak_wheel_speed_fraction"] > 0
    run("modes", "--count", "3", "--rerun", "m.rrd")
    assert (work / "m.rrd").read_bytes()[:4] == b"RRF2"


def test_the_console_command_sets_the_collectors_thresholds_before_its_imports():
    """flexsat.cli.script (the console command and python -m flexsat) sets GC_THRESHOLDS before it imports numpy
    and the rest of the command; importing flexsat.cli changes nothing (a library user keeps Python's)."""
    code = """
import builtins, gc, sys
default = gc.get_threshold()
import flexsat.cli as cli
assert gc.get_threshold() == default and "numpy" not in sys.modules
seen, real = {}, builtins.__import__
def spy(name, *args, **kwargs):
    if name.startswith("numpy"):
        seen.setdefault("numpy", gc.get_threshold())
    return real(name, *args, **kwargs)
builtins.__import__ = spy
sys.argv = ["flexsat", "--help"]
try:
    cli.script()
except SystemExit:
    pass
print(seen["numpy"] == cli.GC_THRESHOLDS != default)
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=_env(), timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "True"


def test_the_console_command_exits_with_its_status_after_every_exit_handler(tmp_path):
    """flexsat.cli.console (the console command, python -m flexsat) ends the process with the command's status
    (flexsat.cli._Exit) once the exit handlers registered after it (the command's imports': Dask's,
    multiprocessing's, logging's) have run, its output flushed; a reader that went away is not an error
    (status 0, as main() says for a broken pipe); with a handler registered before it (coverage run) and for
    a program calling script(), Python's own exit."""
    marker = tmp_path / "handler-ran"
    code = """
import atexit, sys
import flexsat.cli as cli
import flexsat.cli.main as main
def command():
    atexit.register(lambda: open(sys.argv[1], "a").write("late "))
    print("out " * 5000)  # more than a pipe's buffer holds unread
    sys.exit(3)
main.script = command
if sys.argv[2] == "early":
    atexit.register(lambda: open(sys.argv[1], "a").write("early "))
if sys.argv[2] == "program":
    try:
        cli.script()
    except SystemExit:
        pass
    sys.exit(5)
cli.console()
"""
    for case, status, ran in (("plain", 3, "late "), ("early", 3, "late early "), ("program", 5, "late ")):
        marker.unlink(missing_ok=True)
        proc = subprocess.run([sys.executable, "-c", code, str(marker), case], capture_output=True, text=True,
                              env=_env(), timeout=120)
        assert proc.returncode == status, (case, proc.stderr)
        assert proc.stdout.strip() == ("out " * 5000).strip() and proc.stderr == "", case
        assert marker.read_text() == ran, case
    # `flexsat modes | head -c 0`: the reader goes away before the output is flushed
    head = subprocess.Popen([sys.executable, "-m", "flexsat", "modes"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env=_env())
    head.stdout.close()
    assert head.wait(timeout=120) == 0
    assert head.stderr.read() == b""
