"""Issue 21: the second round of hostile input. Every example of the issue is a test here: nothing is
written outside ``--out``, nothing read back is trusted, a setting that cannot take effect is refused,
every key has a physical range, every refusal is one line naming the file, section and key (or the
option), and the public API checks its argument types."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from flexsat.cli import main

FAST = "[model]\nmt = 4\nnt = 2\nmodes = 2\n[simulation]\nt_final = 1\nmethod = 'linear'\n"


def _one_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


def _tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


# ------------------------------------------------------------------ 1. writes outside --out


@pytest.mark.parametrize("name", ["", "/abs/path", "../escape", "a\0b", "x" * 300, ".hidden", "comparison.json"])
def test_compare_refuses_a_name_that_is_no_folder_name_and_writes_nothing(name, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    bad = tmp_path / "bad.toml"
    bad.write_text(f"name = {json.dumps(name)}\n" + FAST)  # a TOML basic string (NUL as \u0000)
    good = tmp_path / "good.toml"
    good.write_text(FAST)
    before = _tree(tmp_path)
    assert main(["compare", str(good), str(bad), "--out", str(tmp_path / "out")]) == 2
    err = _one_line(capsys)
    assert "name = " in err and ("bad.toml" in err or "share the name" in err or "a file compare writes" in err)
    assert _tree(tmp_path) == before
    assert not Path("/summary.json").exists() or Path("/summary.json").stat().st_mtime < os.path.getmtime(bad)


def test_compare_commits_nothing_when_a_later_scenario_is_refused(tmp_path, capsys, monkeypatch):
    import flexsat.run as run

    first, second = tmp_path / "a.toml", tmp_path / "b.toml"
    first.write_text("name = 'a'\n" + FAST)
    second.write_text("name = 'b'\n" + FAST)
    real = run.run_scenario

    def refuse_b(sc, **kw):
        if sc.name == "b":
            raise ValueError("[sensors] star_tracker_rate_hz = 3: refused at run time")
        return real(sc, **kw)

    monkeypatch.setattr(run, "run_scenario", refuse_b)
    before = _tree(tmp_path)
    assert main(["compare", str(first), str(second), "--out", str(tmp_path / "out")]) == 2
    err = _one_line(capsys)
    assert str(second) in err and "star_tracker_rate_hz" in err  # names the scenario the refusal is about
    assert _tree(tmp_path) == before  # no folder, no staging leftovers


def test_staged_outputs_keep_every_name_inside_the_folder(tmp_path):
    from flexsat.io import StagedOutputs

    with pytest.raises(ValueError, match="relative"), StagedOutputs(tmp_path / "o") as staged:
        staged / "/etc/x"
    with pytest.raises(ValueError, match=r"'\.\.'"), StagedOutputs(tmp_path / "o") as staged:
        staged / "a/../../x"
    assert _tree(tmp_path) == set()


def test_a_full_disk_names_the_output_folder_not_the_staging_one(tmp_path):
    import errno

    from flexsat.io import StagedOutputs

    with pytest.raises(OSError) as info, StagedOutputs(tmp_path / "o"):
        raise OSError(errno.ENOSPC, "No space left on device")
    assert info.value.filename == str(tmp_path / "o")
    with pytest.raises(ValueError) as info, StagedOutputs(tmp_path / "o") as staged:
        raise ValueError(f"cannot write {staged / 'x.npz'}")
    assert ".partial-" not in str(info.value) and str(tmp_path / "o" / "x.npz") in str(info.value)
