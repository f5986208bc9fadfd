"""Issue 35, the delay margin and every crossing: delay margins against the single-crossing closed form
DM = PM / w_c (and 2 pi - |PM| for a lead), the sampled loop with the delay realised exactly (whole
intervals as z^-d, the fraction by the modified z-transform) against its eigenvalues at DM -+ eps, the
fractional-delay split against the held input integrated, the disk margin's refined peak against a dense
grid, the phase-stabilised modes named in a warning, and the command line's layout."""

import json
from pathlib import Path

import numpy as np
import pytest
from flexsat.controllers.design import design_model
from flexsat.controllers.margins import (
    alias_hz,
    all_axes_delay_margin,
    closed_loop_matrix,
    delay_split,
    delayed_closed_loop_matrix,
    delayed_loop_response,
    delayed_plant_matrices,
    disk_margin,
    frequency_grid,
    loop_margins,
    loop_response,
    siso_margins,
)

from flexsat.dynamics.equations import zoh_matrices

from .test_margins import pd_feedback, rigid_design

DT = 0.1
#: The default scenario before issue 35's retune: the loop these tests reproduce the issue's findings on.
BEFORE = str(Path(__file__).parent / "data" / "issue35_default_before.toml")


def radius(a: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(a))))


@pytest.fixture(scope="module")
def default_loop():
    """The pre-retune default scenario's LQG (tests/data/issue35_default_before.toml) on its model (design = truth),
    as `flexsat margins` builds it."""
    from flexsat.app.run import designed_controller
    from flexsat.app.scenario import load_scenario

    controller, design, _ = designed_controller(load_scenario(BEFORE))
    dm = design_model(design, DT)
    fb = controller.feedback()
    return dm, fb, loop_margins(dm, fb), design


def continuous_grid(nyq: float = 10.0) -> np.ndarray:
    return np.geomspace(1e-3, nyq, 4000)


def test_single_crossing_delay_margin_is_pm_over_wc():
    """A PD on a double integrator, l = (k + c s) / s^2 at s = j w (continuous, so a delay is exp(-j w tau)):
    one crossing w_c, PM = 180 + arg l(w_c) > 0, and the smallest destabilising delay is DM = PM / w_c."""
    k, c = 1.0, 1.4

    def l_of(w):
        s = 1j * np.asarray(w)
        return (k + c * s) / s**2

    omega = continuous_grid()
    res = siso_margins(l_of, omega, l_of(omega))
    wc = np.sqrt((c**2 + np.sqrt(c**4 + 4 * k**2)) / 2)  # |k + j c w| = w^2
    pm = np.arctan2(c * wc, k)  # arg l = atan2(c w, k) - pi, PM = pi + arg l
    assert len(res["gain_crossings_hz"]) == 1
    crossing = res["gain_crossings_hz"][0]
    assert crossing["frequency_hz"] * 2 * np.pi == pytest.approx(wc, rel=1e-10)
    assert crossing["phase_margin_deg"] == pytest.approx(np.degrees(pm), abs=1e-8)
    assert res["delay_margin_s"] == pytest.approx(pm / wc, rel=1e-9)
    assert crossing["delay_margin_s"] == res["delay_margin_s"]


def test_a_crossing_below_minus_180_needs_a_lag_of_2pi_minus_the_lead():
    """l = (w0 / w)^2 exp(-j 200 deg): unit gain at w0, phase 20 deg below -180 (a lead of 20 deg to the critical
    point, printed -20); a delay only lags, so it reaches -180 - 360 deg after 340 deg: DM = (2 pi - 20 deg) / w0."""
    w0 = 0.7

    def l_of(w):
        return (w0 / np.asarray(w)) ** 2 * np.exp(-1j * np.radians(200.0))

    omega = continuous_grid()
    res = siso_margins(l_of, omega, l_of(omega))
    crossing = res["gain_crossings_hz"][0]
    assert crossing["phase_margin_deg"] == pytest.approx(-20.0, abs=1e-9)
    assert res["delay_margin_s"] == pytest.approx(np.radians(340.0) / w0, rel=1e-9)


