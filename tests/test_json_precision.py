"""JSON is for programs: every JSON output carries full double precision (issue: a fresh install
that works today and next year). Each is read back and compared with the Python API to 1e-15."""

from __future__ import annotations

import json

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from flexsat import ModelSpec, Spacecraft, load_scenario, run_scenario, solve_cantilever_modes, solve_global_modes
from flexsat.cli.main import main

REL = 1e-15


def _close(a, b) -> bool:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.shape == b.shape and bool(np.all(np.abs(a - b) <= REL * np.abs(b)))


def test_modes_json_carries_full_precision(capsys):
    assert main(["modes", "--json", "--count", "20"]) == 0
    listed = [row["frequency_hz"] for row in json.loads(capsys.readouterr().out)["modes"]]
    with threadpool_limits(limits=1, user_api="blas"):  # the command line runs BLAS on one thread
        api = solve_global_modes(Spacecraft.table2(), 11, 7).frequency_hz[:20]
    assert _close(listed, api)
    assert any(len(repr(f).split(".")[1]) > 6 for f in listed)  # not rounded for a table


def test_cantilever_json_carries_full_precision(capsys):
    assert main(["modes", "--cantilever", "--json", "--count", "6"]) == 0
    listed = [row["frequency_hz"] for row in json.loads(capsys.readouterr().out)["modes"]]
    with threadpool_limits(limits=1, user_api="blas"):  # as the command line computes them
        api = solve_cantilever_modes(Spacecraft.table2(), 11, 7).frequency_hz[:6]
    assert _close(listed, api)


@pytest.mark.parametrize("suffix", [".npz", ".mat"])
def test_statespace_metadata_carries_full_precision(tmp_path, suffix):
    out = tmp_path / f"model{suffix}"
    assert main(["statespace", "--modes", "6", "--length", "7.3", "--out", str(out)]) == 0
    sc = Spacecraft.table2().replace(panel_length=7.3)
    with threadpool_limits(limits=1, user_api="blas"):
        _, model = ModelSpec(modes=6).build(sc)
    if suffix == ".npz":
        data = np.load(out)
        spacecraft = json.loads(str(data["spacecraft"]))
    else:
        import scipy.io

        data = scipy.io.loadmat(out)
        spacecraft = json.loads(str(np.squeeze(data["spacecraft"])))
    assert _close(np.ravel(data["frequencies_hz"]), model.omega / (2 * np.pi))
    assert spacecraft == json.loads(json.dumps(sc.parameters()))


def test_summary_json_carries_full_precision(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('name = "s"\n[model]\nmt = 5\nnt = 3\nmodes = 4\n[maneuver]\nangle_deg = 7.3\nduration = 10.0\n'
                    '[simulation]\nt_final = 12.0\nmethod = "linear"\n')
    assert main(["simulate", str(path), "--out", str(tmp_path / "out")]) == 0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    with threadpool_limits(limits=1, user_api="blas"):
        run = run_scenario(load_scenario(path))
    for key, value in run.metrics.to_dict().items():
        if isinstance(value, float):
            assert _close(summary["metrics"][key], value), key
    assert _close(summary["model"]["frequencies_hz"], run.model.omega / (2 * np.pi))

