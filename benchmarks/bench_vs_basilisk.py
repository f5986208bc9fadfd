"""flexsat against Basilisk on a comparable model, timed in one process, as JSON.

Both fly the Table 2 hub (150 kg, 100 kg m^2) with two 8 m panels under a +-1 N m torque about y
(+1 for 300 s, -1 for 300 s): flexsat's reduced model (12 global modes, exp-rk4, 10 Hz control
intervals) and Basilisk's ``spacecraft.Spacecraft`` with two ``hingedRigidBodyStateEffector`` panels
(RK4 at dt 0.01 s and 0.05 s; torque through ``extForceTorque``). The hinge springs are tuned so
the coupled antisymmetric frequency with the hub free is flexsat's AS(1,1):
k = omega^2 m_eff / 2, m_eff = 2 I_h - (2 I_c)^2 / (J + 2 I_o) with I_h = int s^2 dm (about the
hinge), I_c = int (r0 + s) s dm, I_o = int (r0 + s)^2 dm over one panel.

Basilisk is optional (``pip install bsk``); without it the script prints flexsat's number only.
Run: ``python benchmarks/bench_vs_basilisk.py``.
"""

from __future__ import annotations

import json
import time

import numpy as np
from flexsat.controllers.open_loop import OpenLoop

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

T_FINAL = 600.0


def flexsat_run() -> tuple[float, float]:
    sc = Spacecraft.table2()
    model = reduced_model(solve_global_modes(sc, 11, 7), 12)
    profile = [[0.0, 300.0, 0.0, 1.0, 0.0], [300.0, 600.0, 0.0, -1.0, 0.0]]
    options = RunOptions(simulation=SimulationOptions(t_final=T_FINAL), loop=ControlLoop(rate_hz=10.0,
                                                                                         torque_limit=1.0))
    run = lambda: simulate(model, OpenLoop(torque_profile=profile), Slew(angle_deg=0.0, duration=1.0), options)  # noqa: E731
    run()  # warm-up: imports and the stepper's compile
    start = time.perf_counter()
    res = run()
    return time.perf_counter() - start, float(np.rad2deg(res.attitude[-1, 1]))


def basilisk_run(dt: float) -> tuple[float, float] | None:
    try:
        from Basilisk.simulation import extForceTorque, hingedRigidBodyStateEffector, spacecraft
        from Basilisk.utilities import SimulationBaseClass, macros
    except ImportError:
        return None
    sc = Spacecraft.table2()
    m, length, r0 = sc.panel_mass, sc.panel.length, sc.hub.half_side
    s = np.linspace(0.0, length, 4001)
    dm = m / length
    i_h, i_c, i_o = (np.trapezoid(f * dm, s) for f in (s**2, (r0 + s) * s, (r0 + s) ** 2))
    omega = 2 * np.pi * solve_global_modes(sc, 11, 7).frequency_hz[1]  # AS(1,1)
    m_eff = 2 * i_h - (2 * i_c) ** 2 / (sc.hub.inertia[1] + 2 * i_o)
    k = omega**2 * m_eff / 2

    sim = SimulationBaseClass.SimBaseClass()
    proc = sim.CreateNewProcess("p")
    proc.addTask(sim.CreateNewTask("t", macros.sec2nano(dt)))
    body = spacecraft.Spacecraft()
    body.hub.mHub = sc.hub.mass
    body.hub.IHubPntBc_B = np.diag(sc.hub.inertia).tolist()
    for side in (1.0, -1.0):
        panel = hingedRigidBodyStateEffector.HingedRigidBodyStateEffector()
        panel.mass = m
        panel.IPntS_S = [[m * sc.panel.width**2 / 12, 0, 0], [0, m * length**2 / 12, 0], [0, 0, m * length**2 / 12]]
        panel.d = length / 2
        panel.k = k
        panel.c = 2 * 0.005 * np.sqrt(k * m_eff / 2)
        panel.r_HB_B = [[side * r0], [0.0], [0.0]]
        # H frame: h1 points back along the panel (Basilisk's panel lies along -h1), h2 the hinge axis
        panel.dcm_HB = [[-side, 0, 0], [0, -side, 0], [0, 0, 1]]
        panel.thetaInit, panel.thetaDotInit = 0.0, 0.0
        body.addStateEffector(panel)
        sim.AddModelToTask("t", panel)
    torque = extForceTorque.ExtForceTorque()
    body.addDynamicEffector(torque)
    sim.AddModelToTask("t", body)
    sim.AddModelToTask("t", torque)
    sim.InitializeSimulation()
    start = time.perf_counter()
    torque.extTorquePntB_B = [[0.0], [1.0], [0.0]]
    sim.ConfigureStopTime(macros.sec2nano(300.0))
    sim.ExecuteSimulation()
    torque.extTorquePntB_B = [[0.0], [-1.0], [0.0]]
    sim.ConfigureStopTime(macros.sec2nano(T_FINAL))
    sim.ExecuteSimulation()
    wall = time.perf_counter() - start
    sigma = np.array(body.scStateOutMsg.read().sigma_BN)
    # the principal angle about y, signed as flexsat's attitude[:, 1] (the rotation is about y only)
    angle = float(np.rad2deg(4 * np.arctan(np.linalg.norm(sigma)))) * float(np.sign(sigma[1]) or 1.0)
    return wall, angle


def main() -> dict:
    wall, angle = flexsat_run()
    out = {"t_final_s": T_FINAL, "flexsat": {"wall_s": wall, "times_real_time": T_FINAL / wall,
                                             "final_angle_deg": angle}}
    for dt in (0.01, 0.05):
        got = basilisk_run(dt)
        if got is None:
            out["basilisk"] = "not installed (pip install bsk)"
            break
        bw, bangle = got
        out[f"basilisk_dt_{dt:g}"] = {"wall_s": bw, "times_real_time": T_FINAL / bw, "final_angle_deg": bangle,
                                      "flexsat_speedup": bw / wall}
    print(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
