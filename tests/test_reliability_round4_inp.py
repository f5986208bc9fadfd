"""Issue 34, "trust no file we did not write; a cache that cannot be used is a note": every input file (a
scenario, a table profile, a cache entry, a compiled library) is read only when it is a regular file of
bounded size; a table's columns and its rate steps are checked; a local NAME.toml wins over a shipped name;
refusals name the file and the key the user wrote; a cache that cannot be used is one ``note:`` line and the
run goes on; the record says which loop ran."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flexsat.app.scenario import ScenarioError, load_scenario
from flexsat.cli.main import main

FAST = "[model]\nmt = 4\nnt = 2\nmodes = 2\n[simulation]\nt_final = 1\nmethod = 'linear'\n"
#: A hang guard: a child that waits on a FIFO or reads /dev/zero is killed after this long, s.
GUARD_S = 60


def _cli(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    """``python -m flexsat ARGS`` in a child with a timeout and a 2 GB address-space limit: a regression that
    waits for a FIFO's writer or reads /dev/zero to the end fails the test instead of hanging the suite."""
    limit = "import resource; resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30)); "
    code = limit + "import sys; sys.argv = ['flexsat', *sys.argv[1:]]; from flexsat.cli import console; console()"
    return subprocess.run([sys.executable, "-c", code, *args], cwd=cwd, capture_output=True, text=True,
                          timeout=GUARD_S)


def _refused(proc: subprocess.CompletedProcess, *needles: str) -> str:
    """The child's one stderr line (exit 2, no traceback), holding every needle."""
    err = proc.stderr
    assert proc.returncode == 2, (proc.returncode, err)
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for needle in needles:
        assert needle in err, (needle, err)
    return err


def _quaternions(angle_deg: np.ndarray) -> np.ndarray:
    half = np.deg2rad(angle_deg) / 2
    return np.column_stack([0 * half, np.sin(half), 0 * half, np.cos(half)])


# ------------------------------------------------------------------ 1. input files: regular and bounded


def test_a_fifo_as_the_scenario_is_refused_in_one_line_without_waiting(tmp_path):
    os.mkfifo(tmp_path / "pipe.toml")
    _refused(_cli(["simulate", "pipe.toml", "--out", "o"], tmp_path), "pipe.toml", "not a regular file (a FIFO)")


def test_dev_zero_as_the_scenario_is_refused_in_one_line(tmp_path):
    _refused(_cli(["simulate", "/dev/zero", "--out", "o"], tmp_path), "/dev/zero", "a character device")


def test_a_scenario_larger_than_the_bound_is_refused_unread(tmp_path):
    from flexsat.common.inputs import MAX_SCENARIO_BYTES

    (tmp_path / "big.toml").write_text("# " + "x" * MAX_SCENARIO_BYTES + "\n")
    with pytest.raises(ScenarioError, match=r"big\.toml: \d+ bytes: larger than the 1048576 bytes read"):
        load_scenario(tmp_path / "big.toml")


@pytest.mark.parametrize("name", ["pipe.csv", "pipe.npz"])
def test_a_fifo_as_the_table_profile_is_refused_naming_the_key_and_the_file(name, tmp_path):
    os.mkfifo(tmp_path / name)
    (tmp_path / "s.toml").write_text(FAST + f"[maneuver]\nprofile = 'table'\ntable = '{name}'\n")
    _refused(_cli(["simulate", "s.toml", "--out", "o"], tmp_path), "s.toml: [maneuver] table = ", name,
             "not a regular file (a FIFO)")


def test_dev_zero_as_the_table_profile_is_refused_naming_the_key_and_the_file(tmp_path):
    (tmp_path / "zero.csv").symlink_to("/dev/zero")
    (tmp_path / "s.toml").write_text(FAST + "[maneuver]\nprofile = 'table'\ntable = 'zero.csv'\n")
    _refused(_cli(["simulate", "s.toml", "--out", "o"], tmp_path), "[maneuver] table = 'zero.csv'",
             "a character device")


def _good_npz(path: Path) -> bytes:
    np.savez(path, t=np.array([0.0, 20.0, 40.0]), quaternion=_quaternions(np.array([0.0, 1.0, 2.0])))
    return path.read_bytes()


