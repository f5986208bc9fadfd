"""Real-time factors of the default slew (12 modes, 10 Hz, 135 s), per plant and controller, as JSON.

Each entry runs the same slew (30 deg about y in 75 s, Table 2 spacecraft) side by side in one
process, best of ``--repeat`` runs after one warm-up (imports, the stepper's compile, caches):
the large-angle plant with the exp-rk4 stepper compiled and interpreted, with the DOP853 reference, and the
exact linear plant, under LQR, MPC and the rigid PD. ``times_real_time`` is simulated seconds per
wall second. Run: ``python benchmarks/bench_simulate.py [--repeat N]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

from flexsat.controllers.lqr import LQR
from flexsat.controllers.mpc import MPC
from flexsat.controllers.pd import RigidPD

from flexsat import (
    ControlLoop,
    RunOptions,
    SimulationOptions,
    Slew,
    Spacecraft,
    reduced_model,
    simulate,
    solve_global_modes,
)

T_FINAL = 135.0


def _best(fn, repeat: int) -> float:
    fn()  # warm-up
    walls = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        walls.append(time.perf_counter() - start)
    return min(walls)


def main() -> dict:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    model = reduced_model(solve_global_modes(Spacecraft.table2(), 11, 7), 12)
    slew = Slew(axis=(0.0, 1.0, 0.0), angle_deg=30.0, duration=75.0)
    out = {"machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
           "t_final_s": T_FINAL, "modes": 12, "rate_hz": 10.0, "runs": {}}
    cases = [("nonlinear exp-rk4", {"method": "nonlinear", "integrator": "exp-rk4", "compile": "always"}),
             ("nonlinear exp-rk4 interpreted", {"method": "nonlinear", "integrator": "exp-rk4", "compile": "never"}),
             ("nonlinear DOP853", {"method": "nonlinear", "integrator": "DOP853"}),
             ("linear", {"method": "linear"})]
    for controller in ("lqr", "mpc", "pd"):
        for label, kw in cases:
            if controller != "lqr" and ("DOP853" in label or "interpreted" in label):
                continue  # the reference integrator once is enough

            def run(controller=controller, kw=kw):
                ctrl = {"lqr": LQR, "mpc": MPC, "pd": RigidPD}[controller]()
                simulate(model, ctrl, slew, RunOptions(simulation=SimulationOptions(t_final=T_FINAL, **kw),
                                                       loop=ControlLoop(rate_hz=10.0, torque_limit=1.0)))

            wall = _best(run, 1 if "DOP853" in label or controller == "mpc" else args.repeat)
            out["runs"][f"{controller} {label}"] = {"wall_s": wall, "times_real_time": T_FINAL / wall}
    r = out["runs"]
    out["exp_rk4_speedup_over_dop853"] = r["lqr nonlinear DOP853"]["wall_s"] / r["lqr nonlinear exp-rk4"]["wall_s"]
    print(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
