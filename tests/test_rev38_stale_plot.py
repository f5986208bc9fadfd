"""simulate --plots that cannot draw pointing.png removes an earlier run's (rev38 review).

Before: the warning said 'pointing.png not written' and the folder kept the previous run's pointing.png beside the
new summary.json and timeseries.npz: a plot of another run.
"""

import json

from flexsat.cli.main import main

SMALL = """
[model]
mt = 7
nt = 3
modes = 4
[maneuver]
angle_deg = 10.0
duration = 20.0
[simulation]
t_final = 40.0
method = "linear"
"""


def test_plots_not_drawn_leave_no_earlier_plot(tmp_path, capsys):
    first, second = tmp_path / "a.toml", tmp_path / "b.toml"
    first.write_text(SMALL)
    second.write_text(SMALL + "[pointing]\nstart_after_s = 100.0\n")  # the span starts after the run
    out = tmp_path / "o"
    assert main(["simulate", str(first), "--plots", "--out", str(out)]) == 0
    assert (out / "pointing.png").stat().st_size > 10_000
    capsys.readouterr()
    assert main(["simulate", str(second), "--plots", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "pointing.png not written (the earlier run's removed)" in err
    assert not (out / "pointing.png").exists()
    assert json.loads((out / "summary.json").read_text())["pointing"]["samples"] == 0
    assert main(["simulate", str(second), "--plots", "--out", str(out)]) == 0  # none to remove: said so
    err = capsys.readouterr().err
    assert "pointing.png not written" in err and "removed" not in err


def test_staged_remove_happens_only_with_the_commit(tmp_path):
    """StagedOutputs.remove: the file goes with a commit, and stays when the block fails."""
    import pytest

    from flexsat.common.io import StagedOutputs

    out = tmp_path / "o"
    out.mkdir()
    (out / "old.png").write_text("x")
    with pytest.raises(RuntimeError):
        with StagedOutputs(out) as staged:
            staged.remove("old.png")
            (staged / "summary.json").write_text("{}")
            raise RuntimeError("interrupted")
    assert (out / "old.png").exists() and not (out / "summary.json").exists()
    with StagedOutputs(out) as staged:
        staged.remove("old.png")
        (staged / "summary.json").write_text("{}")
    assert not (out / "old.png").exists() and (out / "summary.json").exists()
