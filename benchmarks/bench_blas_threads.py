"""BLAS threads for flexsat's small matrices: a hub-inertia sweep with the default BLAS threads and
with one thread (what the CLI uses), side by side in the same run, as JSON.

On an idle machine the two are close; with other work on the cores the threaded run slows several
times over (oversubscription), which is why ``flexsat`` pins BLAS to one thread.
Run: ``python benchmarks/bench_blas_threads.py [--points N] [--busy K]`` (``--busy`` starts K
busy-looping processes for the duration, as a loaded machine).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import time

import numpy as np
from threadpoolctl import threadpool_info, threadpool_limits

from flexsat import Spacecraft
from flexsat.structure.sweep import sweep


def _spin(seconds: float) -> None:
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--points", type=int, default=100)
    parser.add_argument("--busy", type=int, default=0)
    args = parser.parse_args()
    values = np.geomspace(1.0, 1000.0, args.points)
    sc = Spacecraft.table2()
    burners = [multiprocessing.Process(target=_spin, args=(120.0,), daemon=True) for _ in range(args.busy)]
    for b in burners:
        b.start()
    out = {"points": args.points, "busy_processes": args.busy,
           "blas": [{"api": i["internal_api"], "threads": i["num_threads"]} for i in threadpool_info()]}
    for label, limit in (("default_threads_s", None), ("one_thread_s", 1)) * 2:
        start = time.perf_counter()
        with threadpool_limits(limits=limit, user_api="blas"):
            sweep(sc, "hub-inertia", values)
        out[label] = min(out.get(label, np.inf), time.perf_counter() - start)
    for b in burners:
        b.terminate()
    out["ratio"] = out["default_threads_s"] / out["one_thread_s"]
    print(json.dumps(out))


if __name__ == "__main__":
    main()
