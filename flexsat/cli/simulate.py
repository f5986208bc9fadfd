"""``flexsat statespace`` and ``flexsat simulate`` (the model and simulator layers of the CLI)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from ..common.params import arg_type
from ..model.reduced import EXPORT_MAX_DT_S, ModelSpec
from ..sim.plants import PLANTS
from ..sim.simulator import SimulationOptions
from .outputs import check_outputs, output_file, output_folder

__all__: list[str] = []


def _cmd_statespace(args: argparse.Namespace, spacecraft_from_args, usage_error) -> int:
    import scipy.io

    from ..common.io import write_atomic
    from ..common.params import ParameterError
    from ..model.reduced import ModelSpec

    out = Path(args.out)
    try:
        values = [float(v) for v in args.damping.split(",")]
    except ValueError:
        raise usage_error(f"flexsat statespace: error: --damping={args.damping!r}: give one ratio or one per "
                          "mode, comma-separated, each in [0, 1)") from None
    damping = tuple(values) if len(values) > 1 else values[0]
    try:
        spec = ModelSpec(mt=args.mt, nt=args.nt, modes=args.modes, inertia_fraction=args.inertia_fraction,
                         damping=damping)
        sc = spacecraft_from_args(args)
        _, model = spec.build(sc)
        unresolved = spec.basis(sc).warning()
    except ParameterError as exc:
        option = {"modes": "--modes", "inertia_fraction": "--inertia-fraction", "damping": "--damping"}
        raise usage_error(f"flexsat statespace: error: {option.get(exc.key, exc.key)}: {exc.reason}") from None
    try:
        data = model.export(translation=not args.no_translation, outputs=args.outputs, dt=args.dt)
    except ParameterError as exc:
        raise usage_error(f"flexsat statespace: error: --dt {args.dt:g}: {exc.reason}") from None
    if out.suffix == ".npz":
        write_atomic(out, lambda p: np.savez(p, **data))
    else:
        write_atomic(out, lambda p: scipy.io.savemat(p, matlab_arrays(data)))
    if unresolved:  # once written: a refusal stays one line
        print("warning: flexsat statespace: " + unresolved.replace("[model] mt, nt", "--mt, --nt").replace(
            "drop mt and nt", "drop --mt and --nt").replace("the run goes on", "the model is built"), file=sys.stderr)
    print(f"wrote {out}: {data['A'].shape[0]} states ({model.n_modes} global modes: "
          f"{', '.join(model.mode_labels[:8])}{' ...' if model.n_modes > 8 else ''}), "
          f"{data['B'].shape[1]} inputs, {data['C'].shape[0]} outputs"
          + ("" if not args.no_translation else "; translation condensed out (torque inputs only)")
          + (f"; discrete, zero-order hold, Ts = {args.dt:g} s" if args.dt is not None else "")
          + ("" if model.modes.spacecraft.symmetric else
             f"; reference point the hub centre, centre of mass at x = {data['center_of_mass'][0]:.4g} m"))
    return 0


def _cmd_scenarios(args: argparse.Namespace) -> int:
    """``flexsat scenarios``: the shipped scenarios with their descriptions."""
    import json

    from ..app.scenario import load_scenario, shipped_scenarios

    found = [(name, load_scenario(path).description, path) for name, path in shipped_scenarios().items()]
    if args.json:
        print(json.dumps([{"name": n, "description": d, "file": str(p)} for n, d, p in found]))
        return 0
    width = max(len(n) for n, _, _ in found)
    for name, description, _ in found:
        print(f"{name:<{width}}  {description}")
    return 0


def matlab_arrays(data: dict) -> dict:
    """The export as a ``.mat``: names as cell arrays, and ``StateName``/``InputName``/``OutputName``
    (n x 1 cells) with their ``...Unit`` cells, which MATLAB's ``ss(A, B, C, D, Ts, 'StateName',
    StateName, 'InputName', InputName, 'OutputName', OutputName)`` takes as they are."""
    import json

    mat = {k: (np.array(v, dtype=object) if v.dtype.kind == "U" and v.ndim else v) for k, v in data.items()}
    units = json.loads(str(data["units"]))
    for kind, key in (("State", "state_names"), ("Input", "input_names"), ("Output", "output_names")):
        names = [str(n) for n in data[key]]
        mat[f"{kind}Name"] = np.array(names, dtype=object).reshape(-1, 1)
        mat[f"{kind}Unit"] = np.array([units[n] for n in names], dtype=object).reshape(-1, 1)
    return mat


def _cmd_simulate(args: argparse.Namespace, progress_cls) -> int:
    import sys

    from ..app.run import run_scenario
    from ..app.scenario import default_scenario, load_scenario

    start = time.perf_counter()
    check_outputs("--out", args.out, RUN_FILES + ((POINTING_PLOT,) if args.plots else ()))
    scenario = _overridden(load_scenario(args.scenario) if args.scenario else default_scenario(), args)
    progress = progress_cls(f"simulate {scenario.name}")
    phases = PhaseTimes(progress) if profiling() else None
    t0 = time.perf_counter()
    try:
        run = run_scenario(scenario, progress=phases or progress, warn=_warn(progress))
    finally:
        progress.close()
    wall = time.perf_counter() - t0
    out = Path(args.out)
    warn = _warn(progress)
    plots = args.plots and run.metrics.pointing.samples >= 2
    if args.plots and not plots:
        warn(f"--plots: the pointing indices' evaluation span holds {run.metrics.pointing.samples} sample(s) (from "
             f"t = {run.metrics.pointing.start_s:g} s, [pointing] start_after_s after the maneuver, to the run's end, "
             f"{run.result.t[-1]:g} s): no spectrum, {POINTING_PLOT} not written"
             + (" (the earlier run's removed)" if (out / POINTING_PLOT).is_file() else ""))
    summary = write_run(run, out, args.rerun, {"wall_time_s": wall}, plots=plots,
                        drop=(POINTING_PLOT,) if args.plots and not plots else ())
    robust = summary["controller_design"]["robustness"]
    if robust.get("skipped", {}).get("setting") == "auto":  # a degraded summary: said, with how to get it
        print(f"note: {scenario.name}: {robust['note']}", file=sys.stderr)
    for text in summary["controller_design"]["margins"].get("warnings", ()):  # in summary.json's warnings too
        warn(text)
    for text in summary["controller_design"]["criteria"].get("warnings", ()):
        warn(text)
    written = time.perf_counter()
    m = run.metrics
    loop = f" on the Python loop ({run.result.loop_reason})" if run.result.loop == "python" else ""  # summary's run
    head = (f"{scenario.name}: {scenario.controller.type}, {run.model.n_modes} modes, {scenario.simulation.method}"
            f"{loop}, {scenario.t_final:g} s in {wall:.1f} s")
    if m.final_pointing_error_deg is None:
        body = "no maneuver (no pointing target)"
    else:
        settle = (f"settled {m.settling_time_s:.1f} s after the slew" if m.settling_time_s is not None
                  else "never settled" if run.result.t[-1] >= run.result.maneuver_end else "run ends before the slew")
        body = (f"final pointing error {m.final_pointing_error_deg:.2g} deg, {settle} (to {m.pointing_tolerance_deg:g}"
                f" deg), max tracking error {m.max_tracking_error_deg:.2g} deg")
    residual = (f"{1e3 * m.residual_tip_amplitude_m:.3f} mm" if m.residual_tip_amplitude_m is not None else "n/a")
    print(f"{head} | {body}, residual tip {residual}, peak torque {m.max_torque_nm:.3f} N m{_hardware_text(m)}"
          f"{requirements_text(run.requirements)} -> {out}")
    if phases is not None:
        phases.report(start, t0, t0 + wall, written)
    return 0


def profiling() -> bool:
    """``FLEXSAT_PROFILE`` set (and not ``0``/``off``): ``flexsat simulate`` prints its phases to stderr."""
    import os

    return os.environ.get("FLEXSAT_PROFILE", "").strip().lower() not in ("", "0", "off", "no", "false")


class PhaseTimes:
    """A progress callback that also times the run's phases (``FLEXSAT_PROFILE``): the control
    intervals' stepping is the time from the first interval's report to the last's, scaled by
    n / (n - 1); what runs before the first report (model, design, plant set-up, one interval, less
    that interval) is the set-up.

    Parameters
    ----------
    progress : callable
        The progress bar it forwards to.
    """

    def __init__(self, progress) -> None:
        self.progress = progress
        self.first = self.last = None
        self.intervals = 0

    def __call__(self, done: int, total: int) -> None:
        now = time.perf_counter()
        if self.first is None:
            self.first, self.first_done = now, done
        self.last, self.intervals = now, done
        self.progress(done, total)

    def report(self, start: float, run_start: float, run_end: float, end: float) -> None:
        """Print ``profile: ...`` (s) to stderr: scenario, set-up, stepping, after the run, outputs."""
        import sys

        if self.first is None or self.intervals <= self.first_done:
            stepping, setup = 0.0, (self.first or run_end) - run_start
        else:
            per = (self.last - self.first) / (self.intervals - self.first_done)
            stepping = per * self.intervals
            setup = self.first - run_start - per * self.first_done
        parts = {"scenario": run_start - start, "setup": setup, "stepping": stepping,
                 "after_run": run_end - (self.last or run_end), "outputs": end - run_end, "in_command": end - start}
        print("profile: " + ", ".join(f"{k} {v:.4f} s" for k, v in parts.items())
              + f" ({self.intervals} intervals)", file=sys.stderr)


def requirements_text(judged) -> str:
    """``, requirements 2 of 3 pass (failed: pointing)`` for the summary line (empty without any); ``(failed:
    unstable truth)`` when every one failed for the reason ``unstable``."""
    if not judged:
        return ""
    failed = [r["name"] for r in judged if not r["pass"]]
    why = "unstable truth" if all(r.get("reason") == "unstable" for r in judged) else ", ".join(failed)
    return (f", requirements {len(judged) - len(failed)} of {len(judged)} pass"
            + (f" (failed: {why})" if failed else ""))


def _cmd_margins(args: argparse.Namespace, usage_error) -> int:
    import json
    import sys

    from ..app.run import designed_controller, loop_criteria
    from ..app.scenario import default_scenario, load_scenario

    scenario = load_scenario(args.scenario) if args.scenario else default_scenario()
    from ..controllers.margins import design_and_truth_margins

    controller, design, model = designed_controller(scenario)
    loop = scenario.controller.loop
    out = design_and_truth_margins(controller, design, model, loop.dt, loop.delay_steps, scenario)
    if "design" in out:
        out["criteria"] = loop_criteria(scenario, controller, design, model, out)
    if args.plot and "design" not in out:  # no loop: nothing to plot (without --plot: the note, exit 0)
        raise usage_error(f"flexsat margins: error: --plot {args.plot}: nothing to plot: {scenario.name} has "
                          f"{out['note']}")
    if args.plot:
        from ..viz.plots import plot_margins

        plot_margins(controller, design, model, loop.dt, loop.delay_steps, args.plot, out)
    def warned():  # after what they qualify
        sys.stdout.flush()
        for text in (*out.get("warnings", ()), *out.get("criteria", {}).get("warnings", ())):
            print(f"warning: {text}", file=sys.stderr)

    if args.json:
        print(json.dumps(out, indent=1))
        warned()
        return 0
    if "design" not in out:
        print(f"{scenario.name}: {out['note']}")
        return 0
    print(f"{scenario.name}: {scenario.controller.type} at {loop.rate_hz:g} Hz, loop broken at the plant input "
          f"(each axis with the others closed), delay {loop.delay_steps} steps")
    if "structural_filter" in out:
        where = ("the feedback only, the feed-forward bypassing them: T = T_ff + F(v)"
                 if out["structural_filter"].get("filter_on") == "feedback" else "the torque command")
        print(f"structural filters on {where} (in the loop): " + ", ".join(
            _filter_text(f) for f in out["structural_filter"]["filters"]))
    print(f"{'model':6} {'axis':4} {'GM (dB)':>8} {'at (Hz)':>8} {'PM (deg)':>9} {'fc (Hz)':>8} {'DM (s)':>8} "
          f"{'at (Hz)':>8} {'peak |S| (dB)':>13}")
    same = out["truth"] is out["design"]
    crossings = []
    for which in ("design",) if same else ("design", "truth"):
        res = out[which]
        if not res["closed_loop_stable"]:
            print(f"{which:6} closed loop unstable (max |z| = {res['closed_loop_spectral_radius']:.5f})")
            continue
        for axis, m in res["axes"].items():
            print(f"{which:6} {axis:4} {_num(m['gain_margin_db'], '8.2f', 'inf'):>8} "
                  f"{_num(m['gain_margin_hz'], '8.4g'):>8} {_num(m['phase_margin_deg'], '9.2f', 'inf'):>9} "
                  f"{_num(m['crossover_hz'], '8.4g'):>8} {_num(m['delay_margin_s'], '8.4g', 'inf'):>8} "
                  f"{_num(m['delay_margin_hz'], '8.4g'):>8} {m['peak_sensitivity_db']:13.2f}")
            crossings.append(f"{which:6} {axis:4} " + (", ".join(
                f"{c['frequency_hz']:.4g}{' ' + c['mode'] if c.get('mode') else ''} ({c['phase_margin_deg']:.1f}, "
                f"{c['delay_margin_s']:.3g})" for c in m["gain_crossings_hz"]) or "none"))
        every = res["all_axes"]
        print(f"{which:6} all  delay margin {_num(every['delay_margin_s'], '.4g', 'inf')} s"
              + (f" at {every['delay_margin_hz']:.4g} Hz" if every["delay_margin_hz"] is not None else "")
              + " (a common delay on every input)")
        disk = res["disk_margin"]
        print(f"{which:6} disk alpha {disk['alpha']:.3f}: gain +-{_num(disk['gain_db'], '.2f', 'inf')} dB, phase "
              f"+-{disk['phase_deg']:.1f} deg (at {disk['frequency_hz']:.3g} Hz)")
    if crossings:
        print("0 dB crossings, Hz (mode above the rigid crossover) (phase margin deg, > 0 a lag, < 0 a lead; "
              "delay margin s):")
        for line in crossings:
            print(line)
    if same:
        print("truth  = design (no [design] section: the controller designs on the truth model)")
    _print_criteria(out["criteria"], ("gain_margin_db", "phase_margin_deg", "delay_margin_intervals",
                                      "frequency_scale", "damping_scale"))
    if args.plot:
        print(f"wrote {args.plot}")
    warned()
    return 0


def _print_criteria(verdicts: dict, names: tuple[str, ...]) -> None:
    """The design criteria (:func:`flexsat.controllers.criteria.criteria_verdicts`) named in ``names``, one line
    per criterion and model: the worst value over its axes or modes, the bound and the verdict."""
    if "design" not in verdicts:
        return
    units = {"gain_margin_db": "dB", "phase_margin_deg": "deg", "delay_margin_intervals": "intervals",
             "frequency_scale": "", "damping_scale": ""}
    overall = {True: "PASSED", False: "FAILED", None: "NOT EVALUATED (the modal robustness not searched)"}
    print(f"design criteria (bounds from [controller] criteria): {overall[verdicts['passed']]}")
    for which in ("design",) if verdicts["same_model"] else ("design", "truth"):
        found = verdicts[which]["criteria"]
        if not found[0]["passed"]:
            print(f"{which:6} {'closed loop':24} unstable: every criterion fails")
            continue
        for name in names:
            rows = [v for v in found if v["criterion"] == name]
            if not rows:
                continue
            bound = rows[0]["bound"]
            if isinstance(bound, list):
                failed = [v for v in rows if v["passed"] is False]
                text = "all contain it" if not failed else ", ".join(
                    f"{v['where']} " + ("none" if v["value"] is None else f"[{v['value'][0]:.3f}, {v['value'][1]:.3f}]")
                    for v in failed)
                if any(v["passed"] is None for v in rows):
                    text, failed = "the modal robustness not searched", None
                print(f"{which:6} {name:24} over [{bound[0]:g}, {bound[1]:g}]: {text} "
                      f"({'FAIL' if failed else 'pass' if failed is not None else 'not evaluated'})")
                continue
            worst = min(rows, key=lambda v: float("inf") if v["value"] is None else v["value"])
            value = "inf" if worst["value"] is None else f"{worst['value']:.3g}"
            print(f"{which:6} {name:24} {value:>8} {units[name]:9} >= {bound:g} (least: {worst['where']}) "
                  f"{'pass' if all(v['passed'] for v in rows) else 'FAIL'}")


def _filter_text(f: dict) -> str:
    """One filter of ``[controller] filters`` as text, e.g. 'notch 3.705 Hz (width 1 Hz, depth 20 dB)'."""
    if f["type"] == "notch":
        return f"notch {f['frequency_hz']:g} Hz (width {f['width_hz']:g} Hz, depth {f['depth_db']:g} dB)"
    order = f["order"]
    damping = f", damping {f['damping']:.3g}" if order == 2 else ""
    return f"lowpass {f['frequency_hz']:g} Hz (order {order}{damping})"

def _cmd_noise(args: argparse.Namespace) -> int:
    """``flexsat noise``: the predicted jitter at rest (:func:`flexsat.app.noise.predict_noise`); the sources it
    leaves out as ``warning:`` lines."""
    import json
    import sys

    from ..app.noise import AXES, predict_noise
    from ..app.scenario import default_scenario, load_scenario

    scenario = load_scenario(args.scenario) if args.scenario else default_scenario()
    pred = predict_noise(scenario)
    for text in pred.info.get("warnings", ()):
        print(f"warning: {scenario.name}: {text}", file=sys.stderr)
    if args.plot:
        from ..viz.plots import plot_noise

        plot_noise(pred, args.plot, title=f"{scenario.name}: predicted attitude error at rest")
    out = pred.to_dict()
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    loop = scenario.controller.loop
    print(f"{scenario.name}: {scenario.controller.type} at {loop.rate_hz:g} Hz as flown on the truth, at rest "
          f"({out['states']} states, max |z| = {out['spectral_radius']:.6f}); 1 sigma, urad; RPE over "
          f"{pred.window_s:g} s")
    print(f"{'source':24} " + " ".join(f"{'sigma ' + a:>8} {'RPE ' + a:>8}" for a in AXES) + "  share y")
    rows = [(name, src["axes"]) for name, src in out["sources"].items()]
    for name, axes in rows:
        print(f"{name:24} " + " ".join(f"{1e6 * axes[a]['sigma_rad']:8.4g} {1e6 * axes[a]['rpe_rad']:8.4g}"
                                       for a in AXES) + f"  {100 * axes['y']['share']:6.1f} %")
    print(f"{'total':24} " + " ".join(f"{1e6 * out['axes'][a]['sigma_rad']:8.4g} {1e6 * out['axes'][a]['rpe_rad']:8.4g}"
                                      for a in AXES))
    return 0


def _cmd_robustness(args: argparse.Namespace, usage_error, progress_cls) -> int:
    import json
    import sys

    from ..app.modal_robustness import duration_text
    from ..app.run import scenario_robustness
    from ..app.scenario import default_scenario, load_scenario

    scenario = load_scenario(args.scenario) if args.scenario else default_scenario()

    def announce(cost: dict) -> None:  # a large loop: what the search will cost, before it starts
        print(f"note: {scenario.name}: searching the modal robustness of a {cost['closed_loop_states']}-state closed "
              f"loop: ~{cost['estimated_solves']} eigen-solves of {cost['seconds_per_solve']:.2g} s, "
              f"~{duration_text(cost['estimated_s'])}", file=sys.stderr)

    progress = progress_cls(f"robustness {scenario.name}")
    try:
        out, checked = scenario_robustness(scenario, progress, announce)
    finally:
        progress.close()
    if args.plot and checked is None:
        raise usage_error(f"flexsat robustness: error: --plot {args.plot}: nothing to plot: {scenario.name} has "
                          f"{out['note']}")
    if "modes" in out and not out["nominal_stable"]:
        print(f"warning: {scenario.name}: {out['note']}", file=sys.stderr)
    if args.plot:
        from ..app.modal_robustness import robustness_curves
        from ..viz.plots import plot_robustness

        plot_robustness(out, robustness_curves(checked), args.plot,
                        title=f"{scenario.name}: {scenario.controller.type} as flown on the truth")
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    if "modes" not in out:
        print(f"{scenario.name}: {out['note']}")
        return 0
    loop = scenario.controller.loop
    lo, hi = out["search"]["scale_bounds"]
    print(f"{scenario.name}: {scenario.controller.type} at {loop.rate_hz:g} Hz as flown on the truth, delay "
          f"{loop.delay_steps} steps: nominal max |z| = {out['nominal_spectral_radius']:.6f} "
          f"({'stable' if out['nominal_stable'] else 'UNSTABLE'})")
    if not out["nominal_stable"]:
        print(f"{scenario.name}: {out['note']}")
        return 0
    print(f"stable for frequency scale s in [lo, hi] (omega_k -> s omega_k, zeta_k held, the others nominal), "
          f"searched over [{lo:g}, {hi:g}]; *: stable up to the search's bound")

    def ends(entry) -> str:
        a, b = entry["stable_scale"]
        return (f"{a:7.4f}{'*' if entry['lo_limited_by_search'] else ' '} "
                f"{b:7.4f}{'*' if entry['hi_limited_by_search'] else ' '}")

    print(f"{'mode':>4} {'label':8} {'f (Hz)':>8} {'s lo':>8} {'s hi':>8} {'f lo (Hz)':>10} {'f hi (Hz)':>10}")
    for m in out["modes"]:
        f_lo, f_hi = m["stable_frequency_hz"]
        print(f"{m['mode']:4d} {m['label']:8} {m['frequency_hz']:8.4f} {ends(m)} {f_lo:10.4f} {f_hi:10.4f}")
    print(f"{'all modes together':22} {ends(out['all_modes'])}")
    print(f"{'damping ratios (all)':22} {ends(out['damping'])}")
    if args.plot:
        print(f"wrote {args.plot}")
    return 0


def _hardware_text(m) -> str:
    """The wheel and estimator metrics of the summary line (empty without that hardware)."""
    extra, parts = m.extra, []
    if "peak_wheel_speed_fraction" in extra:
        parts.append(f"peak wheel speed {100 * extra['peak_wheel_speed_fraction']:.1f} % of limit")
    if "estimation_error_max_deg" in extra:
        parts.append(f"max estimation error {extra['estimation_error_max_deg']:.2g} deg, final bias error "
                     f"{extra['final_bias_error_deg_per_h']:.2g} deg/h")
    return "".join(", " + p for p in parts)


#: The files a run writes in its folder (:func:`write_run`).
RUN_FILES = ("summary.json", "timeseries.npz")
#: ``flexsat simulate --plots``: the pointing error's PSD, cumulative RMS and RPE against the window, per axis.
POINTING_PLOT = "pointing.png"


def write_run(run, out: Path, rerun: str | None, extra: dict, plots: bool = False, drop: tuple[str, ...] = ()) -> dict:
    """A run's ``summary.json`` (with ``extra`` keys), ``timeseries.npz``, recording and (``plots``) its
    :data:`POINTING_PLOT`, as one unit, removing the folder's files ``drop`` with it (an earlier run's plot this
    one could not draw); returns the summary."""
    from ..common.io import StagedOutputs, write_json

    summary = {**run.summary(), **extra}
    summary_name, series_name = RUN_FILES
    with StagedOutputs(out) as staged:  # summary, series, recording and plots: all or none
        run.result.write_npz(staged / series_name)
        for name in drop:
            staged.remove(name)
        if plots:
            from ..viz.plots import plot_pointing

            plot_pointing(run.result, run.scenario.pointing, run.model.omega / (2 * np.pi), staged / POINTING_PLOT)
        if rerun:
            from ..viz import telemetry

            telemetry.write_simulation(run, staged.file(rerun))
        write_json(staged / summary_name, summary)
    return summary


def _num(value, fmt: str, none: str = "-") -> str:
    return none if value is None else format(value, fmt)


def _warn(progress, who: str = ""):
    """A ``warn`` callback printing ``warning: ...`` lines on stderr (after closing a progress bar)."""
    import sys

    def warn(text: str) -> None:
        progress.close()
        print(f"warning: {who + ': ' if who else ''}{text}", file=sys.stderr)

    return warn


def _overridden(scenario, args: argparse.Namespace):
    """The scenario with the command line's [simulation] overrides (--t-final, --method)."""
    from ..app.scenario import replace_section

    changes = {k: v for k, v in (("t_final", args.t_final), ("method", args.method)) if v is not None}
    return replace_section(scenario, "simulation", **changes) if changes else scenario


