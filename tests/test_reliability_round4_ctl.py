"""Issue 34, the controllers' slice: every controller design runs or refuses in one line saying what to
change (the Kalman filter's Riccati solve guarded as the LQR's), and margins that mean what they say (a
crossover below the grid's start, the phase margin's sign, the delay as z^-d, statespace --dt, --plot on
an open loop)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from flexsat.controllers import margins as margins_module
from flexsat.controllers.design import _doubling, stabilizing_dare
from flexsat.controllers.margins import (
    _response,
    axis_loops,
    closed_loop_matrix,
    controller_response,
    loop_margins,
    plant_matrices,
)
from scipy.optimize import brentq

from flexsat.app.controller_types import CONTROLLERS
from flexsat.app.run import designed_controller
from flexsat.app.scenario import ScenarioError, scenario_from_dict
from flexsat.cli.main import main
from flexsat.common.params import describe

from .test_margins import ZETA, pd_feedback, rigid_design

hypothesis = pytest.importorskip("hypothesis")
st = hypothesis.strategies


@pytest.fixture(autouse=True)
def _no_artefact_cache(monkeypatch):
    """Every design solved here, not read back from an earlier run's cache."""
    monkeypatch.setenv("FLEXSAT_CACHE", "off")


# ---------------------------------------------------------------- 1. the Kalman filter's Riccati solve


@pytest.mark.parametrize("panel, model", [(1.0, {}), (2.0, {"mt": 7, "nt": 3, "modes": 4})])
def test_the_default_lqg_on_a_1_m_or_2_m_panel_designs_a_stable_loop(panel, model):
    """scipy's solve_discrete_are failed on the Kalman filter's equation ("Reordering of (A, B) failed
    ...": the 1 m panel's modes, 22-157 Hz, sampled at 10 Hz, noise variances 1e-10 and 1e-12); the
    guard's fallbacks solve it: the whole sampled loop (plant, filter, gain) is strictly stable."""
    sc = scenario_from_dict({"spacecraft": {"panel_length": panel}, "model": model, "controller": {"type": "lqr"}})
    ctl, _, _ = designed_controller(sc)
    assert ctl.kf is not None
    assert ctl.kf.spectral_radius(ctl.dm) < 1.0
    radius = float(np.max(np.abs(np.linalg.eigvals(closed_loop_matrix(ctl.dm, ctl.feedback())))))
    assert radius == pytest.approx(ctl.loop_radius, abs=1e-12) and radius < 1.0 - 1e-3


def test_the_doubling_algorithm_matches_the_scalar_riccati_closed_form():
    """x+ = x + dt u: S = (Q dt^2 + sqrt(Q^2 dt^4 + 4 dt^2 Q R)) / (2 dt^2) (the positive root of
    dt^2 S^2 - Q dt^2 S - Q R = 0)."""
    dt, q, r = 0.1, 3.0, 0.5
    s = (q * dt**2 + np.sqrt(q**2 * dt**4 + 4 * dt**2 * q * r)) / (2 * dt**2)
    x = _doubling(np.array([[1.0]]), np.array([[dt]]), np.array([[q]]), np.array([[r]]))
    assert x[0, 0] == pytest.approx(s, rel=1e-12)


def test_a_riccati_equation_without_a_stabilising_solution_is_refused_naming_what_to_change():
    """x+ = x (z = 1) with Q = 0: the cost never sees x, so no gain stabilises it (not detectable)."""
    with pytest.raises(ValueError, match=r"^Kalman filter: .*no stabilising solution.*; raise torque_noise$"):
        stabilizing_dare(np.eye(1), np.eye(1), np.zeros((1, 1)), np.eye(1), "Kalman filter", "raise torque_noise")


# ---------------------------------------------------------------- 2. refusals that say what to change


def _refusal(data: dict) -> str:
    with pytest.raises(ScenarioError) as info:
        designed_controller(scenario_from_dict(data))
    text = str(info.value)
    assert "\n" not in text and "nan" not in text.lower()
    return text


SMALL = {"mt": 3, "nt": 2, "modes": 3}


