"""Benchmark the controllers; prints JSON.

MPC solve time per step (median, max) on the default slew for nx = 30 (12 modes) and nx = 60
(27 modes), and closed-loop simulation wall time per simulated second for each controller
(nonlinear plant, 10 Hz).
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import time

import numpy as np
from flexsat.controllers.lqr import LQR
from flexsat.controllers.mpc import MPC
from flexsat.controllers.open_loop import OpenLoop
from flexsat.controllers.pd import RigidPD
from flexsat.controllers.shaping import ShapedPD

from flexsat import Spacecraft, solve_global_modes
from flexsat.model.maneuver import Slew
from flexsat.model.reduced import reduced_model
from flexsat.sim.simulator import ControlLoop, RunOptions, SimulationOptions, simulate


@contextlib.contextmanager
def _stdout_to_stderr():
    """qpOASES prints a licence banner on C-level stdout; keep stdout for the JSON."""
    sys.stdout.flush()
    saved = os.dup(1)
    os.dup2(2, 1)
    try:
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def main() -> dict:
    modes = solve_global_modes(Spacecraft.table2(), 11, 7)
    slew = Slew.from_degrees([0, 1, 0], 30.0, 75.0)
    out: dict = {"mpc_solve": {}, "closed_loop_wall_per_sim_second": {}}
    for n_modes in (12, 27):
        model = reduced_model(modes, n_modes)
        for solver in ("daqp", "qpoases"):
            with _stdout_to_stderr():
                res = simulate(model, MPC(horizon=40, solver=solver), slew,
                               RunOptions(simulation=SimulationOptions(t_final=100.0, method="linear"),
                                          loop=ControlLoop(rate_hz=10.0, torque_limit=1.0)))
            st = res.info["solve_time_s"][:-1]
            out["mpc_solve"][f"nx{2 * (3 + n_modes)}_N40_{solver}"] = {
                "median_ms": 1e3 * float(np.median(st)), "max_ms": 1e3 * float(np.max(st)),
                "fallbacks": int(np.sum(res.info["fallback"][:-1]))}
    model = reduced_model(modes, 12)
    controllers = {"lqr": LQR(modal_feedback="truth"), "lqr_kalman": LQR(noise_seed=1), "mpc": MPC(),
                   "pd": RigidPD(bandwidth=0.5),
                   "shaped": ShapedPD(shaper="ZVD", bandwidth=0.5), "open-loop": OpenLoop()}
    t_final = 60.0
    for name, ctrl in controllers.items():
        t0 = time.perf_counter()
        simulate(model, ctrl, slew, RunOptions(simulation=SimulationOptions(t_final=t_final, method="nonlinear"),
                                               loop=ControlLoop(rate_hz=10.0, torque_limit=1.0)))
        out["closed_loop_wall_per_sim_second"][name] = (time.perf_counter() - t0) / t_final
    print(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
