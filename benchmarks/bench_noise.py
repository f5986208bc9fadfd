"""`flexsat noise` timed through the command line, as JSON: the shipped slew_y_noise (66 closed-loop states)
and the same loop at 98 modes (410 states), each a new process on a fresh cache (``XDG_CACHE_HOME`` an empty
folder), best of ``--repeat``; with each run's ``states`` and ``lyapunov_seconds`` (the discrete Lyapunov
solves alone, from the command's JSON). The 66-state case is the 410-state one's peer in the same run.
Run: ``python benchmarks/bench_noise.py [--repeat N]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = ROOT / "scenarios" / "slew_y_noise.toml"


def _case(path: Path, repeat: int) -> dict:
    best, out = float("inf"), {}
    for _ in range(repeat):
        with tempfile.TemporaryDirectory() as cache:
            env = {**os.environ, "XDG_CACHE_HOME": cache}
            start = time.perf_counter()
            done = subprocess.run([sys.executable, "-m", "flexsat", "noise", str(path), "--json"], env=env,
                                  capture_output=True, text=True, check=True)
            wall = time.perf_counter() - start
        if wall < best:
            best, out = wall, json.loads(done.stdout)
    return {"wall_s": round(best, 3), "states": out["states"], "lyapunov_seconds": round(out["lyapunov_seconds"], 3),
            "sigma_y_rad": out["axes"]["y"]["sigma_rad"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=2)
    args = parser.parse_args()
    text = SCENARIO.read_text()
    big = (text.replace("mt = 11", "mt = 13").replace("nt = 7", "nt = 13").replace("modes = 12", "modes = 98")
           .replace('name = "slew_y_noise"', 'name = "slew_y_noise_98_modes"'))
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "slew_y_noise_98_modes.toml"
        path.write_text(big)
        result = {"slew_y_noise": _case(SCENARIO, args.repeat), "slew_y_noise_98_modes": _case(path, args.repeat)}
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
