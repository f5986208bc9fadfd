"""An output whose staging folder cannot be made is named in the error, not the staging folder (rev38 review).

Before: `flexsat noise --plot /proc/x.png` said 'flexsat: error: /proc/.x.png.epcp4tf4: No such file or directory'
(and `simulate --out /proc/foo`, `margins --plot`: the same), naming a random hidden name the user never gave.
"""

import errno
import os
import tempfile
from pathlib import Path

import pytest

from flexsat.common.io import StagedOutputs, atomic_path


def _refusing(monkeypatch):
    def mkdtemp(prefix="", dir=None):
        raise OSError(errno.EACCES, "Permission denied", os.path.join(dir, prefix + "k_jk9h20"))

    monkeypatch.setattr(tempfile, "mkdtemp", mkdtemp)


def test_atomic_path_names_the_target(tmp_path, monkeypatch):
    _refusing(monkeypatch)
    target = tmp_path / "x.png"
    with pytest.raises(OSError) as exc:
        with atomic_path(target):
            pass
    assert exc.value.filename == str(target) and "k_jk9h20" not in str(exc.value)
    assert exc.value.errno == errno.EACCES


def test_staged_outputs_names_the_folder(tmp_path, monkeypatch):
    _refusing(monkeypatch)
    with pytest.raises(OSError) as exc:
        StagedOutputs(tmp_path / "out")
    assert exc.value.filename == str(tmp_path / "out") and "k_jk9h20" not in str(exc.value)


@pytest.mark.skipif(not Path("/proc/self").exists(), reason="needs Linux's /proc (no folder can be made in it)")
def test_cli_plot_in_proc_names_the_plot(capsys):
    from flexsat.cli.main import main

    assert main(["margins", "slew_y_pd", "--plot", "/proc/rev38.png"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["flexsat: error: /proc/rev38.png: No such file or directory"]