#: The files ``flexsat compare`` writes beside the scenarios' folders (no scenario may be named so).
COMPARE_FILES = ("comparison.json", "attitude_error.png", "torque.png", "tip_deflection.png")


def _cmd_compare(args: argparse.Namespace, progress_cls, usage_error) -> int:
    from ..app.scenario import load_scenario
    from ..common.io import StagedOutputs, write_json
    from ..viz.plots import plot_comparison

    scenarios = [load_scenario(path) for path in args.scenarios]  # validate all before running any
    folded = [s.name.casefold() for s in scenarios]  # one folder each, on case-insensitive file systems too
    for i, sc in enumerate(scenarios):
        if folded.index(folded[i]) != i:
            other = scenarios[folded.index(folded[i])]
            raise usage_error(f"flexsat compare: error: {sc.source} and {other.source} share the name {sc.name!r} "
                              "(each scenario's results go to a folder of its name); give each a distinct 'name'")
        if folded[i] in COMPARE_FILES:
            raise usage_error(f"flexsat compare: error: {sc.source}: name = {sc.name!r} is a file compare writes; "
                              "choose another name")
    check_outputs("--out", args.out, COMPARE_FILES + tuple(f"{s.name}/{f}" for s in scenarios for f in RUN_FILES))
    scenarios = [_overridden(s, args) for s in scenarios]
    tunings = {}
    if args.tune:  # before any run: each baseline at its best tuning meeting the criteria the others are held to
        for i, sc in enumerate(scenarios):
            tuning = _tune_one(sc, progress_cls)
            if tuning is not None:
                tunings[sc.name] = tuning
                scenarios[i] = tuning.scenario(sc)
    out = Path(args.out)
    runs, rows = {}, []
    with StagedOutputs(out) as staged:  # every run's files, the table and the plots: all or none
        for sc in scenarios:
            run = _compare_one(sc, progress_cls)
            runs[sc.name] = run.result
            summary = run.summary()
            verdicts = summary["controller_design"]["criteria"]
            tuning = tunings.get(sc.name)
            rows.append({"scenario": sc.name, "controller": sc.controller.type, **run.metrics.to_dict(),
                         "criteria_passed": verdicts.get("passed"), "criteria_failed": verdicts.get("warnings", []),
                         "tuning": None if tuning is None else tuning.to_dict(), "warnings": list(run.warnings)})
            summary_name, series_name = RUN_FILES  # each run's summary and series, as simulate writes them
            run.result.write_npz(staged / f"{sc.name}/{series_name}")
            write_json(staged / f"{sc.name}/{summary_name}", summary)
        _print_comparison(rows)
        write_json(staged / "comparison.json", {"runs": rows})
        files = plot_comparison(runs, staged.dir)
    print(f"wrote {out / 'comparison.json'}, " + ", ".join(Path(f).name for f in files))
    return 0


