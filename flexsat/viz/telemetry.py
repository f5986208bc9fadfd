"""Telemetry to rerun: replayable recordings of slews and of the global mode shapes.

The only module of flexsat that imports ``rerun`` (lazily, inside the functions), so the numerical
core works without it. Everything is sent with the batch API (``send_columns``) on one
``sim_time`` timeline; mesh topology is logged static and vertex positions per step. A recording is
written to a temporary file beside the target and moved into place only when complete, with its
default blueprint embedded (:func:`simulation_blueprint`): what the viewer shows first.

What is plotted is in engineering units (deg, deg/s, mm, rpm, deg/h; the unit is in each view's
name); the data files (``timeseries.npz``) stay SI. Each vector is one entity holding its three
axes as named, coloured series (``rr.SeriesLines``).

Entity tree of a simulation recording
-------------------------------------
``world/hub``                    Transform3D (hub position, attitude quaternion) per step
``world/hub/body``               Boxes3D, the cubic hub (static, follows world/hub)
``world/panel_right``,
``world/panel_left``             Mesh3D in world coordinates: the undeformed panel moved with the hub
                                 plus the elastic deflection (modal superposition, Eq. 21) times
                                 ``exaggeration``
``world/boresight``              Arrows3D per step: the line of sight R b from the hub centre, one span long
``world/boresight_trace``        LineStrips3D (static): the path of the line of sight's tip in the inertial frame
``world/boresight_target``       Arrows3D (static): the target's line of sight R_target b (runs with a target)
``plots/pointing/error``         angle to the target, deg; ``plots/pointing/tolerance`` the tolerance
``plots/boresight/angle``        angle between the line of sight and the target's, µrad; ``across``: the error's
                                 components across b (u, v of :func:`flexsat.sim.pointing.across_sight`), µrad;
                                 ``indices/<ape|rpe|pde|ake>`` the run's boresight indices (max), µrad
``plots/attitude/{attitude,reference,error}``  rotation vectors (x, y, z), deg (``estimate``: the MEKF's)
``plots/rates``                  body rates (x, y, z), deg/s
``plots/torque/{applied,command}``  torque (x, y, z), N m; ``plots/torque/limit`` +-limit
``plots/tip/{right,left}``       elastic deflection at the two tip centres, mm
``plots/tip_points/<point>``     every tip point, mm
``plots/modal/energy``           modal energy (eta'^2 + omega^2 eta^2) / 2 per kept mode, J
``plots/modal/eta``              modal coordinates, kg^1/2 m
``plots/controller/<key>``       controller diagnostics (MPC ``solve_time_ms`` with
                                 ``control_period_ms``, ``fallback``), ``saturated`` (1: at the limit)
``plots/wheels/{speed,limit}``   wheel speeds, rpm (with reaction wheels); ``plots/wheels/torque`` N m
``plots/estimator/error``        truth against the MEKF estimate, deg (``error_3sigma`` its 3 sigma)
``plots/estimator/bias/{true,estimate}``  gyro bias, deg/h
``plots/system/momentum``        whole-system inertial angular momentum, N m s; ``plots/system/energy``, J
``meta``                         TextDocument (JSON): exaggeration, mode labels, grid, units
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..common.io import atomic_path, fd_redirected
from ..common.rotations import quat_to_rotvec
from ..model.reduced import TIP_POINTS, deflection_matrix
from ..structure.modes import GlobalModes

__all__ = ["write_simulation", "write_mode_animation", "simulation_blueprint", "recording_problem", "END_ENTITY"]

TIMELINE = "sim_time"


def _rerun():
    try:
        import rerun as rr
    except ImportError as exc:  # pragma: no cover - rerun-sdk is a dependency
        raise ValueError("rerun: the rerun-sdk package is needed for telemetry (pip install rerun-sdk)") from exc
    return rr


def panel_grid(length: float, half_width: float, nx: int = 17,
               ny: int = 5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Panel-coordinate grid (x from the root, 0..L; y in -b..b) and its triangles.

    Returns
    -------
    x, y : ndarray, shape (nx ny,)
    triangles : ndarray of int, shape (2 (nx - 1) (ny - 1), 3)
    """
    xs, ys = np.meshgrid(np.linspace(0.0, length, nx), np.linspace(-half_width, half_width, ny), indexing="ij")
    tri = []
    for i in range(nx - 1):
        for j in range(ny - 1):
            a, b, c, d = i * ny + j, (i + 1) * ny + j, (i + 1) * ny + j + 1, i * ny + j + 1
            tri += [[a, b, c], [a, c, d]]
    return xs.ravel(), ys.ravel(), np.array(tri, dtype=np.uint32)


