"""The fixed cost of ``flexsat simulate`` against the mode count, phase by phase, in process; prints JSON.

Each size runs in its own process on an empty cache (``XDG_CACHE_HOME`` a new folder) with one BLAS thread (as
the CLI runs), its scenario the default but for ``[model] modes`` and the Ritz basis :data:`BASIS` (the smallest
of those tried whose kept frequencies are within 1e-3 of the (40, 28) basis', the largest the limits allow), and
times, s:

* ``modal_solve_s``: the global modes (``solve_global_modes``, the eigen-solution);
* ``reduced_model_s``: the reduced model of the kept modes;
* ``design_s``: the controller's design (LQR and Kalman filter: two Riccati equations at 2 n + 6 states);
* ``margins_s``: the margins on the design model and the truth (``design_and_truth_margins``);
* ``robustness_s``: the modal robustness (``modal_robustness``) up to ``--robustness-up-to`` modes; above,
  ``robustness_estimate_s`` = (modes + 2) x 142 x the cost of one closed-loop matrix and its eigenvalues (142 grid
  points per interval when it is stable over the whole search, the bisections left out);
* ``criteria_s``: the criteria's verdicts from those (with the robustness computed);
* ``simulate_s``: the run (plan, compile of the closed loop, 135 s of stepping, its series): nonlinear, or, where
  the nonlinear default is refused, ``[simulation] method = "linear"`` (``refused`` holds the message);
  ``simulate_again_s`` the same run with the closed loop compiled (the difference: the compile);
* ``times_real_time``: (T - 15) s / (wall of a T s run - wall of a 15 s run), compiled, best of two each (the
  stepping and the series, per simulated second), T = 615 s, or 3615 s where that stepping took < 0.3 s, and
  ``ms_per_interval`` its cost per 0.1 s control interval;
* ``peak_rss_mb``: the process's peak resident memory, and ``peak_rss_after_mb`` after each phase.

Run: ``python benchmarks/bench_fixed_cost.py [--modes 12,24,40,96,200] [--robustness-up-to 40]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: The Ritz basis (m_t, n_t) of each size: max |f_k / f_k(40, 28) - 1| over the kept modes, measured:
#: 12 at (11, 7) 3.5e-4, 24 at (13, 9) 2.1e-4, 48 at (17, 13) 6.2e-4, 96 at (25, 19) 3.7e-4, 200 at (36, 26) 5.1e-4
#: (the default (11, 7) is 1.7e-3 off at 24 modes, 6.4e-2 at 40, 2.2e-1 at 48, 5.1e-1 at 96).
BASIS = {6: (11, 7), 12: (11, 7), 24: (13, 9), 40: (17, 13), 48: (17, 13), 96: (25, 19), 200: (36, 26)}
#: Grid points of the robustness search per interval stable over the whole search (:func:`scale_grid`).
GRID_POINTS = 142


def basis(modes: int) -> tuple[int, int]:
    """The (m_t, n_t) of :data:`BASIS` for ``modes`` (the next size up's for one not listed)."""
    return BASIS[min(k for k in BASIS if k >= modes)] if modes <= max(BASIS) else BASIS[max(BASIS)]


def scenario_text(modes: int, method: str | None = None) -> str:
    """The benchmark's scenario: the default with ``modes`` kept on :func:`basis`' Ritz basis."""
    mt, nt = basis(modes)
    text = f"[model]\nmodes = {modes}\nmt = {mt}\nnt = {nt}\n"
    return text + (f'\n[simulation]\nmethod = "{method}"\n' if method else "")


def _timed(fn):
    start = time.perf_counter()
    value = fn()
    return value, time.perf_counter() - start


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _stepping(scenario, run, out: dict) -> None:
    """``simulate_again_s``, ``times_real_time`` and ``ms_per_interval`` of ``scenario`` (compiled already)."""
    from flexsat.app import run as app_run
    from flexsat.app.scenario import replace_section

    controller, design, model = app_run.designed_controller(scenario)
    _, out["simulate_again_s"] = _timed(lambda: run(scenario, model, controller, design, None))
    def wall(t_final: float) -> float:
        changed = replace_section(scenario, "simulation", t_final=t_final)
        return min(_timed(lambda: run(changed, model, controller, design, None))[1] for _ in range(2))

    short = wall(15.0)
    for t_long in (615.0, 3615.0):  # the longer only while the stepping is lost in the noise
        stepping = wall(t_long) - short
        if stepping > 0.3:
            break
    out["stepping_t_final_s"] = t_long
    out["times_real_time"] = (t_long - 15.0) / stepping if stepping > 0.01 else None  # else below the noise
    out["ms_per_interval"] = 1e3 * stepping / ((t_long - 15.0) / scenario.controller.loop.dt)


def one(modes: int, robustness_up_to: int, folder: Path) -> dict:
    """The phases of one size, in this process (module docstring)."""
    from flexsat.controllers.margins import design_and_truth_margins

    from flexsat.app import run as app_run
    from flexsat.app.modal_robustness import ModalLoop, modal_robustness
    from flexsat.app.scenario import load_scenario
    from flexsat.common.blas import one_blas_thread
    from flexsat.model.reduced import reduced_model
    from flexsat.structure.modes import solve_global_modes

    path = folder / f"modes_{modes}.toml"
    path.write_text(scenario_text(modes))
    out: dict = {"modes": modes, "basis": list(basis(modes))}
    rss = out["peak_rss_after_mb"] = {}
    with one_blas_thread():
        scenario = load_scenario(str(path))
        spec = scenario.model
        gm, out["modal_solve_s"] = _timed(lambda: solve_global_modes(scenario.spacecraft, spec.mt, spec.nt))
        out["ritz_size"] = int(gm.omega.size)
        rss["modal_solve"] = _rss_mb()
        _, out["reduced_model_s"] = _timed(lambda: reduced_model(gm, modes, damping=spec.damping))
        app_run.build_model(scenario)  # the run's own (cached) copy, not timed again
        (controller, design, model), out["design_s"] = _timed(lambda: app_run.designed_controller(scenario))
        out["states"] = int(model.n_states)
        rss["design"] = _rss_mb()
        loop = scenario.controller.loop
        margins, out["margins_s"] = _timed(lambda: design_and_truth_margins(controller, design, model, loop.dt,
                                                                           loop.delay_steps))
        rss["margins"] = _rss_mb()
        if modes <= robustness_up_to:
            robust, out["robustness_s"] = _timed(lambda: modal_robustness(controller, design, model, loop.dt,
                                                                          loop.delay_steps))
            _, out["criteria_s"] = _timed(lambda: app_run.loop_criteria(scenario, controller, design, model,
                                                                        margins, robust))
        else:
            checked = ModalLoop(controller, design, model, loop.dt, loop.delay_steps)
            _, per = _timed(lambda: checked.radius_at("all_modes", [0.98, 0.99, 1.01, 1.02]))
            out["robustness_per_matrix_s"] = per / 4
            out["robustness_estimate_s"] = (modes + 2) * GRID_POINTS * per / 4
        out["closed_loop_states"] = int(ModalLoop(controller, design, model, loop.dt,
                                                  loop.delay_steps).matrix().shape[0])
        rss["robustness"] = _rss_mb()
        try:
            _, out["simulate_s"] = _timed(lambda: app_run._simulate(scenario, model, controller, design, None))
            out["method"] = "nonlinear"
        except ValueError as exc:
            out["refused"] = str(exc)
            path.write_text(scenario_text(modes, "linear"))
            scenario = load_scenario(str(path))
            controller, design, model = app_run.designed_controller(scenario)
            _, out["simulate_s"] = _timed(lambda: app_run._simulate(scenario, model, controller, design, None))
            out["method"] = "linear"
        rss["simulate"] = _rss_mb()
        _stepping(scenario, app_run._simulate, out)
    out["peak_rss_mb"] = _rss_mb()
    return out


def main() -> dict:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--modes", default="12,24,40,96,200")
    parser.add_argument("--robustness-up-to", type=int, default=40)
    parser.add_argument("--one", type=int, help=argparse.SUPPRESS)  # the child: one size, JSON on stdout
    args = parser.parse_args()
    if args.one is not None:
        with tempfile.TemporaryDirectory() as tmp:
            print(json.dumps(one(args.one, args.robustness_up_to, Path(tmp))))
        return {}
    rows = []
    for modes in (int(m) for m in args.modes.split(",") if m):
        with tempfile.TemporaryDirectory() as tmp:
            env = dict(os.environ, XDG_CACHE_HOME=str(Path(tmp) / "cache"))
            proc = subprocess.run([sys.executable, __file__, "--one", str(modes), "--robustness-up-to",
                                   str(args.robustness_up_to)], env=env, capture_output=True, text=True)
        if proc.returncode != 0:
            rows.append({"modes": modes, "error": proc.stderr.strip()[-400:]})
        else:
            rows.append(json.loads(proc.stdout.strip().splitlines()[-1]))
        print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    result = {"machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores", "sizes": rows}
    print(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