def _tune_one(sc, progress_cls):
    """``compare --tune`` of one scenario: its bandwidth tuned under its ``[controller] criteria``
    (:func:`flexsat.app.tuning.tune_bandwidth`) and said in one line (stdout; a ``warning:`` on stderr when no
    value in the range meets them, the scenario then running as given); None for a type without a bandwidth
    (left as given). A failure names the scenario's file."""
    import sys

    from ..app.scenario import ScenarioError
    from ..app.tuning import tunable, tune_bandwidth

    if not tunable(sc):
        return None
    progress = progress_cls(f"{sc.name} tuning")
    try:
        t = tune_bandwidth(sc, progress=progress)
    except ValueError as exc:
        text = str(exc)
        raise ScenarioError(text if text.startswith(sc.source) else f"{sc.source}: {text}") from None
    finally:
        progress.close()
    searched = f"[{t.lo:.4g}, {t.hi:.4g}] {t.unit}"
    if t.tuned is None:
        print(f"warning: {sc.name}: no {t.parameter} in {searched} meets the [controller] criteria on design and "
              f"truth ({t.evaluations} evaluations); it runs as given ({t.given:.4g} {t.unit})", file=sys.stderr)
    else:
        top = "" if t.failed_above is not None else f", the top of the range searched {searched}"
        print(f"tuned {sc.name}: {t.parameter} {t.given:.4g} -> {t.tuned:.4g} {t.unit}, the largest meeting "
              f"[controller] criteria on design and truth{top} ({t.evaluations} evaluations)")
    return t