def test_the_smallest_delay_over_several_crossings():
    """Two crossings: a PD's at w_c with PM / w_c, and a resonance lifted above 0 dB far above it whose upper
    crossing needs a small lag: DM is the smaller of the two PM_c / w_c, each crossing's own."""
    def l_of(w):
        s = 1j * np.asarray(w)
        return (0.04 + 0.28 * s) / s**2 * (1 + 30.0 * 0.02 * 3.0 * s / (s**2 + 0.04 * 3.0 * s + 9.0))

    omega = np.unique(np.concatenate([continuous_grid(), np.linspace(2.5, 3.5, 4001)]))
    res = siso_margins(l_of, omega, l_of(omega))
    rows = res["gain_crossings_hz"]
    assert len(rows) == 3
    for row in rows:
        w = 2 * np.pi * row["frequency_hz"]
        lag = np.radians(row["phase_margin_deg"]) % (2 * np.pi)
        assert row["delay_margin_s"] == pytest.approx(lag / w, rel=1e-9)
    assert res["delay_margin_s"] == pytest.approx(min(r["delay_margin_s"] for r in rows), rel=1e-12)
    assert res["delay_margin_s"] < rows[0]["delay_margin_s"]  # not the crossover's


def test_delay_split_is_the_held_input_integrated():
    """x_k+1 = Phi x_k + Gamma1 u_k-d + Gamma2 u_k-d-1 with u held over each interval and delayed (d + f) dt:
    Gamma1 = int_{f dt}^{dt} e^{A (dt - s)} ds B, Gamma2 = int_0^{f dt} e^{A (dt - s)} ds B (quadrature)."""
    import scipy.linalg
    from scipy.integrate import quad_vec

    dm = rigid_design(DT)
    a = dm.a.copy()
    a[0:3, 0:3] = -0.3 * np.eye(3)  # not nilpotent, so the exponential matters
    a[3:6, 0:3] = -2.0 * np.eye(3)
    phi, gamma = zoh_matrices(a, dm.b, DT)
    dm = type(dm)(a, dm.b, phi, gamma, dm.tip, dm.inertia, DT, 0, np.zeros(0), np.zeros((3, 0)))
    for tau, d_exact in ((0.0, 0), (0.037, 0), (0.1, 1), (0.2731, 2)):
        d, g1, g2 = delay_split(dm, tau)
        f = tau / DT - d_exact
        assert d == d_exact

        def kernel(s):
            return scipy.linalg.expm(a * (DT - s)) @ dm.b

        late = quad_vec(kernel, f * DT, DT, epsabs=1e-15)[0]
        early = quad_vec(kernel, 0.0, f * DT, epsabs=1e-15)[0] if f > 0 else np.zeros_like(dm.b)
        if f > 0:
            assert np.abs(g1 - late).max() < 1e-12 and np.abs(g2 - early).max() < 1e-12
        assert np.abs(g1 + g2 - quad_vec(kernel, 0.0, DT, epsabs=1e-15)[0]).max() < 1e-12 or f == 0


def test_whole_interval_delays_are_z_to_the_minus_d():
    """At d dt the exact delay is the integer one: the frequency response equals loop_response's z^-d and the
    closed loop has plant_matrices' eigenvalues; at a fraction, the response equals the realisation's."""
    dm, fb = rigid_design(DT), pd_feedback()
    w = np.array([0.05, 1.0, 12.0, np.pi / DT])
    for d in (0, 1, 3):
        assert np.abs(delayed_loop_response(dm, fb, w, d * DT) - loop_response(dm, fb, w, d)).max() < 1e-12
        lhs = np.sort_complex(np.linalg.eigvals(delayed_closed_loop_matrix(dm, fb, d * DT)))
        rhs = np.sort_complex(np.linalg.eigvals(closed_loop_matrix(dm, fb, d)))
        assert np.abs(np.sort(np.abs(lhs))[-6:] - np.sort(np.abs(rhs))[-6:]).max() < 1e-9
    phi, gamma, h = delayed_plant_matrices(dm, fb, [0.03, 0.0, 0.17])
    z = np.exp(1j * w * DT)
    p = np.array([h @ np.linalg.solve(zz * np.eye(phi.shape[0]) - phi, gamma) for zz in z])
    assert np.abs(-(fb.d @ p) - delayed_loop_response(dm, fb, w, [0.03, 0.0, 0.17])).max() < 1e-12


def test_a_fractional_delay_is_not_the_factor_exp_minus_j_w_tau():
    """The held input's aliases are delayed too: at half an interval the exact response differs from
    l exp(-j w tau) (so a delay margin read as PM / w_c is not the sampled loop's)."""
    dm, fb = rigid_design(DT), pd_feedback(wn=3.0)
    w = np.array([10.0])
    exact = delayed_loop_response(dm, fb, w, 0.05)
    factor = loop_response(dm, fb, w) * np.exp(-1j * w * 0.05)
    assert np.abs(exact - factor).max() > 1e-3 * np.abs(factor).max()


