"""State-space exports an engineer can take elsewhere (issue #24): the zero-order-hold discrete model
against scipy's cont2discrete and the eigenvalue map z = exp(s dt), every state as an output, and a
.mat whose names MATLAB's ss() takes, read back with scipy.io."""

from __future__ import annotations

import re

import numpy as np
import scipy.io

from flexsat.cli.main import main

ARGS = ["statespace", "--mt", "7", "--nt", "3", "--modes", "4", "--no-translation"]


def test_zoh_export_equals_c2d_and_maps_the_poles(tmp_path):
    """A_d, B_d equal scipy.signal.cont2discrete(..., method='zoh') (an independent implementation); every
    continuous pole s maps to exp(s dt); C and D stay; Ts records dt (0: continuous)."""
    from scipy.signal import cont2discrete

    assert main([*ARGS, "--out", str(tmp_path / "c.npz")]) == 0
    assert main([*ARGS, "--dt", "0.1", "--out", str(tmp_path / "d.npz")]) == 0
    c, d = np.load(tmp_path / "c.npz"), np.load(tmp_path / "d.npz")
    assert float(c["Ts"]) == 0.0 and float(d["Ts"]) == 0.1
    ad, bd, *_ = cont2discrete((c["A"], c["B"], c["C"], c["D"]), 0.1, method="zoh")
    assert np.allclose(d["A"], ad, atol=1e-12) and np.allclose(d["B"], bd, atol=1e-12)
    assert np.array_equal(d["C"], c["C"]) and np.array_equal(d["D"], c["D"])
    poles = np.exp(np.linalg.eigvals(c["A"]) * 0.1)
    for z in np.linalg.eigvals(d["A"]):
        assert np.min(np.abs(poles - z)) < 1e-8


def test_full_state_outputs_are_every_state_with_modal_rates(tmp_path):
    assert main([*ARGS, "--outputs", "full-state", "--out", str(tmp_path / "f.npz")]) == 0
    f = np.load(tmp_path / "f.npz")
    n = f["A"].shape[0]
    assert np.array_equal(f["C"], np.eye(n)) and not f["D"].any()
    assert list(f["output_names"]) == list(f["state_names"]) and "eta_4_dot" in list(f["output_names"])


def test_mat_has_the_names_matlab_ss_takes(tmp_path, capsys):
    """StateName/InputName/OutputName as n x 1 cells of char vectors matching the sizes of A, B, C (what
    ss(A, B, C, D, Ts, 'StateName', StateName, ...) requires), with their units; every variable a valid
    MATLAB identifier; the matrices equal the .npz export."""
    assert main([*ARGS, "--dt", "0.05", "--out", str(tmp_path / "m.mat")]) == 0
    assert "discrete, zero-order hold, Ts = 0.05 s" in capsys.readouterr().out
    assert main([*ARGS, "--dt", "0.05", "--out", str(tmp_path / "m.npz")]) == 0
    mat, npz = scipy.io.loadmat(tmp_path / "m.mat"), np.load(tmp_path / "m.npz")
    assert all(re.fullmatch(r"[A-Za-z][A-Za-z0-9_]{0,62}", k) for k in mat if not k.startswith("__"))
    for kind, size, key in (("State", mat["A"].shape[0], "state_names"), ("Input", mat["B"].shape[1], "input_names"),
                            ("Output", mat["C"].shape[0], "output_names")):
        cells = mat[f"{kind}Name"]
        assert cells.dtype == object and cells.shape == (size, 1)
        assert [str(c[0]) for c in cells[:, 0]] == list(npz[key])
        assert mat[f"{kind}Unit"].shape == (size, 1)
    assert [str(u[0]) for u in mat["StateUnit"][:2, 0]] == ["rad", "rad"]
    assert np.allclose(mat["A"], npz["A"]) and float(mat["Ts"][0, 0]) == 0.05


def test_bad_export_options_exit_2(tmp_path, capsys):
    assert main([*ARGS, "--dt", "-1", "--out", str(tmp_path / "m.npz")]) == 2
    assert main([*ARGS, "--outputs", "all", "--out", str(tmp_path / "m.npz")]) == 2
    assert "dt" in capsys.readouterr().err