def _compare_one(sc, progress_cls):
    """One scenario of a comparison; a refusal or failure names the scenario's file."""
    from ..app.run import run_scenario
    from ..app.scenario import ScenarioError

    progress = progress_cls(f"{sc.name}")
    try:
        return run_scenario(sc, progress=progress, warn=_warn(progress, sc.name))
    except ValueError as exc:
        text = str(exc)
        raise ScenarioError(text if text.startswith(sc.source) else f"{sc.source}: {text}") from None
    except RuntimeError as exc:
        raise RuntimeError(f"{sc.source} ({sc.name}): {exc}") from None
    finally:
        progress.close()


def _print_comparison(rows: list[dict]) -> None:
    print(f"{'scenario':<22} {'controller':<10} {'settle (s)':>10} {'track (deg)':>11} {'final (deg)':>11} "
          f"{'resid tip (mm)':>14} {'peak T (N m)':>12} {'sat %':>6} {'solve ms med/max':>16} {'fallbacks':>9}")
    for r in rows:
        settle = _num(r["settling_time_s"], ".1f", "never")
        solve = (f"{1e3 * r['solve_time_median_s']:.2f}/{1e3 * r['solve_time_max_s']:.2f}"
                 if "solve_time_median_s" in r else "-")
        resid = None if r["residual_tip_amplitude_m"] is None else 1e3 * r["residual_tip_amplitude_m"]
        print(f"{r['scenario']:<22} {r['controller']:<10} {settle:>10} {_num(r['max_tracking_error_deg'], '.2e'):>11} "
              f"{_num(r['final_pointing_error_deg'], '.2e'):>11} {_num(resid, '.4f', 'n/a'):>14} "
              f"{r['max_torque_nm']:>12.3f} {100 * r['saturation_fraction']:>6.1f} {solve:>16} "
              f"{str(r.get('fallback_steps', '-')):>9}")


