"""The ``flexsat`` command line.

Every subcommand validates its arguments; bad input prints one line to stderr and exits 2.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import signal
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from ..common.params import arg_type
from ..model.reduced import ModelSpec
from ..structure.spacecraft import Hub, Panel, Spacecraft
from .interrupt import INTERRUPTED, INTERRUPTED_STATUS, interrupted_early
from .outputs import check_outputs, output_folder, rrd_path

__all__ = ["main"]


class UsageError(Exception):
    """A bad command-line argument (exit status 2)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, no usage block
        raise UsageError(f"{self.prog}: error: {message}")


class Progress:
    """A one-line progress bar on stderr, shown only if the job runs for more than ``delay`` s."""

    def __init__(self, label: str, enabled: bool = True, delay: float = 1.0) -> None:
        self.label = label
        self.enabled = enabled and sys.stderr.isatty()
        self.start = time.perf_counter()
        self.delay = delay
        self.shown = False

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled or time.perf_counter() - self.start < self.delay:
            return
        width = 30
        fill = int(width * done / max(total, 1))
        sys.stderr.write(f"\r{self.label} [{'#' * fill}{'.' * (width - fill)}] {done}/{total}")
        sys.stderr.flush()
        self.shown = True
        if done >= total:
            self.close()

    def close(self) -> None:
        if self.shown:
            sys.stderr.write("\n")
            self.shown = False


# ---------------------------------------------------------------- argument types


def _positive_float(name: str) -> Callable[[str], float]:
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}={text!r}: must be a number") from None
        if not np.isfinite(value) or value <= 0:
            raise argparse.ArgumentTypeError(f"{name}={text!r}: must be a finite number > 0")
        return value

    return parse


def _finite_float(name: str) -> Callable[[str], float]:
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}={text!r}: must be a number") from None
        if not np.isfinite(value):
            raise argparse.ArgumentTypeError(f"{name}={text!r}: must be a finite number")
        return value

    return parse


def _int_range(name: str, lo: int, hi: int) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}={text!r}: must be an integer in {lo}..{hi}") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"{name}={text!r}: must be an integer in {lo}..{hi}")
        return value

    return parse


#: The longest sweep accepted: about 20 s on two cores at (11, 7).
MAX_SWEEP_POINTS = 10_000
#: Seconds after which a Ctrl-C lost in a callback is sent again (:func:`_redeliver`).
REDELIVER_S = 0.005


def _int_list(name: str) -> Callable[[str], list[int]]:
    def parse(text: str) -> list[int]:
        out: list[int] = []
        for part in text.split(","):
            if ".." in part:
                lo, _, hi = part.partition("..")
                if not (lo.strip().isdigit() and hi.strip().isdigit()) or int(lo) > int(hi):
                    raise argparse.ArgumentTypeError(f"{name}={text!r}: use a list like 3,5,7 or a range 3..13")
                out.extend(range(int(lo), int(hi) + 1))
            elif part.strip().isdigit() and int(part) >= 1:
                out.append(int(part))
            else:
                raise argparse.ArgumentTypeError(f"{name}={text!r}: use positive integers like 3,5,7 or 3..13")
        return out

    return parse