def panel_vertices(quaternion: np.ndarray, position: np.ndarray, deflection: np.ndarray, x: np.ndarray,
                   y: np.ndarray, side: float, hub_half_side: float, exaggeration: float,
                   drive_angle: float | np.ndarray = 0.0) -> np.ndarray:
    """World-frame vertices of one panel over time, the panel turned by its drive angle about x.

    A grid point (x, y) with deflection w sits at (side (r0 + x), y cos beta - w sin beta,
    y sin beta + w cos beta) in body axes (the deflection along the panel's normal).

    Parameters
    ----------
    quaternion : ndarray, shape (n, 4)
        Hub attitude (scalar-last).
    position : ndarray, shape (n, 3)
        Hub centre, m.
    deflection : ndarray, shape (n, n_vertices)
        Elastic deflection at the grid points, m.
    x, y : ndarray, shape (n_vertices,)
        Grid in panel coordinates (x from the root).
    side : float
        +1 right panel, -1 left panel.
    hub_half_side : float
        r0, m.
    exaggeration : float
        Factor on the deflection.
    drive_angle : float or ndarray, shape (n,)
        beta, rad: fixed, or one per time (turning arrays).

    Returns
    -------
    ndarray, shape (n, n_vertices, 3)
    """
    beta = np.broadcast_to(np.asarray(drive_angle, dtype=float), (deflection.shape[0],))[:, None]
    w = exaggeration * deflection
    body = np.zeros((deflection.shape[0], x.size, 3))
    body[:, :, 0] = side * (hub_half_side + x)
    body[:, :, 1] = np.cos(beta) * y - np.sin(beta) * w
    body[:, :, 2] = np.sin(beta) * y + np.cos(beta) * w
    rot = Rotation.from_quat(quaternion).as_matrix()  # (n, 3, 3)
    return np.einsum("nij,nvj->nvi", rot, body) + position[:, None, :]


#: The entity flexsat logs last in every recording it writes, after everything else has reached the
#: file: a recording without it was cut short (rerun itself only warns about a truncated file).
END_ENTITY = "flexsat/end"


def _close(rec) -> None:
    import rerun as rr

    rec.flush()  # everything before the marker is in the file ...
    rec.log(END_ENTITY, rr.TextDocument("complete", media_type="text/plain"), static=True)
    rec.flush()  # ... and the marker is the last data message
    rec.disconnect()


def recording_problem(path: str | os.PathLike) -> str | None:
    """Why ``path`` is not a complete recording written by flexsat, or None if it is one.

    Rerun reads a cut file without an error: it logs "Ignoring the incomplete last message" and
    (0.46) warns "RRD file has no footer/manifest". The rule that holds on every supported
    rerun-sdk: the file reads, rerun raises no warning about its end, and the last thing flexsat
    logged, :data:`END_ENTITY`, is in it (0.41 files have no footer: the marker is what shows
    they are whole).

    Parameters
    ----------
    path : str or path-like
    """
    import warnings

    with open(path, "rb") as fh:
        if fh.read(4) != b"RRF2":
            return "not a rerun recording (no RRF2 header)"
    from rerun.chunk import RrdReader

    ended = False
    with warnings.catch_warnings(record=True) as caught, _stderr_captured() as log:
        warnings.simplefilter("always")
        try:
            for chunk in RrdReader(str(path)).stream().to_chunks():
                ended = ended or str(getattr(chunk, "entity_path", "")).strip("/") == END_ENTITY
        except (RuntimeError, OSError, ValueError) as exc:  # rerun 0.46 raises ValueError
            return "an incomplete or damaged recording (" + str(exc).split(": ", 2)[-1][:80] + ")"
    said = [str(w.message).split(":")[0] for w in caught] + [
        line.split(": ", 1)[-1].strip()[:80] for line in log if "incomplete" in line or "truncated" in line]
    if said:
        return f"an incomplete recording (rerun: {said[0]})"
    if not ended:
        return f"an incomplete recording (no {END_ENTITY} marker: cut short, or not written by flexsat)"
    return None