def test_an_unweighted_attitude_or_integral_is_refused_as_its_key():
    """attitude_weight = 0 leaves the rigid rotation (z = 1) out of the LQR cost, integral_weight = 0
    the integrator: no stabilising gain (scipy said "Failed to find a finite solution")."""
    text = _refusal({"model": SMALL, "controller": {"type": "lqr", "attitude_weight": 0.0}})
    assert "[controller] attitude_weight = 0.0" in text
    text = _refusal({"model": SMALL, "controller": {"type": "lqr", "integral": True, "integral_weight": 0.0}})
    assert "[controller] integral_weight = 0.0" in text and "integral = true" in text


def test_an_undamped_mode_the_torque_cannot_reach_names_the_model_damping():
    """Nearly undamped (1e-9), the modes that couple with no rotation stay at |z| = 1 - 1e-10 whatever the
    weights: the refusal said "increase the attitude/rate weights"; it names [model] damping. Exactly
    undamped (|z| = 1 to rounding: marginal, or no stabilising solution) the refusal names it too."""
    text = _refusal({"model": {**SMALL, "damping": 1e-9}, "controller": {"type": "lqr"}})
    assert "marginal" in text and "[model] damping" in text and "cannot reach" in text
    text = _refusal({"model": {**SMALL, "damping": 0.0}, "controller": {"type": "lqr"}})
    assert "[model] damping" in text


def test_a_shaped_pd_with_no_coupled_mode_names_the_modes():
    text = _refusal({"model": {"mt": 3, "nt": 2, "modes": 0}, "controller": {"type": "shaped"}})
    assert "nothing to shape" in text and "[model] modes" in text and text.startswith("<built-in>: [controller]")


def test_a_pd_destabilised_by_a_rigid_motion_names_it_without_nan():
    """The least stable eigenvector had no modal part: its modal energy share was printed 'nan%'."""
    text = _refusal({"spacecraft": {"panel_length": 2.0}, "model": {"mt": 3, "nt": 1, "modes": 3},
                     "controller": {"type": "pd", "rate_hz": 1.0, "damping_ratio": 0.026426483047387053,
                                    "bandwidth": 0.27359112350201753}})
    assert "nan" not in text and "stable with" in text
    # the newest numpy's eigenvector is the rigid motion (the case the fuzzer found); numpy 2.0's, for the same
    # max |z| = 1.0114, is mostly S(2,1): then that mode is named, with its share
    assert ("driven by the rigid attitude" in text and "bandwidth <=" in text) or "driven by mode" in text


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    return repr(value)


@st.composite
def designs(draw) -> dict:
    """A controller of any kind with weights and tunings drawn over their whole ranges (log-uniform, and
    zero where allowed), on a small model of any panel length, rate and delay."""
    ctype = draw(st.sampled_from(["pd", "shaped", "lqr", "lqr", "mpc"]))
    ctrl: dict = {"type": ctype, "rate_hz": draw(st.sampled_from([0.5, 2.0, 10.0, 50.0]))}
    if draw(st.integers(0, 3)) == 0:
        ctrl["delay_steps"] = draw(st.integers(1, 4))
    keys = {d["name"]: d for d in describe(CONTROLLERS[ctype].Params)
            if d["name"] not in ("noise_seed", "tip_noise", "measure_tip", "delay_compensation", "integral",
                                 "integral_weight", "modal_feedback", "shaper", "solver", "torque_rate_limit",
                                 "tip_bound")}
    for key in draw(st.sets(st.sampled_from(sorted(keys)), max_size=4)):
        d = keys[key]
        lo, hi = d["range"][:2]
        if isinstance(d["default"], int):
            ctrl[key] = draw(st.integers(max(int(lo), 1), min(int(hi), 12)))
        else:
            lo_pos = max(lo, 1e-12) * (1 + 1e-9)
            exponent = draw(st.floats(math.log10(lo_pos), math.log10(min(hi, 1e12))))
            ctrl[key] = 0.0 if lo == 0 and not d["range"][2] and draw(st.integers(0, 6)) == 0 else 10.0**exponent
    if ctype == "lqr":
        ctrl["modal_feedback"] = draw(st.sampled_from(["kalman", "truth"]))
        if ctrl["modal_feedback"] == "truth":  # the noise levels are the Kalman filter's (refused without it)
            ctrl = {k: v for k, v in ctrl.items() if not k.endswith("_noise")}
        if draw(st.booleans()) and not ctrl.get("delay_steps"):
            ctrl["integral"] = True
    if ctype == "mpc":
        ctrl["horizon"] = draw(st.integers(1, 8))
    mt, nt = draw(st.integers(2, 4)), draw(st.integers(1, 2))
    model = {"mt": mt, "nt": nt, "modes": draw(st.integers(0, min(4, mt * nt)))}
    return {"spacecraft": {"panel_length": draw(st.sampled_from([0.5, 1.0, 2.0, 8.0, 20.0]))}, "model": model,
            "controller": ctrl}