def _add_spacecraft_options(p: argparse.ArgumentParser) -> None:
    # each type is the declaration's own check (flexsat.common.params.arg_type): the bounds of the Python API
    g = p.add_argument_group("spacecraft (defaults: Table 2)")
    g.add_argument("--length", type=arg_type(Panel, "length"), help="panel length L, m (8)")
    g.add_argument("--width", type=arg_type(Panel, "width"), help="panel width 2b, m (2)")
    g.add_argument("--hub-mass", type=arg_type(Hub, "mass"), help="hub mass m_R, kg (150)")
    g.add_argument("--hub-inertia", type=arg_type(Hub, "inertia"), metavar="J|Jx,Jy,Jz",
                   help="hub principal inertia, kg m^2 (100)")
    g.add_argument("--length-left", type=arg_type(Panel, "length", "panel_length_left"),
                   help="left panel length, m (default: --length)")
    g.add_argument("--width-left", type=arg_type(Panel, "width", "panel_width_left"),
                   help="left panel width, m (default: --width)")
    g.add_argument("--single-wing", action="store_true", help="the right panel only (no left panel)")
    g.add_argument("--drive-angle", type=arg_type(Spacecraft, "drive_angle_deg"), metavar="BETA",
                   help="solar-array drive angle of both panels about x, deg (0)")
    g.add_argument("--drive-angle-left", type=arg_type(Spacecraft, "drive_angle_left_deg"), metavar="BETA",
                   help="the left panel's drive angle, deg (default: --drive-angle)")


def _add_truncation_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mt", type=arg_type(ModelSpec, "mt"), default=None,
                   help="length polynomials m_t (11; modes, statespace: the basis that resolves the modes)")
    p.add_argument("--nt", type=arg_type(ModelSpec, "nt"), default=None, help="width polynomials n_t (7; as --mt)")


def _truncation(args: argparse.Namespace) -> tuple[int, int]:
    """--mt, --nt, each the paper's 11, 7 when not given."""
    return (11 if args.mt is None else args.mt), (7 if args.nt is None else args.nt)


def _modes_basis(args: argparse.Namespace, sc: Spacecraft) -> tuple[int, int, dict | None]:
    """``flexsat modes``' basis: --mt/--nt as given (the paper's 11, 7 for the one not given; a truncation
    study lists what it asks), or, with neither, the one that resolves the modes listed
    (:meth:`flexsat.model.reduced.ModelSpec.basis`; (11, 7) and a warning where no basis resolves that many)."""
    from ..common.params import ParameterError
    from ..model.reduced import MAX_MODES

    if args.cantilever or args.mt is not None or args.nt is not None:
        return (*_truncation(args), None)
    spec = ModelSpec(modes=min(args.count, MAX_MODES))
    try:
        choice = spec.basis(sc)
    except ParameterError as exc:
        if exc.key != "modes":
            raise
        print(f"warning: flexsat modes: --count {args.count}: {exc.reason}; listed on (11, 7)", file=sys.stderr)
        return 11, 7, None
    return choice.mt, choice.nt, choice.to_dict()


def spacecraft_from_args(args: argparse.Namespace) -> Spacecraft:
    return Spacecraft.from_parameters(_spacecraft_params(args))


def _spacecraft_params(args: argparse.Namespace) -> dict[str, object]:
    """The flat spacecraft parameters the command line gives (names of ``Spacecraft.PARAMETERS``)."""
    params: dict[str, object] = {}
    for opt, name in (("length", "panel_length"), ("width", "panel_width"),
                      ("hub_mass", "hub_mass"), ("hub_inertia", "hub_inertia"),
                      ("length_left", "panel_length_left"), ("width_left", "panel_width_left"),
                      ("drive_angle", "drive_angle_deg"), ("drive_angle_left", "drive_angle_left_deg")):
        value = getattr(args, opt, None)
        if value is not None:
            params[name] = value
    if getattr(args, "single_wing", False):
        if "panel_length_left" in params or "panel_width_left" in params:
            raise UsageError("flexsat: error: --single-wing has no left panel: drop --length-left/--width-left")
        if "drive_angle_left_deg" in params:
            raise UsageError("flexsat: error: --single-wing has no left panel: drop --drive-angle-left")
        params["panels"] = "right"
    return params


# ---------------------------------------------------------------- subcommands