@contextlib.contextmanager
def _stderr_captured():
    """Capture what native code writes on file descriptor 2 (rerun's Rust log) while reading: the
    lines are in the yielded list when the block ends."""
    import tempfile

    sys.stderr.flush()
    lines: list[str] = []
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        try:
            with fd_redirected(2, tmp.fileno()):
                yield lines
        finally:
            tmp.seek(0)
            lines += tmp.read().decode("utf-8", "replace").splitlines()


AXES = ("x", "y", "z")
AXIS_COLORS = ([220, 60, 60], [60, 170, 60], [60, 100, 230])


def _series(rec, rr, path: str, times: np.ndarray, values: np.ndarray, names=None, colors=None, width=None) -> None:
    """One entity of one or more scalar series (columns of ``values``), styled once (static)."""
    values = np.asarray(values, dtype=float)
    values = values[:, None] if values.ndim == 1 else values
    if names is not None or colors is not None:
        rec.log(path, rr.SeriesLines(names=names, colors=colors, widths=width), static=True)
    rec.send_columns(path, indexes=[rr.TimeColumn(TIMELINE, duration=times)],
                     columns=rr.Scalars.columns(scalars=values))


def _vector(rec, rr, path: str, t: np.ndarray, values: np.ndarray, label: str) -> None:
    _series(rec, rr, path, t, values, [f"{label} {a}" for a in AXES], list(AXIS_COLORS))


def _log_panels(rec, rr, run, t, exaggeration, grid) -> None:
    res, model = run.result, run.model
    sc = model.modes.spacecraft
    idx = [rr.TimeColumn(TIMELINE, duration=t)]
    for i, (panel, side, geometry) in enumerate(sc.wings):  # the panels that exist, each its own size
        x, y, tri = panel_grid(geometry.length, geometry.half_width, *grid)
        defl = res.modal @ deflection_matrix(model.modes, model.panel_coefficients, side * x, y, panel).T
        beta = sc.drive_angles[i] if res.drive_angle is None else res.drive_angle[:, i]  # turning: per frame
        verts = panel_vertices(res.quaternion, res.position, defl, x, y, side, sc.hub.half_side, exaggeration,
                               beta)
        entity = f"world/panel_{panel}"
        rec.log(entity, rr.Mesh3D(vertex_positions=verts[0], triangle_indices=tri,
                                  vertex_colors=np.tile([[70, 110, 200]], (x.size, 1))), static=True)
        rec.send_columns(entity, indexes=idx, columns=rr.Mesh3D.columns(
            vertex_positions=verts.reshape(-1, 3)).partition([x.size] * t.size))