@pytest.mark.parametrize("cut", ["empty", "half", "header", "garbage", "npy"])
def test_an_empty_or_truncated_npz_table_is_refused_in_one_line(cut, tmp_path, capsys):
    data = _good_npz(tmp_path / "good.npz")
    table = tmp_path / "t.npz"
    if cut == "npy":  # a lone array saved as .npz: np.load gives an array, not an archive
        np.save(tmp_path / "a.npy", np.zeros(3))
        table.write_bytes((tmp_path / "a.npy").read_bytes())
    else:
        table.write_bytes({"empty": b"", "half": data[: len(data) // 2], "header": data[:30],
                           "garbage": b"PK\x03\x04" + os.urandom(200)}[cut])
    (tmp_path / "s.toml").write_text(FAST + "[maneuver]\nprofile = 'table'\ntable = 't.npz'\n")
    assert main(["simulate", str(tmp_path / "s.toml"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err and "[maneuver] table = 't.npz'" in err, err


def test_an_npz_table_whose_arrays_unpack_past_the_bound_is_refused(tmp_path, monkeypatch):
    import flexsat.common.inputs as inputs
    from flexsat.model.maneuver import Slew

    t = np.arange(10_000.0)  # compresses ~10x: a small file of large arrays
    np.savez_compressed(tmp_path / "t.npz", t=t, quaternion=_quaternions(0 * t))
    real = inputs.MAX_TABLE_BYTES
    monkeypatch.setattr(inputs, "MAX_TABLE_BYTES", (tmp_path / "t.npz").stat().st_size)  # the file fits, not more
    assert (tmp_path / "t.npz").stat().st_size < real
    with pytest.raises(ValueError, match="uncompressed: larger than"):
        Slew(profile="table", table=str(tmp_path / "t.npz"))


# ------------------------------------------------------------------ 2. table profiles: columns and torque


@pytest.mark.parametrize(("header", "row"), [("t,qx,qy,qz,qw", "{t},0,{s},0,{c},0,0.01,0"),
                                             ("t,qx,qy,qz,qw,wx,wy,wz", "{t},0,{s},0,{c}"),
                                             ("t,qx,qy,qz,qw", "{t},0,{s},0,{c},0")])
def test_csv_rows_that_do_not_match_the_header_are_refused_naming_both(header, row, tmp_path):
    from flexsat.model.maneuver import Slew

    q = _quaternions(np.array([0.0, 1.0]))
    lines = [header] + [row.format(t=t, s=qk[1], c=qk[3]) for t, qk in zip((0.0, 10.0), q, strict=True)]
    (tmp_path / "t.csv").write_text("\n".join(lines) + "\n")
    columns = len(header.split(","))
    found = len(lines[1].split(","))
    with pytest.raises(ValueError, match=rf"the header names {columns} columns \({header}\) but the rows have "
                                         rf"{found}"):
        Slew(profile="table", table=str(tmp_path / "t.csv"))


def test_an_npz_table_with_an_array_it_does_not_read_is_refused_naming_what_it_holds(tmp_path):
    from flexsat.model.maneuver import Slew

    np.savez(tmp_path / "t.npz", t=np.array([0.0, 10.0]), quaternion=_quaternions(np.array([0.0, 1.0])),
             omega=np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"holds arrays t, quaternion, omega; it needs t and quaternion, and "
                                         r"optionally rate \(not omega\)"):
        Slew(profile="table", table=str(tmp_path / "t.npz"))


def test_a_csv_table_with_a_header_and_no_rows_is_refused(tmp_path):
    from flexsat.model.maneuver import Slew

    (tmp_path / "t.csv").write_text("t,qx,qy,qz,qw\n")
    with pytest.raises(ValueError, match="has a header and no rows of numbers"):
        Slew(profile="table", table=str(tmp_path / "t.csv"))


def test_a_table_whose_rate_steps_from_rest_is_checked_against_the_torque_limit(tmp_path, capsys):
    """Two samples 10 s apart, 15 deg about y: the rate steps from rest to 1.5 deg/s at t = 0 and back at
    t = 10 s (its own samples' acceleration is zero): the loop needs I d omega / dt, far above 1 N m."""
    from flexsat.app.run import build_model, preflight_warnings

    np.savez(tmp_path / "t.npz", t=np.array([0.0, 10.0]), quaternion=_quaternions(np.array([0.0, 15.0])))
    (tmp_path / "s.toml").write_text("[model]\nmt = 4\nnt = 2\nmodes = 2\n[maneuver]\nprofile = 'table'\n"
                                     "table = 't.npz'\n")
    scenario = load_scenario(tmp_path / "s.toml")
    warnings = preflight_warnings(scenario, build_model(scenario)[1])
    assert any("peak reference torque" in w and "about y exceeds the 1 N m limit" in w and "table" in w
               for w in warnings), warnings


def test_a_table_at_rest_at_both_ends_within_the_limit_gives_no_torque_warning(tmp_path):
    """The same 15 deg over 300 s sampled from a quintic (rest at both ends): no warning."""
    from flexsat.app.run import build_model, preflight_warnings

    t = np.linspace(0.0, 300.0, 301)
    tau = t / 300.0
    angle = 15.0 * tau**3 * (10 - 15 * tau + 6 * tau**2)
    np.savez(tmp_path / "t.npz", t=t, quaternion=_quaternions(angle))
    (tmp_path / "s.toml").write_text("[model]\nmt = 4\nnt = 2\nmodes = 2\n[maneuver]\nprofile = 'table'\n"
                                     "table = 't.npz'\n")
    scenario = load_scenario(tmp_path / "s.toml")
    assert not [w for w in preflight_warnings(scenario, build_model(scenario)[1]) if "torque" in w]


# ------------------------------------------------------------------ 3. a local NAME.toml wins


def test_a_local_name_toml_wins_over_the_shipped_scenario_of_that_name(tmp_path, monkeypatch):
    """The README: "a file of that name in the working folder comes first"; ``slew_y_wheels`` ran the shipped
    one although ``slew_y_wheels.toml`` was here."""
    from flexsat.app.scenario import scenario_path, shipped_scenarios

    assert "slew_y_wheels" in shipped_scenarios()
    monkeypatch.chdir(tmp_path)
    (tmp_path / "slew_y_wheels.toml").write_text('name = "mine"\ndescription = "the local one"\n' + FAST)
    assert scenario_path("slew_y_wheels") == Path("slew_y_wheels.toml")
    assert load_scenario("slew_y_wheels").description == "the local one"
    assert load_scenario("slew_y_wheels.toml").description == "the local one"
    assert load_scenario("slew_y_pd").source == str(shipped_scenarios()["slew_y_pd"])  # no local file: shipped