@pytest.mark.parametrize("wn", [0.3, 3.0])
def test_rigid_pd_delay_margin_is_where_the_delayed_loop_reaches_the_unit_circle(wn):
    """A PD on a ZOH double integrator, one crossing per axis: the closed loop with that axis's input delayed
    exactly has spectral radius < 1 at DM (1 - 1e-6) and > 1 at DM (1 + 1e-6); the same for a common delay
    (all_axes)."""
    dm, fb = rigid_design(DT), pd_feedback(wn=wn)
    res = loop_margins(dm, fb)
    assert res["closed_loop_stable"]
    for i, axis in enumerate("xyz"):
        tau = res["axes"][axis]["delay_margin_s"]
        below = [tau * (1 - 1e-6) if j == i else 0.0 for j in range(3)]
        above = [tau * (1 + 1e-6) if j == i else 0.0 for j in range(3)]
        assert radius(delayed_closed_loop_matrix(dm, fb, below)) < 1.0
        assert radius(delayed_closed_loop_matrix(dm, fb, above)) > 1.0
    tau = res["all_axes"]["delay_margin_s"]
    assert radius(delayed_closed_loop_matrix(dm, fb, tau * (1 - 1e-6))) < 1.0
    assert radius(delayed_closed_loop_matrix(dm, fb, tau * (1 + 1e-6))) > 1.0


def test_default_y_loop_crosses_five_times_and_its_delay_margin_is_under_one_interval(default_loop):
    """The issue's five crossings of the default y loop (0.063, 0.839, 1.009, 2.605, 2.715 Hz) and its
    delay margin at the 2.715 Hz crossing (AS(2,1)), under one 0.1 s interval: the closed loop with the y input
    delayed exactly is stable just below it and unstable just above; one whole interval on every input gives
    the issue's |z| = 1.0045 (plant_matrices' z^-1 queue, an independent realisation). The issue measured
    them with the Kalman filter's hidden 1e-12 I floor; its explicit modal_process_noise moves the crossings
    by up to 6 mHz (0.0616, 0.8335, 1.003, 2.604, 2.714 Hz)."""
    dm, fb, res, design = default_loop
    y = res["axes"]["y"]
    found = [c["frequency_hz"] for c in y["gain_crossings_hz"]]
    assert found == pytest.approx([0.063, 0.839, 1.009, 2.605, 2.715], abs=1e-2)
    assert y["delay_margin_s"] < DT
    assert y["delay_margin_s"] == y["gain_crossings_hz"][4]["delay_margin_s"]
    assert [design.mode_labels[c["mode_index"]] if c["mode_index"] is not None else None
            for c in y["gain_crossings_hz"]] == [None, "AS(1,1)", "AS(1,1)", "AS(2,1)", "AS(2,1)"]
    tau = y["delay_margin_s"]
    for eps, stable in ((-1e-7, True), (1e-7, False)):
        a = delayed_closed_loop_matrix(dm, fb, [0.0, tau * (1 + eps), 0.0])
        assert (radius(a) < 1.0) is stable
    # the issue measured 1.0045 with the Kalman filter's old hidden 1e-12 I floor; the explicit
    # modal_process_noise (1e-6) gives 1.0029: still unstable with one interval of delay
    assert radius(closed_loop_matrix(dm, fb, 1)) == pytest.approx(1.0029, abs=5e-5)
    every = res["all_axes"]["delay_margin_s"]
    assert radius(delayed_closed_loop_matrix(dm, fb, every * (1 - 1e-7))) < 1.0
    assert radius(delayed_closed_loop_matrix(dm, fb, every * (1 + 1e-7))) > 1.0
    # x's 2.837 Hz crossing (S(1,2)): PM / w_c, the exp(-j w tau) estimate, is 4 % short of the threshold
    crossing = res["axes"]["x"]["gain_crossings_hz"][2]
    estimate = np.radians(crossing["phase_margin_deg"]) / (2 * np.pi * crossing["frequency_hz"])
    assert radius(delayed_closed_loop_matrix(dm, fb, [estimate * 1.02, 0.0, 0.0])) < 1.0
    assert crossing["delay_margin_s"] == res["axes"]["x"]["delay_margin_s"] > estimate * 1.02