def _log_signals(rec, rr, run, t) -> None:
    """The time series of the module docstring's tree, in engineering units."""
    res, model = run.result, run.model
    deg = np.rad2deg
    _series(rec, rr, "plots/pointing/error", t, res.pointing_error_deg(), ["pointing error"], [[230, 120, 30]])
    tol = run.metrics.pointing_tolerance_deg
    _series(rec, rr, "plots/pointing/tolerance", t, np.full(t.size, tol), [f"tolerance {tol:g} deg"], [[150] * 3], 1.0)
    _vector(rec, rr, "plots/attitude/attitude", t, deg(res.attitude), "attitude")
    _vector(rec, rr, "plots/attitude/reference", t, deg(res.reference), "reference")
    _vector(rec, rr, "plots/attitude/error", t, deg(res.attitude_error), "error")
    _vector(rec, rr, "plots/rates", t, deg(res.body_rate), "rate")
    _vector(rec, rr, "plots/torque/applied", t, res.torque, "T")
    _vector(rec, rr, "plots/torque/command", t, res.torque_command, "T command")
    limit = np.asarray(res.torque_limit, dtype=float)
    _series(rec, rr, "plots/torque/limit", t, np.tile(np.r_[limit.max(), -limit.max()], (t.size, 1)),
            ["+limit", "-limit"], [[150] * 3, [150] * 3], 1.0)
    _series(rec, rr, "plots/tip/right", t, 1e3 * res.tip_deflection[:, 0], ["right tip"], [[70, 110, 200]])
    _series(rec, rr, "plots/tip/left", t, 1e3 * res.tip_deflection[:, 1], ["left tip"], [[200, 110, 70]])
    for j, (name, *_rest) in enumerate(TIP_POINTS):
        _series(rec, rr, f"plots/tip_points/{name}", t, 1e3 * res.tip_points[:, j], [name])
    if res.modal.shape[1]:
        w2 = model.omega**2
        energy = 0.5 * (res.modal_rate**2 + w2 * res.modal**2)
        labels = [f"{k + 1} {lab}" for k, lab in enumerate(model.mode_labels)]
        _series(rec, rr, "plots/modal/energy", t, energy, labels)
        _series(rec, rr, "plots/modal/eta", t, res.modal, labels)
    for key, values in res.info.items():
        ok = np.isfinite(values)
        if key == "solve_time_s":
            _series(rec, rr, "plots/controller/solve_time_ms", t[ok], 1e3 * values[ok], ["solve time"])
            dt = float(t[1] - t[0]) if t.size > 1 else 0.0
            _series(rec, rr, "plots/controller/control_period_ms", t, np.full(t.size, 1e3 * dt),
                    ["control period"], [[150] * 3], 1.0)
        else:
            _series(rec, rr, f"plots/controller/{key}", t[ok], values[ok], [key])
    _series(rec, rr, "plots/controller/saturated", t, np.any(res.saturated, axis=1).astype(float), ["saturated"])
    _log_hardware(rec, rr, res, t)


def _log_boresight(rec, rr, run, t, length: float) -> None:
    """The line of sight (``[pointing] boresight``) drawn from the hub, its tip's trace, and its error and the
    run's indices as series (µrad)."""
    from ..common.rotations import quat_from_rotvec, quat_to_matrix
    from ..sim.pointing import across_sight, sight_angle

    res, spec = run.result, run.scenario.pointing
    b = spec.line_of_sight
    sight = length * (quat_to_matrix(res.quaternion) @ b)
    rec.send_columns("world/boresight", indexes=[rr.TimeColumn(TIMELINE, duration=t)], columns=rr.Arrows3D.columns(
        origins=res.position, vectors=sight))
    rec.log("world/boresight", rr.Arrows3D.from_fields(colors=[[240, 200, 40]]), static=True)
    rec.log("world/boresight_trace", rr.LineStrips3D([res.position + sight], colors=[[240, 200, 40]], radii=0.01),
            static=True)
    if res.target is not None:
        rec.log("world/boresight_target", rr.Arrows3D(origins=[res.position[0]], vectors=[
            length * (quat_to_matrix(quat_from_rotvec(res.target)) @ b)], colors=[[150, 150, 150]]), static=True)
    error, urad = res.pointing_error(), 1e6
    _series(rec, rr, "plots/boresight/angle", t, urad * sight_angle(error, b), ["line of sight to target"],
            [[240, 200, 40]])
    _series(rec, rr, "plots/boresight/across", t, urad * across_sight(error, b), ["across u", "across v"],
            [AXIS_COLORS[0], AXIS_COLORS[2]])
    indices = run.metrics.pointing
    for name in ("ape", "rpe", "pde", "ake"):
        value = None if indices is None else indices.boresight[name]["max"]
        if value is not None:
            _series(rec, rr, f"plots/boresight/indices/{name}", t, np.full(t.size, urad * value),
                    [f"{name.upper()} {urad * value:.4g} µrad"], [[150] * 3], 1.0)


