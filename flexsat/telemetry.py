"""Telemetry to rerun: replayable recordings of slews and of the global mode shapes.

The only module of flexsat that imports ``rerun`` (lazily, inside the functions), so the numerical
core works without it. Everything is sent with the batch API (``send_columns``) on one
``sim_time`` timeline; mesh topology is logged static and vertex positions per step. A recording is
written to a temporary file beside the target and moved into place only when complete.

Entity tree of a simulation recording
-------------------------------------
``world/hub``                 Transform3D (hub position, attitude quaternion) per step
``world/hub/body``            Boxes3D, the cubic hub (static, follows world/hub)
``world/panel_right``,
``world/panel_left``          Mesh3D in world coordinates: the undeformed panel moved with the hub
                              plus the elastic deflection (modal superposition, Eq. 21) times
                              ``exaggeration``
``plots/attitude/{x,y,z}``    hub rotation vector, deg (and ``plots/reference``, ``plots/attitude_error``)
``plots/pointing_error_deg``  angle to the target, deg
``plots/rates/{x,y,z}``       body rates, deg/s
``plots/torque/{x,y,z}``      applied torque, N m (``plots/torque_command``: before saturation;
                              ``plots/saturated/{x,y,z}``: 1 when saturated)
``plots/tip/<point>``         elastic tip deflections, m
``plots/modal/eta_<k>``       modal coordinates
``plots/controller/<key>``    controller diagnostics (e.g. MPC ``solve_time_s``, ``fallback``)
``meta``                      TextDocument (JSON): exaggeration, mode labels, grid, units
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from .io import atomic_path
from .modes import GlobalModes
from .reduced import TIP_POINTS, deflection_matrix

__all__ = ["write_simulation", "write_mode_animation"]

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
                   y: np.ndarray, side: float, hub_half_side: float, exaggeration: float) -> np.ndarray:
    """World-frame vertices of one panel over time.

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

    Returns
    -------
    ndarray, shape (n, n_vertices, 3)
    """
    body = np.zeros((deflection.shape[0], x.size, 3))
    body[:, :, 0] = side * (hub_half_side + x)
    body[:, :, 1] = y
    body[:, :, 2] = exaggeration * deflection
    rot = Rotation.from_quat(quaternion).as_matrix()  # (n, 3, 3)
    return np.einsum("nij,nvj->nvi", rot, body) + position[:, None, :]


def _scalars(rec, rr, path: str, times: np.ndarray, values: np.ndarray) -> None:
    rec.send_columns(path, indexes=[rr.TimeColumn(TIMELINE, duration=times)],
                     columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=float)))


def _open(rr, application: str, path: Path):
    rec = rr.RecordingStream(application)
    rec.save(str(path))
    return rec


def _close(rec) -> None:
    rec.flush()
    rec.disconnect()


def write_simulation(run, path: str | os.PathLike, exaggeration: float | None = None, grid: tuple[int, int] = (17, 5)
                     ) -> Path:
    """Write a replayable recording of a :class:`flexsat.run.RunOutput` to ``path`` (.rrd).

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
    length, b, r0 = sc.panel.length, sc.panel.half_width, sc.hub.half_side
    peak = float(np.abs(res.tip_points).max())
    if exaggeration is None:
        exaggeration = 0.1 * length / peak if peak > 0 else 1.0
    if not (np.isfinite(exaggeration) and exaggeration > 0):
        raise ValueError(f"exaggeration={exaggeration!r}: must be > 0")
    x, y, tri = panel_grid(length, b, *grid)
    t = res.t
    with atomic_path(path) as tmp:
        rec = _open(rr, "flexsat", tmp)
        meta = {"exaggeration": exaggeration, "scenario": run.scenario.name, "mode_labels": list(model.mode_labels),
                "grid": list(grid), "units": "SI; angles in plots/ in deg", "timeline": TIMELINE,
                "hub_half_side": r0, "panel_length": length, "panel_half_width": b}
        rec.log("meta", rr.TextDocument(json.dumps(meta), media_type="text/plain"), static=True)
        rec.log("world/hub/body", rr.Boxes3D(half_sizes=[[r0, r0, r0]], colors=[[200, 200, 210]]), static=True)
        idx = [rr.TimeColumn(TIMELINE, duration=t)]
        rec.send_columns("world/hub", indexes=idx, columns=rr.Transform3D.columns(
            translation=res.position, quaternion=res.quaternion))
        for side, panel in ((1.0, "right"), (-1.0, "left")):
            defl = res.modal @ deflection_matrix(model.modes, model.panel_coefficients, side * x, y, panel).T
            verts = panel_vertices(res.quaternion, res.position, defl, x, y, side, r0, exaggeration)
            entity = f"world/panel_{panel}"
            rec.log(entity, rr.Mesh3D(vertex_positions=verts[0], triangle_indices=tri,
                                      vertex_colors=np.tile([[70, 110, 200]], (x.size, 1))), static=True)
            rec.send_columns(entity, indexes=idx, columns=rr.Mesh3D.columns(
                vertex_positions=verts.reshape(-1, 3)).partition([x.size] * t.size))
        for i, axis in enumerate("xyz"):
            _scalars(rec, rr, f"plots/attitude/{axis}", t, np.rad2deg(res.attitude[:, i]))
            _scalars(rec, rr, f"plots/reference/{axis}", t, np.rad2deg(res.reference[:, i]))
            _scalars(rec, rr, f"plots/attitude_error/{axis}", t, np.rad2deg(res.attitude_error[:, i]))
            _scalars(rec, rr, f"plots/rates/{axis}", t, np.rad2deg(res.body_rate[:, i]))
            _scalars(rec, rr, f"plots/torque/{axis}", t, res.torque[:, i])
            _scalars(rec, rr, f"plots/torque_command/{axis}", t, res.torque_command[:, i])
            _scalars(rec, rr, f"plots/saturated/{axis}", t, res.saturated[:, i].astype(float))
        _scalars(rec, rr, "plots/pointing_error_deg", t, res.pointing_error_deg())
        for j, (name, *_rest) in enumerate(TIP_POINTS):
            _scalars(rec, rr, f"plots/tip/{name}", t, res.tip_points[:, j])
        for k in range(res.modal.shape[1]):
            _scalars(rec, rr, f"plots/modal/eta_{k + 1}", t, res.modal[:, k])
        for key, values in res.info.items():
            ok = np.isfinite(values)
            _scalars(rec, rr, f"plots/controller/{key}", t[ok], values[ok])
        _close(rec)
    return path


