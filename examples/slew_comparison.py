"""The controllers on the same slew: LQR, MPC, rigid PD, shaped PD and open loop.

Runs the 30 deg slew of the Table 2 spacecraft about y with each controller, prints the metrics,
draws the comparison plots (pointing error, torque, tip deflection) and writes a rerun recording
of the MPC run for replay (``flexsat replay OUT_DIR/slew_mpc.rrd``).

    python examples/slew_comparison.py [OUT_DIR]
"""

from __future__ import annotations

import sys
from pathlib import Path

from flexsat.app.run import run_scenario
from flexsat.app.scenario import load_scenario, replace_section
from flexsat.viz import telemetry
from flexsat.viz.plots import plot_comparison

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
NAMES = ("slew_y_lqr", "slew_y_mpc", "slew_y_pd", "slew_y_shaped", "slew_y_open_loop")


def main(out_dir: str | Path = "docs", quick: bool = False) -> list[Path]:
    out = Path(out_dir)
    runs = {}
    results = {}
    for name in NAMES:
        scenario = load_scenario(SCENARIOS / f"{name}.toml")
        if quick:
            scenario = replace_section(scenario, "simulation", t_final=10.0, method="linear")
        run = run_scenario(scenario)
        runs[name] = run
        results[name] = run.result
        m = run.metrics
        settle = f"{m.settling_time_s:6.1f} s" if m.settling_time_s is not None else "  never"
        resid = f"{1e3 * m.residual_tip_amplitude_m:.4f} mm" if m.residual_tip_amplitude_m is not None else "n/a"
        print(f"{name:<18} settle {settle}  final {m.final_pointing_error_deg:.2e} deg  "
              f"residual tip {resid}  peak {m.max_torque_nm:.3f} N m")
    written = [Path(p) for p in plot_comparison(results, out)]
    rrd = out / "slew_mpc.rrd"
    telemetry.write_simulation(runs["slew_y_mpc"], rrd)
    written.append(rrd)
    return written


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "docs")