def _log_hardware(rec, rr, res, t) -> None:
    if res.wheel_speed is not None:
        rpm = 60.0 / (2.0 * np.pi)
        names = [f"wheel {i + 1}" for i in range(res.wheel_speed.shape[1])]
        _series(rec, rr, "plots/wheels/speed", t, rpm * res.wheel_speed, names)
        lim = rpm * res.wheel_speed_limit
        _series(rec, rr, "plots/wheels/limit", t, np.tile([lim, -lim], (t.size, 1)), ["+limit", "-limit"],
                [[150] * 3, [150] * 3], 1.0)
        _series(rec, rr, "plots/wheels/torque", t, res.wheel_torque, names)
    if res.attitude_estimate is not None:
        _vector(rec, rr, "plots/attitude/estimate", t, np.rad2deg(quat_to_rotvec(res.attitude_estimate)), "estimate")
        _vector(rec, rr, "plots/estimator/error", t, np.rad2deg(res.estimation_error), "error")
        _vector(rec, rr, "plots/estimator/error_3sigma", t, 3.0 * np.rad2deg(res.estimate_sigma[:, :3]), "3 sigma")
        per_h = np.rad2deg(1.0) * 3600.0
        _vector(rec, rr, "plots/estimator/bias/true", t, per_h * res.gyro_bias, "true bias")
        _vector(rec, rr, "plots/estimator/bias/estimate", t, per_h * res.gyro_bias_estimate, "estimated bias")
    if res.angular_momentum_inertial is not None:
        _vector(rec, rr, "plots/system/momentum", t, res.angular_momentum_inertial, "H")
        _series(rec, rr, "plots/system/energy", t, res.energy, ["energy"])


def simulation_blueprint(run, exaggeration: float):
    """The recording's default layout: the 3-D view beside grouped time-series views.

    Parameters
    ----------
    run : RunOutput
    exaggeration : float
        The drawn deflection's scale, shown in the 3-D view's name.

    Returns
    -------
    rerun.blueprint.Blueprint
    """
    import rerun.blueprint as rrb

    res = run.result
    whole = rrb.TimeAxis(view_range=rrb.TimeRange(start=rrb.TimeRangeBoundary.absolute(seconds=0.0),
                                                  end=rrb.TimeRangeBoundary.absolute(seconds=float(res.t[-1]))))
    legend = rrb.PlotLegend(rrb.components.Corner2D.RightTop)

    def view(origin, name, contents="$origin/**"):
        return rrb.TimeSeriesView(origin=origin, name=name, contents=contents, axis_x=whole, plot_legend=legend)

    views = [view("plots/pointing", "Pointing error (deg)"),
             view("plots/boresight", "Boresight error and indices (µrad)"),
             view("plots/torque", "Torque (N m)", ["$origin/applied", "$origin/limit"]),
             view("plots/tip", "Tip deflection (mm)"),
             view("plots/rates", "Body rates (deg/s)"),
             view("plots/modal/energy", "Modal energy (J)"),
             view("plots/attitude", "Attitude and reference (deg)", ["$origin/attitude", "$origin/reference"]
                  + (["$origin/estimate"] if res.attitude_estimate is not None else [])),
             view("plots/controller", "Controller (ms; 1 = active)")]
    if res.wheel_speed is not None:
        views += [view("plots/wheels", "Wheel speed (rpm)", ["$origin/speed", "$origin/limit"]),
                  view("plots/wheels/torque", "Wheel torque (N m)")]
    if res.attitude_estimate is not None:
        views += [view("plots/estimator", "Estimation error (deg)", ["$origin/error", "$origin/error_3sigma"]),
                  view("plots/estimator/bias", "Gyro bias (deg/h)")]
    views.append(view("plots/system", "System momentum (N m s)", ["$origin/momentum"]))
    sc = run.model.modes.spacecraft
    span = sc.hub.half_side + max(p.length for _, _, p in sc.wings)
    eye = rrb.EyeControls3D(position=[0.9 * span, -1.6 * span, 0.8 * span], look_target=[0.0, 0.0, 0.0],
                            eye_up=[0.0, 0.0, 1.0])
    scene = rrb.Spatial3DView(origin="world", name=f"Hub and panels (deflection x{exaggeration:.3g})",
                              eye_controls=eye)
    return rrb.Blueprint(rrb.Horizontal(scene, rrb.Grid(*views), column_shares=[2, 3]),
                         rrb.SelectionPanel(state="collapsed"), rrb.BlueprintPanel(state="collapsed"),
                         rrb.TimePanel(state="collapsed"))