def viewer_url(web_port: int, grpc_port: int, host: str = "127.0.0.1") -> str:
    """The web viewer's address for a recording served on ``grpc_port``, with the WebGL renderer
    (the default WebGPU path fails on software-rendered browsers: "createBuffer failed").

    Parameters
    ----------
    web_port, grpc_port : int
    host : str
    """
    from urllib.parse import quote

    return f"http://{host}:{web_port}/?url={quote(f'rerun+http://{host}:{grpc_port}/proxy', safe='')}&renderer=webgl"


def _die_with_parent() -> None:  # pragma: no cover - runs in the child before exec
    """Linux: the viewer gets SIGTERM when flexsat dies, even by SIGKILL (prctl PR_SET_PDEATHSIG)."""
    import ctypes
    import signal

    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)
    except OSError:
        pass


def viewer_command() -> list[str]:
    """The rerun viewer executable: rerun-sdk's bundled binary itself (so that stopping it stops the
    servers; ``python -m rerun`` would run it as a grandchild), or ``python -m rerun`` without it."""
    import importlib.util
    import os
    import sys

    if os.environ.get("RERUN_CLI_PATH"):
        return [os.environ["RERUN_CLI_PATH"]]
    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin:
        binary = Path(spec.origin).parent / ("rerun.exe" if sys.platform.startswith("win") else "rerun")
        if binary.is_file():
            return [str(binary)]
    return [sys.executable, "-m", "rerun"]