@hypothesis.settings(max_examples=30, deadline=None, derandomize=True, database=None,
                     suppress_health_check=[hypothesis.HealthCheck.function_scoped_fixture,
                                            hypothesis.HealthCheck.too_slow])
@hypothesis.given(data=designs())
def test_every_controller_design_runs_or_refuses_in_one_line_naming_a_key(data, tmp_path_factory, capsys):
    """``flexsat margins`` (the design and its loop margins) on any controller's tuning: exit 0 with finite
    margins of a strictly stable loop, or 2 and one line naming the file and a key to change, never a
    scipy or casadi traceback."""
    path = tmp_path_factory.mktemp("design") / "s.toml"
    path.write_text("".join(f"[{s}]\n" + "".join(f"{k} = {_toml_value(v)}\n" for k, v in t.items())
                            for s, t in data.items()))
    code = main(["margins", str(path), "--json"])
    out, err = capsys.readouterr()
    if code == 0:
        result = json.loads(out)
        assert "nan" not in out.lower() and "infinity" not in out.lower()
        design = result["design"]
        assert (design["closed_loop_spectral_radius"] < 1.0) == design["closed_loop_stable"]
        return
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err, (code, err)
    assert str(path) in err, err
    words = {w.strip("[]=:,;'\"()") for w in err.split()}
    known = {d["name"] for cls in (*{type(c.Params()) for c in CONTROLLERS.values()},) for d in describe(cls)}
    assert words & (known | {"rate_hz", "delay_steps", "torque_limit", "modes", "damping", "type"}), err


# ---------------------------------------------------------------- 3. a crossover below the grid's start


def _sampled_pd_loop(w: float, dt: float, wn: float, zeta: float) -> complex:
    """The ZOH double integrator under PD, exactly (tests/test_margins.py's sampled_pd_loop, at w_n):
    l = exp(-j h) [-w_n^2 (T/2)^2 cos h / sin^2 h + 2 zeta w_n (T/2) / (j sin h)], h = w T / 2."""
    h = w * dt / 2
    return np.exp(-1j * h) * (wn**2 * -(dt / 2) ** 2 * np.cos(h) / np.sin(h) ** 2
                              + 2 * zeta * wn * (dt / 2) / (1j * np.sin(h)))


def test_a_crossover_below_the_grid_start_matches_the_double_integrator_pd_closed_form():
    """PD at w_n = 1e-5 rad/s on a rigid body: w_c = w_n sqrt(2 zeta^2 + sqrt(4 zeta^4 + 1)) = 1.54e-5 rad/s
    (2.5e-6 Hz, below the grid's 1e-4 Hz), PM = atan(2 zeta w_c / w_n) = 65.16 deg less the half-sample lag
    w_c T / 2 (7e-5 deg). margins said "phase margin infinite: |l| never crosses 1"."""
    dt, wn = 0.1, 1e-5
    res = loop_margins(rigid_design(dt), pd_feedback(wn=wn))
    wc_cont = wn * np.sqrt(2 * ZETA**2 + np.sqrt(4 * ZETA**4 + 1))
    wc = brentq(lambda w: abs(_sampled_pd_loop(w, dt, wn, ZETA)) - 1.0, 0.5 * wc_cont, 2 * wc_cont, xtol=1e-20)
    pm = 180.0 + np.degrees(np.angle(_sampled_pd_loop(wc, dt, wn, ZETA)))
    assert pm == pytest.approx(np.degrees(np.arctan(2 * ZETA * wc_cont / wn)), abs=1e-3)
    for axis in "xyz":
        m = res["axes"][axis]
        assert m["crossover_hz"] * 2 * np.pi == pytest.approx(wc, rel=1e-6)
        assert m["phase_margin_deg"] == pytest.approx(pm, abs=1e-5)
        assert "note" not in m
    assert res["closed_loop_stable"] and "note" not in res


# ---------------------------------------------------------------- 4. the phase margin's sign


