"""Benchmark the slew simulator: a 120 s slew, 12 modes, 10 Hz control; prints JSON.

Wall time of the nonlinear path (solve_ivp per control interval) and of the exact linear path
(matrix-exponential ZOH), as multiples of real time (simulated seconds per wall second).
"""

from __future__ import annotations

import json
import time

import numpy as np

from controllers.open_loop import OpenLoop
from flexsat import Spacecraft, solve_global_modes
from flexsat.maneuver import Slew
from flexsat.reduced import reduced_model
from flexsat.simulator import simulate


def main() -> dict:
    model = reduced_model(solve_global_modes(Spacecraft.table2(), 11, 7), 12)
    slew = Slew.from_degrees([0.3, 1.0, 0.2], 30.0, 60.0)
    out = {"t_final_s": 120.0, "modes": 12, "rate_hz": 10.0}
    for method in ("nonlinear", "linear"):
        walls = []
        for _ in range(3 if method == "linear" else 1):
            t0 = time.perf_counter()
            simulate(model, OpenLoop(), slew, 120.0, 10.0, 1.0, method=method)
            walls.append(time.perf_counter() - t0)
        wall = float(np.min(walls))
        out[method] = {"wall_s": wall, "times_real_time": 120.0 / wall}
    out["linear_speedup"] = out["nonlinear"]["wall_s"] / out["linear"]["wall_s"]
    print(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
