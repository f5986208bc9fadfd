"""Real-time factors of the default slew (12 modes, 10 Hz, 135 s), per plant and controller, as JSON.

Each entry runs the same slew (30 deg about y in 75 s, Table 2 spacecraft) side by side in one
process, best of ``--repeat`` runs after one warm-up (imports, the stepper's compile, caches):
the large-angle plant with the exp-rk4 stepper compiled and interpreted, with the DOP853 reference, and the
exact linear plant, under LQR, MPC and the rigid PD. ``times_real_time`` is simulated seconds per
wall second. ``step_cost`` is the compiled plant step alone (``IntervalStepper.step``, µs per 0.1 s
interval, best of ``--repeat`` batches of 2,000 calls) at 4 and 12 modes, with the substeps of the default
slew's rate bound and of no bound. Run: ``python benchmarks/bench_simulate.py [--repeat N] [--step-only]``.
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


def step_cost(repeat: int, slew: Slew) -> dict:
    """µs per interval of the compiled plant step, {modes: {"rate bound"|"no bound": {...}}}."""
    import numpy as np

    from flexsat.dynamics.stepper import IntervalStepper, rate_bound

    t = np.arange(0.0, T_FINAL, 0.1)
    rate = rate_bound((0.0, 0.0, 0.0), slew.references(t)[1])
    out = {}
    for modes in (4, 12):
        model = reduced_model(solve_global_modes(Spacecraft.table2(), 11, 7), modes)
        out[modes] = {}
        for label, bound in (("rate bound", rate), ("no bound", None)):
            stepper = IntervalStepper(model, 0.1, compile="always", rate=bound)
            y = np.zeros(model.n_states)
            y[model.n_states // 2 + 4] = 0.01
            q, u = np.array([0.0, 0.0, 0.0, 1.0]), np.array([0.1, 0.2, 0.0, 0.0, 0.0, 0.0])

            def calls(stepper=stepper, y=y, q=q, u=u):
                for _ in range(2000):
                    stepper.step(y, q, u)

            wall = _best(calls, repeat)
            out[modes][label] = {"rate_rad_s": bound, "substeps": stepper.substeps, "compiled": stepper.compiled,
                                 "us_per_interval": wall / 2000 * 1e6}
    return out


def main() -> dict:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--step-only", action="store_true", help="only the compiled plant step's cost")
    args = parser.parse_args()
    model = reduced_model(solve_global_modes(Spacecraft.table2(), 11, 7), 12)
    slew = Slew(axis=(0.0, 1.0, 0.0), angle_deg=30.0, duration=75.0)
    out = {"machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
           "t_final_s": T_FINAL, "modes": 12, "rate_hz": 10.0, "step_cost": step_cost(args.repeat, slew), "runs": {}}
    if args.step_only:
        print(json.dumps(out, indent=2))
        return out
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
