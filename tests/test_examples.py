"""Every example runs headless with small settings and writes its figures."""

import importlib.util
from pathlib import Path

import pytest

EXAMPLES = sorted((Path(__file__).parent.parent / "examples").glob("*.py"))


def _load(path: Path):
    spec = importlib.util.spec_from_file_location(f"example_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_there_are_five_examples():
    assert len(EXAMPLES) == 5


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_example_runs_headless(path, tmp_path, capsys):
    written = _load(path).main(tmp_path, quick=True)
    assert written
    for file in written:
        assert Path(file).is_file() and Path(file).stat().st_size > 1000
    assert capsys.readouterr().out  # each example reports what it computed