def _cmd_modes(args: argparse.Namespace) -> int:
    from ..structure.cantilever import solve_cantilever_modes
    from ..structure.modes import solve_global_modes

    if args.cantilever:  # one panel on a hub that cannot move: options that cannot take effect
        idle = [o for o, v in (("--identities", args.identities), ("--rerun", args.rerun),
                               ("--length-left", args.length_left), ("--width-left", args.width_left),
                               ("--single-wing", args.single_wing), ("--hub-mass", args.hub_mass),
                               ("--hub-inertia", args.hub_inertia)) if v]
        if idle:
            raise UsageError(f"flexsat modes: error: --cantilever solves the right panel clamped to a fixed hub: "
                             f"{', '.join(idle)} would have no effect (the modal identities and the animation are "
                             "of the global modes; the left panel and the hub do not enter); drop it")
    sc = spacecraft_from_args(args)
    args.mt, args.nt, basis = _modes_basis(args, sc)
    if args.cantilever:
        result = solve_cantilever_modes(sc, args.mt, args.nt)
        rows = result.summary(args.count)
    else:
        modes = solve_global_modes(sc, args.mt, args.nt)
        rows = modes.summary(args.count)
        if args.identities:
            from ..structure.modal_identities import modal_identities

            ident = modal_identities(modes)
            for i, row in enumerate(rows):
                row["momentum_z"] = float(ident.momentum[i])
                row["angular_momentum_x"] = float(ident.angular_momentum[i, 0])
                row["angular_momentum_y"] = float(ident.angular_momentum[i, 1])
                row["effective_fraction"] = dict(zip(("z", "x", "y"), ident.effective_fraction[i].tolist(),
                                                     strict=True))
                row["cumulative_fraction"] = dict(zip(("z", "x", "y"), ident.cumulative_fraction[i].tolist(),
                                                      strict=True))
        if args.rerun:
            from ..viz import telemetry

            telemetry.write_mode_animation(modes, args.rerun, count=args.count)
    if args.json:
        out = {"mt": args.mt, "nt": args.nt, "basis": basis, "cantilever": bool(args.cantilever),
               "spacecraft": sc.parameters(), "modes": rows}
        print(json.dumps(out))
        return 0
    kind = "hub-fixed (cantilever) panel modes" if args.cantilever else "global modes"
    left = sc.left_panel
    equal = sc.panels == "both" and (sc.panel_left is None or sc.panel_left == sc.panel)
    panels = (f"L = {sc.panel.length:g} m, 2b = {sc.panel.width:g} m" if equal else
              f"right L = {sc.panel.length:g} m, 2b = {sc.panel.width:g} m; " +
              ("no left panel (single wing)" if left is None else f"left L = {left.length:g} m, 2b = {left.width:g} m")
              + f"; centre of mass x = {sc.center_of_mass[0]:.4g} m")
    betas = [sc.drive_angle_deg] + ([] if sc.drive_angle_left_deg is None else [sc.drive_angle_left_deg])
    drive = "" if not any(betas) else ("; drive angle beta = " + " (right), ".join(f"{b:g}" for b in betas)
                                       + (" (left)" if len(betas) > 1 else "") + " deg")
    print(f"{kind}: {panels}, m_R = {sc.hub.mass:g} kg, "
          f"J = {', '.join(f'{j:g}' for j in sc.hub.inertia)} kg m^2{drive}; m_t = {args.mt}, n_t = {args.nt}"
          + (f" ({basis['reason']})" if basis and ((args.mt, args.nt) != (11, 7) or not basis["resolves"]) else ""))
    extra = "" if not args.identities else (
        f"  {'P_z':>9} {'H_x':>9} {'H_y':>9}  {'captured z/x/y inertia (cumulative)':>36}")
    print(f"{'order':>5}  {'frequency (Hz)':>14}  {'label':<8}  {'coupled':<8}{extra}".rstrip())
    for row in rows:
        coupled = ", ".join(row["coupled"]) or "-"
        line = f"{row['order']:>5}  {row['frequency_hz']:>14.5f}  {row['label']:<8}  {coupled:<8}"
        if args.identities:
            cum = row["cumulative_fraction"]
            line += (f"  {row['momentum_z']:>9.4f} {row['angular_momentum_x']:>9.4f} "
                     f"{row['angular_momentum_y']:>9.4f}  {cum['z']:>11.1%} {cum['x']:>11.1%} {cum['y']:>11.1%}")
        print(line.rstrip())
    if args.rerun:
        print(f"wrote {args.rerun}")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from ..structure.sweep import SIGNED, SWEEP_PARAMETERS, sweep

    check_outputs("--out", args.out, ("sweep.json", "sweep.png"))
    robust_scenario = None
    if args.design_at is not None or args.scenario is not None:
        if args.parameter != "drive-angle":
            raise UsageError("flexsat sweep: error: --design-at and --scenario apply to the drive-angle sweep only")
        if args.design_at is None:
            raise UsageError("flexsat sweep: error: --scenario needs --design-at BETA (the design's drive angle)")
        import dataclasses

        from ..app.scenario import default_scenario, load_scenario

        robust_scenario = load_scenario(args.scenario) if args.scenario else default_scenario()
        given = _spacecraft_params(args)
        if given:
            robust_scenario = dataclasses.replace(robust_scenario,
                                                  spacecraft=robust_scenario.spacecraft.replace(**given))
        sc = robust_scenario.spacecraft
    else:
        sc = spacecraft_from_args(args)
    if args.parameter not in SIGNED and (args.start <= 0 or args.stop <= 0):
        raise UsageError(f"flexsat sweep: error: --start and --stop of {args.parameter} must be > 0")
    if args.log and args.parameter in SIGNED:
        raise UsageError(f"flexsat sweep: error: --log does not apply to the {args.parameter} sweep (deg)")
    if args.stop <= args.start:
        raise UsageError(f"flexsat sweep: --stop={args.stop:g} must be greater than --start={args.start:g}")
    if args.scale_hub_mass and args.parameter != "hub-inertia":
        raise UsageError("flexsat sweep: error: --scale-hub-mass applies only to the hub-inertia sweep")
    swept = {"length": "length", "hub-inertia": "hub_inertia", "length-left": "length_left",
             "drive-angle": "drive_angle", "drive-angle-left": "drive_angle_left"}[args.parameter]
    if getattr(args, swept) is not None:
        raise UsageError(f"flexsat sweep: error: --{args.parameter}: it is the swept parameter (--start .. --stop); "
                         "drop it")
    spacing = np.geomspace if args.log else np.linspace
    values = spacing(args.start, args.stop, args.points)
    progress = Progress("sweep", enabled=not args.json)
    try:
        result = sweep(sc, args.parameter, values, count=args.count, mt=_truncation(args)[0], nt=_truncation(args)[1],
                       scale_hub_mass=args.scale_hub_mass, progress=progress)
    finally:
        progress.close()
    data = result.to_dict()
    robust = None
    if robust_scenario is not None:
        from ..app.robustness import drive_angle_robustness

        robust = drive_angle_robustness(robust_scenario, values, args.design_at)
        data["robustness"] = robust.to_dict()
    out = Path(args.out)
    from ..common.io import StagedOutputs, write_json
    from ..viz.plots import plot_sweep

    with StagedOutputs(out) as staged:
        write_json(staged / "sweep.json", data)
        plot_sweep(result, staged / "sweep.png")
    if args.json:
        print(json.dumps(data))
        return 0
    unit = SWEEP_PARAMETERS[args.parameter][0]
    print(f"swept {args.parameter} over {args.points} points ({args.start:g} .. {args.stop:g} {unit}); "
          f"curves: {', '.join(result.labels)}")
    coarse = []
    for e in result.events:
        k = int(np.clip(np.searchsorted(values, e.value), 1, values.size - 1))
        half = 0.5 * (values[k] - values[k - 1])  # the event lies between two sweep points
        print(f"  {e.kind:<8} {e.curves[0]:>8} / {e.curves[1]:<8} at {e.value:10.4g} {unit} (+- {half:.2g}) "
              f"({e.frequency_hz:.4f} Hz, gap {e.gap_hz:.2e} Hz)")
        if half > 0.05 * (abs(values[-1] - values[0]) if args.parameter in SIGNED else abs(e.value)):
            coarse.append(e)
    if coarse:
        print(f"warning: {len(coarse)} event(s) located only to within +-5 % or worse of their {args.parameter} "
              f"by {args.points} points; use more --points", file=sys.stderr)
    if not result.events:
        print("  no veering or crossing among the tracked curves")
    if robust is not None:
        _print_robustness(robust)
    print(f"wrote {out / 'sweep.json'} and {out / 'sweep.png'}")
    return 0


