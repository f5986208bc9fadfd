"""The cost curve: ``flexsat simulate`` against the mode count, through the command line, as JSON and a PNG.

For each mode count of ``--modes`` (default 6, 12, 24, 48, 96, 200) the default scenario (nonlinear LQG slew,
10 Hz) with ``[model] modes`` on a Ritz basis that resolves them (:data:`bench_fixed_cost.BASIS`) runs as a
user runs it (``python -m flexsat simulate FILE --out DIR``, a new process) on an empty cache
(``XDG_CACHE_HOME`` a new folder), and the built-in 12-mode default is the peer in the same run:

* ``cold_s``: the first 15 s run on the empty cache (modal solve, design, compiles, margins, robustness, outputs);
* ``fixed_s``: the same run again, warm (what every run pays: start-up, cached design, checks, outputs);
* ``times_real_time``: (T_long - T_short) / (wall_long - wall_short), warm, best of two each, T_short = 15 s,
  T_long = 3615 s, or 36015 s where the 3615 s run's stepping took < 0.3 s (the fixed cost cancels: the
  stepping's real-time factor, as :mod:`bench_cli`; null when the difference is below 10 ms, the noise);
* ``peak_rss_mb``: the largest resident memory of the cold run (``os.wait4``'s rusage of that child);
* ``refused``: the CLI's error line where a size is refused (nothing else is run for it), ``timed_out_s``
  where a run took longer than ``--timeout``.

The curve is drawn to ``--plot`` (default docs/modes_curve.png). Run:
``python benchmarks/bench_modes_curve.py [--modes 6,12,24,48,96,200] [--timeout 150] [--plot FILE.png]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_fixed_cost import basis, scenario_text  # noqa: E402

MODES = (6, 12, 24, 48, 96, 200)
T_SHORT = 15.0
#: The long runs, s: the second (10 times longer) only where the first's stepping took < MIN_STEPPING_S.
T_LONGS = (3615.0, 36015.0)
MIN_STEPPING_S = 0.3
DOCS = Path(__file__).resolve().parent.parent / "docs"


class Refused(Exception):
    """The CLI refused the run (exit 2): its one error line."""


class TimedOut(Exception):
    """The run took longer than the timeout (s)."""


def _run(args: list[str], env: dict, timeout: float) -> tuple[float, float]:
    """Wall time (s) and peak resident memory (MB) of one ``flexsat simulate``; raises :class:`Refused` (exit 2),
    :class:`TimedOut` or ``RuntimeError`` (any other failure)."""
    with tempfile.TemporaryFile("w+") as err:
        start = time.perf_counter()
        proc = subprocess.Popen([sys.executable, "-m", "flexsat", "simulate", *args], env=env,
                                stdout=subprocess.DEVNULL, stderr=err, text=True)
        while True:  # poll with wait4: the rusage of this child alone (getrusage(CHILDREN) is the max of all)
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                break
            if time.perf_counter() - start > timeout:
                proc.kill()
                os.wait4(proc.pid, 0)
                proc.returncode = -9
                raise TimedOut(timeout)
            time.sleep(0.02)
        wall = time.perf_counter() - start
        proc.returncode = os.waitstatus_to_exitcode(status)
        err.seek(0)
        text = err.read().strip()
    if proc.returncode == 2:
        raise Refused(text.splitlines()[-1] if text else "exit 2")
    if proc.returncode != 0:
        raise RuntimeError(f"flexsat simulate {' '.join(args)} failed ({proc.returncode}): {text[-400:]}")
    return wall, usage.ru_maxrss / 1024


def case(modes: int | None, timeout: float) -> dict:
    """Cold, fixed and stepping cost and peak memory of one size (``None``: the built-in default, the peer)."""
    out: dict = {"modes": 12 if modes is None else modes,
                 "basis": [11, 7] if modes is None else list(basis(modes))}
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, XDG_CACHE_HOME=str(Path(tmp) / "cache"))
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        args = []
        if modes is not None:
            path = Path(tmp) / f"modes_{modes}.toml"
            path.write_text(scenario_text(modes))
            args = [str(path)]
        args += ["--out", str(Path(tmp) / "out")]
        try:
            out["cold_s"], out["peak_rss_mb"] = _run([*args, "--t-final", str(T_SHORT)], env, timeout)
            short = min(_run([*args, "--t-final", str(T_SHORT)], env, timeout)[0] for _ in range(2))
            for t_long in T_LONGS:  # the next, longer, only while the stepping is lost in the noise
                long = _run([*args, "--t-final", str(t_long)], env, timeout)[0]  # compiles what a long run repays
                long = min(long, _run([*args, "--t-final", str(t_long)], env, timeout)[0])
                if long - short > MIN_STEPPING_S:
                    break
        except Refused as exc:
            out["refused"] = str(exc)
            return out
        except TimedOut as exc:
            out["timed_out_s"] = float(exc.args[0])
            return out
    out["fixed_s"], out["long_s"], out["t_long_s"] = short, long, t_long
    # below 10 ms the stepping is lost in the runs' noise
    out["times_real_time"] = (t_long - T_SHORT) / (long - short) if long - short > 0.01 else None
    return out


def plot(rows: list[dict], peer: dict, path: Path) -> None:
    """Real-time factor, cold and warm fixed cost and peak memory against the mode count, to ``path`` (PNG)."""
    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 3.6), layout="constrained")
    axes = fig.subplots(1, 3)
    ran = [r for r in rows if "fixed_s" in r]
    m = [r["modes"] for r in ran]
    panels = ((axes[0], [("times_real_time", "stepping")], "times real time"),
              (axes[1], [("cold_s", "cold (empty cache)"), ("fixed_s", "warm")], "fixed cost, s"),
              (axes[2], [("peak_rss_mb", "cold run")], "peak memory, MB"))
    for ax, keys, label in panels:
        for key, name in keys:
            ax.plot(m, [r[key] if r.get(key) is not None else np.nan for r in ran], "o-", label=name)
            if peer.get(key) is not None:
                ax.plot([peer["modes"]], [peer[key]], "k*", ms=10)
        for r in rows:
            if "fixed_s" not in r:
                ax.axvline(r["modes"], color="0.7", ls=":")
                ax.text(r["modes"], 0.5, " refused" if "refused" in r else " timed out", rotation=90,
                        transform=ax.get_xaxis_transform(), color="0.4", fontsize=8, va="center")
        ax.set_xscale("log")
        if key != "peak_rss_mb":
            ax.set_yscale("log")
        ax.set_xlabel("[model] modes")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
        if len(keys) > 1:
            ax.legend(fontsize=8)
    fig.suptitle("flexsat simulate (default LQG slew, 10 Hz) against the mode count; * the built-in default",
                 fontsize=10)
    FigureCanvasAgg(fig)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=100)
    tmp.replace(path)


def main() -> dict:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--modes", default=",".join(map(str, MODES)))
    parser.add_argument("--timeout", type=float, default=150.0, help="per run, s")
    parser.add_argument("--plot", type=Path, default=DOCS / "modes_curve.png")
    args = parser.parse_args()
    peer = case(None, args.timeout)
    print(json.dumps({"peer": peer}), file=sys.stderr, flush=True)
    rows = []
    for modes in (int(m) for m in args.modes.split(",") if m):
        rows.append(case(modes, args.timeout))
        print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    result = {"machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
              "t_short_s": T_SHORT, "peer_builtin_default": peer, "sizes": rows}
    if args.plot:
        plot(rows, peer, args.plot)
        result["plot"] = str(args.plot)
    print(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