def _stop(child) -> None:
    """End the viewer and anything it started (its own process group), politely then firmly."""
    import os
    import signal
    import subprocess

    if child.poll() is not None:
        return
    try:
        os.killpg(child.pid, signal.SIGTERM)
    except (ProcessLookupError, PermissionError, AttributeError):
        child.terminate()
    try:
        child.wait(timeout=5)
    except subprocess.TimeoutExpired:
        child.kill()
        child.wait()


def display_problem(environ) -> str | None:
    """Why the desktop viewer could open no window under ``environ`` (Linux), or None when a display answers:
    DISPLAY and WAYLAND_DISPLAY unset, or neither's server accepting a connection (the viewer itself then
    printed four lines of its logs and winit's "Failed to open connection to X server"). X11: the local socket
    /tmp/.X11-unix/XN (also Linux's abstract one) or TCP port 6000 + N of DISPLAY's host; Wayland: the socket
    WAYLAND_DISPLAY names, in XDG_RUNTIME_DIR when relative."""
    import os
    import re
    import socket

    x11, wayland = environ.get("DISPLAY"), environ.get("WAYLAND_DISPLAY")
    if not x11 and not wayland:
        return "DISPLAY and WAYLAND_DISPLAY are unset"

    def answers(family, address) -> bool:
        with socket.socket(family, socket.SOCK_STREAM) as s:
            s.settimeout(2.0)
            try:
                s.connect(address)
            except OSError:
                return False
            return True

    if wayland:
        where = wayland if os.path.isabs(wayland) else os.path.join(environ.get("XDG_RUNTIME_DIR", ""), wayland)
        if answers(socket.AF_UNIX, where):
            return None
    if x11:
        match = re.fullmatch(r"(?P<host>[^:]*):(?P<number>\d+)(\.\d+)?", x11)
        if match:
            host, number = match["host"], int(match["number"])
            if host in ("", "unix"):
                sockets = [f"/tmp/.X11-unix/X{number}", f"\0/tmp/.X11-unix/X{number}"]
                if any(answers(socket.AF_UNIX, a) for a in sockets):
                    return None
            if host not in ("unix",) and answers(socket.AF_INET, (host or "127.0.0.1", 6000 + number)):
                return None
        elif x11.startswith("/") and answers(socket.AF_UNIX, x11.split(":")[0]):  # macOS launchd style
            return None
    given = " and ".join(f"{k}={v}" for k, v in (("DISPLAY", x11), ("WAYLAND_DISPLAY", wayland)) if v)
    return f"{given}: no display server answers"


