"""Rerun recordings read back with rerun.chunk.RrdReader (issue: telemetry)."""

import json
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from flexsat.cli import main
from flexsat.modes import solve_global_modes
from flexsat.scenario import load_scenario
from flexsat.telemetry import panel_grid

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
                 "/plots/attitude/y", "/plots/torque/y", "/plots/pointing_error_deg", "/plots/tip/tip_right",
                 "/plots/modal/eta_1", "/plots/controller/solve_time_s", "/plots/saturated/x"):
        assert path in ent, path


def test_number_of_logged_steps_matches_the_simulation(recording):
    out, ent = recording
    n = np.load(out / "run" / "timeseries.npz")["t"].size
    times = _column(ent["/plots/attitude/y"], "sim_time")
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
    modes = solve_global_modes(scenario.spacecraft, scenario.model.mt, scenario.model.nt)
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
    assert capsys.readouterr().out.split() == [sys.executable, "-m", "rerun", str(path), "--bind", "127.0.0.1"]
    assert main(["replay", str(path), "--web", "--print-command"]) == 0
    assert capsys.readouterr().out.split() == [sys.executable, "-m", "rerun", str(path), "--bind", "127.0.0.1",
                                               "--web-viewer", "--web-viewer-port", "9090"]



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
