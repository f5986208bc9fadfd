"""Times real time of the compiled closed loop against the Python loop, per controller, as JSON.

The default slew (Table 2 spacecraft, 12 modes, 10 Hz, 30 deg about y in 75 s) runs ``--t-final`` s
under each controller, on the compiled loop (``compile = "auto"``, after a warm-up run that compiles or
loads its library: the first run of a structure compiles once, ~10-90 s on a loaded 2-core machine) and
on the Python loop with the compiled exp-rk4 stepper (the same controller without its compiled stage),
same run, best of ``--repeat``. ``times_real_time`` = simulated s per wall s of ``simulate`` (model and
design outside). Run: ``python benchmarks/bench_compiled_loop.py [--cases default,mpc] [--repeat N]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

from flexsat.controllers.lqr import LQR
from flexsat.controllers.mpc import MPC
from flexsat.controllers.shaping import ShapedPD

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

CASES = {"default": LQR, "lqr-truth": lambda: LQR(modal_feedback="truth"), "integral": lambda: LQR(integral=True),
         "shaped-pd": ShapedPD, "mpc": MPC}


class PythonOnly:
    """The controller without its compiled stage: the Python loop runs it."""

    def __init__(self, inner) -> None:
        self.inner, self.name = inner, inner.name

    @property
    def reads_modal_state(self) -> bool:
        return getattr(self.inner, "reads_modal_state", False)

    def reset(self, context) -> None:
        self.inner.reset(context)

    def __call__(self, t, meas, ref):
        return self.inner(t, meas, ref)


def _best(fn, repeat: int) -> tuple[float, str]:
    fn()  # warm-up: imports, the compile or the cached library
    walls = []
    for _ in range(repeat):
        start = time.perf_counter()
        loop = fn()
        walls.append(time.perf_counter() - start)
    return min(walls), loop


def main() -> dict:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--t-final", type=float, default=135.0)
    parser.add_argument("--cases", default=",".join(CASES))
    args = parser.parse_args()
    model = reduced_model(solve_global_modes(Spacecraft.table2(), 11, 7), 12)
    slew = Slew(axis=(0.0, 1.0, 0.0), angle_deg=30.0, duration=75.0)
    opts = RunOptions(simulation=SimulationOptions(t_final=args.t_final, compile="always"),
                      loop=ControlLoop(rate_hz=10.0, torque_limit=1.0))
    out = {"machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
           "t_final_s": args.t_final, "modes": 12, "rate_hz": 10.0, "runs": {}}
    for case in args.cases.split(","):
        make = CASES[case]
        row = {}
        for label, wrap in (("compiled", lambda c: c), ("python", PythonOnly)):
            wall, loop = _best(lambda make=make, wrap=wrap: simulate(model, wrap(make()), slew, opts).loop,
                               1 if label == "python" and case == "mpc" else args.repeat)
            row[label] = {"loop": loop, "wall_s": wall, "times_real_time": args.t_final / wall,
                          "us_per_interval": 1e6 * wall / (args.t_final * 10.0)}
        row["speedup"] = row["python"]["wall_s"] / row["compiled"]["wall_s"]
        out["runs"][case] = row
    print(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