def _replay_options(args: argparse.Namespace, usage_error) -> tuple[object, str]:
    """Check replay's options before anything starts: the ports only with --web, each a port number
    and distinct, --bind an IP address. Returns the bind address and the host the URL names."""
    import ipaddress
    import socket

    def refuse(text: str):
        return usage_error(f"flexsat replay: error: {text}")

    if not args.web:
        given = [o for o, v in (("--port", args.port), ("--grpc-port", args.grpc_port)) if v is not None]
        if given:
            raise refuse(f"{', '.join(given)} without --web would have no effect (the desktop viewer serves no "
                         "ports); add --web or drop it")
    args.port = 9090 if args.port is None else args.port
    args.grpc_port = 9876 if args.grpc_port is None else args.grpc_port
    for name in ("port", "grpc_port"):
        if not 1 <= getattr(args, name) <= 65535:
            raise refuse(f"--{name.replace('_', '-')} {getattr(args, name)}: must be a port number in 1..65535")
    if args.web and args.port == args.grpc_port:
        raise refuse(f"--port and --grpc-port are both {args.port}: the web viewer and the recording need two ports")
    try:
        bind = ipaddress.ip_address(args.bind)
    except ValueError:
        raise refuse(f"--bind {args.bind!r}: must be an IP address (127.0.0.1, or 0.0.0.0 for every "
                     "interface)") from None
    if bind.is_loopback:
        host = str(bind)
    elif bind.is_unspecified:
        host = socket.gethostname()  # every interface: the URL names this machine as others reach it
    else:
        host = str(bind)
    return bind, f"[{host}]" if ":" in host else host


def _busy_port(bind, ports) -> int | None:
    """The first of ``ports`` that something already listens on at ``bind`` (None: all free)."""
    import socket

    family = socket.AF_INET6 if bind.version == 6 else socket.AF_INET
    for port in ports:
        with socket.socket(family, socket.SOCK_STREAM) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind((str(bind), port))
            except OSError:
                return port
    return None


def _cmd_replay(args: argparse.Namespace, usage_error) -> int:
    import os
    import subprocess
    import sys

    from ..viz.telemetry import recording_problem

    bind, host = _replay_options(args, usage_error)
    path = Path(args.file)
    if path.suffix != ".rrd" or not path.is_file():
        raise usage_error(f"flexsat replay: error: {args.file!r}: no such .rrd recording")
    problem = recording_problem(path)
    if problem:
        raise usage_error(f"flexsat replay: error: {args.file!r}: {problem}")
    # The viewer is a desktop window: it needs a display (X11/Wayland) or a browser (--web-viewer)
    cmd = [*viewer_command(), str(path), "--bind", str(bind)]
    if args.web:
        cmd += ["--web-viewer", "--web-viewer-port", str(args.port), "--port", str(args.grpc_port),
                "--renderer", "webgl"]
    if args.print_command:
        print(" ".join(cmd))
        return 0
    if not args.web and sys.platform.startswith("linux"):
        problem = display_problem(os.environ)
        if problem:
            raise usage_error(f"flexsat replay: error: no display ({problem}): use --web to serve the web viewer, "
                              f"or set DISPLAY to a running X server, or copy {path.name} to a desktop and run "
                              f"`rerun {path.name}`")
    if args.web:
        busy = _busy_port(bind, (args.port, args.grpc_port))
        if busy is not None:
            option = "--port" if busy == args.port else "--grpc-port"
            raise usage_error(f"flexsat replay: error: {option} {busy}: already in use on {bind}; choose another")
        if not bind.is_loopback:
            print(f"warning: --bind {bind} serves {path.name} to every host that can reach "
                  f"{'this machine' if bind.is_unspecified else bind}, unauthenticated", file=sys.stderr)
        print(f"serving {path.name}: open {viewer_url(args.port, args.grpc_port, host)}  (Ctrl-C stops it)", flush=True)
    linux = sys.platform.startswith("linux")
    child = subprocess.Popen(cmd, preexec_fn=_die_with_parent if linux else None, start_new_session=linux)
    try:
        return child.wait()
    finally:  # Ctrl-C or SIGTERM (flexsat.cli.main turns it into KeyboardInterrupt): the viewer ends with us
        _stop(child)