def write_simulation(run, path: str | os.PathLike, exaggeration: float | None = None, grid: tuple[int, int] = (17, 5)
                     ) -> Path:
    """Write a replayable recording of a :class:`flexsat.app.run.RunOutput` to ``path`` (.rrd), with
    its default blueprint (:func:`simulation_blueprint`) embedded.

    Parameters
    ----------
    exaggeration : float, optional
        Factor on the elastic deflection of the drawn panels; default: 10 % of the panel length
        over the largest tip deflection of the run.
    """
    rr = _rerun()
    path = Path(path)
    if path.suffix != ".rrd":
        raise ValueError(f"rerun={str(path)!r}: the recording file must end in .rrd")
    res, model = run.result, run.model
    sc = model.modes.spacecraft
    length, b, r0 = max(p.length for _, _, p in sc.wings), sc.panel.half_width, sc.hub.half_side
    peak = float(np.abs(res.tip_points).max())
    if exaggeration is None:
        exaggeration = 0.1 * length / peak if peak > 0 else 1.0
    if not (np.isfinite(exaggeration) and exaggeration > 0):
        raise ValueError(f"exaggeration={exaggeration!r}: must be > 0")
    t = res.t
    with atomic_path(path) as tmp:
        rec = rr.RecordingStream("flexsat")
        rec.save(str(tmp), default_blueprint=simulation_blueprint(run, exaggeration))
        meta = {"exaggeration": exaggeration, "scenario": run.scenario.name, "mode_labels": list(model.mode_labels),
                "grid": list(grid), "units": "plots/ in deg, deg/s, mm, rpm, deg/h, N m, J (view names)",
                "timeline": TIMELINE, "hub_half_side": r0, "panel_length": length, "panel_half_width": b,
                "panels": {name: {"length": p.length, "half_width": p.half_width} for name, _, p in sc.wings}}
        rec.log("meta", rr.TextDocument(json.dumps(meta), media_type="text/plain"), static=True)
        rec.log("world/hub/body", rr.Boxes3D(half_sizes=[[r0, r0, r0]], colors=[[200, 200, 210]]), static=True)
        rec.send_columns("world/hub", indexes=[rr.TimeColumn(TIMELINE, duration=t)], columns=rr.Transform3D.columns(
            translation=res.position, quaternion=res.quaternion))
        _log_panels(rec, rr, run, t, exaggeration, grid)
        _log_boresight(rec, rr, run, t, max(r0 + p.length for _, _, p in sc.wings))
        _log_signals(rec, rr, run, t)
        _close(rec)
    return path