def test_every_axis_delay_margin_of_the_default_is_its_eigenvalue_threshold(default_loop):
    """x and z too (z's 2.7 s is 27 intervals: the realisation's queue holds them)."""
    dm, fb, res, _ = default_loop
    for axis in "xz":
        j = "xyz".index(axis)
        tau = res["axes"][axis]["delay_margin_s"]
        below = [tau * (1 - 1e-6) if k == j else 0.0 for k in range(3)]
        above = [tau * (1 + 1e-6) if k == j else 0.0 for k in range(3)]
        assert radius(delayed_closed_loop_matrix(dm, fb, below)) < 1.0
        assert radius(delayed_closed_loop_matrix(dm, fb, above)) > 1.0


def test_a_mimo_common_delay_is_an_eigenvalue_of_l_rotated_onto_minus_one():
    """Coupled loops L = M diag(l1, l2, l3) M^-1 (a common delay commutes with M): det(I + L e^{-j w tau}) = 0
    first at min_k PM_k / w_k of the eigen-loops l_k."""
    rng = np.random.default_rng(3)
    m = np.eye(3) + 0.3 * rng.standard_normal((3, 3))
    gains = np.array([0.5, 1.0, 2.0])

    def loop_of(w):
        s = 1j * np.asarray(w)
        ls = (gains[None, :] * (1 + 1.4 * s[:, None])) / s[:, None] ** 2
        return np.einsum("ij,kj,jl->kil", m, ls, np.linalg.inv(m))

    omega = continuous_grid()
    res = all_axes_delay_margin(loop_of, omega, loop_of(omega))
    expect = []
    for g in gains:
        def lk(w, g=g):
            s = 1j * np.asarray(w)
            return g * (1 + 1.4 * s) / s**2
        one = siso_margins(lk, omega, lk(omega))
        expect.append(one["delay_margin_s"])
    assert len(res["gain_crossings_hz"]) == 3
    assert res["delay_margin_s"] == pytest.approx(min(expect), rel=1e-8)


def test_the_disk_margin_peak_is_refined_to_a_dense_grid(default_loop):
    """The refined alpha equals the peak of mu on a grid 1000 times denser around it, to 1e-6, and is never
    above the coarse grid's (a peak read off the grid is optimistic)."""
    import tomllib

    from flexsat.controllers.margins import _mu_upper

    from flexsat.app.run import designed_controller
    from flexsat.app.scenario import scenario_from_dict, shipped_scenarios
    from flexsat.model.reduced import match_modes

    # campaign_slew_y as issue 35 found it (modal_process_noise 1e-6, before its retune to 3e-6), where the grid
    # read alpha 0.44 % high
    data = tomllib.loads(Path(shipped_scenarios()["campaign_slew_y"]).read_text())
    data["controller"]["modal_process_noise"] = 1e-6
    controller, design, truth = designed_controller(scenario_from_dict(data))
    fb = controller.feedback()
    dm = design_model(truth, DT)
    mm = match_modes(design, truth).map if fb.measures == "state" else None
    poles = np.concatenate([np.linalg.eigvals(closed_loop_matrix(dm, fb, 0, mm)), np.linalg.eigvals(dm.phi)])
    omega = frequency_grid(DT, poles)
    loop = loop_response(dm, fb, omega, 0, mm)

    def mu_at(w):
        return _mu_upper(np.linalg.inv(np.eye(3) + loop_response(dm, fb, w, 0, mm)) - 0.5 * np.eye(3))

    coarse = disk_margin(loop, omega)
    refined = disk_margin(loop, omega, lambda w: loop_response(dm, fb, w, 0, mm))
    assert refined["alpha"] <= coarse["alpha"]
    w = 2 * np.pi * refined["frequency_hz"]
    k = np.searchsorted(omega, w)
    dense = np.linspace(omega[k - 2], omega[k + 1], 4001)
    assert refined["alpha"] == pytest.approx(1.0 / mu_at(dense).max(), rel=1e-6)
    assert coarse["alpha"] / refined["alpha"] - 1 > 1e-4  # the grid alone was optimistic here


def test_alias_frequencies_fold_about_the_sampling_rate():
    """f seen at |f - k / dt| (k nearest f dt): 6.257 Hz at 10 Hz sampling is 3.743 Hz; below Nyquist unchanged."""
    assert alias_hz(6.257, DT) == pytest.approx(3.743, abs=1e-12)
    assert alias_hz(2.65, DT) == pytest.approx(2.65, abs=1e-12)
    assert alias_hz(11.69, DT) == pytest.approx(1.69, abs=1e-12)


