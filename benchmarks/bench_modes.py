"""Benchmark the modal solve and the hub-inertia sweep; prints JSON.

Run: python benchmarks/bench_modes.py [--repeat N]
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import numpy as np
import scipy.linalg

from flexsat import Spacecraft, solve_global_modes
from flexsat.structure.assembly import system_matrices
from flexsat.structure.sweep import sweep


def _median_time(fn, repeat: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def _solve_row(sc: Spacecraft, mt: int, nt: int, repeat: int) -> dict:
    from flexsat.structure.modes import _solve_blocks

    mats = system_matrices(sc, mt, nt)
    k, m = mats.full()
    row = {
        "size": int(k.shape[0]),
        "block_eigensolve_only_ms": 1e3 * _median_time(lambda: _solve_blocks(mats), repeat),
        "assembly_ms": 1e3 * _median_time(lambda: system_matrices(sc, mt, nt), repeat),
        "dense_eigh_only_ms": 1e3 * _median_time(lambda: scipy.linalg.eigh(k, m), repeat),
        "block_solve_ms": 1e3 * _median_time(lambda: solve_global_modes(sc, mt, nt, "block"), repeat),
        "dense_solve_ms": 1e3 * _median_time(lambda: solve_global_modes(sc, mt, nt, "dense"), repeat),
    }
    row["dense_over_block"] = row["dense_solve_ms"] / row["block_solve_ms"]
    row["dense_eigh_over_block_eigensolve"] = row["dense_eigh_only_ms"] / row["block_eigensolve_only_ms"]
    return row


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeat", type=int, default=15)
    parser.add_argument("--sweep-points", type=int, default=400)
    args = parser.parse_args(argv)
    sc = Spacecraft.table2()
    out: dict = {"machine": {"python": platform.python_version(), "numpy": np.__version__,
                             "scipy": scipy.__version__, "cpu_count": __import__("os").cpu_count()}}
    for mt, nt in ((11, 7), (13, 13)):
        out[f"solve_{mt}x{nt}"] = _solve_row(sc, mt, nt, args.repeat)
    values = np.geomspace(1.0, 1000.0, args.sweep_points)
    t0 = time.perf_counter()
    sweep(sc, "hub-inertia", values, count=8, scale_hub_mass=True)
    wall = time.perf_counter() - t0
    out["sweep_hub_inertia"] = {"points": args.sweep_points, "truncation": [11, 7], "wall_s": wall,
                                "ms_per_point": 1e3 * wall / args.sweep_points}
    print(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
