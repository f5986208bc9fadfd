"""Wall time of a Monte Carlo campaign of the default slew, as JSON.

``benchmarks/campaign_slew_y_light.toml`` (the default LQR slew on the large-angle plant, 135 s, ideal
torque and sensors, with the panel stiffness, hub mass, damping and slew angle dispersed: the shipped
campaign_slew_y before it flew wheels and the MEKF), N runs on a local Dask cluster of K
worker processes. Run: ``python benchmarks/bench_campaign.py [--runs 1000] [--workers K]``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

from flexsat.cli.main import main as flexsat

ROOT = Path(__file__).resolve().parent.parent


def main() -> dict:
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--workers", type=int, default=os.cpu_count())
    args = parser.parse_args()
    out = Path(tempfile.mkdtemp(prefix="flexsat-campaign-"))
    try:
        start = time.perf_counter()
        code = flexsat(["campaign", str(ROOT / "benchmarks" / "campaign_slew_y_light.toml"), "--runs", str(args.runs),
                        "--seed", "1", "--workers", str(args.workers), "--out", str(out / "c")])
        wall = time.perf_counter() - start
        stats = json.loads((out / "c" / "campaign.json").read_text())
    finally:
        shutil.rmtree(out, ignore_errors=True)
    result = {"runs": args.runs, "workers": args.workers, "exit": code, "wall_s": wall,
              "runs_per_s": args.runs / wall, "ok": stats["counts"]["ok"], "failed": stats["counts"]["failed"]}
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
