"""PNG figures (presentation edge: the numerical core never imports this module).

Uses matplotlib's object API with the Agg canvas, so no display and no global pyplot state.
Every figure is written atomically.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..common.io import write_atomic
from ..common.params import ParameterError
from ..structure.convergence import ConvergenceResult
from ..structure.modes import GlobalModes
from ..structure.sweep import SWEEP_PARAMETERS, SweepResult

__all__ = ["plot_sweep", "plot_convergence", "plot_mode_shapes", "plot_comparison", "plot_campaign", "plot_hardware",
           "plot_robustness", "plot_pointing"]


def save_figure(fig: Figure, path: str | os.PathLike, dpi: int = 110) -> None:
    """Render ``fig`` to a PNG at ``path`` atomically."""
    FigureCanvasAgg(fig)
    write_atomic(path, lambda p: fig.savefig(p, dpi=dpi, format="png", pil_kwargs={"compress_level": 1}))


def plot_sweep(result: SweepResult, path: str | os.PathLike) -> None:
    """Frequencies against the swept parameter, one tracked curve per mode (Figs. 11–13)."""
    fig = Figure(figsize=(8, 5.5), layout="constrained")
    ax = fig.add_subplot()
    styles = {"S": "-", "AS": "--"}
    for i, (label, block) in enumerate(zip(result.labels, result.blocks, strict=True)):
        ax.plot(result.values, result.frequency_hz[:, i], styles.get(block.split("/")[0], "-"), lw=1.6,
                label=f"{label} [{block}]")
    for e in result.events:
        ax.plot([e.value], [e.frequency_hz], "o" if e.kind == "veering" else "x", color="k", ms=6)
    unit, desc = SWEEP_PARAMETERS[result.parameter]
    if result.values.min() > 0 and result.values.max() / result.values.min() > 30:
        ax.set_xscale("log")
    ax.set_xlabel(f"{desc} ({unit})")
    ax.set_ylabel("frequency (Hz)")
    ax.set_title("Global-mode frequencies, tracked by MAC (x: crossing, o: veering)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    save_figure(fig, path)


def plot_convergence(result: ConvergenceResult, path: str | os.PathLike) -> None:
    """Relative tolerance Rt(m_t, n_t) of Eq. (38) as heat maps on a log colour scale, one per
    frequency order, against the finest truncation as the reference (Figs. 7–8).

    Parameters
    ----------
    result : ConvergenceResult
    path : str or path-like
        The PNG to write.
    """
    from matplotlib.colors import LogNorm

    n = len(result.orders)
    fig = Figure(figsize=(5.0 * n, 4.2), layout="constrained")
    tol = result.tolerance_percent
    finite = tol[np.isfinite(tol)]  # NaN: a coarse truncation with fewer modes than the order
    positive = finite[finite > 0]
    floor = max(float(positive.min()), 1e-6) if positive.size else 1e-6
    norm = LogNorm(vmin=floor, vmax=max(float(finite.max()) if finite.size else 0.0, 10 * floor))
    for k, order in enumerate(result.orders):
        ax = fig.add_subplot(1, n, k + 1)
        data = np.maximum(result.tolerance_percent[k], floor)
        image = ax.pcolormesh(result.nt_values, result.mt_values, data, norm=norm, cmap="viridis", shading="nearest")
        ax.set_xticks(result.nt_values)
        ax.set_yticks(result.mt_values)
        ax.set_xlabel("$n_t$ (width polynomials)")
        ax.set_ylabel("$m_t$ (length polynomials)")
        label = result.labels[k] if getattr(result, "labels", None) else f"frequency {order}"
        ax.set_title(f"{label}: Rt (%) against the {result.reference[0]}x{result.reference[1]} reference\n"
                     f"({result.exact_hz[k]:.4f} Hz)", fontsize=9)
        fig.colorbar(image, ax=ax, label="Rt (%), log scale")
    save_figure(fig, path)


def plot_mode_shapes(modes: GlobalModes, path: str | os.PathLike, count: int = 8,
                     exaggeration: float = 1.0, grid: int = 21) -> None:
    """The first ``count`` global mode shapes with the hub's rigid motion (Figs. 9–10).

    Each panel shows the total z displacement (rigid + elastic) of both panels as a surface over
    the body-frame (x, y) plane; the hub is drawn as the segment between the panel roots.
    """
    cols = 4
    rows = int(np.ceil(count / cols))
    fig = Figure(figsize=(4.2 * cols, 3.4 * rows), layout="constrained")
    sc = modes.spacecraft
    r0 = sc.hub.half_side
    grids = {}
    for name, side, panel in sc.wings:  # each panel its own size
        x_loc, y_loc = np.meshgrid(np.linspace(0.0, panel.length, grid),
                                   np.linspace(-panel.half_width, panel.half_width, max(5, grid // 3)), indexing="ij")
        grids[name] = (side, x_loc, y_loc)
    length = max(p.length for _, _, p in sc.wings)
    b = max(p.half_width for _, _, p in sc.wings)
    for k in range(min(count, modes.omega.size)):
        shape = modes.shape(k)
        ax = fig.add_subplot(rows, cols, k + 1, projection="3d")
        w = {name: shape.displacement(side * x_loc, y_loc, name) for name, (side, x_loc, y_loc) in grids.items()}
        scale = exaggeration * 0.25 * length / max(max(np.abs(v).max() for v in w.values()), 1e-30)
        for name, (side, x_loc, y_loc) in grids.items():
            ax.plot_surface(side * (r0 + x_loc), y_loc, scale * w[name], cmap="coolwarm", lw=0)
        z0, _, ty = shape.rigid[2:5]
        hub_x = np.array([-r0, r0])
        ax.plot(hub_x, [0, 0], scale * (z0 - hub_x * ty), color="k", lw=4)
        ax.set_title(f"{k + 1}: {shape.label}, {shape.frequency_hz:.3f} Hz", fontsize=9)
        ax.set_zlim(-0.4 * length, 0.4 * length)
        ax.set_box_aspect((2 * (length + r0), 2 * b, 0.8 * length))
        ax.set_axis_off()
    save_figure(fig, path)


def plot_comparison(runs: dict, out_dir: str | os.PathLike) -> list[str]:
    """Pointing error, torque and tip deflection of several runs on shared axes.

    Parameters
    ----------
    runs : dict of str -> SimulationResult
    out_dir : folder for attitude_error.png, torque.png, tip_deflection.png

    Returns
    -------
    list of str
        The written file paths.
    """
    out = Path(out_dir)
    written = []
    fig = Figure(figsize=(8, 4.5), layout="constrained")
    ax = fig.add_subplot()
    for name, res in runs.items():
        ax.semilogy(res.t, np.maximum(res.pointing_error_deg(), 1e-8), label=name)
    ax.axhline(0.01, color="k", ls=":", lw=1, label="0.01 deg")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("pointing error to target (deg)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    save_figure(fig, out / "attitude_error.png")
    written.append(str(out / "attitude_error.png"))

    fig = Figure(figsize=(8, 6.5), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    for name, res in runs.items():
        for i in range(3):
            axes[i].step(res.t, res.torque[:, i], where="post", label=name)
    for i, axis in enumerate("xyz"):
        axes[i].set_ylabel(f"T_{axis} (N m)")
        axes[i].grid(True, alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("time (s)")
    save_figure(fig, out / "torque.png")
    written.append(str(out / "torque.png"))

    fig = Figure(figsize=(8, 4.5), layout="constrained")
    ax = fig.add_subplot()
    for name, res in runs.items():
        ax.plot(res.t, 1e3 * res.tip_deflection[:, 0], label=f"{name}")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("right tip elastic deflection (mm)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    save_figure(fig, out / "tip_deflection.png")
    written.append(str(out / "tip_deflection.png"))
    return written


def _failed_any(row: dict, names) -> bool:
    return any(row.get(f"pass_{n}") == 0 for n in names)


def plot_campaign(rows: list[dict], campaign, out_dir: str | os.PathLike) -> list[str]:
    """Histograms of the main metrics over a campaign's ok runs (runs failing a requirement stacked
    in red, a requirement on that metric drawn at its bound), one histogram per requirement of its
    value with the bound (``requirements.png``), each metric against the dispersed parameter
    that explains most of its variance (largest squared correlation), and where an imbalanced wheel's
    speed is dispersed the jitter metrics against its harmonic with the modes marked (``wheel_speed.png``).

    Parameters
    ----------
    rows : list of dict
        ``runs.csv`` rows.
    campaign : Campaign
    out_dir : str or path-like
        Folder for ``histograms.png``, ``requirements.png``, ``sensitivity.png`` and ``wheel_speed.png``.
    """
    from ..app.campaign import MAIN_METRICS

    out = Path(out_dir)
    ok = [r for r in rows if r["status"] == "ok"]
    reqs = campaign.scenario.requirements.items
    names = [r.name for r in reqs]
    metrics = [m for m in MAIN_METRICS if any(r.get(m) is not None for r in ok)]
    units = {"settling_time_s": "s", "max_tracking_error_deg": "deg", "final_pointing_error_deg": "deg",
             "residual_tip_amplitude_m": "mm", "max_torque_nm": "N m"}
    scale = {"residual_tip_amplitude_m": 1e3}
    files = []
    fig = _panel_row(len(metrics))
    for i, name in enumerate(metrics):
        ax = _panel(fig, len(metrics), i)
        _stacked(ax, [r for r in ok if r.get(name) is not None], name, names, scale.get(name, 1.0))
        for req in reqs:
            if req.metric == name:
                ax.axvline(req.bound * scale.get(name, 1.0), color="tab:red", ls="--",
                           label=f"{req.name}: {req.kind} {req.bound:g}")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
        ax.set_xlabel(f"{name.rsplit('_', 1)[0] if name.endswith(('_s', '_m', '_nm')) else name} ({units[name]})",
                      fontsize=8)
        ax.set_ylabel("runs")
    failed = sum(_failed_any(r, names) for r in ok)
    fig.suptitle(f"{campaign.scenario.name}: {len(ok)} of {len(rows)} runs ok"
                 + (f", {failed} failing a requirement (red)" if names else ""), fontsize=9)
    save_figure(fig, out / "histograms.png")
    files.append(str(out / "histograms.png"))
    if reqs:
        fig = _panel_row(len(reqs))
        for i, req in enumerate(reqs):
            ax = _panel(fig, len(reqs), i)
            col = f"req_{req.name}"
            _stacked(ax, [r for r in ok if r.get(col) is not None], col, [req.name], 1.0)
            ax.axvline(req.bound, color="tab:red", ls="--", label=f"{req.kind} {req.bound:g}")
            ax.legend(fontsize=7)
            window = f" from {req.after_maneuver_s:g} s after" if req.after_maneuver_s is not None else ""
            n_pass = sum(1 for r in ok if r.get(f"pass_{req.name}") == 1)
            ax.set_title(f"{req.name}: {n_pass} of {len(rows)} pass", fontsize=8)
            ax.set_xlabel(f"{req.metric}{window}", fontsize=8)
            ax.set_ylabel("runs")
        save_figure(fig, out / "requirements.png")
        files.append(str(out / "requirements.png"))
    keys = campaign.scenario.dispersions.columns
    if keys and metrics:
        fig = _panel_row(len(metrics))
        for i, name in enumerate(metrics):
            ax = _panel(fig, len(metrics), i)
            pts = [(r, r[name]) for r in ok if r.get(name) is not None]
            y = np.array([v for _, v in pts], dtype=float) * scale.get(name, 1.0)
            best, r2 = keys[0], -1.0
            for key in keys:
                x = np.array([r[key] for r, _ in pts], dtype=float)
                if x.size > 2 and np.ptp(x) > 0 and np.ptp(y) > 0:
                    c = float(np.corrcoef(x, y)[0, 1] ** 2)
                    if c > r2:
                        best, r2 = key, c
            ax.plot([r[best] for r, _ in pts], y, ".", ms=3)
            ax.set_xlabel(f"{best} (R^2 = {max(r2, 0.0):.2f})", fontsize=8)
            ax.set_ylabel(f"{name} ({units[name]})", fontsize=8)
        save_figure(fig, out / "sensitivity.png")
        files.append(str(out / "sensitivity.png"))
    files += _plot_wheel_speed(ok, campaign, out)
    return files


def _plot_wheel_speed(ok: list[dict], campaign, out: Path) -> list[str]:
    """``wheel_speed.png``: the pointing-jitter metrics (:data:`flexsat.app.campaign.JITTER_METRICS`) of the ok
    runs against each imbalanced wheel's dispersed speed as its harmonic |Omega| / 2 pi (Hz), the nominal truth
    model's modes in that band marked; nothing when no imbalanced wheel's speed is dispersed (the file list)."""
    from ..app.campaign import JITTER_METRICS, imbalanced_speed_columns, mode_frequencies

    columns = [c for c in imbalanced_speed_columns(campaign.scenario)
               if len({r.get(c) for r in ok if r.get(c) is not None}) > 1]
    metrics = [m for m in JITTER_METRICS if any(r.get(m) is not None for r in ok)]
    if not columns or not metrics:
        return []
    modes, labels = mode_frequencies(campaign.scenario)
    fig = _panel_row(len(columns))
    for i, col in enumerate(columns):
        ax = _panel(fig, len(columns), i)
        pts = sorted((abs(float(r[col])) / 60.0, r) for r in ok if r.get(col) is not None)
        f = np.array([p[0] for p in pts])
        for name in metrics:
            y = np.array([np.nan if r.get(name) is None else float(r[name]) for _, r in pts])
            ax.semilogy(f, 3600.0 * y, ".-", ms=4, lw=0.8, label=name.removesuffix("_deg"))
        for hz, label in zip(modes, labels, strict=True):
            if f[0] <= hz <= f[-1]:
                ax.axvline(hz, color="0.5", ls="--", lw=0.8)
                ax.annotate(f" {label} {hz:.3f} Hz", (hz, 0.03), xycoords=("data", "axes fraction"), fontsize=7,
                            ha="left", va="bottom", color="0.35")
        wheel = "xyz".index(col[-1]) + 1
        ax.set_xlabel(f"wheel {wheel} harmonic |Omega| / 2 pi, Hz (rpm / 60)", fontsize=8)
        ax.set_ylabel("pointing error, arcsec", fontsize=8)
        ax.legend(fontsize=7)
    fig.suptitle(f"{campaign.scenario.name}: {len(ok)} ok runs\njitter against the imbalanced wheel's speed "
                 "(dashed: the modes)", fontsize=8)
    save_figure(fig, out / "wheel_speed.png")
    return [str(out / "wheel_speed.png")]


#: The campaign figures' margins, in: left, right, bottom, top, and between panels (a fixed layout: matplotlib's
#: constrained layout took ~0.9 s of a 1000-run campaign's ~1.7 s of figures).
_MARGINS_IN = (0.75, 0.15, 0.5, 0.45, 0.8)
#: The most intervals between ticks on a campaign panel's axis (:func:`_panel`).
_TICKS = 5


def _panel_row(n: int) -> Figure:
    """A figure of ``n`` panels side by side, 4.2 in x 3.4 in each, laid out by :data:`_MARGINS_IN`."""
    left, right, bottom, top, gap = _MARGINS_IN
    n = max(n, 1)
    width, height = 4.2 * n, 3.4
    fig = Figure(figsize=(width, height))
    panel = (width - left - right - gap * (n - 1)) / n
    fig.subplots_adjust(left=left / width, right=1.0 - right / width, bottom=bottom / height, top=1.0 - top / height,
                        wspace=gap / panel)
    return fig


def _panel(fig: Figure, n: int, i: int):
    """Panel i of the n of a :func:`_panel_row` figure, with at most ``_TICKS`` + 1 ticks an axis (matplotlib's
    own choice for a 4 in panel is up to 9: each tick is a line pair and a text, most of a figure's drawing)."""
    from matplotlib.ticker import MaxNLocator

    ax = fig.add_subplot(1, n, i + 1)
    ax.xaxis.set_major_locator(MaxNLocator(_TICKS))
    ax.yaxis.set_major_locator(MaxNLocator(_TICKS))
    return ax


def _stacked(ax, rows: list[dict], column: str, names, factor: float) -> None:
    """A histogram of ``column``: runs passing every requirement in blue, the others in red on top."""
    good = np.array([r[column] for r in rows if not _failed_any(r, names)], dtype=float) * factor
    bad = np.array([r[column] for r in rows if _failed_any(r, names)], dtype=float) * factor
    both = np.concatenate([good, bad])
    if both.size == 0:
        return
    bins = np.histogram_bin_edges(both, bins=min(30, max(5, both.size // 5)))
    ax.hist([good, bad], bins=bins, stacked=True, histtype="stepfilled", color=["tab:blue", "tab:red"], alpha=0.85,
            label=["pass", "fail"] if bad.size else None)


def plot_hardware(wheels, mekf, path: str | os.PathLike) -> None:
    """A wheel run and an MEKF run: wheel speeds (rpm) against their limit, wheel torques (N m), the
    estimation error (deg) against the filter's 3 sigma, and the gyro bias (deg/h), true and estimated.

    Parameters
    ----------
    wheels, mekf : SimulationResult
        A run with reaction wheels and a run with the MEKF.
    path : str or path-like
        The PNG.
    """
    fig = Figure(figsize=(11, 7), layout="constrained")
    axes = fig.subplots(2, 2)
    rpm = 60.0 / (2.0 * np.pi)
    ax = axes[0, 0]
    for i in range(wheels.wheel_speed.shape[1]):
        ax.plot(wheels.t, rpm * wheels.wheel_speed[:, i], label=f"wheel {i + 1}")
    for sign in (1.0, -1.0):
        ax.axhline(sign * rpm * wheels.wheel_speed_limit, color="0.5", ls="--", lw=1)
    ax.set(title="Wheel speed (rpm), limit dashed", xlabel="t (s)")
    ax.legend(fontsize=8)
    ax = axes[0, 1]
    ax.plot(wheels.t, wheels.wheel_torque)
    ax.set(title="Wheel motor torque (N m)", xlabel="t (s)")
    ax = axes[1, 0]
    err, sigma = np.rad2deg(mekf.estimation_error), np.rad2deg(mekf.estimate_sigma[:, :3])
    for i, (axis, color) in enumerate(zip("xyz", ("C3", "C2", "C0"), strict=True)):
        ax.plot(mekf.t, err[:, i], color=color, lw=0.8, label=f"error {axis}")
        ax.plot(mekf.t, 3 * sigma[:, i], color=color, ls="--", lw=0.8)
        ax.plot(mekf.t, -3 * sigma[:, i], color=color, ls="--", lw=0.8)
    ax.set(title="Estimation error (deg), 3 sigma dashed", xlabel="t (s)")
    ax.legend(fontsize=8)
    ax = axes[1, 1]
    per_h = np.rad2deg(1.0) * 3600.0
    for i, (axis, color) in enumerate(zip("xyz", ("C3", "C2", "C0"), strict=True)):
        ax.plot(mekf.t, per_h * mekf.gyro_bias[:, i], color=color, ls="--", lw=1)
        ax.plot(mekf.t, per_h * mekf.gyro_bias_estimate[:, i], color=color, lw=1, label=f"{axis} (true dashed)")
    ax.set(title="Gyro bias (deg/h): estimate and truth", xlabel="t (s)")
    ax.legend(fontsize=8)
    save_figure(fig, path)


def plot_margins(controller, design, truth, dt: float, delay: int, path: str | os.PathLike,
                 margins: dict | None = None) -> None:
    """The loop broken at each plant input (others closed), on the design model (solid) and the truth (dashed)
    (:mod:`flexsat.controllers.margins`): Bode magnitude and unwrapped phase with the design model's modes
    marked (grey; a mode above the Nyquist rate dashed at the frequency the sampled loop sees it, its alias),
    sigma_max of the sensitivity S = (I + L)^-1 and of T = I - S at the plant input, and a Nichols chart per
    axis with the critical points at -180 - k 360 deg for every k its unwrapped phase covers, every 0 dB
    crossing annotated with its phase margin and delay margin (and mode), the phase margin's crossing (PM),
    the gain margin's phase crossing (GM, an arrow to 0 dB) and the delay margin's crossing (DM) marked.

    Parameters
    ----------
    controller : Controller
        Designed (after ``reset``), with ``feedback()``.
    design, truth : ReducedModel
    dt : float
        Control interval, s.
    delay : int
        Control intervals of delay.
    path : str or PathLike
        PNG.
    margins : dict, optional
        :func:`~flexsat.controllers.margins.design_and_truth_margins` of the same loop (computed when not given).
    """
    from ..controllers.design import design_model
    from ..controllers.margins import alias_hz, axis_loops, design_and_truth_margins, frequency_grid, loop_response
    from ..model.reduced import match_modes

    if margins is None:
        margins = design_and_truth_margins(controller, design, truth, dt, delay)
    fb = controller.feedback()
    fig = Figure(figsize=(16, 12), layout="constrained")
    grid = fig.add_gridspec(3, 2, width_ratios=(1.0, 1.0))
    mag, ph, sens = (fig.add_subplot(grid[r, 0]) for r in range(3))
    mag.sharex(ph)
    sens.sharex(ph)
    nichols = [fig.add_subplot(grid[r, 1]) for r in range(3)]
    colors = ("tab:red", "tab:green", "tab:blue")
    nyq_hz = 0.5 / dt
    models = [("design", design, "-")] + ([] if truth is design else [("truth", truth, "--")])
    for which, model, style in models:
        dm = design_model(model, dt)
        mm = match_modes(design, truth).map if (fb.measures == "state" and model is not design) else None
        omega = frequency_grid(dt, np.linalg.eigvals(dm.phi))
        loop = loop_response(dm, fb, omega, delay, mm)
        per = axis_loops(loop)
        f = omega / (2 * np.pi)
        s_mat = np.linalg.inv(np.eye(3) + loop)
        t_mat = np.eye(3) - s_mat
        for name, mat, color in (("S", s_mat, "k"), ("T", t_mat, "tab:purple")):
            sig = np.linalg.svd(mat, compute_uv=False)[:, 0]
            sens.semilogx(f, 20 * np.log10(sig), style, color=color, lw=1.1, label=f"sigma_max({name}) ({which})")
        res = margins[which]
        for i, axis in enumerate("xyz"):
            db = 20 * np.log10(np.abs(per[:, i]))
            deg = np.degrees(np.unwrap(np.angle(per[:, i])))
            mag.semilogx(f, db, style, color=colors[i], lw=1, label=f"{axis} ({which})")
            ph.semilogx(f, deg, style, color=colors[i], lw=1)
            _nichols_axis(nichols[i], deg, db, f, res.get("axes", {}).get(axis), which, style, colors[i])
    coupling = design_model(design, dt).coupling
    coupled = np.abs(coupling).max(axis=0) > 1e-9 * max(np.abs(coupling).max(), 1e-300) if design.n_modes else []
    lowest = [c["frequency_hz"] for which, _, _ in models for m in margins[which].get("axes", {}).values()
              for c in m["gain_crossings_hz"]]
    shown = 0
    for hz, label, seen_by in zip(design.omega / (2 * np.pi), design.mode_labels, coupled, strict=True):
        seen = float(alias_hz(hz, dt))
        folded = hz > nyq_hz
        tint = "tab:orange" if folded else "0.6"
        for ax in (mag, ph, sens):
            ax.axvline(seen, color=tint if seen_by else "0.9", lw=0.7, ls="--" if folded else "-", zorder=0)
        if not seen_by:  # a mode no torque excites: not in the loop
            continue
        text = f"{label} {hz:.3g} Hz" + (f" -> {seen:.3g} (aliased)" if folded else "")
        mag.annotate(text, (seen, 0.99 - 0.3 * (shown % 2)), xycoords=("data", "axes fraction"), rotation=90,
                     fontsize=6.5, va="top", ha="right", color="tab:orange" if folded else "0.3")
        shown += 1
    mag.set_xlim(min(lowest) / 10 if lowest else mag.get_xlim()[0], nyq_hz * 1.1)
    for ax in (mag, ph, sens):
        ax.axvline(nyq_hz, color="k", lw=0.8, ls=":")
        ax.grid(True, which="both", alpha=0.3)
    mag.set_ylabel("|l| (dB)")
    mag.axhline(0.0, color="k", lw=0.6)
    mag.legend(fontsize=7, ncol=2, loc="lower left")
    mag.set_ylim(max(mag.get_ylim()[0], -80.0), min(mag.get_ylim()[1], 80.0))
    mag.set_title("|l|, others closed; grey: modes the torques excite; orange dashed: above Nyquist "
                  f"({nyq_hz:g} Hz, dotted), at its alias", fontsize=9)
    ph.set_ylabel("arg l, unwrapped (deg)")
    sens.set_ylabel("dB")
    sens.set_xlabel("frequency (Hz)")
    sens.axhline(0.0, color="k", lw=0.6)
    sens.legend(fontsize=7, ncol=2, loc="lower left")
    sens.set_ylim(max(sens.get_ylim()[0], -60.0), sens.get_ylim()[1])
    sens.set_title("sigma_max of S = (I + L)^-1 and T = L (I + L)^-1 at the plant input", fontsize=9)
    fig.suptitle("loop broken at the plant input: Bode, sensitivity and Nichols (solid design, dashed truth); "
                 "crossings: frequency, mode, phase margin (> 0 lag, < 0 lead), delay margin")
    save_figure(fig, path)


def plot_robustness(result: dict, curves: dict, path: str | os.PathLike, title: str = "") -> None:
    """The sampled closed loop's spectral radius max |z| against the modal frequency scale s, one panel per
    kept mode (the others nominal) and one for all modes together, and one against the damping scale: the
    stable interval containing s = 1 shaded, s = 1 marked, |z| = 1 drawn
    (:func:`flexsat.app.modal_robustness.modal_robustness`, :func:`~flexsat.app.modal_robustness.robustness_curves`).

    Parameters
    ----------
    result : dict
        ``modal_robustness``'s output (the intervals).
    curves : dict
        ``robustness_curves``' output (max |z| on the search grid).
    path : str or PathLike
        PNG.
    title : str
    """
    panels = [(f"{m['label']} ({m['frequency_hz']:.3g} Hz)", curves["modes"][k], m) for k, m in
              enumerate(result["modes"])]
    panels += [("all modes together", curves["all_modes"], result["all_modes"]),
               ("all damping ratios (scale of zeta)", curves["damping"], result["damping"])]
    cols = 4
    rows = -(-len(panels) // cols)
    fig = Figure(figsize=(3.4 * cols, 2.3 * rows + 0.8))
    s = curves["scale"]
    nominal = result["nominal_spectral_radius"]
    for i, (name, radius, entry) in enumerate(panels):
        ax = fig.add_subplot(rows, cols, i + 1)
        if entry["stable_scale"] is not None:
            lo, hi = entry["stable_scale"]
            ax.axvspan(lo, hi, color="tab:green", alpha=0.15, lw=0)
            ax.set_title(f"{name}\nstable in [{lo:.4f}, {hi:.4f}]", fontsize=8)
        else:
            ax.set_title(f"{name}\nnominal unstable", fontsize=8, color="tab:red")
        ax.semilogx(s, radius, color="k", lw=1)
        unstable = np.where(radius >= 1.0, radius, np.nan)
        ax.semilogx(s, unstable, color="tab:red", lw=1.5)
        ax.axhline(1.0, color="tab:red", lw=0.6, ls="--")
        ax.axvline(1.0, color="tab:blue", lw=0.8)
        top = max(1.01, min(float(np.nanmax(radius)), 1.05))
        ax.set_ylim(min(nominal, 1.0) - 0.3 * (top - 1.0) - 0.002, top)
        ax.set_xlim(s[0], s[-1])
        ticks = [0.5, 0.7, 1.0, 1.4, 2.0]
        ax.set_xticks([t for t in ticks if s[0] <= t <= s[-1]])
        ax.set_xticklabels([f"{t:g}" for t in ticks if s[0] <= t <= s[-1]], fontsize=7)
        ax.xaxis.set_minor_formatter("")
        ax.tick_params(labelsize=7)
        ax.grid(True, which="both", alpha=0.3)
        if i % cols == 0:
            ax.set_ylabel("max |z|", fontsize=8)
        if i + cols >= len(panels):  # nothing below it
            ax.set_xlabel("damping scale r (zeta_k -> r zeta_k)" if i == len(panels) - 1
                          else "frequency scale s (omega_k -> s omega_k)", fontsize=8)
    fig.suptitle((title + "\n" if title else "") + "spectral radius of the sampled closed loop against the modal "
                 "scale (one mode, the others nominal); green: the stable interval containing 1 (blue), "
                 "red: |z| >= 1 (clipped at 1.05)", fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    save_figure(fig, path)

def _nichols_axis(ax, deg: np.ndarray, db: np.ndarray, f: np.ndarray, res: dict | None, which: str, style: str,
                  color: str) -> None:
    """One axis's Nichols curve with its critical points, crossings and GM/PM/DM markers (:func:`plot_margins`)."""
    axis = "xyz"[("tab:red", "tab:green", "tab:blue").index(color)]
    ax.plot(deg, db, style, color=color, lw=1, label=f"{axis} ({which})")
    lo, hi = float(np.min(deg)), float(np.max(deg))
    ks = range(int(np.ceil((-180.0 - hi) / 360.0)), int(np.floor((-180.0 - lo) / 360.0)) + 1)
    for k in ks:
        ax.plot([-180.0 - 360.0 * k], [0.0], "k+", ms=11, mew=1.5)
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_ylim(-40.0, 40.0)
    ax.set_xlim(lo - 30.0, hi + 30.0)
    ax.set_xlabel("arg l, unwrapped (deg); +: critical points -180 - k 360")
    ax.set_ylabel("|l| (dB)")
    ax.grid(True, alpha=0.3)
    if res is None:
        ax.legend(fontsize=7)
        return
    logf = np.log(f)
    rows = res.get("gain_crossings_hz", [])
    pm_at = res.get("crossover_hz")
    dm_s = res.get("delay_margin_s")
    for n, c in enumerate(rows):
        x = float(np.interp(np.log(c["frequency_hz"]), logf, deg))
        ax.plot([x], [0.0], "o", color=color, ms=4, mfc="none" if which == "truth" else color)
        mode = f" {c['mode']}" if c.get("mode") else ""
        text = (f"{c['frequency_hz']:.3g} Hz{mode}\nPM {c['phase_margin_deg']:.1f}, DM {c['delay_margin_s']:.3g} s")
        up = (n % 2 == 0) != (which == "truth")
        ax.annotate(text, (x, 0.0), xytext=(6, (14 + 8 * (n % 3)) * (1 if up else -1)), textcoords="offset points",
                    fontsize=6.5, color="k" if which == "design" else "0.4", ha="left", va="bottom" if up else "top",
                    arrowprops={"arrowstyle": "-", "lw": 0.4, "color": "0.5"})
        if pm_at is not None and abs(c["frequency_hz"] - pm_at) < 1e-12 * pm_at:
            target = x - c["phase_margin_deg"]
            ax.annotate("", (target, 0.0), xytext=(x, 0.0), arrowprops={"arrowstyle": "->", "color": color, "lw": 1.2})
            ax.text((x + target) / 2, 1.0, "PM", color=color, fontsize=7, ha="center", va="bottom")
        if dm_s is not None and c["delay_margin_s"] == dm_s:
            ax.plot([x], [0.0], "*", color=color, ms=12, mec="k", mew=0.5)
            ax.text(x, -2.5, "DM", color=color, fontsize=7, ha="center", va="top")
    gm, gm_hz = res.get("gain_margin_db"), res.get("gain_margin_hz")
    if gm is not None and gm_hz is not None:
        x = float(np.interp(np.log(gm_hz), logf, deg))
        ax.annotate("", (x, 0.0), xytext=(x, -gm), arrowprops={"arrowstyle": "->", "color": color, "lw": 1.2})
        ax.plot([x], [-gm], "s", color=color, ms=4)
        ax.text(x + 4, -gm / 2, f"GM {gm:.1f} dB\n{gm_hz:.3g} Hz", color=color, fontsize=6.5, va="center")
    if which != "design":
        ax.legend(fontsize=7, loc="lower right")
        return
    ax.set_title(f"Nichols, {axis} axis (design): DM {'inf' if dm_s is None else f'{dm_s:.3g} s'}"
                 + ("" if res.get("phase_margin_deg") is None else f", PM {res['phase_margin_deg']:.1f} deg")
                 + ("" if gm is None else f", GM {gm:.1f} dB"), fontsize=9)
    ax.legend(fontsize=7, loc="lower right")


def plot_noise(pred, path: str | os.PathLike, title: str = "") -> None:
    """The predicted attitude error at rest (:class:`flexsat.app.noise.NoisePrediction`): per axis the one-sided
    PSD of the white sources (rad^2/Hz, log-log) with the truth's modes marked (grey) and each sinusoid's line
    (red, its variance |Y|^2 / 2 as text), the cumulative RMS sqrt(int_0^f S df) (lines included at their
    frequency) on a second axis; then the RPE's 1 sigma against the window length Dt, the ``[pointing] window_s``
    marked.

    Parameters
    ----------
    pred : NoisePrediction
    path : str or PathLike
        PNG.
    title : str
    """
    fig = Figure(figsize=(9, 10), layout="constrained")
    axes = fig.subplots(4, 1)
    f = pred.frequency_hz
    positive = f > 0
    from ..controllers.jitter import Spectrum

    cumulative = Spectrum(f, pred.psd).cumulative()
    for i, name in enumerate("xyz"):
        ax = axes[i]
        ax.loglog(f[positive], pred.psd[positive, i], lw=1.2, color="C0", label=f"PSD {name}")
        top = float(pred.psd[positive, i].max())
        if top > 0:
            ax.set_ylim(top * 1e-12, top * 10)  # twelve decades: a zero at the Nyquist rate would take the rest
        for _label, fm in pred.modes_hz:
            if f[positive][0] <= fm <= f[-1]:
                ax.axvline(fm, color="0.8", lw=0.7, zorder=0)
        total = cumulative[:, i].copy()
        for f0, var in pred.lines:
            ax.axvline(f0, color="C3", lw=1.2)
            ax.text(f0, ax.get_ylim()[1], f" {1e6 * np.sqrt(var[i]):.3g} urad", color="C3", va="top", fontsize=7)
            total[f >= f0] += var[i]
        ax.set_ylabel(f"S_{name} (rad^2/Hz)")
        twin = ax.twinx()
        twin.semilogx(f[positive], 1e6 * np.sqrt(total[positive]), color="C1", lw=1.2, label="cumulative RMS")
        twin.set_ylabel("cumulative RMS (urad)", color="C1")
        ax.set_title(f"axis {name}: sigma {1e6 * pred.sigma_rad[i]:.4g} urad, RPE({pred.window_s:g} s) "
                     f"{1e6 * pred.rpe_rad[i]:.4g} urad (grey: modes)", fontsize=9)
    axes[2].set_xlabel("frequency (Hz)")
    windows, rpe = pred.rpe_curve
    ax = axes[3]
    for i, name in enumerate("xyz"):
        ax.semilogx(windows, 1e6 * rpe[:, i], lw=1.4, label=name)
    ax.axvline(pred.window_s, color="0.5", ls="--", lw=1)
    ax.set_xlabel("window Dt (s)")
    ax.set_ylabel("RPE 1 sigma (urad)")
    ax.legend()
    ax.grid(True, which="both", alpha=0.3)
    if title:
        fig.suptitle(title)
    save_figure(fig, path)


def plot_pointing(result, spec, frequencies_hz, path: str | os.PathLike) -> None:
    """Per axis (rows x, y, z) over the pointing indices' evaluation span: the pointing error's PSD
    (:func:`flexsat.sim.pointing.pointing_psd`) and its cumulative RMS against frequency with the model's modes
    marked (below the Nyquist frequency), and the RPE's 1 sigma and the APE's against the window length.

    Parameters
    ----------
    result : SimulationResult
    spec : PointingSpec
        ``[pointing]``: the evaluation start and the window marked.
    frequencies_hz : array_like
        The model's modal frequencies, Hz.
    path : str or path-like
        The PNG.
    """
    from ..sim.pointing import AXES, cumulative_rms, pointing_psd, rpe_by_window

    start = result.maneuver_end + spec.start_after_s
    inside = result.t >= start - 1e-9
    t, e = result.t[inside], result.pointing_error()[inside]
    if t.size < 2:
        raise ParameterError("[pointing] start_after_s", spec.start_after_s,
                             f"the evaluation span from {start:g} s holds {t.size} sample(s): nothing to plot")
    urad = 1e6
    f, psd = pointing_psd(t, e)
    cum = cumulative_rms(f, psd)
    h = float(t[1] - t[0])
    span = t[-1] + h - t[0]
    windows = np.unique(np.geomspace(2 * h, span, 30))
    rpe = rpe_by_window(t, e, t[0], windows)
    nyquist = 0.5 / h
    modes = [fm for fm in np.asarray(frequencies_hz, dtype=float) if 0 < fm < nyquist]
    fig = Figure(figsize=(12, 8.5), layout="constrained")
    axes = fig.subplots(3, 3)
    for i, axis in enumerate(AXES):
        ax = axes[i, 0]
        ax.loglog(f[1:], urad**2 * psd[1:, i] + 1e-300, lw=0.9)
        ax.set(ylabel=f"{axis}: PSD (µrad²/Hz)")
        ax = axes[i, 1]
        ax.semilogx(f[1:], urad * cum[1:, i], lw=1.2)
        ax.axhline(urad * np.sqrt(np.mean(e[:, i] ** 2)), color="0.5", ls=":", lw=1, label="RMS of the series")
        ax.set(ylabel=f"{axis}: cumulative RMS (µrad)")
        for col in (0, 1):
            for fm in modes:
                axes[i, col].axvline(fm, color="tab:red", lw=0.6, alpha=0.5)
        ax = axes[i, 2]
        ax.loglog(windows, urad * rpe[:, i] + 1e-300, "o-", ms=3, lw=1, label="RPE 1 sigma")
        ax.axhline(urad * np.sqrt(np.mean(e[:, i] ** 2)), color="0.5", ls=":", lw=1, label="APE 1 sigma")
        ax.axvline(spec.window_s, color="tab:green", ls="--", lw=1, label=f"window_s = {spec.window_s:g} s")
        ax.set(ylabel=f"{axis}: RPE (µrad)")
    axes[0, 1].legend(fontsize=7)
    axes[0, 2].legend(fontsize=7)
    axes[0, 0].set_title("pointing-error PSD (modes red)")
    axes[0, 1].set_title("cumulative RMS from 0 Hz (Welch: a stationary error's)")
    axes[0, 2].set_title("RPE against the window length")
    for col, label in enumerate(("frequency (Hz)", "frequency (Hz)", "window (s)")):
        axes[2, col].set_xlabel(label)
    fig.suptitle(f"Pointing error from t = {start:g} s ({t.size} samples, {span:g} s)", fontsize=10)
    save_figure(fig, path)
