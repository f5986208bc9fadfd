"""Rerun recordings read back with rerun.chunk.RrdReader (issue: telemetry)."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from flexsat import Spacecraft
from flexsat.app.scenario import load_scenario
from flexsat.cli.main import main
from flexsat.cli.simulate import viewer_command
from flexsat.structure.modes import solve_global_modes
from flexsat.viz.telemetry import panel_grid

rerun_chunk = pytest.importorskip("rerun.chunk")

from .conftest import SCENARIOS  # noqa: E402


def _read(path):
    """entity path -> list of (is_static, record batch)."""
    out = {}
    for chunk in rerun_chunk.RrdReader(str(path)).stream().to_chunks():
        out.setdefault(chunk.entity_path, []).append((chunk.is_static, chunk.to_record_batch()))
    return out


def _column(batches, name, static=False):
    rows = []
    for is_static, rb in batches:
        if is_static == static and name in rb.schema.names:
            rows.extend(rb.column(name).to_pylist())
    return rows


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    out = tmp_path_factory.mktemp("rr")
    path = [p for p in SCENARIOS if p.stem == "slew_y_mpc"][0]
    assert main(["simulate", str(path), "--t-final", "12", "--method", "linear", "--out", str(out / "run"),
                 "--rerun", str(out / "run.rrd")]) == 0
    return out, _read(out / "run.rrd")


def test_entity_tree(recording):
    _, ent = recording
    for path in ("/world/hub", "/world/hub/body", "/world/panel_right", "/world/panel_left", "/meta",
                 "/plots/attitude/attitude", "/plots/torque/applied", "/plots/torque/limit", "/plots/pointing/error",
                 "/plots/pointing/tolerance", "/plots/tip/right", "/plots/tip/left", "/plots/tip_points/tip_right",
                 "/plots/modal/energy", "/plots/modal/eta", "/plots/controller/solve_time_ms",
                 "/plots/controller/control_period_ms", "/plots/controller/saturated", "/plots/rates",
                 "/plots/system/momentum", "/plots/system/energy"):
        assert path in ent, path


def test_number_of_logged_steps_matches_the_simulation(recording):
    out, ent = recording
    n = np.load(out / "run" / "timeseries.npz")["t"].size
    times = _column(ent["/plots/attitude/attitude"], "sim_time")
    assert len(times) == n
    assert len(_column(ent["/world/panel_right"], "Mesh3D:vertex_positions")) == n
    assert len(_column(ent["/world/hub"], "Transform3D:quaternion")) == n


def test_logged_vertices_equal_the_modal_superposition_from_the_result_file(recording):
    """Vertices at a sample time = R (undeformed + exaggeration * sum_k W_k eta_k) + r_o, with W_k
    evaluated by the mode-shape callables (Eq. 21), independently of the logging code."""
    out, ent = recording
    ts = np.load(out / "run" / "timeseries.npz")
    meta = json.loads(_column(ent["/meta"], "TextDocument:text", static=True)[0][0])
    exag = meta["exaggeration"]
    scenario = load_scenario([p for p in SCENARIOS if p.stem == "slew_y_mpc"][0])
    basis = scenario.model.basis(scenario.spacecraft)
    modes = solve_global_modes(scenario.spacecraft, basis.mt, basis.nt)
    x, y, _ = panel_grid(8.0, 1.0, *meta["grid"])
    k = 87  # t = 8.7 s
    eta = ts["modal"][k]
    for side, panel in ((1.0, "right"), (-1.0, "left")):
        w = sum(eta[i] * modes.shape(i)(side * x, y, panel) for i in range(eta.size))
        body = np.stack([side * (1.0 + x), y, exag * w], axis=1)
        expected = Rotation.from_quat(ts["quaternion"][k]).apply(body) + ts["position"][k]
        logged = np.array(_column(ent[f"/world/panel_{panel}"], "Mesh3D:vertex_positions")[k])
        assert np.allclose(logged, expected, rtol=1e-5, atol=1e-5)  # rerun stores float32
        assert np.abs(w).max() > 1e-6  # the panels are really deflected at this time


def test_mesh_topology_is_static(recording):
    _, ent = recording
    tris = _column(ent["/world/panel_right"], "Mesh3D:triangle_indices", static=True)
    assert len(tris) == 1 and len(tris[0]) == 2 * 16 * 4


def test_modes_rerun_animation(tmp_path, capsys):
    path = tmp_path / "modes.rrd"
    assert main(["modes", "--count", "3", "--mt", "7", "--nt", "5", "--rerun", str(path)]) == 0
    ent = _read(path)
    assert "/modes/1_S1_1/panel_right" in ent and "/modes/3_S2_1/hub" in ent
    assert len(_column(ent["/modes/1_S1_1/panel_right"], "Mesh3D:vertex_positions")) == 48


def test_bad_recording_name_leaves_nothing(tmp_path, capsys):
    assert main(["modes", "--rerun", str(tmp_path / "modes.txt")]) == 2
    assert list(tmp_path.iterdir()) == []


def test_replay_missing_file_exits_2(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "none.rrd")]) == 2
    assert "no such" in capsys.readouterr().err


def test_replay_prints_viewer_command(recording, capsys):
    out, _ = recording
    path = out / "run.rrd"
    assert main(["replay", str(path), "--print-command"]) == 0
    viewer = viewer_command()
    assert Path(viewer[0]).name in ("rerun", "rerun.exe", Path(sys.executable).name)
    assert capsys.readouterr().out.split() == [*viewer, str(path), "--bind", "127.0.0.1"]
    assert main(["replay", str(path), "--web", "--print-command"]) == 0
    assert capsys.readouterr().out.split() == [*viewer, str(path), "--bind", "127.0.0.1", "--web-viewer",
                                               "--web-viewer-port", "9090", "--port", "9876", "--renderer", "webgl"]



def test_replay_without_a_display_is_one_line_exit_2(recording, capsys, monkeypatch):
    out, _ = recording
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["replay", str(out / "run.rrd")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "use --web" in err


@pytest.mark.parametrize("content", [b"", b"not a recording at all", "truncated"])
def test_replay_refuses_what_is_not_a_complete_recording(recording, tmp_path, capsys, content):
    out, _ = recording
    bad = tmp_path / "bad.rrd"
    bad.write_bytes((out / "run.rrd").read_bytes()[:5000] if content == "truncated" else content)
    assert main(["replay", str(bad), "--print-command"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and ("not a rerun recording" in err or "incomplete" in err)


def _view_names(path):
    reader = rerun_chunk.RrdReader(str(path))
    names = []
    for store in reader.blueprints():
        for chunk in reader.stream(store=store).to_chunks():
            table = chunk.to_record_batch()
            if "ViewBlueprint:display_name" in table.schema.names:
                names += [v[0] for v in table.column("ViewBlueprint:display_name").to_pylist() if v]
    return names


def test_every_recording_embeds_its_blueprint(recording, tmp_path):
    """The default layout travels in the file: the 3-D view (with the deflection scale) and the grouped
    views, each with its unit; the mode animation gets one view per mode with label and frequency."""
    out, ent = recording
    names = _view_names(out / "run.rrd")
    meta = json.loads(_column(ent["/meta"], "TextDocument:text", static=True)[0][0])
    assert f"Hub and panels (deflection x{meta['exaggeration']:.3g})" in names
    for view in ("Pointing error (deg)", "Torque (N m)", "Tip deflection (mm)", "Body rates (deg/s)",
                 "Modal energy (J)", "Controller (ms; 1 = active)", "System momentum (N m s)"):
        assert view in names
    assert main(["modes", "--count", "3", "--mt", "7", "--nt", "5", "--rerun", str(tmp_path / "m.rrd")]) == 0
    modes = solve_global_modes(Spacecraft.table2(), 7, 5)  # what `flexsat modes` solves by default
    expected = {f"{k + 1}: {modes.labels[k].name}, {modes.omega[k] / (2 * np.pi):.4f} Hz" for k in range(3)}
    assert set(_view_names(tmp_path / "m.rrd")) == expected


def test_plots_are_in_engineering_units_and_the_file_in_si(recording):
    """plots/ holds mm, deg and deg/s; timeseries.npz holds m, rad and rad/s."""
    out, ent = recording
    ts = np.load(out / "run" / "timeseries.npz")
    right = np.array(_column(ent["/plots/tip/right"], "Scalars:scalars"))[:, 0]
    assert np.allclose(right, 1e3 * ts["tip_deflection"][:, 0], rtol=1e-6, atol=1e-9)
    rates = np.array(_column(ent["/plots/rates"], "Scalars:scalars"))
    assert np.allclose(rates, np.rad2deg(ts["body_rate"]), rtol=1e-6, atol=1e-9)
    solve = np.array(_column(ent["/plots/controller/solve_time_ms"], "Scalars:scalars"))[:, 0]
    assert np.allclose(solve, 1e3 * ts["info_solve_time_s"][np.isfinite(ts["info_solve_time_s"])], rtol=1e-6)


def test_hardware_runs_record_wheel_and_estimator_views(tmp_path):
    """Reaction wheels add wheel speed (rpm) and torque views; the MEKF adds the estimation error
    against its 3 sigma and the true and estimated gyro bias (deg/h)."""
    for scenario, views, entities in (
            ("slew_y_wheels", ["Wheel speed (rpm)", "Wheel torque (N m)"],
             ["/plots/wheels/speed", "/plots/wheels/limit"]),
            ("slew_x_mekf", ["Estimation error (deg)", "Gyro bias (deg/h)"],
             ["/plots/estimator/error", "/plots/estimator/error_3sigma", "/plots/estimator/bias/true",
              "/plots/attitude/estimate",
              "/plots/estimator/bias/estimate"])):
        path = [p for p in SCENARIOS if p.stem == scenario][0]
        rrd = tmp_path / f"{scenario}.rrd"
        assert main(["simulate", str(path), "--t-final", "5", "--out", str(tmp_path / scenario), "--rerun",
                     str(rrd)]) == 0
        assert set(views) <= set(_view_names(rrd))
        ent = _read(rrd)
        for entity in entities:
            assert entity in ent, entity
        ts = np.load(tmp_path / scenario / "timeseries.npz")
        if scenario == "slew_y_wheels":
            rpm = np.array(_column(ent["/plots/wheels/speed"], "Scalars:scalars"))
            assert np.allclose(rpm, ts["wheel_speed"] * 60 / (2 * np.pi), rtol=1e-6)
        else:
            bias = np.array(_column(ent["/plots/estimator/bias/estimate"], "Scalars:scalars"))
            assert np.allclose(bias, np.rad2deg(ts["gyro_bias_estimate"]) * 3600, rtol=1e-6, atol=1e-9)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
@pytest.mark.parametrize("signal_name", ["SIGTERM", "SIGKILL"])
def test_web_replay_servers_end_with_flexsat(recording, signal_name):
    """Stopping `flexsat replay --web` (politely, or by SIGKILL) stops the viewer: its ports close."""
    import signal
    import socket
    import subprocess
    import time

    def free_port():
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            return s.getsockname()[1]

    def listening(port):
        with socket.socket() as s:
            return s.connect_ex(("127.0.0.1", port)) == 0

    out, _ = recording
    web, grpc = free_port(), free_port()
    proc = subprocess.Popen([sys.executable, "-m", "flexsat", "replay", str(out / "run.rrd"), "--web", "--port",
                             str(web), "--grpc-port", str(grpc)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 30
    while not (listening(web) and listening(grpc)) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert listening(web) and listening(grpc)
    proc.send_signal(getattr(signal, signal_name))
    proc.wait(timeout=20)
    deadline = time.monotonic() + 10
    while (listening(web) or listening(grpc)) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not listening(web) and not listening(grpc)


def test_replay_draws_each_panel_at_its_turning_drive_angle(tmp_path):
    """Turning arrays: the logged panel vertices at frame k are the panel grid turned by beta(t_k) about x
    (deflection along the turned normal), then by the hub attitude; the left panel at its own angle."""
    scenario = tmp_path / "turning.toml"
    scenario.write_text("[spacecraft]\ndrive_angle_deg = 10.0\n[model]\nmt = 5\nnt = 3\nmodes = 4\n"
                        "[maneuver]\nangle_deg = 1.0\nduration = 2.0\n[actuators]\narray_drive_rate_deg_s = 10.0\n"
                        "[simulation]\nt_final = 3.0\nintegrator = \"DOP853\"\n")
    out = tmp_path / "run"
    assert main(["simulate", str(scenario), "--out", str(out), "--rerun", str(tmp_path / "run.rrd")]) == 0
    ts = np.load(out / "timeseries.npz")
    ent = _read(tmp_path / "run.rrd")
    meta = json.loads(_column(ent["/meta"], "TextDocument:text", static=True)[0][0])
    modes = solve_global_modes(Spacecraft.table2().replace(drive_angle_deg=10.0), 5, 3)
    x, y, _ = panel_grid(8.0, 1.0, *meta["grid"])
    for k in (0, 25):
        beta = ts["drive_angle"][k]
        assert beta[0] == pytest.approx(np.radians(10.0 + 10.0 * ts["t"][k]), rel=1e-12)
        for i, (side, panel) in enumerate(((1.0, "right"), (-1.0, "left"))):
            w = meta["exaggeration"] * sum(ts["modal"][k][j] * modes.shape(j)(side * x, y, panel) for j in range(4))
            c, s = np.cos(beta[i]), np.sin(beta[i])
            body = np.stack([side * (1.0 + x), c * y - s * w, s * y + c * w], axis=1)
            expected = Rotation.from_quat(ts["quaternion"][k]).apply(body) + ts["position"][k]
            logged = np.array(_column(ent[f"/world/panel_{panel}"], "Mesh3D:vertex_positions")[k])
            assert np.allclose(logged, expected, rtol=1e-5, atol=1e-5)
