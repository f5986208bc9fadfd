"""What a user gets: `flexsat simulate` timed through the command line on a fresh cache, as JSON.

Each case runs the CLI as a user does (a new process, the shipped scenario, outputs written), with
``XDG_CACHE_HOME`` pointing at an empty folder, so the first run pays every compile:

* ``cold_s``: the first 15 s run on the empty cache (compiles included);
* ``first_long_s``: the first 3615 s run after it (it compiles what a long run repays, "auto");
* ``fixed_s``: a 15 s run on the warm cache (start-up, design, checks, outputs: the fixed cost);
* ``times_real_time``: (T_long - T_short) / (wall_long - wall_short) on the warm cache, with
  T_long = 3615 s (the stepping, not the noise of the fixed cost, dominates) and T_short = 15 s, so the
  fixed cost cancels and what is left is the stepping;
* ``breakdown``: one more warm 15 s run with ``FLEXSAT_PROFILE=1`` (the command's phases, printed on
  stderr: scenario, set-up, stepping, after the run, outputs) and one with ``python -X importtime``
  (``imports_s``, the top-level imports' cumulative time, and ``heavy_imported``, which of scipy,
  control, matplotlib, rerun, dask, tqdm, rich it imported: none on a warm cache);
  ``fixed_without_stepping_s`` = wall - stepping, the fixed cost with the run's own stepping taken out.

Cases: the built-in default (nonlinear LQG), ``campaign_slew_y`` (four reaction wheels, star tracker,
gyro, MEKF, a design model ≠ the truth) and ``slew_y_mpc`` (MPC). Best of ``--repeat`` on the warm
cache; the machine is noisy, so compare cases from the same run. When Basilisk (``bsk``) is
importable, :mod:`bench_vs_basilisk`'s peer runs in the same process for the ratio.
Run: ``python benchmarks/bench_cli.py [--repeat N] [--cases default,wheels,mpc]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CASES = {"default": [], "wheels": ["campaign_slew_y"], "mpc": ["slew_y_mpc"]}
T_SHORT, T_LONG = 15.0, 3615.0
#: Issue #23's targets: times real time per case, the warm 15 s run's wall time (s), the default against
#: Basilisk at dt 0.01 s; the JSON says which the run met.
TARGETS = {"default": 10000.0, "wheels": 3000.0, "mpc": 1000.0}
FIXED_TARGET_S, BASILISK_TARGET = 0.5, 30.0


def _flexsat() -> list[str]:
    exe = shutil.which("flexsat")
    return [exe] if exe else [sys.executable, "-m", "flexsat"]


def _wall(args: list[str], env: dict, out: Path) -> float:
    """Wall time of one CLI run, s; raises if it fails."""
    start = time.perf_counter()
    proc = subprocess.run([*_flexsat(), "simulate", *args, "--out", str(out)], env=env, capture_output=True,
                          text=True)
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        raise RuntimeError(f"flexsat simulate {' '.join(args)} failed: {proc.stderr.strip()[-400:]}")
    return wall


HEAVY = ("scipy", "control", "matplotlib", "rerun", "dask", "distributed", "tqdm", "rich")


def _profiled(args: list[str], env: dict, out: Path) -> dict:
    """One run with ``FLEXSAT_PROFILE=1``: its wall time and the phases it prints, s."""
    start = time.perf_counter()
    proc = subprocess.run([*_flexsat(), "simulate", *args, "--out", str(out)], env=dict(env, FLEXSAT_PROFILE="1"),
                          capture_output=True, text=True)
    wall = time.perf_counter() - start
    line = next((x for x in proc.stderr.splitlines() if x.startswith("profile: ")), None)
    if proc.returncode != 0 or line is None:
        raise RuntimeError(f"flexsat simulate {' '.join(args)} (profiled) failed: {proc.stderr.strip()[-400:]}")
    phases = {}
    for part in line.removeprefix("profile: ").split(" (")[0].split(", "):
        name, value, _ = part.split()
        phases[name] = float(value)
    return {"wall_s": wall, "phases_s": phases, "outside_command_s": wall - phases["in_command"],
            "fixed_without_stepping_s": wall - phases["stepping"]}


def _import_times(args: list[str], env: dict, out: Path) -> dict:
    """One run under ``python -X importtime``: the top-level imports' total, s, and the heavy libraries it loaded."""
    proc = subprocess.run([sys.executable, "-X", "importtime", "-m", "flexsat", "simulate", *args, "--out", str(out)],
                          env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"flexsat simulate {' '.join(args)} (-X importtime) failed: {proc.stderr.strip()[-400:]}")
    total, loaded = 0, set()
    for line in proc.stderr.splitlines():
        if not line.startswith("import time:") or "|" not in line:
            continue
        _, cumulative, name = line.split("|", 2)
        if not cumulative.strip().isdigit():
            continue  # the header
        loaded.add(name.strip().split(".")[0])
        if name.startswith(" ") and not name.startswith("   "):  # depth 1: a top-level import
            total += int(cumulative)
    return {"imports_s": total * 1e-6, "heavy_imported": sorted(loaded & set(HEAVY))}


