"""Times the compiled exp-rk4 plant step (one control interval) against the mode count, as JSON.

For each mode count (Table 2 spacecraft, 10 Hz) the stepper of a slew from rest (rate bound 0.014 rad/s, the
default 30 deg slew's, modes at rest: :func:`flexsat.dynamics.stepper.substeps_for`) is compiled (or loaded from
the cache) and called ``--steps`` times on a state with the modes moving; ``plant_us`` is the wall time per interval,
best of ``--repeat``. The peer in the same run is one dense product by the interval's flow (exp(A dt) y, numpy, the
linear plant's step): ``products`` = plant_us / that. Run:
``python benchmarks/bench_plant_step.py [--modes 12,48,96,200] [--steps 2000] [--repeat 3]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np

from flexsat import Spacecraft, reduced_model, solve_global_modes

#: The Ritz basis (m_t, n_t) per mode count: (11, 7) has 77 functions a panel, enough for 48 modes.
BASIS = {6: (11, 7), 12: (11, 7), 24: (11, 7), 48: (11, 7), 96: (20, 14), 200: (20, 14)}


def _best(fn, repeat: int) -> float:
    fn()
    walls = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        walls.append(time.perf_counter() - start)
    return min(walls)


def row(n: int, steps: int, repeat: int) -> dict:
    from flexsat.dynamics.stepper import IntervalStepper

    mt, nt = BASIS[n]
    model = reduced_model(solve_global_modes(Spacecraft.table2(), mt, nt), n)
    start = time.perf_counter()
    st = IntervalStepper(model, 0.1, compile="always", rate=0.014, frequency=0.0)
    build = time.perf_counter() - start
    rng = np.random.default_rng(0)
    y = np.zeros(st.n_states)
    y[st.layout.body_rate] = [0.001, 0.01, -0.002]
    y[st.layout.modal] = 1e-3 * rng.standard_normal(n)
    q, u = np.array([0.0, 0.0, 0.0, 1.0]), np.full(6, 0.1)

    def run():
        z = y
        for k in range(steps):
            z, _ = st.step(z, q, u, 0.1 * k)

    flow = rng.standard_normal((st.n_states, st.n_states))

    def product():
        z = y
        for _ in range(steps):
            z = flow @ z * 1e-3

    plant = _best(run, repeat) / steps * 1e6
    dense = _best(product, repeat) / steps * 1e6
    return {"modes": n, "basis": [mt, nt], "n_states": st.n_states,
            "highest_mode_hz": float(model.omega.max()) / (2 * np.pi),
            "substeps": st.substeps, "compiled": st.compiled, "build_s": build, "plant_us": plant,
            "dense_product_us": dense, "products": plant / dense, "real_time_factor_plant": 0.1 / (plant * 1e-6)}


def main() -> dict:
    parser = argparse.ArgumentParser()
    parser.add_argument("--modes", default="12,48,96,200")
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    out = {"machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores", "dt_s": 0.1,
           "rows": [row(int(n), args.steps, args.repeat) for n in args.modes.split(",")]}
    print(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
