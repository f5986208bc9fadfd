"""The Ritz basis a [model] builds on resolves the kept modes (issue 37): chosen when the file gives no mt/nt,
checked (a warning) when it does, refused where no basis within the limits resolves them."""

import subprocess
import sys

import numpy as np
import pytest

from flexsat import solve_global_modes
from flexsat.app.scenario import load_scenario, shipped_scenarios
from flexsat.common.params import ParameterError
from flexsat.model.reduced import ModelSpec
from flexsat.structure.convergence import BASIS_TOLERANCE, larger_basis
from flexsat.structure.spacecraft import Spacecraft

from .conftest import read_table


@pytest.fixture(scope="module")
def table2():
    return Spacecraft.table2()


def test_basis_default_is_the_papers_table3_truncation(table2):
    """12 modes (the default) stay on (11, 7), and its frequencies are Table 3's converged column."""
    choice = ModelSpec().basis(table2)
    assert (choice.mt, choice.nt, choice.chosen, choice.resolves) == (11, 7, True, True)
    modes, model = ModelSpec().build(table2)
    assert (modes.mt, modes.nt, model.n_modes) == (11, 7, 12)
    assert [f"{f:.3f}" for f in modes.frequency_hz[:8]] == [r["11x7"] for r in read_table("table3.csv")]


def test_basis_every_shipped_scenario_unchanged_and_resolved():
    """Every shipped scenario builds on the basis it did (its file's mt, nt or the paper's (11, 7)), no warning."""
    for name, path in shipped_scenarios().items():
        scenario = load_scenario(path)
        for sc, spec in [(scenario.spacecraft, scenario.model)] + (
                [(scenario.design.spacecraft, scenario.design.model)] if scenario.design is not None else []):
            choice = spec.basis(sc)
            assert (choice.mt, choice.nt) == (spec.mt or 11, spec.nt or 7), name
            assert choice.resolves and choice.warning() is None, (name, choice)


def test_basis_48_modes_rayleigh_ritz_against_the_largest_basis(table2):
    """48 modes without mt/nt: a larger basis than (11, 7) (whose 45th mode is ~19 % high); by Rayleigh-Ritz its
    frequencies lie above every larger basis' (the (40, 28) the limits allow at this aspect ratio), and within
    the tolerance of them, the 48th mode included."""
    modes, model = ModelSpec(modes=48).build(table2)
    assert model.n_modes == 48 and (modes.mt, modes.nt) != (11, 7)
    f = modes.frequency_hz[:48]
    for mt, nt in (larger_basis(table2, modes.mt, modes.nt), (40, 28)):
        ref = solve_global_modes(table2, mt, nt).frequency_hz[:48]
        assert np.all(f >= ref * (1 - 1e-9)), (mt, nt)  # Rayleigh-Ritz: only falls as the basis grows
        assert np.all(f / ref - 1 <= BASIS_TOLERANCE), (mt, nt, np.max(f / ref - 1))
    wrong = solve_global_modes(table2, 11, 7).frequency_hz[:48]
    assert np.max(wrong / solve_global_modes(table2, 40, 28).frequency_hz[:48] - 1) > 0.1  # what it was before
    # the smallest: the basis before it in the sequence does not resolve the 48 modes
    assert not ModelSpec(modes=48, mt=modes.mt - 2, nt=modes.nt - 2).basis(table2).resolves


def test_basis_given_that_does_not_resolve_warns(table2):
    """[model] modes = 48, mt = 11, nt = 7: the warning names the keys, the worst mode's error and the basis that
    resolves; the model is still built on (11, 7)."""
    spec = ModelSpec(modes=48, mt=11, nt=7)
    choice = spec.basis(table2)
    text = choice.warning()
    assert not choice.resolves and choice.instead == (17, 13)
    assert text.startswith("[model] mt, nt = (11, 7) do not resolve the 48 kept modes")
    assert f"mode {choice.worst} is {choice.error:.2g} above" in text and "(17, 13) resolves them" in text
    assert choice.error > 0.1
    modes, _ = spec.build(table2)
    assert (modes.mt, modes.nt) == (11, 7)


