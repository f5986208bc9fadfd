"""Hardware in the loop: a slew flown on reaction wheels, and one on an MEKF's estimates.

Runs ``scenarios/slew_y_wheels.toml`` (LQR on four pyramid wheels with friction) and
``scenarios/slew_x_mekf.toml`` (rigid PD on the MEKF's attitude and gyro rate, star tracker and
biased gyro, gravity gradient), prints their metrics (and, for the wheels, whose torques are
internal, the whole system's angular-momentum drift), and draws the wheel speeds and torques, the
estimation error against the filter's 3 sigma, and the gyro bias estimate against the truth.

    python examples/hardware_in_the_loop.py [OUT_DIR]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from flexsat.app.run import run_scenario
from flexsat.app.scenario import load_scenario, replace_section
from flexsat.viz.plots import plot_hardware

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"


def main(out_dir: str | Path = "docs", quick: bool = False) -> list[Path]:
    out = Path(out_dir)
    results = {}
    for name in ("slew_y_wheels", "slew_x_mekf"):
        scenario = load_scenario(SCENARIOS / f"{name}.toml")
        if quick:
            scenario = replace_section(scenario, "simulation", t_final=20.0)
            scenario = replace_section(scenario, "model", mt=7, nt=3, modes=4)
        run = run_scenario(scenario)
        results[name] = run.result
        m, h = run.metrics, run.result.angular_momentum_inertial
        extra = ", ".join(f"{k} {v:.3g}" for k, v in m.extra.items())
        if run.result.wheel_speed is not None:  # the wheels' torques are internal: the momentum stays put
            extra += f", momentum drift {float(np.abs(h - h[0]).max()):.2g} N m s"
        print(f"{name}: final pointing {m.final_pointing_error_deg:.2g} deg, {extra}")
    path = out / "hardware_in_the_loop.png"
    plot_hardware(results["slew_y_wheels"], results["slew_x_mekf"], path)
    return [path]


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "docs")