def write_mode_animation(modes: GlobalModes, path: str | os.PathLike, count: int = 8, frames: int = 48,
                         grid: tuple[int, int] = (17, 5)) -> Path:
    """Animate the first ``count`` global modes (hub and panels, Fig. 9 in 3-D) over one period.

    Mode k is drawn under ``modes/<k>_<label>/`` (hub box and the panels), in its own 3-D view of
    the embedded blueprint named with its order, label and frequency, with displacement
    sin(2 pi phase) times the mode shape (rigid and elastic parts) scaled so that its largest
    displacement is 15 % of the panel length. The timeline is ``sim_time`` in units of one period (0..1 s).
    """
    rr = _rerun()
    path = Path(path)
    if path.suffix != ".rrd":
        raise ValueError(f"rerun={str(path)!r}: the recording file must end in .rrd")
    sc = modes.spacecraft
    r0 = sc.hub.half_side
    length = max(p.length for _, _, p in sc.wings)
    grids = {name: (side, *panel_grid(p.length, p.half_width, *grid)) for name, side, p in sc.wings}
    phase = np.arange(frames) / frames
    wave = np.sin(2 * np.pi * phase)
    idx = [rr.TimeColumn(TIMELINE, duration=phase)]
    import rerun.blueprint as rrb

    shown = range(min(count, modes.omega.size))
    bases = [f"modes/{k + 1}_{modes.labels[k].name.replace('(', '').replace(')', '').replace(',', '_')}"
             for k in shown]
    span = r0 + length
    views = [rrb.Spatial3DView(origin=bases[k], name=f"{k + 1}: {modes.labels[k].name}, "
                               f"{modes.omega[k] / (2 * np.pi):.4f} Hz",
                               eye_controls=rrb.EyeControls3D(position=[0.9 * span, -1.8 * span, 0.9 * span],
                                                              look_target=[0.0, 0.0, 0.0], eye_up=[0.0, 0.0, 1.0]))
             for k in shown]
    time_panel = _time_panel(rrb, state="collapsed", loop_mode="all", play_state="playing")
    blueprint = rrb.Blueprint(rrb.Grid(*views), rrb.SelectionPanel(state="collapsed"),
                              rrb.BlueprintPanel(state="collapsed"), time_panel)
    with atomic_path(path) as tmp:
        rec = rr.RecordingStream("flexsat-modes")
        rec.save(str(tmp), default_blueprint=blueprint)
        meta = {"modes": [], "timeline": f"{TIMELINE} (fraction of one period)"}
        for k in shown:
            shape = modes.shape(k)
            label = modes.labels[k].name
            base = bases[k]
            offset = np.zeros(3)  # each mode has its own view, centred on its hub
            w = {name: shape.displacement(side * x, y, name) for name, (side, x, y, _) in grids.items()}
            scale = 0.15 * length / max(max(np.abs(v).max() for v in w.values()), 1e-30)
            meta["modes"].append({"order": k + 1, "label": label, "frequency_hz": shape.frequency_hz,
                                  "scale": scale, "entity": base})
            quat = Rotation.from_rotvec(np.outer(wave * scale, shape.rigid[3:6])).as_quat()
            rec.log(f"{base}/hub/body", rr.Boxes3D(half_sizes=[[r0, r0, r0]]), static=True)
            rec.send_columns(f"{base}/hub", indexes=idx, columns=rr.Transform3D.columns(
                translation=offset + np.outer(wave * scale, [0.0, shape.rigid[1], shape.rigid[2]]), quaternion=quat))
            for k_panel, (panel, (side, x, y, tri)) in enumerate(grids.items()):
                beta = shape.drive_angles[k_panel]  # the panel at its drive angle, moving along its normal
                normal = np.outer(wave * scale, w[panel])  # rigid + elastic, small-angle (Eq. 26)
                body = np.zeros((frames, x.size, 3))
                body[:, :, 0] = side * (r0 + x)
                body[:, :, 1] = np.cos(beta) * y - np.sin(beta) * normal
                body[:, :, 2] = np.sin(beta) * y + np.cos(beta) * normal
                verts = body + offset
                rec.log(f"{base}/panel_{panel}", rr.Mesh3D(vertex_positions=verts[0], triangle_indices=tri),
                        static=True)
                rec.send_columns(f"{base}/panel_{panel}", indexes=idx, columns=rr.Mesh3D.columns(
                    vertex_positions=verts.reshape(-1, 3)).partition([x.size] * frames))
            rec.log(f"{base}/label", rr.TextDocument(f"{k + 1}: {label}, {shape.frequency_hz:.4f} Hz"), static=True)
        rec.log("meta", rr.TextDocument(json.dumps(meta), media_type="text/plain"), static=True)
        _close(rec)
    return path


def _time_panel(rrb, **kwargs):
    """``rrb.TimePanel`` with the keywords this rerun-sdk takes: 0.41–0.45 take ``play_state``, 0.46
    dropped it (probed by the signature, not the version); the others are in every supported version."""
    import inspect

    accepted = inspect.signature(rrb.TimePanel.__init__).parameters
    return rrb.TimePanel(**{k: v for k, v in kwargs.items() if k in accepted})