def test_basis_warning_through_the_cli(tmp_path):
    """flexsat simulate on a given basis that does not resolve its modes: one warning line, the run goes on, and
    summary.json's model block records the basis and why."""
    import json

    scenario = tmp_path / "s.toml"
    scenario.write_text("[model]\nmodes = 12\nmt = 5\nnt = 3\n[simulation]\nt_final = 2\n")
    run = subprocess.run([sys.executable, "-m", "flexsat", "simulate", str(scenario), "--out", str(tmp_path / "o")],
                         capture_output=True, text=True, cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    lines = [ln for ln in run.stderr.splitlines() if "[model] mt, nt" in ln]
    assert len(lines) == 1 and lines[0].startswith("warning: [model] mt, nt = (5, 3) do not resolve the 12 kept")
    assert "(11, 7) resolves them" in lines[0]
    basis = json.loads((tmp_path / "o" / "summary.json").read_text())["model"]["basis"]
    assert basis["mt"] == 5 and basis["nt"] == 3 and not basis["resolves"] and basis["resolving"] == [11, 7]


def test_basis_refused_beyond_the_largest_basis():
    """A panel of L/2b = 30 allows n_t <= 7: 200 modes are more than (39, 7) resolves against (40, 7), refused
    naming [model] modes, the value and the most it resolves."""
    narrow = Spacecraft.table2().replace(panel_width=8.0 / 30)
    with pytest.raises(ParameterError) as err:
        ModelSpec(modes=200).build(narrow)
    assert err.value.key == "modes" and err.value.value == 200
    most = int(str(err.value).split("at most ")[1].split()[0])
    assert 12 < most < 200
    ModelSpec(modes=most).basis(narrow)  # that many are resolved
    with pytest.raises(ParameterError):
        ModelSpec(modes=most + 1).basis(narrow)


def test_basis_refusal_through_the_cli(tmp_path):
    """flexsat simulate of 200 modes on the narrow panel: one error line naming [model] modes, exit 2."""
    scenario = tmp_path / "s.toml"
    scenario.write_text(f"[spacecraft]\npanel_width = {8.0 / 30!r}\n[model]\nmodes = 200\n")
    run = subprocess.run([sys.executable, "-m", "flexsat", "simulate", str(scenario), "--out", str(tmp_path / "o")],
                         capture_output=True, text=True, cwd=tmp_path)
    assert run.returncode == 2 and run.stderr.count("\n") == 1 and "Traceback" not in run.stderr, run.stderr
    assert "[model] modes = 200: the largest Ritz basis" in run.stderr and "resolves at most" in run.stderr
    assert not (tmp_path / "o").exists()


def test_basis_flexsat_modes_lists_resolved_modes():
    """flexsat modes --count 48 without --mt/--nt lists them on the basis that resolves them, and says so;
    --count 8 stays on (11, 7) with its header as before."""
    import json


    run = subprocess.run([sys.executable, "-m", "flexsat", "modes", "--count", "48", "--json"],
                         capture_output=True, text=True)
    out = json.loads(run.stdout)
    assert (out["mt"], out["nt"]) == (17, 13) and out["basis"]["chosen"] and out["basis"]["resolves"]
    assert len(out["modes"]) == 48
    text = subprocess.run([sys.executable, "-m", "flexsat", "modes"], capture_output=True, text=True).stdout
    assert text.splitlines()[0].endswith("m_t = 11, n_t = 7")
    run = subprocess.run([sys.executable, "-m", "flexsat", "modes", "--count", "48", "--mt", "11", "--nt", "7",
                          "--json"], capture_output=True, text=True)  # a truncation study: as asked
    assert run.returncode == 0 and json.loads(run.stdout)["basis"] is None and json.loads(run.stdout)["mt"] == 11


def test_basis_statespace_chooses_and_warns(tmp_path):
    """flexsat statespace --modes 48 exports the resolving basis; --mt 11 --nt 7 warns once written."""
    import numpy as np

    run = subprocess.run([sys.executable, "-m", "flexsat", "statespace", "--modes", "48", "--out",
                          str(tmp_path / "a.npz")], capture_output=True, text=True)
    assert run.returncode == 0 and run.stderr == "", run.stderr
    assert (int(np.load(tmp_path / "a.npz")["mt"]), int(np.load(tmp_path / "a.npz")["nt"])) == (17, 13)
    run = subprocess.run([sys.executable, "-m", "flexsat", "statespace", "--modes", "48", "--mt", "11", "--nt", "7",
                          "--out", str(tmp_path / "b.npz")], capture_output=True, text=True)
    assert run.returncode == 0 and run.stderr.count("\n") == 1
    assert run.stderr.startswith("warning: flexsat statespace: --mt, --nt = (11, 7) do not resolve the 48 kept")
    assert "(17, 13) resolves them" in run.stderr
