"""``flexsat campaign``: Monte Carlo on Dask, streamed, resumable, reproducible run by run (adapter)."""

from __future__ import annotations

import argparse
import csv
import io
import json
import os
import sys
from pathlib import Path

__all__: list[str] = []

SPEC = "campaign-spec.json"
ROWS = "runs.csv"
VERIFICATION = "verification.md"
#: Worst runs listed per requirement in verification.md.
WORST = 5


def _format(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _line(row: dict, columns) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow([_format(row.get(c)) for c in columns])
    return buf.getvalue()


def _csv_text(rows: list[dict], columns) -> str:
    """``runs.csv``: the header and the rows in order."""
    return "".join([_line(dict(zip(columns, columns, strict=True)), columns), *(_line(r, columns) for r in rows)])


def _parse(value: str, column: str):
    if column in ("status", "error"):
        return value
    if column == "run" or (column.startswith("pass_") and value != ""):
        return int(float(value))
    return None if value == "" else float(value)


def _read_rows(path: Path, columns) -> dict[int, dict]:
    """The complete rows of an existing runs.csv (a torn last line, from an interrupt, is dropped)."""
    if not path.exists():
        return {}
    text = path.read_text()
    lines = text.splitlines(keepends=True)
    if not lines or lines[0].rstrip("\n").split(",") != list(columns):
        return {}
    rows = {}
    for line in lines[1:]:
        if not line.endswith("\n"):
            break  # torn: written when the run was interrupted
        fields = next(csv.reader([line]))
        if len(fields) != len(columns):
            break
        row = {c: _parse(v, c) for c, v in zip(columns, fields, strict=True)}
        rows[row["run"]] = row
    return rows


def _client(args):
    from dask.distributed import Client, LocalCluster

    if args.scheduler:
        return Client(args.scheduler, timeout=30), None
    cluster = LocalCluster(n_workers=args.workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=40)
    return Client(cluster), cluster


def _cmd_campaign(args: argparse.Namespace, usage_error, write_run) -> int:
    from .campaign import Campaign, run_row, verification
    from .io import StagedOutputs, write_atomic, write_json
    from .scenario import load_scenario

    scenario = load_scenario(args.scenario)
    campaign = Campaign(scenario, args.runs, args.seed)
    if args.run is not None:  # one run alone, written as `flexsat simulate` writes it
        if not 0 <= args.run < args.runs:
            raise usage_error(f"flexsat campaign: error: --run={args.run}: must be in 0..{args.runs - 1}")
        from .run import run_scenario

        run = run_scenario(campaign.scenario_for(args.run), warn=lambda t: print(f"warning: {t}", file=sys.stderr))
        write_run(run, Path(args.out), None, {"campaign": {"run": args.run, "draws": campaign.draw(args.run)}})
        print(f"run {args.run} of {args.runs} (seed {args.seed}) -> {args.out}")
        return 0
    out = Path(args.out)
    spec = campaign.fingerprint()
    if (out / SPEC).exists() and not args.overwrite:
        if json.loads((out / SPEC).read_text()) != json.loads(json.dumps(spec)):
            raise usage_error(f"flexsat campaign: error: {out} holds a campaign of another scenario, seed or "
                              "dispersions; use --overwrite to replace it, or another --out")
    elif out.exists() and any(out.iterdir()) and not args.overwrite and not (out / SPEC).exists():
        raise usage_error(f"flexsat campaign: error: {out} is not empty and holds no campaign; use --overwrite")
    if args.overwrite and out.exists():
        for name in (SPEC, ROWS, "campaign.json", VERIFICATION):
            (out / name).unlink(missing_ok=True)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / SPEC, spec)
    columns = campaign.columns
    done = _read_rows(out / ROWS, columns)
    write_atomic(out / ROWS, lambda p: p.write_text(_csv_text([done[k] for k in sorted(done)], columns)))
    todo = [k for k in range(args.runs) if k not in done]
    if todo:
        _stream(campaign, todo, done, out / ROWS, columns, args, run_row)
    rows = [done[k] for k in sorted(done)]
    stats = _summary(campaign, rows)
    stats["verification"] = verification(rows, scenario.requirements.names, args.confidence, args.reliability)
    report = verification_report(campaign, rows, stats["verification"], args.scenario) if len(scenario.requirements) \
        else None
    with StagedOutputs(out) as staged:
        (staged / ROWS).write_text(_csv_text(rows, columns))
        write_json(staged / "campaign.json", stats)
        if report is not None:
            (staged / VERIFICATION).write_text(report)
        from .plots import plot_campaign

        figures = plot_campaign(rows, campaign, staged.dir)
    _print(stats, out, figures, report is not None)
    return 0


