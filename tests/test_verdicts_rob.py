"""Issue 35, robustness to the structure we don't know (``flexsat robustness``,
``summary.json`` ``controller_design.robustness``).

Every check is against a theorem or a computation written here, independently of the code under test:
the free-free eigenproblem of the scaled model (``ReducedModel.with_modal``), and the sampled closed loop
assembled in this file from the truth's second-order matrices, scipy's matrix exponential and the
controller's feedback matrices, never from ``design_model`` or ``closed_loop_matrix``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from flexsat.app.modal_robustness import GRID_RATIO, SCALE_BOUNDS, modal_robustness, scale_grid
from flexsat.app.run import designed_controller
from flexsat.app.scenario import load_scenario, scenario_from_dict
from flexsat.cli.main import main
from flexsat.common.params import ParameterError
from flexsat.structure.spacecraft import Spacecraft

#: The default scenario before issue 35's retune (the design the issue measured).
BEFORE = str(Path(__file__).parent / "data" / "issue35_default_before.toml")
#: Its [controller] weights (the ones the default had before the retune).
OLD_WEIGHTS = {"type": "lqr", "attitude_weight": 1e4, "rate_weight": 1e5, "modal_weight": 1.0, "modal_rate_weight": 1e2,
               "torque_weight": 1.0}

EPS = 1e-3  # the issue's resolution in scale


def independent_radius(controller, truth, dt: float, which, s: float, delay: int = 0) -> float:
    """max |z| of the sampled loop of ``controller`` (its feedback a, b, c, d on the attitude and rate) on
    ``truth`` with mode ``which`` (0-based; "all": every mode; "damping": every damping ratio) scaled by ``s``:
    K_kk -> s^2 K_kk, C_kk -> s C_kk (a frequency, the ratio held) or C_kk -> s C_kk (damping), the
    condensed second-order model to first order, the zero-order hold by expm([[A, B], [0, 0]] dt), the
    command applied ``delay`` intervals late (a queue of commands in flight)."""
    mc, cc, kc, bc = (np.array(m, dtype=float) for m in truth.attitude_matrices())
    n = mc.shape[0]
    modes = range(truth.n_modes) if which in ("all", "damping") else [which]
    for k in modes:
        if which != "damping":
            kc[3 + k, 3 + k] *= s**2
        cc[3 + k, 3 + k] *= s
    minv = np.linalg.inv(mc)
    a = np.block([[np.zeros((n, n)), np.eye(n)], [-minv @ kc, -minv @ cc]])
    b = np.vstack([np.zeros((n, 3)), minv @ bc])
    aug = np.zeros((2 * n + 3, 2 * n + 3))
    aug[: 2 * n, : 2 * n], aug[: 2 * n, 2 * n :] = a * dt, b * dt
    e = scipy.linalg.expm(aug)
    phi, gamma = e[: 2 * n, : 2 * n], e[: 2 * n, 2 * n :]
    fb = controller.feedback()
    assert fb.measures == "sensors" and not fb.tip and not fb.accelerometers and not fb.strain_gauges
    h = np.zeros((6, 2 * n))
    h[0:3, 0:3] = np.eye(3)  # attitude
    h[3:6, n : n + 3] = np.eye(3)  # rate
    # plant with its queue: [x, q_1 .. q_d], q_1 the command applied next
    npl = 2 * n + 3 * delay
    p_phi, p_gamma, p_h = np.zeros((npl, npl)), np.zeros((npl, 3)), np.zeros((6, npl))
    p_phi[: 2 * n, : 2 * n] = phi
    p_h[:, : 2 * n] = h
    if delay:
        p_phi[: 2 * n, 2 * n : 2 * n + 3] = gamma
        for j in range(delay - 1):
            p_phi[2 * n + 3 * j : 2 * n + 3 * j + 3, 2 * n + 3 * (j + 1) : 2 * n + 3 * (j + 2)] = np.eye(3)
        p_gamma[npl - 3 :] = np.eye(3)
    else:
        p_gamma[: 2 * n] = gamma
    nc = fb.a.shape[0]
    closed = np.zeros((npl + nc, npl + nc))
    closed[:npl, :npl] = p_phi + p_gamma @ fb.d @ p_h
    closed[:npl, npl:] = p_gamma @ fb.c
    closed[npl:, :npl] = fb.b @ p_h
    closed[npl:, npl:] = fb.a
    return float(np.max(np.abs(np.linalg.eigvals(closed))))


@pytest.fixture(scope="module")
def default_design():
    sc = load_scenario(BEFORE)
    controller, design, truth = designed_controller(sc)
    loop = sc.controller.loop
    return controller, design, truth, loop.dt, loop.delay_steps, modal_robustness(controller, design, truth,
                                                                                   loop.dt, loop.delay_steps)


def _entries(result):
    yield from ((m["mode"] - 1, m) for m in result["modes"])
    yield "all", result["all_modes"]
    yield "damping", result["damping"]


def _check_ends(controller, truth, dt, delay, result):
    """At each end found: unstable 1e-3 outside, stable 1e-3 inside (the issue's resolution); at an end the
    search's bound limited: stable at the bound."""
    for which, entry in _entries(result):
        lo, hi = entry["stable_scale"]
        assert lo <= 1.0 <= hi
        for end, limited, outward in ((lo, entry["lo_limited_by_search"], -1), (hi, entry["hi_limited_by_search"],
                                                                                 +1)):
            if limited:
                assert end == (SCALE_BOUNDS[0] if outward < 0 else SCALE_BOUNDS[1])
                assert independent_radius(controller, truth, dt, which, end, delay) < 1.0, (which, end)
            else:
                assert independent_radius(controller, truth, dt, which, end + outward * EPS, delay) > 1.0, (which, end)
                assert independent_radius(controller, truth, dt, which, end - outward * EPS, delay) < 1.0, (which, end)


# --- ReducedModel.with_modal: the free-free eigenproblem ---------------------------------------------------

def test_with_modal_moves_only_the_scaled_free_free_mode_to_s_omega(default_design):
    """K' phi = w^2 M phi of the scaled model (translation included, rigid modes at 0): mode k at s omega_k,
    every other kept frequency unchanged (the shapes are kept, M phi_k = [0; e_k])."""
    truth = default_design[2]
    s = np.ones(truth.n_modes)
    s[5], s[2] = 0.9, 1.37
    scaled = truth.with_modal(s)
    w2 = scipy.linalg.eigh(scaled.stiffness, scaled.mass, eigvals_only=True)
    flexible = np.sqrt(np.sort(w2)[6:])
    assert np.allclose(np.sort(w2)[:6], 0.0, atol=1e-9)
    assert np.allclose(flexible, np.sort(s * truth.omega), rtol=1e-10)
    assert np.array_equal(scaled.mass, truth.mass) and np.array_equal(scaled.tip_matrix, truth.tip_matrix)


def test_with_modal_damping_gives_the_poles_of_the_scaled_ratio_and_frequency(default_design):
    """The continuous poles of the classically damped scaled model: -r zeta s omega +- j s omega sqrt(1 - (r zeta)^2)
    for every mode, and the rigid poles at 0."""
    from flexsat.model.reduced import first_order

    truth = default_design[2]
    s, r = 0.8, 3.0
    scaled = truth.with_modal(s, r)
    poles = np.linalg.eigvals(first_order(*scaled.attitude_matrices())[0])
    flex = poles[np.abs(poles) > 1e-6]
    zeta, wn = r * truth.zeta, s * truth.omega
    damped = 1j * wn * np.sqrt(1 - zeta**2)
    expected = np.concatenate([-zeta * wn + damped, -zeta * wn - damped])
    assert flex.size == expected.size
    assert np.allclose(np.sort_complex(flex), np.sort_complex(expected), rtol=1e-9)
    assert np.allclose(scaled.zeta, zeta) and np.allclose(scaled.omega, wn)


@pytest.mark.parametrize("kwargs, key", [({"frequency_scale": 0.0}, "frequency_scale"),
                                         ({"frequency_scale": [1.0, 2.0]}, "frequency_scale"),
                                         ({"frequency_scale": np.nan}, "frequency_scale"),
                                         ({"damping_scale": -1.0}, "damping_scale")])
def test_with_modal_refuses_scales_naming_the_parameter(default_design, kwargs, key):
    with pytest.raises(ParameterError, match=f"^{key} = "):
        default_design[2].with_modal(**kwargs)


# --- the intervals against an independent eigenvalue computation ------------------------------------------

def test_default_interval_ends_are_stability_changes_of_an_independent_loop(default_design):
    controller, _, truth, dt, delay, result = default_design
    assert result["nominal_stable"]
    _check_ends(controller, truth, dt, delay, result)


def test_scale_one_reproduces_the_nominal_radius(default_design):
    """s = 1 (every mode, the damping) is the nominal truth: the radius of the design's own check and of the
    loop assembled here."""
    controller, _, truth, dt, delay, result = default_design
    nominal = result["nominal_spectral_radius"]
    assert nominal == pytest.approx(controller.design_summary()["closed_loop_spectral_radius"], abs=1e-12)
    assert nominal == pytest.approx(independent_radius(controller, truth, dt, "all", 1.0), abs=1e-12)
    assert nominal == pytest.approx(independent_radius(controller, truth, dt, "damping", 1.0), abs=1e-12)


def test_default_lqg_loses_stability_where_issue_35_says(default_design):
    """Issue 35: unstable when S(1,2)'s frequency alone is 4.2 % low, AS(2,1)'s 10 % low, or all modes 4 % low
    (measured with the Kalman filter's hidden 1e-12 I floor; its explicit modal_process_noise moves AS(2,1)'s
    end from 10.0 % to 10.6 %)."""
    result = default_design[5]
    by_label = {m["label"]: m for m in result["modes"]}
    assert 1.0 - by_label["S(1,2)"]["stable_scale"][0] == pytest.approx(0.042, abs=1e-3)
    assert 1.0 - by_label["AS(2,1)"]["stable_scale"][0] == pytest.approx(0.100, abs=1e-2)
    assert 0.035 <= 1.0 - result["all_modes"]["stable_scale"][0] < 0.045  # "4 %" (4.25 %)
    assert by_label["S(1,2)"]["frequency_hz"] == pytest.approx(default_design[2].omega[5] / (2 * np.pi))


def test_the_commanded_delay_is_in_the_loop():
    """delay_steps = 1 uncompensated: the ends are the stability changes of the loop with one command in
    flight (and not of the undelayed loop: its radius differs)."""
    sc = scenario_from_dict({"controller": {**OLD_WEIGHTS, "delay_steps": 1, "delay_compensation": False}})
    controller, design, truth = designed_controller(sc)
    dt = sc.controller.loop.dt
    result = modal_robustness(controller, design, truth, dt, 1)
    assert result["delay_steps"] == 1
    assert result["nominal_spectral_radius"] == pytest.approx(independent_radius(controller, truth, dt, "all", 1.0,
                                                                                 1), abs=1e-12)
    assert abs(result["nominal_spectral_radius"] - independent_radius(controller, truth, dt, "all", 1.0, 0)) > 1e-6
    _check_ends(controller, truth, dt, 1, {**result, "modes": result["modes"][3:6]})


def test_a_rigid_pd_on_the_truth_against_the_independent_loop():
    """The unfiltered rigid PD (slew_y_pd before its retune: 0.3 rad/s, no roll-off), which leans on the panels'
    damping: its damping scale has a lower end inside the search."""
    sc = load_scenario(Path(__file__).parent / "data" / "issue35_slew_y_pd_before.toml")
    controller, design, truth = designed_controller(sc)
    loop = sc.controller.loop
    result = modal_robustness(controller, design, truth, loop.dt, loop.delay_steps)
    _check_ends(controller, truth, loop.dt, loop.delay_steps, result)
    assert not result["damping"]["lo_limited_by_search"]  # the PD needs some of the panels' damping


def test_an_unstable_nominal_truth_has_no_interval():
    """The truth's panels 10 % softer than the design's: every frequency 5 % low, beyond the pre-retune default's
    4.25 % (tests/data/issue35_default_before.toml's weights)."""
    e = Spacecraft.table2().parameters()["youngs_modulus"]
    sc = scenario_from_dict({"spacecraft": {"youngs_modulus": 0.9 * e}, "design": {"youngs_modulus": e},
                             "controller": OLD_WEIGHTS})
    controller, design, truth = designed_controller(sc)
    loop = sc.controller.loop
    result = modal_robustness(controller, design, truth, loop.dt, loop.delay_steps)
    assert not result["nominal_stable"] and result["nominal_spectral_radius"] > 1.0
    assert "unstable" in result["note"]
    assert all(m["stable_scale"] is None for m in result["modes"])
    assert result["all_modes"]["stable_scale"] is None and result["damping"]["stable_scale"] is None


def test_the_search_grid_spans_the_bounds_from_one_at_its_ratio():
    down, up = scale_grid()
    for side, bound in ((down, SCALE_BOUNDS[0]), (up, SCALE_BOUNDS[1])):
        assert side[0] == 1.0 and side[-1] == pytest.approx(bound, rel=1e-15)
        ratios = np.exp(np.abs(np.diff(np.log(side))))
        assert np.all(ratios <= GRID_RATIO * (1 + 1e-12))
    assert SCALE_BOUNDS[0] <= 0.5 and SCALE_BOUNDS[1] >= 2.0  # at least [0.5, 2] (issue 35)


# --- the command and summary.json ----------------------------------------------------------------------

def test_robustness_json_is_summary_jsons_controller_design_robustness(tmp_path, capsys):
    assert main(["robustness", "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    out = tmp_path / "run"
    assert main(["simulate", "--t-final", "2", "--out", str(out)]) == 0
    capsys.readouterr()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["controller_design"]["robustness"] == printed
    assert printed["modes"][5]["label"] == "S(1,2)" and len(printed["modes"]) == 12


def test_robustness_plot_writes_a_png_and_the_table(tmp_path, capsys):
    png = tmp_path / "r.png"
    assert main(["robustness", "--plot", str(png)]) == 0
    text = capsys.readouterr().out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "S(1,2)" in text and "all modes together" in text and f"wrote {png}" in text


def test_robustness_refuses_a_plot_name_and_an_open_loop_plot_in_one_line(tmp_path, capsys):
    assert main(["robustness", "--plot", str(tmp_path / "r.txt")]) == 2
    err = capsys.readouterr().err
    assert "--plot" in err and ".png" in err and len(err.strip().splitlines()) == 1
    assert main(["robustness", "slew_y_open_loop", "--plot", str(tmp_path / "o.png")]) == 2
    err = capsys.readouterr().err
    assert "nothing to plot" in err and len(err.strip().splitlines()) == 1 and not (tmp_path / "o.png").exists()
    assert main(["robustness", "slew_y_open_loop"]) == 0 and "open loop" in capsys.readouterr().out


def test_robustness_plot_onto_a_folder_is_refused_before_any_work(tmp_path, capsys, monkeypatch):
    from flexsat.app import run

    def work(*a, **k):
        raise AssertionError("the command worked before refusing its output")

    monkeypatch.setattr(run, "scenario_robustness", work)
    folder = tmp_path / "f.png"
    folder.mkdir()
    assert main(["robustness", "--plot", str(folder)]) == 2
    err = capsys.readouterr().err
    assert "--plot" in err and len(err.strip().splitlines()) == 1 and folder.is_dir()


def test_with_modal_dynamics_is_design_model_of_the_scaled_truth(default_design):
    """The fast path the search builds its ~1,850 loops with equals the project's design model of the scaled
    truth, array for array, to the bit."""
    import dataclasses

    from flexsat.controllers.design import design_model, with_modal_dynamics

    truth, dt = default_design[2], default_design[3]
    scaled = truth.with_modal(np.linspace(0.7, 1.3, truth.n_modes), 1.7)
    fast, full = with_modal_dynamics(design_model(truth, dt), scaled), design_model(scaled, dt)
    for f in dataclasses.fields(full):
        a, b = getattr(fast, f.name), getattr(full, f.name)
        assert (np.array_equal(a, b) if isinstance(b, np.ndarray) else a == b), f.name