def write_mode_animation(modes: GlobalModes, path: str | os.PathLike, count: int = 8, frames: int = 48,
                         grid: tuple[int, int] = (17, 5)) -> Path:
    """Animate the first ``count`` global modes (hub and panels, Fig. 9 in 3-D) over one period.

    Mode k is drawn under ``modes/<k>_<label>/`` (hub box and both panels), placed side by side
    along y, with displacement sin(2 pi phase) times the mode shape (rigid and elastic parts)
    scaled so that its largest displacement is 15 % of the panel length. The timeline is
    ``sim_time`` in units of one period (0..1 s).
    """
    rr = _rerun()
    path = Path(path)
    if path.suffix != ".rrd":
        raise ValueError(f"rerun={str(path)!r}: the recording file must end in .rrd")
    sc = modes.spacecraft
    length, b, r0 = sc.panel.length, sc.panel.half_width, sc.hub.half_side
    x, y, tri = panel_grid(length, b, *grid)
    phase = np.arange(frames) / frames
    wave = np.sin(2 * np.pi * phase)
    idx = [rr.TimeColumn(TIMELINE, duration=phase)]
    with atomic_path(path) as tmp:
        rec = _open(rr, "flexsat-modes", tmp)
        meta = {"modes": [], "timeline": f"{TIMELINE} (fraction of one period)"}
        for k in range(min(count, modes.omega.size)):
            shape = modes.shape(k)
            label = modes.labels[k].name
            base = f"modes/{k + 1}_{label.replace('(', '').replace(')', '').replace(',', '_')}"
            offset = np.array([0.0, k * (2 * b + 2 * r0 + 1.0), 0.0])
            w_right = shape.displacement(x, y, "right")
            w_left = shape.displacement(-x, y, "left")
            scale = 0.15 * length / max(np.abs(w_right).max(), np.abs(w_left).max(), 1e-30)
            meta["modes"].append({"order": k + 1, "label": label, "frequency_hz": shape.frequency_hz,
                                  "scale": scale, "entity": base})
            z0, ty = shape.rigid[2], shape.rigid[4]
            tx = shape.rigid[3]
            quat = Rotation.from_rotvec(np.outer(wave * scale, [tx, ty, 0.0])).as_quat()
            rec.log(f"{base}/hub/body", rr.Boxes3D(half_sizes=[[r0, r0, r0]]), static=True)
            rec.send_columns(f"{base}/hub", indexes=idx, columns=rr.Transform3D.columns(
                translation=offset + np.outer(wave * scale, [0.0, 0.0, z0]), quaternion=quat))
            for side, panel, w in ((1.0, "right", w_right), (-1.0, "left", w_left)):
                body = np.zeros((frames, x.size, 3))
                body[:, :, 0] = side * (r0 + x)
                body[:, :, 1] = y
                body[:, :, 2] = np.outer(wave * scale, w)  # rigid + elastic, small-angle (Eq. 26)
                verts = body + offset
                rec.log(f"{base}/panel_{panel}", rr.Mesh3D(vertex_positions=verts[0], triangle_indices=tri),
                        static=True)
                rec.send_columns(f"{base}/panel_{panel}", indexes=idx, columns=rr.Mesh3D.columns(
                    vertex_positions=verts.reshape(-1, 3)).partition([x.size] * frames))
            rec.log(f"{base}/label", rr.TextDocument(f"{k + 1}: {label}, {shape.frequency_hz:.4f} Hz"), static=True)
        rec.log("meta", rr.TextDocument(json.dumps(meta), media_type="text/plain"), static=True)
        _close(rec)
    return path