def _stream(campaign, todo, done, path: Path, columns, args, run_row) -> None:
    from dask.distributed import as_completed
    from tqdm import tqdm

    client, cluster = _client(args)
    bar = tqdm(total=campaign.runs, initial=len(done), unit="run", file=sys.stderr, disable=None, leave=False)
    try:
        shared = client.scatter(campaign, broadcast=True)
        futures = [client.submit(run_row, shared, k, pure=False) for k in todo]
        with path.open("a") as fh:
            for future in as_completed(futures):
                row = future.result()
                fh.write(_line(row, columns))  # one whole line per write: an interrupt tears nothing
                fh.flush()
                done[row["run"]] = row
                bar.update(1)
    finally:
        bar.close()
        client.close()
        if cluster is not None:
            cluster.close()


def _summary(campaign, rows) -> dict:
    from .campaign import metric_columns, statistics

    failed = [{"run": r["run"], "error": r["error"]} for r in rows if r["status"] != "ok"]
    return {"scenario": campaign.fingerprint()["scenario"], "dispersions": campaign.scenario.dispersions.to_dict(),
            "seed": campaign.seed, "runs": campaign.runs,
            "counts": {"ok": len(rows) - len(failed), "failed": len(failed)},
            "metrics": statistics(rows, metric_columns(campaign.scenario)), "failures": failed}


def _print(stats: dict, out: Path, figures, report: bool) -> None:
    from .campaign import MAIN_METRICS

    counts = stats["counts"]
    print(f"{stats['runs']} runs (seed {stats['seed']}): {counts['ok']} ok, {counts['failed']} failed")
    print(f"{'metric':<28} {'mean':>11} {'p50':>11} {'p95':>11} {'p99':>11} {'max':>11}")
    for name in MAIN_METRICS:
        s = stats["metrics"].get(name, {})
        if s.get("count"):
            print(f"{name:<28} " + " ".join(f"{s[k]:>11.4g}" for k in ("mean", "p50", "p95", "p99", "max")))
    for name, v in stats["verification"].items():
        print(f"requirement {name}: {v['passed']} of {v['runs']} pass ({100 * v['fraction']:.1f} %), "
              f"{100 * v['confidence']:g} % lower bound {100 * v['lower_bound']:.2f} %; "
              f"{100 * v['reliability']:g} % needs {v['runs_needed']} zero-failure runs")
    written = [out / ROWS, out / "campaign.json"] + ([out / VERIFICATION] if report else [])
    print("wrote " + ", ".join(str(p) for p in written) + ", " + ", ".join(Path(f).name for f in figures))