def case(name: str, repeat: int) -> dict:
    """Cold, fixed and stepping cost of one case (see the module docstring)."""
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, XDG_CACHE_HOME=str(Path(tmp) / "cache"))
        env.pop("PYTHONDONTWRITEBYTECODE", None)  # a user's Python keeps its bytecode cache
        args = CASES[name]
        out = Path(tmp) / "out"
        cold = _wall([*args, "--t-final", str(T_SHORT)], env, out)
        compiled = _wall([*args, "--t-final", str(T_LONG)], env, out)  # a long run compiles what it repays
        short = min(_wall([*args, "--t-final", str(T_SHORT)], env, out) for _ in range(repeat))
        long = min(_wall([*args, "--t-final", str(T_LONG)], env, out) for _ in range(repeat))
        breakdown = {**_profiled([*args, "--t-final", str(T_SHORT)], env, out),
                     **_import_times([*args, "--t-final", str(T_SHORT)], env, out)}
    stepping = max(long - short, 1e-9)
    return {"scenario": args[0] if args else "built-in default", "cold_s": cold, "first_long_s": compiled,
            "fixed_s": short,
            "long_s": long, "times_real_time": (T_LONG - T_SHORT) / stepping, "breakdown": breakdown}


def basilisk() -> dict | None:
    """Basilisk's peer run (bench_vs_basilisk), or None without bsk."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    try:
        import bench_vs_basilisk as peer
    except ImportError:
        return None
    out = {}
    for dt in (0.01, 0.05):
        run = peer.basilisk_run(dt)
        if run is None:
            return None
        out[f"dt_{dt:g}"] = {"wall_s": run[0], "times_real_time": peer.T_FINAL / run[0]}
    return out


def main() -> dict:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--cases", default=",".join(CASES))
    args = parser.parse_args()
    names = [c for c in args.cases.split(",") if c]
    unknown = sorted(set(names) - set(CASES))
    if unknown:
        parser.error(f"--cases: unknown {', '.join(unknown)}; choose from {', '.join(CASES)}")
    result = {"machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
              "t_short_s": T_SHORT, "t_long_s": T_LONG, "cases": {n: case(n, args.repeat) for n in names}}
    peer = basilisk()
    if peer is not None:
        result["basilisk"] = peer
        default = result["cases"].get("default")
        if default is not None:
            result["default_vs_basilisk_dt_0.01"] = default["times_real_time"] / peer["dt_0.01"]["times_real_time"]
    met = {n: {"times_real_time": TARGETS[n], "met": c["times_real_time"] >= TARGETS[n]}
           for n, c in result["cases"].items()}
    if "default" in result["cases"]:
        met["fixed_s"] = {"target": FIXED_TARGET_S, "met": result["cases"]["default"]["fixed_s"] <= FIXED_TARGET_S}
    if "default_vs_basilisk_dt_0.01" in result:
        met["vs_basilisk_dt_0.01"] = {"target": BASILISK_TARGET,
                                      "met": result["default_vs_basilisk_dt_0.01"] >= BASILISK_TARGET}
    result["targets"] = met
    print(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
