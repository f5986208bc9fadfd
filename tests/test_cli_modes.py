"""The ``flexsat modes`` / ``sweep`` / ``convergence`` command line."""

import json
import subprocess
import sys

import numpy as np
import pytest

from flexsat import Spacecraft, solve_global_modes
from flexsat.cli.main import main

from .conftest import read_table


def test_modes_json_prints_table3_and_table5(capsys):
    assert main(["modes", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["mt"] == 11 and out["nt"] == 7
    assert [f"{m['frequency_hz']:.3f}" for m in out["modes"]] == [r["11x7"] for r in read_table("table3.csv")]
    assert [m["label"] for m in out["modes"]] == [r["label"] for r in read_table("table5_L8.csv")]
    first = dict(out["modes"][0])
    assert first.pop("frequency_hz") == pytest.approx(0.3632, abs=5e-5)
    assert first == {"order": 1, "label": "S(1,1)", "symmetry": "S", "m": 1, "n": 1, "coupled": ["z"]}


def test_modes_text_table(capsys):
    assert main(["modes", "--count", "3", "--hub-inertia", "100,100,100"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[1].split()[:3] == ["order", "frequency", "(Hz)"]
    assert lines[2].split() == ["1", "0.36324", "S(1,1)", "z"]
    assert len(lines) == 5


def test_modes_cantilever(capsys):
    assert main(["modes", "--cantilever", "--json", "--count", "4"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [m["label"] for m in out["modes"]] == ["(1,1)", "(2,1)", "(1,2)", "(3,1)"]
    assert out["modes"][2]["frequency_hz"] == pytest.approx(2.6815, abs=1e-4)  # = AS(1,2)


@pytest.mark.parametrize("argv,needle", [
    (["modes", "--mt", "0"], "mt"),
    (["modes", "--length", "-3"], "length"),
    (["modes", "--hub-inertia", "1,2"], "hub-inertia"),
    (["modes", "--hub-inertia", "1,1,50"], "hub_inertia"),
    (["modes", "--count", "x"], "count"),
    (["sweep", "length", "--start", "5", "--stop", "4"], "stop"),
    (["bogus"], "invalid choice"),
])
def test_bad_arguments_one_line_exit_2(argv, needle, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err and "Traceback" not in err


def test_console_script_exit_status_2_no_traceback():
    proc = subprocess.run([sys.executable, "-m", "flexsat", "modes", "--width", "0"],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr


def test_sweep_writes_json_and_png(tmp_path, capsys):
    out = tmp_path / "sw"
    assert main(["sweep", "hub-inertia", "--start", "20", "--stop", "80", "--points", "12",
                 "--scale-hub-mass", "--mt", "7", "--nt", "5", "--out", str(out)]) == 0
    data = json.loads((out / "sweep.json").read_text())
    assert len(data["values"]) == 12 and data["scale_hub_mass"] is True
    assert (out / "sweep.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert any(e["curves"] == ["AS(2,1)", "S(1,2)"] or e["curves"] == ["S(1,2)", "AS(2,1)"]
               for e in data["events"])
    assert "crossing" in capsys.readouterr().out


def test_convergence_writes_table_and_png(tmp_path, capsys):
    out = tmp_path / "cv"
    assert main(["convergence", "--length", "2", "--mt-values", "3..5", "--nt-values", "3,5",
                 "--ref-mt", "9", "--ref-nt", "9", "--out", str(out)]) == 0
    data = json.loads((out / "convergence.json").read_text())
    assert data["reference"] == [9, 9] and [o["order"] for o in data["orders"]] == [2, 8]
    # Eq. (38) recomputed: Rt = (f(mt, nt) - f_ref) / f_ref in percent, >= 0 by Rayleigh-Ritz
    sc = Spacecraft.table2().replace(panel_length=2.0)
    ref = solve_global_modes(sc, 9, 9).frequency_hz
    coarse = solve_global_modes(sc, 4, 5).frequency_hz
    tol = np.array([o["tolerance_percent"] for o in data["orders"]])  # (orders, mt, nt), 6 decimals
    assert tol[0, 1, 1] == pytest.approx(100 * (coarse[1] - ref[1]) / ref[1], abs=1e-6)
    assert np.all(tol >= -1e-6) and np.all(np.diff(tol, axis=1) <= 1e-6)  # more terms: never worse
    assert (out / "convergence.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert f"{tol[0, 0, 0]:8.4f}" in capsys.readouterr().out


def test_modes_identities_columns(capsys, modes_11x7):
    """The JSON carries Hablani's coefficients of each mode: S(1,1) momentum along z only, AS(1,1)
    angular momentum about y only, and delta_k = -M_rr r_k computed from the rigid amplitudes."""
    assert main(["modes", "--identities", "--json", "--count", "3"]) == 0
    rows = json.loads(capsys.readouterr().out)["modes"]
    delta = -(modes_11x7.vectors[:6].T @ modes_11x7.matrices.rigid_mass)
    for k, row in enumerate(rows):
        assert row["momentum_z"] == pytest.approx(delta[k, 2], abs=1e-9)
        assert row["angular_momentum_y"] == pytest.approx(delta[k, 4], abs=1e-9)
    assert rows[0]["angular_momentum_y"] == pytest.approx(0, abs=1e-12)
    assert rows[1]["momentum_z"] == pytest.approx(0, abs=1e-12) and abs(rows[1]["angular_momentum_y"]) > 10


def test_unwritable_output_is_one_line_exit_2(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert main(["sweep", "length", "--start", "4", "--stop", "5", "--points", "2", "--mt", "3", "--nt", "3",
                 "--out", str(blocker / "sub")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
