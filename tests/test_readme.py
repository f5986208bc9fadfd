"""Every ```python block of the README runs as printed (from the repository root)."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
BLOCKS = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)


def test_the_readme_has_python_examples():
    assert len(BLOCKS) >= 4


@pytest.mark.parametrize("code", BLOCKS, ids=[f"block{i + 1}" for i in range(len(BLOCKS))])
def test_readme_block_runs_as_printed(code, monkeypatch):
    monkeypatch.chdir(ROOT)
    exec(compile(code, "README.md", "exec"), {"__name__": "__readme__"})


def test_readme_comparison_table_matches_a_real_run(tmp_path, capsys):
    """The pasted `flexsat compare scenarios/slew_x_20m_*.toml` table is what the command prints."""
    from flexsat.cli.main import main

    text = (ROOT / "README.md").read_text()
    block = text[text.index("$ flexsat compare scenarios/slew_x_20m_*.toml"):]
    lines = block.splitlines()[1:]
    lines = lines[: next(i for i, ln in enumerate(lines) if ln.startswith("wrote "))]
    pasted = [ln for ln in lines if not ln.startswith("warning:")]  # stdout; the warnings are stderr's
    paths = sorted(str(p) for p in (ROOT / "scenarios").glob("slew_x_20m_*.toml"))
    assert main(["compare", *paths, "--out", str(tmp_path)]) == 0
    captured = capsys.readouterr()
    printed = captured.out.splitlines()
    assert [ln for ln in captured.err.splitlines() if ln.startswith("warning:")] == [
        ln for ln in lines if ln.startswith("warning:")]
    assert printed[0] == pasted[0]
    for ours, theirs in zip(printed[1:4], pasted[1:4], strict=True):
        a, b = ours.split(), theirs.split()
        assert a[:3] == b[:3] and a[-1] == b[-1]  # name, controller, settling; fallbacks
        for x, y in zip(a[3:8], b[3:8], strict=True):  # the numbers as printed, to their printed digits;
            x, y = float(x), float(y)  # a pointing error below 1e-9 deg is round-off: both must be
            assert (x < 1e-9 and y < 1e-9) or x == pytest.approx(y, rel=2e-3)  # (solve times vary)
