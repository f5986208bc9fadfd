"""What the attitude-control hardware costs: the default LQR slew with each section added, as JSON.

The same slew (Table 2 spacecraft, 12 modes, 30 deg about y in 75 s, 10 Hz, 135 s) run side by side in
one process, best of ``--repeat`` after a warm-up: ideal torque and true states (the compiled fast
path), the same in the Python loop, reaction wheels (their speeds as states of the compiled exp-rk4
stepper, and by DOP853), the MEKF on a star tracker and gyro, and gravity gradient. ``times_real_time`` is
simulated seconds per wall second; ``overhead`` is each run's wall time over the ideal one's. Run:
``python benchmarks/bench_hardware.py [--repeat N]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
from pathlib import Path

from flexsat.controllers.lqr import LQR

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
from flexsat.hardware.actuators import Actuators
from flexsat.hardware.disturbances import Disturbances
from flexsat.hardware.estimator import Estimator
from flexsat.hardware.sensors import Sensors

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_simulate import T_FINAL, _best  # noqa: E402  (the same slew, timed the same way)


def main() -> dict:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    model = reduced_model(solve_global_modes(Spacecraft.table2(), 11, 7), 12)
    slew = Slew(axis=(0.0, 1.0, 0.0), angle_deg=30.0, duration=75.0)
    wheels = Actuators(type="reaction_wheels", wheel_inertia=0.08, max_torque=0.6, viscous_friction=1e-5,
                       coulomb_friction=2e-3)
    sim, loop, wheel_loop = SimulationOptions(t_final=T_FINAL), ControlLoop(10.0, 1.0), ControlLoop(10.0, 0.9)
    cases = {
        "ideal (compiled fast path)": RunOptions(simulation=sim, loop=loop),
        "ideal, Python loop": RunOptions(simulation=SimulationOptions(t_final=T_FINAL, compile="never"), loop=loop),
        "reaction wheels (exp-rk4, compiled)": RunOptions(
            simulation=SimulationOptions(t_final=T_FINAL, compile="always"), loop=wheel_loop, actuators=wheels),
        "reaction wheels (DOP853)": RunOptions(simulation=SimulationOptions(t_final=T_FINAL, integrator="DOP853"),
                                               loop=wheel_loop, actuators=wheels),
        "MEKF (star tracker + gyro)": RunOptions(simulation=sim, loop=loop, estimator=Estimator(type="mekf"),
                                                 sensors=Sensors()),
        "gravity gradient 700 km": RunOptions(simulation=sim, loop=loop,
                                              disturbances=Disturbances(orbit_altitude_km=700.0)),
    }
    out = {"machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
           "t_final_s": T_FINAL, "modes": 12, "rate_hz": 10.0, "runs": {}}
    for label, options in cases.items():

        def run(options=options):
            simulate(model, LQR(), slew, options)

        wall = _best(run, 1 if "DOP853" in label else args.repeat)
        out["runs"][label] = {"wall_s": wall, "times_real_time": T_FINAL / wall}
    ideal = out["runs"]["ideal (compiled fast path)"]["wall_s"]
    for entry in out["runs"].values():
        entry["overhead"] = entry["wall_s"] / ideal
    print(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