def test_a_stable_truth_with_a_crossing_past_minus_180_has_a_positive_phase_margin():
    """An LQG designed on 7.2 m panels flying 8 m ones: its truth loop (y) crosses |l| = 1 at 2.29 Hz with
    the phase at -186 deg, and is stable (max |z| < 1). margins printed PM = -6.04 deg, which reads
    unstable (once the guarded Kalman design let it be designed at all: scipy's "Reordering ... failed"
    before); the phase margin is the smallest phase change that destabilises, lag or lead: +6.04 deg, a
    lead, said in a note (7.44 deg since the filter's process noise is the documented torque and modal noise). Checked
    against the crossings of l bracketed on a dense grid of 60,000 points, each solved on the exact response."""
    data = {"spacecraft": {"panel_length": 8.0}, "model": {"mt": 5, "nt": 3, "modes": 8},
            "design": {"panel_length": 7.2, "modes": 4}, "controller": {"type": "lqr", "rate_hz": 5.0}}
    sc = scenario_from_dict(data)
    ctl, design, truth = designed_controller(sc)
    out = margins_module.design_and_truth_margins(ctl, design, truth, sc.controller.loop.dt)
    res = out["truth"]
    assert res["closed_loop_stable"]
    m = res["axes"]["y"]
    assert m["phase_margin_deg"] > 0 and "phase lead" in m["note"]
    from flexsat.controllers.design import design_model

    from flexsat.model.reduced import match_modes

    dm = design_model(truth, sc.controller.loop.dt)
    fb = ctl.feedback()
    mm = match_modes(design, truth).map if fb.measures == "state" else None
    w = np.geomspace(2 * np.pi * 1e-3, np.pi / dm.dt, 60_000)
    ly = axis_loops(margins_module.loop_response(dm, fb, w, 0, mm))[:, 1]
    cross = np.flatnonzero(np.diff(np.sign(np.abs(ly) - 1.0)) != 0)

    def l_y(x):
        return axis_loops(margins_module.loop_response(dm, fb, np.array([x]), 0, mm))[0, 1]

    # each grid bracket's crossing solved on the exact response (the phase moves ~0.1 deg between grid points)
    roots = np.array([brentq(lambda x: abs(l_y(x)) - 1.0, w[c], w[c + 1], xtol=1e-13) for c in cross])
    wrapped = (180.0 + np.degrees(np.angle([l_y(x) for x in roots])) + 180.0) % 360.0 - 180.0
    k = int(np.argmin(np.abs(wrapped)))
    assert wrapped[k] < 0  # the nearest crossing is past -180: a phase lead destabilises
    assert m["phase_margin_deg"] == pytest.approx(abs(wrapped[k]), abs=1e-6)
    assert m["crossover_hz"] == pytest.approx(roots[k] / (2 * np.pi), rel=1e-9)


# ---------------------------------------------------------------- 5. statespace --dt


