"""Every example runs headless with small settings, writes real figures and prints the paper's numbers."""

import importlib.util
import re
import struct
from pathlib import Path

import pytest

from .conftest import read_table

ROOT = Path(__file__).parent.parent
EXAMPLES = sorted((ROOT / "examples").glob("*.py"))


def _load(path: Path):
    spec = importlib.util.spec_from_file_location(f"example_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _png_size(path: Path) -> tuple[int, int]:
    data = Path(path).read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR", f"{path} is not a PNG"
    return struct.unpack(">II", data[16:24])


def _table6():
    return {(int(r["m"]), int(r["n"])): (float(r["symmetric"]), float(r["antisymmetric"]))
            for r in read_table("table6_L8.csv")}


def _check_cantilever_table6(out: str) -> None:
    """The S and AS columns agree with Table 6 (quick settings: a coarser truncation, within 1 %), and
    AS(1,2) equals the cantilever (1,2) mode as the paper states."""
    for m, n, *vals in re.findall(r"\((\d),(\d)\)\s+([\d.]+)\s+([\d.]+)\s+([\d.]+)", out):
        cantilever, s, a = map(float, vals)
        ps, pa = _table6()[(int(m), int(n))]
        assert s == pytest.approx(ps, rel=0.01) and a == pytest.approx(pa, rel=0.01)
        if (m, n) == ("1", "2"):
            assert a == pytest.approx(cantilever, abs=1e-3)


def _check_mode_shapes(out: str) -> None:
    line = next(ln for ln in out.splitlines() if ln.startswith("L = 8 m"))
    assert float(re.search(r"S\(1,1\) ([\d.]+)", line).group(1)) == pytest.approx(0.363, rel=0.01)
    assert float(re.search(r"AS\(1,1\) ([\d.]+)", line).group(1)) == pytest.approx(0.912, rel=0.01)


def _check_parameter_studies(out: str) -> None:
    """Sect. 3.3: the AS(2,1)/S(1,2) exchanges near J_R = 10 and 54 kg m^2 (coarse sweep: within 15 %)."""
    values = [float(v) for v in re.findall(r"hub_inertia: crossing AS\(2,1\) / S\(1,2\) at ([\d.]+)", out)]
    assert len(values) == 2
    assert values[0] == pytest.approx(10, rel=0.15) and values[1] == pytest.approx(54, rel=0.15)


def _check_table3(out: str) -> None:
    rows = {int(r["order"]): r for r in read_table("table3.csv")}
    for line in out.splitlines()[1:]:
        parts = line.split()
        order, ours = int(parts[0]), float(parts[-2])  # the (11, 7) column
        assert ours == pytest.approx(float(rows[order]["11x7"]), abs=1.5e-3)


def _check_slew_comparison(out: str) -> None:
    names = [ln.split()[0] for ln in out.splitlines() if ln.strip()]
    assert names == ["slew_y_lqr", "slew_y_mpc", "slew_y_pd", "slew_y_shaped", "slew_y_open_loop"]


def _check_hardware(out: str) -> None:
    """The wheel run keeps the whole system's momentum (internal torques); the MEKF run reports its errors."""
    wheels = next(ln for ln in out.splitlines() if ln.startswith("slew_y_wheels"))
    assert float(re.search(r"momentum drift ([\d.e+-]+) N m s", wheels).group(1)) < 1e-9
    assert "estimation_error_max_deg" in next(ln for ln in out.splitlines() if ln.startswith("slew_x_mekf"))


def _check_wheel_imbalance_sweep(out: str) -> None:
    """The jitter peaks where the wheel harmonic meets a kept mode of the model (recomputed here, not read): within
    half the sweep's step of the nearest mode's frequency, and it stands above the sweep's ends (a resonance)."""
    import numpy as np

    from flexsat import Spacecraft, reduced_model, solve_global_modes

    rows = [(float(f), float(v)) for f, v in re.findall(r"harmonic\s+([\d.]+) Hz\s+jitter\s+([\d.e+-]+)", out)]
    harmonics, jitter = np.array(rows).T
    modes = reduced_model(solve_global_modes(Spacecraft.table2(), 7, 3), 4).omega / (2 * np.pi)
    peak = harmonics[np.argmax(jitter)]
    step = np.diff(harmonics).min()
    assert np.abs(modes - peak).min() <= 0.5 * step + 1e-9, (peak, modes)
    assert jitter.max() > 5 * max(jitter[0], jitter[-1])


CHECKS = {"cantilever_table6": _check_cantilever_table6, "mode_shapes": _check_mode_shapes,
          "hardware_in_the_loop": _check_hardware, "wheel_imbalance_sweep": _check_wheel_imbalance_sweep,
          "parameter_studies": _check_parameter_studies, "table3_convergence": _check_table3,
          "slew_comparison": _check_slew_comparison}


def test_every_example_is_checked_and_in_the_readme():
    readme = (ROOT / "README.md").read_text()
    assert sorted(p.stem for p in EXAMPLES) == sorted(CHECKS)
    for path in EXAMPLES:
        assert f"{path.stem}.py" in readme


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_example_runs_headless(path, tmp_path, capsys):
    written = _load(path).main(tmp_path, quick=True)
    assert written
    for file in written:
        if Path(file).suffix == ".png":
            width, height = _png_size(file)
            assert width >= 300 and height >= 200
        else:
            assert Path(file).stat().st_size > 1000
    CHECKS[path.stem](capsys.readouterr().out)