def _fmt(value) -> str:
    if value is None or value == "":
        return "-"
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def verification_report(campaign, rows: list[dict], stats: dict, source: str) -> str:
    """``verification.md``: per requirement the pass count and fraction, its one-sided
    Clopper–Pearson lower bound, the zero-failure runs the reliability needs, and the worst runs
    with their draws (each reproducible with ``--run K``)."""
    sc = campaign.scenario
    reqs = {r.name: r for r in sc.requirements.items}
    conf = next(iter(stats.values()))["confidence"]
    rel = next(iter(stats.values()))["reliability"]
    lines = [f"# Verification: {sc.name}", "",
             f"{campaign.runs} runs, seed {campaign.seed}; dispersed: {', '.join(sc.dispersions.keys) or 'nothing'}. "
             "A run that failed to run counts as not passing.", "",
             f"Lower bound: one-sided Clopper–Pearson at {100 * conf:g} % confidence. Runs needed: zero-failure runs "
             f"that demonstrate {100 * rel:g} % reliability at that confidence, n = ln(1 - C) / ln R.", "",
             "| requirement | metric | bound | passed | runs | fraction | lower bound | demonstrated | runs needed |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, v in stats.items():
        r = reqs[name]
        window = f", from {r.after_maneuver_s:g} s after the maneuver" if r.after_maneuver_s is not None else ""
        lines.append(f"| {name} | {r.metric}{window} | {r.kind} {r.bound:g} | {v['passed']} | {v['runs']} | "
                     f"{100 * v['fraction']:.2f} % | {100 * v['lower_bound']:.2f} % | "
                     f"{'yes' if v['demonstrated'] else 'no'} | {v['runs_needed']} |")
    columns = sc.dispersions.columns
    for name in stats:
        r = reqs[name]

        def badness(row, r=r, name=name):
            value = row.get(f"req_{name}")
            if row["status"] != "ok" or value is None:
                return float("inf")
            return value - r.bound if r.kind == "max" else r.bound - value

        worst = sorted(rows, key=lambda row: (-badness(row), row["run"]))[:WORST]
        lines += ["", f"## Worst runs: {name} ({r.metric}, {r.kind} {r.bound:g})", "",
                  "| run | value | pass | " + " | ".join(columns) + " |", "|---" * (3 + len(columns)) + "|"]
        for row in worst:
            status = "failed to run" if row["status"] != "ok" else ("yes" if row.get(f"pass_{name}") == 1 else "no")
            lines.append(f"| {row['run']} | {_fmt(row.get(f'req_{name}'))} | {status} | "
                         + " | ".join(_fmt(row.get(c)) for c in columns) + " |")
        k = worst[0]["run"] if worst else 0
        lines += ["", f"Reproduce run {k}: `flexsat campaign {source} --runs {campaign.runs} --seed {campaign.seed} "
                  f"--run {k} --out run{k}`"]
    return "\n".join(lines) + "\n"


def register(sub, usage_error, write_run) -> None:
    p = sub.add_parser("campaign", help="Monte Carlo over the scenario's [dispersions], on Dask")
    p.add_argument("scenario", help="scenario TOML file with a [dispersions] section")
    p.add_argument("--runs", type=int, required=True, help="N runs")
    p.add_argument("--seed", type=int, default=0, help="S: run k draws from SeedSequence(S).spawn(N)[k] (0)")
    p.add_argument("--out", required=True, help="folder for runs.csv, campaign.json and figures (or, with "
                   "--run, for the run's summary.json and timeseries.npz)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, default=None, help="local Dask worker processes (the cores)")
    g.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run on an existing Dask cluster")
    p.add_argument("--run", type=int, default=None, metavar="K", help="re-run run K alone")
    p.add_argument("--overwrite", action="store_true", help="replace a campaign of another scenario or seed")
    p.add_argument("--confidence", type=float, default=0.95, help="confidence C of the pass-fraction lower bound "
                   "and of the runs needed (0.95)")
    p.add_argument("--reliability", type=float, default=0.99, help="reliability R the runs needed demonstrate (0.99)")
    p.set_defaults(func=lambda a: _check(a, usage_error) or _cmd_campaign(a, usage_error, write_run))


def _check(args, usage_error) -> None:
    if args.runs < 1:
        raise usage_error(f"flexsat campaign: error: --runs={args.runs}: must be >= 1")
    if args.seed < 0:
        raise usage_error(f"flexsat campaign: error: --seed={args.seed}: must be >= 0")
    for name in ("confidence", "reliability"):
        value = getattr(args, name)
        if not 0.0 < value < 1.0:
            raise usage_error(f"flexsat campaign: error: --{name}={value!r}: must be in (0, 1), e.g. 0.95")
    if args.workers is not None and args.workers < 1:
        raise usage_error(f"flexsat campaign: error: --workers={args.workers}: must be >= 1")
