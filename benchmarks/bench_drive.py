"""Turning solar arrays: the cost of one right-hand side of the turning-array equations
(:class:`flexsat.dynamics.drive.DriveDynamics`, M(beta) assembled and solved at each call) against the
constant-mass :class:`flexsat.dynamics.equations.NonlinearDynamics`, as JSON.
Run: ``python benchmarks/bench_drive.py [--modes N]``.
"""

from __future__ import annotations

import argparse
import json
import timeit

import numpy as np

from flexsat import Spacecraft, reduced_model, solve_global_modes
from flexsat.dynamics.drive import DriveDynamics
from flexsat.dynamics.equations import NonlinearDynamics


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--modes", type=int, default=12)
    args = parser.parse_args()
    sc = Spacecraft.table2().replace(hub_inertia=[100.0, 60.0, 140.0], drive_angle_deg=30.0)
    model = reduced_model(solve_global_modes(sc, 11, 7), args.modes)
    n = model.n_modes
    y = np.random.default_rng(0).normal(size=12 + 2 * n) * 0.01
    rot, zero = np.eye(3), np.zeros(3)
    drive = DriveDynamics.from_model(model, np.radians(0.06))
    still = NonlinearDynamics.from_model(model)
    yd = np.concatenate([y, np.radians([30.0, 30.0])])
    reps = 2000
    t_drive = min(timeit.repeat(lambda: drive.rhs(0.0, yd, rot, zero, zero), number=reps, repeat=3)) / reps
    t_still = min(timeit.repeat(lambda: still.rhs(0.0, y, rot, zero, zero), number=reps, repeat=3)) / reps
    print(json.dumps({"modes": n, "drive_rhs_us": round(1e6 * t_drive, 1),
                      "constant_mass_rhs_us": round(1e6 * t_still, 1), "ratio": round(t_drive / t_still, 2)}))


if __name__ == "__main__":
    main()