def register(sub, add_spacecraft_options, add_truncation_options, usage_error, progress_cls,
             spacecraft_from_args, positive_float, rrd_path) -> None:
    p = sub.add_parser("statespace", help="export the reduced model's A, B, C, D with signal names")
    add_spacecraft_options(p)
    add_truncation_options(p)
    p.add_argument("--modes", type=arg_type(ModelSpec, "modes"), default=None,
                   help="global modes kept (12 unless --inertia-fraction)")
    p.add_argument("--inertia-fraction", type=arg_type(ModelSpec, "inertia_fraction"), default=None,
                   help="keep modes until this share of the panels' x/y inertia is captured (e.g. 0.95)")
    p.add_argument("--damping", default="0.005", help="modal damping ratio: one value or one per mode, comma-separated")
    p.add_argument("--no-translation", action="store_true",
                   help="condense the hub translation out: 3 rotations + N modes, torque inputs (for LQR design)")
    p.add_argument("--outputs", choices=("standard", "full-state"), default="standard",
                   help="standard (attitude, rates, tips, modal coordinates) or full-state (every state, C = I)")
    p.add_argument("--dt", type=positive_float("dt"), default=None, metavar="DT",
                   help=f"zero-order-hold discrete model with sample time DT, s, in (0, {EXPORT_MAX_DT_S:g}] "
                   "(default: continuous)")
    p.add_argument("--out", required=True, type=output_file(".npz", ".mat"), help="FILE.npz or FILE.mat")
    p.set_defaults(func=lambda a: _cmd_statespace(a, spacecraft_from_args, usage_error))

    p = sub.add_parser("scenarios", help="list the shipped scenarios (run one by name: flexsat simulate NAME)")
    p.add_argument("--json", action="store_true", help="print name, description and file as JSON")
    p.set_defaults(func=_cmd_scenarios)

    p = sub.add_parser("simulate", help="run a slew scenario (default: Table 2 spacecraft, 30 deg about y)")
    p.add_argument("scenario", nargs="?", help="scenario TOML file or shipped scenario name (default: built-in)")
    p.add_argument("--out", type=output_folder, default="simulate-out",
                   help="folder for summary.json and timeseries.npz")
    p.add_argument("--t-final", type=arg_type(SimulationOptions, "t_final"), help="override [simulation] t_final, s")
    p.add_argument("--method", choices=list(PLANTS), help="override [simulation] method")
    p.add_argument("--rerun", metavar="FILE.rrd", type=rrd_path, help="also write a rerun recording")
    p.add_argument("--plots", action="store_true", help=f"also write {POINTING_PLOT}: per axis the pointing error's "
                   "PSD and cumulative RMS (modes marked) and the RPE against the window length")
    p.set_defaults(func=lambda a: _cmd_simulate(a, progress_cls))

    p = sub.add_parser("margins", help="gain, phase, delay and disk margins of a scenario's sampled loop, every 0 dB "
                       "crossing (design and truth)")
    p.add_argument("scenario", nargs="?", help="scenario TOML file (default: built-in)")
    p.add_argument("--json", action="store_true", help="print the margins as JSON (summary.json's layout)")
    p.add_argument("--plot", metavar="FILE.png", type=output_file(".png"),
                   help="write the loop's Bode plot (modes marked) and Nichols chart")
    p.set_defaults(func=lambda a: _cmd_margins(a, usage_error))

    p = sub.add_parser("robustness", help="the modal frequency and damping scales over which the loop as flown "
                                          "on the truth stays stable")
    p.add_argument("scenario", nargs="?", help="scenario TOML file or shipped scenario name (default: built-in)")
    p.add_argument("--json", action="store_true", help="print the intervals as JSON (summary.json's layout)")
    p.add_argument("--plot", metavar="FILE.png", type=output_file(".png"),
                   help="write the spectral radius against the scale, each mode and all together")
    p.set_defaults(func=lambda a: _cmd_robustness(a, usage_error, progress_cls))

    p = sub.add_parser("noise", help="the jitter at rest predicted from the noise sources: the steady-state "
                                     "attitude error, its RPE over [pointing] window_s and each source's share")
    p.add_argument("scenario", nargs="?", help="scenario TOML file or shipped scenario name (default: built-in)")
    p.add_argument("--json", action="store_true", help="print the prediction as JSON")
    p.add_argument("--plot", metavar="FILE.png", type=output_file(".png"),
                   help="write the PSD per axis and its cumulative RMS (modes marked) and the RPE against the window")
    p.set_defaults(func=_cmd_noise)

    p = sub.add_parser("compare", help="run several scenarios and compare their metrics and plots")
    p.add_argument("scenarios", nargs="+", help="scenario TOML files or shipped scenario names")
    p.add_argument("--out", type=output_folder, default="compare-out",
                   help="folder for comparison.json and the PNG plots")
    p.add_argument("--t-final", type=arg_type(SimulationOptions, "t_final"),
                   help="override every [simulation] t_final, s")
    p.add_argument("--method", choices=list(PLANTS), help="override every [simulation] method")
    p.add_argument("--tune", action="store_true",
                   help="first tune each rigid baseline (pd, shaped): the largest bandwidth in [given/10, 2 x given] "
                        "meeting its [controller] criteria on design and truth")
    p.set_defaults(func=lambda a: _cmd_compare(a, progress_cls, usage_error))

    p = sub.add_parser("replay", help="open a recording (.rrd) in the rerun viewer (needs a display)")
    p.add_argument("file", help="FILE.rrd written by --rerun")
    p.add_argument("--web", action="store_true", help="serve the web viewer instead of opening a window")
    p.add_argument("--print-command", action="store_true", help="print the viewer command instead of running it")
    p.add_argument("--bind", default="127.0.0.1",
                   help="address the viewer's servers listen on (127.0.0.1; 0.0.0.0 for every interface)")
    p.add_argument("--port", type=int, default=None, help="web viewer HTTP port with --web (9090)")
    p.add_argument("--grpc-port", type=int, default=None, help="port the recording is served on with --web (9876)")
    p.set_defaults(func=lambda a: _cmd_replay(a, usage_error))