def test_statespace_refuses_a_dt_whose_discretisation_is_not_finite(tmp_path, capsys, monkeypatch):
    """--dt 1e300 wrote NaN matrices with exit 0: refused in one line naming --dt and the range; a
    discretisation that is not finite at an allowed dt is refused too: nothing written."""
    out = tmp_path / "m.npz"
    assert main(["statespace", "--mt", "3", "--nt", "2", "--modes", "2", "--dt", "1e300", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--dt 1e+300" in err and "(0, 1e+06] s" in err and not out.exists(), err
    from flexsat.model import reduced

    monkeypatch.setattr(reduced, "zoh_matrices", lambda a, b, dt: (a * np.nan, b))
    assert main(["statespace", "--mt", "3", "--nt", "2", "--modes", "2", "--dt", "0.1", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--dt 0.1" in err and "not finite" in err and not out.exists(), err


# ---------------------------------------------------------------- 6. margins --plot on an open loop


def test_margins_plot_on_an_open_loop_is_refused_in_one_line(tmp_path, capsys):
    png = tmp_path / "m.png"
    assert main(["margins", "slew_y_open_loop", "--plot", str(png)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--plot" in err and "nothing to plot" in err and "Traceback" not in err
    assert not png.exists()
    assert main(["margins", "slew_y_open_loop"]) == 0 and "no margins" in capsys.readouterr().out


# ---------------------------------------------------------------- 7. the delay as z^-d


def _augmented_loop_response(dm, fb, omega, delay=0, modal_map=None):
    """The loop as margins solved it before: the plant with the d commands in flight as 3 d states, the
    controller's whole state-space solved at every frequency."""
    phi, gamma, h = plant_matrices(dm, fb, delay, modal_map)
    z = np.exp(1j * np.asarray(omega, dtype=float) * dm.dt)
    return -(_response(fb.a, fb.b, fb.c, fb.d, z) @ _response(phi, gamma, h, None, z))


def _numbers(res: dict) -> list[float]:
    """The margins' numbers, but the disk margin's frequency: a refined peak's location is fixed only to ~sqrt(eps)
    (the peak's value to eps), compared on its own."""
    out = [res["closed_loop_spectral_radius"], *(v for k, v in res["disk_margin"].items() if k != "frequency_hz")]
    for m in res["axes"].values():
        out += [v for k, v in m.items() if k != "note"]
    return [v for v in out if isinstance(v, float)]


@pytest.mark.parametrize("kind, delay", [("pd", 2), ("kalman", 2), ("truth", 3)])
def test_margins_with_the_delay_as_z_to_the_minus_d_equal_the_state_augmented_loops(kind, delay, monkeypatch):
    """A command applied d intervals late is the delay-free plant's input delayed d samples: z^-d exactly;
    and the controller's command queue h_j = z^-(j+1) v. The margins equal those of the plant and
    controller solved with their queues as states, to 1e-9."""
    sc = {"model": {"mt": 4, "nt": 2, "modes": 3}, "controller": {"type": "pd" if kind == "pd" else "lqr",
                                                                  "delay_steps": delay}}
    if kind != "pd":
        sc["controller"]["modal_feedback"] = kind
    else:
        sc["controller"]["bandwidth"] = 0.1
    ctl, design, truth = designed_controller(scenario_from_dict(sc))
    from flexsat.controllers.design import design_model

    dm = design_model(truth, 0.1)
    fb = ctl.feedback()
    w = np.geomspace(1e-3, np.pi / dm.dt, 300)
    if kind != "pd":
        assert fb.queue == (fb.a.shape[0] - 3 * (delay + 1), delay + 1)
        z = np.exp(1j * w * dm.dt)
        full = _response(fb.a, fb.b, fb.c, fb.d, z)
        assert np.max(np.abs(controller_response(fb, z) - full)) < 1e-11 * np.max(np.abs(full))
    fast = margins_module._loop_margins(dm, fb, delay, None, None)
    monkeypatch.setattr(margins_module, "loop_response", _augmented_loop_response)
    slow = margins_module._loop_margins(dm, fb, delay, None, None)
    assert fast["closed_loop_stable"] and len(_numbers(fast)) == len(_numbers(slow))
    np.testing.assert_allclose(_numbers(fast), _numbers(slow), rtol=1e-9, atol=1e-9)
    assert fast["disk_margin"]["frequency_hz"] == pytest.approx(slow["disk_margin"]["frequency_hz"], rel=1e-6)


def test_margins_of_a_100_interval_delay_run():
    """delay_steps = 100 (a Smith predictor's LQR at 10 Hz: 10 s late): 303 queue states in the controller
    and 300 in the plant were solved at each of ~27,000 frequencies (137 s); now the delay-free loop and z^-d."""
    sc = scenario_from_dict({"model": {"mt": 5, "nt": 3, "modes": 4},
                             "controller": {"type": "lqr", "delay_steps": 100, "modal_feedback": "truth"}})
    ctl, design, truth = designed_controller(sc)
    out = margins_module.design_and_truth_margins(ctl, design, truth, 0.1, 100)
    res = out["design"]
    assert res["closed_loop_stable"] and out["delay_steps"] == 100
    assert all(m["phase_margin_deg"] is not None and m["phase_margin_deg"] > 0 for m in res["axes"].values())


def test_mpc_refuses_the_integral_weight_it_never_uses(tmp_path, capsys):
    """The MPC inherits LQRWeights' integral_weight but has no integral action: the key is refused as one
    that cannot take effect, naming the controller type, instead of being accepted and ignored."""
    from flexsat.cli.main import main

    path = tmp_path / "mpc.toml"
    path.write_text("[controller]\ntype = 'mpc'\nintegral_weight = 3.0\n")
    assert main(["simulate", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "integral_weight" in err and "type = 'mpc'" in err, err
    assert not (tmp_path / "out").exists()
