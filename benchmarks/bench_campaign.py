"""Wall time of a Monte Carlo campaign of the default slew through the CLI, as JSON.

``benchmarks/campaign_slew_y_light.toml`` (the default LQR slew on the large-angle plant, 135 s, ideal
torque and sensors, with the panel stiffness, hub mass, damping and slew angle dispersed: the shipped
campaign_slew_y before it flew wheels and the MEKF), N runs on a local Dask cluster of K worker
processes, run as a user runs it: ``flexsat campaign`` in a new process, with ``XDG_CACHE_HOME`` an empty
folder. ``cold_s`` is the first campaign (it compiles the closed loop once), ``wall_s`` the same campaign
again into another folder (the compiled loop cached; the runs' own entries are never cached). Run:
``python benchmarks/bench_campaign.py [--runs 1000] [--workers K]``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _campaign(runs: int, workers: int, out: Path, env: dict) -> tuple[float, dict]:
    """Wall time of one ``flexsat campaign`` and its campaign.json."""
    cmd = [sys.executable, "-m", "flexsat"]  # this interpreter's flexsat, not another install's
    start = time.perf_counter()
    proc = subprocess.run([*cmd, "campaign", str(ROOT / "benchmarks" / "campaign_slew_y_light.toml"), "--runs",
                           str(runs), "--seed", "1", "--workers", str(workers), "--out", str(out)], env=env,
                          capture_output=True, text=True)
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        raise RuntimeError(f"flexsat campaign failed: {proc.stderr.strip()[-400:]}")
    return wall, json.loads((out / "campaign.json").read_text())


def main() -> dict:
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--workers", type=int, default=os.cpu_count())
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="flexsat-campaign-"))
    env = dict(os.environ, XDG_CACHE_HOME=str(tmp / "cache"))
    env.pop("PYTHONDONTWRITEBYTECODE", None)  # a user's Python keeps its bytecode cache
    try:
        cold, _ = _campaign(args.runs, args.workers, tmp / "c1", env)
        wall, stats = _campaign(args.runs, args.workers, tmp / "c2", env)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    result = {"runs": args.runs, "workers": args.workers, "cold_s": cold, "wall_s": wall,
              "runs_per_s": args.runs / wall, "ok": stats["counts"]["ok"], "failed": stats["counts"]["failed"],
              "target_s": 15.0, "met": wall <= 15.0}
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