def test_flexsat_margins_warns_and_reports_every_crossing(capsys):
    """The default: a warning that y's delay margin is under two intervals and that AS(2,1) is phase-stabilised;
    the JSON has delay_margin_s, gain_crossings_hz (objects) per axis and all_axes; the text a DM column."""
    from flexsat.cli.main import main

    assert main(["margins", BEFORE, "--json"]) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    y = out["design"]["axes"]["y"]
    assert y["delay_margin_s"] < 0.2 and len(y["gain_crossings_hz"]) == 5
    assert {"frequency_hz", "phase_margin_deg", "delay_margin_s", "mode"} <= set(y["gain_crossings_hz"][0])
    assert {"delay_margin_s", "delay_margin_hz", "gain_crossings_hz"} <= set(out["design"]["all_axes"])
    lines = [line for line in captured.err.splitlines() if line.startswith("warning: ")]
    assert any("y axis: delay margin" in line and "under two 0.1 s control intervals" in line for line in lines)
    assert any("y axis: 0 dB crossings above the rigid crossover" in line and "AS(2,1)" in line for line in lines)
    assert out["warnings"] + out["criteria"]["warnings"] == [line.removeprefix("warning: ") for line in lines]
    assert main(["margins", BEFORE]) == 0
    text = capsys.readouterr().out
    # the 2.715 Hz was measured with the old hidden 1e-12 I floor in the Kalman filter: 2.714 Hz now
    assert "DM (s)" in text and "2.714 AS(2,1)" in text


def test_summary_json_carries_the_margin_warnings(tmp_path, capsys):
    """flexsat simulate: the margins' warnings on stderr and in summary.json's warnings."""
    from flexsat.cli.main import main

    out = tmp_path / "run"
    assert main(["simulate", BEFORE, "--t-final", "0.5", "--method", "linear", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    margin = [w for w in summary["warnings"] if w.startswith("margins on the design model")]
    assert margin and all(f"warning: {w}" in err for w in margin)


def test_a_delay_that_destabilises_through_minus_one_is_found_at_the_nyquist_rate():
    """A rigid LQG at 0.5 Hz with one interval of delay: a fraction of a further interval sends a real pole
    through z = -1 (the delayed loop stays real at the Nyquist rate, no 0 dB crossing there); its delay margin
    is found there, and the closed loop's largest eigenvalue is -1 -+ at DM (1 -+ 1e-6). (The search had stepped
    onto a singular point of the other axes' closed loop: 'flexsat: error: Singular matrix'.)"""
    from flexsat.app.run import designed_controller
    from flexsat.app.scenario import scenario_from_dict

    sc = scenario_from_dict({"spacecraft": {"panel_length": 0.5}, "model": {"mt": 2, "nt": 1, "modes": 0},
                             "controller": {"type": "lqr", "rate_hz": 0.5, "delay_steps": 1,
                                            "modal_feedback": "kalman"}})
    controller, design, _ = designed_controller(sc)
    dt = 2.0
    dm, fb = design_model(design, dt), controller.feedback()
    res = loop_margins(dm, fb, 1)
    y = res["axes"]["y"]
    assert y["delay_margin_hz"] == pytest.approx(0.25, rel=1e-12)  # the Nyquist rate
    assert all(c["delay_margin_s"] > y["delay_margin_s"] for c in y["gain_crossings_hz"])
    for eps in (-1e-6, 1e-6):
        ev = np.linalg.eigvals(delayed_closed_loop_matrix(dm, fb, [dt, dt + y["delay_margin_s"] * (1 + eps), dt]))
        top = ev[np.argmax(np.abs(ev))]
        assert abs(top.imag) < 1e-9 and top.real < 0 and (abs(top) < 1.0) == (eps < 0)
    assert [c["phase_stabilised"] for c in y["gain_crossings_hz"]] == [False, True]


def test_flexsat_margins_on_the_nyquist_case_exits_0(tmp_path, capsys):
    from flexsat.cli.main import main

    path = tmp_path / "s.toml"
    path.write_text('[spacecraft]\npanel_length = 0.5\n[model]\nmt = 2\nnt = 1\nmodes = 0\n[controller]\n'
                    'type = "lqr"\nrate_hz = 0.5\ndelay_steps = 1\nmodal_feedback = "kalman"\n')
    assert main(["margins", str(path)]) == 0
    err = capsys.readouterr().err
    assert "y axis: 0 dB crossings above the rigid crossover" in err and "(no mode matched)" in err