def _print_robustness(robust) -> None:
    print(f"{robust.controller} designed at beta = {robust.design_at_deg:g} deg, sampled closed loop at "
          f"{robust.rate_hz:g} Hz on the truth at each beta:")
    print(f"  {'beta (deg)':>10}  {'max |z|':>9}  {'min zeta':>9}  stable")
    for b, r, z, ok in zip(robust.angles_deg, robust.spectral_radius, robust.min_damping, robust.stable, strict=True):
        print(f"  {b:>10.4g}  {r:>9.6f}  {z:>9.5f}  {'yes' if ok else 'NO'}")
    bad = robust.angles_deg[~robust.stable]
    if bad.size:
        print(f"warning: the {robust.controller} design of beta = {robust.design_at_deg:g} deg is unstable at "
              f"{bad.size} of {robust.angles_deg.size} drive angles ({bad.min():g} .. {bad.max():g} deg)",
              file=sys.stderr)


def _cmd_convergence(args: argparse.Namespace) -> int:
    from ..common.io import StagedOutputs, write_json
    from ..structure.convergence import convergence_study
    from ..viz.plots import plot_convergence

    check_outputs("--out", args.out, ("convergence.json", "convergence.png"))
    sc = spacecraft_from_args(args)
    progress = Progress("convergence")
    try:
        result = convergence_study(sc, orders=args.orders, mt_values=args.mt_values,
                                   nt_values=args.nt_values, reference=(args.ref_mt, args.ref_nt),
                                   progress=progress)
    finally:
        progress.close()
    out = Path(args.out)
    with StagedOutputs(out) as staged:
        write_json(staged / "convergence.json", result.to_dict())
        plot_convergence(result, staged / "convergence.png")
    for k, order in enumerate(result.orders):
        print(f"frequency {order} ({result.labels[k]}): reference ({result.reference[0]}x{result.reference[1]}) = "
              f"{result.exact_hz[k]:.5f} Hz; Rt (%) rows m_t, columns n_t")
        print("  m_t\\n_t " + " ".join(f"{n:>8d}" for n in result.nt_values))
        for i, mt in enumerate(result.mt_values):
            print(f"  {mt:>7d} " + " ".join(f"{v:8.4f}" for v in result.tolerance_percent[k, i]))
    print(f"wrote {out / 'convergence.json'} and {out / 'convergence.png'}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="flexsat", description="Flexible-spacecraft global modes, models and slews.")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser, required=True)

    p = sub.add_parser("modes", help="global modes of the hub-plate spacecraft (Table 3, Table 5)")
    _add_spacecraft_options(p)
    _add_truncation_options(p)
    p.add_argument("--count", type=_int_range("count", 1, 10000), default=8, help="modes to list (8)")
    p.add_argument("--cantilever", action="store_true", help="hub-fixed panel modes instead (Table 6)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--identities", action="store_true",
                   help="add modal momentum coefficients (kg^1/2, kg^1/2 m) and captured mass/inertia fractions")
    p.add_argument("--rerun", metavar="FILE.rrd", type=rrd_path, help="write a rerun recording animating each mode")
    p.set_defaults(func=_cmd_modes)

    p = sub.add_parser("sweep", help="frequencies against hub inertia or panel length (Figs. 11-13)")
    from ..structure.sweep import SWEEP_PARAMETERS

    p.add_argument("parameter", choices=list(SWEEP_PARAMETERS))
    p.add_argument("--start", type=_finite_float("start"), required=True, help="first value (kg m^2, m or deg)")
    p.add_argument("--stop", type=_finite_float("stop"), required=True, help="last value")
    p.add_argument("--points", type=_int_range("points", 2, MAX_SWEEP_POINTS), default=100,
                   help=f"N points (100; at most {MAX_SWEEP_POINTS}, about 20 s)")
    p.add_argument("--log", action="store_true", help="logarithmic spacing")
    p.add_argument("--scale-hub-mass", action="store_true",
                   help="hub-inertia sweep: m_R of a solid cube of fixed size, m_R = 6 J / (2 r0)^2")
    p.add_argument("--count", type=_int_range("count", 1, 100), default=8, help="curves (8)")
    p.add_argument("--out", type=output_folder, default="sweep-out", help="folder for sweep.json and sweep.png")
    p.add_argument("--json", action="store_true", help="also print the JSON")
    p.add_argument("--design-at", type=arg_type(Spacecraft, "drive_angle_deg", "design_at"), metavar="BETA",
                   help="drive-angle sweep: also check the closed loop of a controller designed at this angle, deg, "
                        "at every swept angle")
    p.add_argument("--scenario", metavar="FILE.toml",
                   help="with --design-at: the controller, model and spacecraft (default: the built-in scenario)")
    _add_spacecraft_options(p)
    _add_truncation_options(p)
    p.set_defaults(func=_cmd_sweep)

    p = sub.add_parser("convergence", help="relative tolerance over (m_t, n_t), Eq. (38) (Figs. 7-8)")
    _add_spacecraft_options(p)
    p.add_argument("--orders", type=_int_list("orders"), default=[2, 8], help="frequency orders (2,8)")
    p.add_argument("--mt-values", type=_int_list("mt-values"), default=list(range(3, 14)),
                   help="m_t grid (3..13)")
    p.add_argument("--nt-values", type=_int_list("nt-values"), default=list(range(3, 14)),
                   help="n_t grid (3..13)")
    p.add_argument("--ref-mt", type=arg_type(ModelSpec, "mt", "ref_mt"), default=13, help="reference m_t (13)")
    p.add_argument("--ref-nt", type=arg_type(ModelSpec, "nt", "ref_nt"), default=13, help="reference n_t (13)")
    p.add_argument("--out", type=output_folder, default="convergence-out", help="folder for convergence.json/.png")
    p.set_defaults(func=_cmd_convergence)

    from . import simulate as cli_sim

    cli_sim.register(sub, _add_spacecraft_options, _add_truncation_options, UsageError, Progress,
                     spacecraft_from_args, _positive_float, rrd_path)
    from . import campaign as cli_campaign

    cli_campaign.register(sub, UsageError, cli_sim.write_run)
    return parser


def main(argv: Sequence[str] | None = None, *, exiting: bool = False) -> int:
    """Run one ``flexsat`` command; returns the exit status (0, 1 failed, 2 bad input, 130 interrupted).

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments (default: ``sys.argv[1:]``).
    exiting : bool
        The process ends with this command (:func:`script`): once interrupted, a further Ctrl-C is
        ignored, so that a second SIGINT during the clean-up or the exit cannot turn the status 130
        into death by the signal (-2) after the one line is printed.
    """
    from ..common.blas import one_blas_thread

    parser = build_parser()
    previous = signal.signal(signal.SIGTERM, functools.partial(_terminate, owner=os.getpid())) \
        if _main_thread() else None
    try:
        _handle_sigint()
        args = parser.parse_args(argv)
        # BLAS on one thread, scipy's too when a command loads it (flexsat.common.blas)
        with one_blas_thread():
            return int(args.func(args) or 0)
    except UsageError as exc:
        print(" ".join(str(exc).split()), file=sys.stderr)
        return 2
    except ValueError as exc:
        print("flexsat: error: " + " ".join(str(exc).split()), file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader of our output went away (e.g. `| head`): not an error of ours
        sys.stderr.close()
        return 0
    except OSError as exc:  # an unreadable input or unwritable output path
        where = f" {exc.filename}:" if exc.filename else ""
        print(f"flexsat: error:{where} {exc.strerror or exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:  # e.g. an integration that failed
        print("flexsat: failed: " + " ".join(str(exc).split()), file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        if exiting and _main_thread():
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        print(INTERRUPTED, file=sys.stderr)
        return INTERRUPTED_STATUS
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def script() -> None:
    """The ``flexsat`` console command: :func:`main` on ``sys.argv``, then exit with its status.

    A Ctrl-C that lands inside a weak-reference callback or a finalizer (an import's module lock, for one) is
    "ignored" by Python: printed as ``Exception ignored ... KeyboardInterrupt`` and lost, so the command would
    run on and end with status 0. :func:`_redeliver` sends it again, to be raised outside the callback.
    Once the command has returned (its outputs committed, or discarded when interrupted), a Ctrl-C is
    ignored: one arriving while the interpreter tears down (Dask's threads, weak-reference callbacks)
    would print a stray traceback after the command's own last line."""
    if _main_thread():
        sys.unraisablehook = functools.partial(_redeliver, owner=os.getpid())
    status = main(exiting=True)
    if _main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    sys.exit(status)


def _redeliver(unraisable, default=sys.unraisablehook, owner: int | None = None) -> None:
    """``sys.unraisablehook`` of the command: a KeyboardInterrupt raised where Python cannot propagate it is
    sent again as SIGINT a few milliseconds later, from a timer thread (raised in the hook it would be lost
    too), so it lands outside the callback (nothing if SIGINT is ignored by then); anything else goes to the
    default hook. ``owner`` is the command's process id: a process forked from it (a campaign's Dask worker
    when Dask is set to fork, :func:`flexsat.cli.campaign.worker_start_method`) inherits the hook and gets
    Python's default instead."""
    if isinstance(unraisable.exc_value, KeyboardInterrupt) and owner in (None, os.getpid()):
        import threading

        timer = threading.Timer(REDELIVER_S, os.kill, (os.getpid(), signal.SIGINT))
        timer.daemon = True
        timer.start()
        return
    default(unraisable)


def _terminate(signum, frame, owner: int | None = None) -> None:
    """SIGTERM ends a run as Ctrl-C does: outputs not yet committed are discarded, earlier ones kept.

    ``owner`` is the command's process id. A process forked from it (a campaign's Dask worker when Dask is set
    to fork) inherits this handler; there SIGTERM takes its default action again, at once: the worker ends as a
    spawned one would.
    (Raised as a KeyboardInterrupt, it could land in a worker already winding down from a Ctrl-C and be lost,
    and the command's exit would wait on that worker for ever.)"""
    if owner not in (None, os.getpid()):
        signal.signal(signum, signal.SIG_DFL)
        os.kill(os.getpid(), signum)
        return
    raise KeyboardInterrupt


def _handle_sigint() -> None:
    """From here on a Ctrl-C is the command's to handle, as a KeyboardInterrupt (outputs not committed are
    discarded, :func:`main` prints the one line): SIGINT back to Python's handler from the console command's
    :func:`flexsat.cli.interrupt.interrupted_early`, which ended the process at once during the imports. Any
    other handler (a program's, or SIGINT ignored) is left as it is."""
    if signal.getsignal(signal.SIGINT) is interrupted_early:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


if __name__ == "__main__":
    script()
