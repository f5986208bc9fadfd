"""Flight-like feedback: what a controller sees, the truth's modes matched by shape, and metrics
smooth across a mode crossing of the truth model (issue #22)."""

import tomllib
from pathlib import Path

import numpy as np
import pytest

from flexsat.app.run import run_scenario
from flexsat.app.scenario import scenario_from_dict
from flexsat.model import reduced

#: Truth densities 0.1 % apart across the AS(2,1)/AS(1,2) crossing (near 2999 kg/m^3 on this model).
DENSITIES = (2991.0, 2994.0, 2997.0, 3000.0, 3003.0, 3006.0)


#: The pre-retune default LQR's weights (issue 35; tests/data/issue35_default_before.toml), the design the
#: campaign that found the index-match jump ran on.
with open(Path(__file__).parent / "data" / "issue35_default_before.toml", "rb") as _f:
    BEFORE_WEIGHTS = {k: v for k, v in tomllib.load(_f)["controller"].items() if k.endswith("_weight")}


def _run(density: float, modal_feedback: str, weights: dict | None = None):
    scenario = scenario_from_dict({"spacecraft": {"density": density}, "model": {"modes": 8},
                                   "design": {"density": 2800.0},  # designed on the nominal panels
                                   "controller": {"type": "lqr", "modal_feedback": modal_feedback,
                                                  **(weights or {})},
                                   "simulation": {"method": "linear", "t_final": 100.0}})
    return run_scenario(scenario)


def _jumps(runs) -> float:
    values = np.array([[r.metrics.max_tracking_error_deg, r.metrics.residual_tip_amplitude_m] for r in runs])
    return float(np.max(np.abs(np.diff(values, axis=0)) / values[:-1]))


@pytest.mark.slow
@pytest.mark.parametrize("modal_feedback", ["kalman", "truth"])
def test_metrics_change_smoothly_across_the_as12_as21_crossing(modal_feedback):
    """The truth's AS(2,1) and AS(1,2) swap order between 2997 and 3000 kg/m^3; neighbouring draws
    0.1 % apart change tracking and residual vibration by less than 10 % (here < 2 %)."""
    runs = [_run(rho, modal_feedback) for rho in DENSITIES]
    labels = [r.model.mode_labels[3] for r in runs]
    assert labels[0] == "AS(2,1)" and labels[-1] == "AS(1,2)"  # the crossing is inside the range
    assert _jumps(runs) < 0.10


def test_index_matched_truth_feedback_would_jump(monkeypatch):
    """The defect the shape match removes: feeding the truth's modal coordinates back by index, the
    gain hits the wrong modes once the order swaps, and the tracking error jumps by more than 10 % between
    draws 0.1 % apart (here 85 %). The counter-example is the campaign's, found on the pre-retune default
    LQR, so it runs on issue 35's pre-retune weights (rate 1e5, modal rate 1e2). On the retuned default
    (rate 2e3, modal rate 1) the index-matched jump is 7.6 % (the shape-matched one 1.5 %): still there,
    but under the 10 % the smooth test allows, so it would not tell the defect from the smooth case."""
    def by_index(design, truth):
        n = design.n_modes
        return reduced.ModeMatch(np.arange(n), np.ones(n), np.eye(n, truth.n_modes), design.mode_labels)

    monkeypatch.setattr(reduced, "match_modes", by_index)
    runs = [_run(rho, "truth", BEFORE_WEIGHTS) for rho in (2997.0, 3000.0)]
    track = [r.metrics.max_tracking_error_deg for r in runs]
    assert abs(track[1] - track[0]) / track[0] > 0.10


def test_controllers_see_no_modal_state_unless_they_read_the_truth():
    """A flight computer measures no modal coordinates: the default LQR is shown NaN for them (a
    controller that read them would fail loudly), the full-state option the shape-matched truth."""
    from flexsat.controllers.lqr import LQR

    from flexsat.app.run import build_model
    from flexsat.model.maneuver import Slew
    from flexsat.sim.simulator import RunOptions, SimulationOptions, simulate

    seen = []

    class Spy(LQR):
        def __call__(self, t, meas, ref):
            seen.append(meas.modal.copy())
            return super().__call__(t, meas, ref)

    model = build_model(scenario_from_dict({"model": {"modes": 4}}))[1]
    slew = Slew.from_degrees([0, 1, 0], 5.0, 10.0)
    # the Python loop, where the spy sees what the controller is shown (a compiled loop cached by an earlier
    # run would not call it)
    simulate(model, Spy(), slew, RunOptions(simulation=SimulationOptions(t_final=1.0, method="linear",
                                                                         compile="never")))
    assert np.all(np.isnan(seen[-1]))
    seen.clear()
    res = simulate(model, Spy(modal_feedback="truth"), slew,
                   RunOptions(simulation=SimulationOptions(t_final=1.0, method="linear", compile="never")))
    assert np.allclose(seen[-1], res.modal[-1])


def test_truth_feedback_matches_modes_by_shape_across_the_index_swap():
    """Design and truth 7 % apart in density: every mode matched with MAC > 0.99, signs aligned;
    the crossed pair is matched across the index swap."""
    design = _run(2800.0, "truth").model
    truth = _run(3003.0, "truth").model
    match = reduced.match_modes(design, truth)
    assert match.mac.min() > 0.99 and not match.poor
    i = design.mode_labels.index("AS(2,1)")
    assert truth.mode_labels[match.index[i]] == "AS(2,1)" and match.index[i] != i


def test_truth_feedback_warns_below_mac_09_and_refuses_an_unmatched_mode():
    """A design left panel 1 % short: RL(5,1) matches the truth at MAC 0.86, a warning naming it;
    5 % short, a design mode matches nothing (MAC < 0.5): the run is refused, naming it."""
    from flexsat.app.run import build_model, modal_feedback_warnings

    def scenario(left):
        return scenario_from_dict({"model": {"modes": 8}, "design": {"panel_length_left": left},
                                   "controller": {"type": "lqr", "modal_feedback": "truth"},
                                   "simulation": {"method": "linear", "t_final": 0.5}})

    near = scenario(7.9)
    text = modal_feedback_warnings(near, build_model(near, design=True)[1], build_model(near)[1])
    assert len(text) == 1 and "RL(5,1) (MAC 0.86)" in text[0]
    assert any("RL(5,1)" in w for w in run_scenario(near).warnings)
    with pytest.raises(ValueError, match=r"match no mode of the truth model by shape"):
        run_scenario(scenario(7.6))
    kalman = scenario_from_dict({"model": {"modes": 8}, "design": {"panel_length_left": 7.6},
                                 "simulation": {"method": "linear", "t_final": 0.5}})
    assert run_scenario(kalman).metrics is not None  # the flight-like default needs no match


def test_the_accelerometer_model_is_the_zoh_step_backwards():
    """On the exact sampled model, T_tip (eta'_k - eta'_k-1) / dt = H x_k + D u_k-1 with
    H = T S (I - Phi^-1) / dt, D = T S Phi^-1 Gamma / dt (x_k-1 = Phi^-1 (x_k - Gamma u_k-1))."""
    from flexsat.controllers.design import design_model, measurement_matrices
    from flexsat.controllers.lqr import sensor_layout

    from flexsat.app.run import build_model

    model = build_model(scenario_from_dict({"model": {"modes": 4}}))[1]
    dm = design_model(model, 0.1)
    layout = sensor_layout(False, (0, 3))
    h, d = measurement_matrices(layout, dm)
    rng = np.random.default_rng(11)
    x = 1e-3 * rng.standard_normal(dm.n_states)
    n = dm.n_modes
    for _ in range(5):
        u = 0.1 * rng.standard_normal(3)
        x_next = dm.phi @ x + dm.gamma @ u
        truth = model.tip_matrix[[0, 3]] @ (x_next[6 + n :] - x[6 + n :]) / dm.dt
        y = h @ x_next + d @ u
        assert np.allclose(y[6:], truth, rtol=1e-8, atol=1e-12 * np.abs(truth).max())
        x = x_next


def test_tip_accelerometers_feed_the_kalman_filter():
    """[sensors] tip_accelerometers (no MEKF needed): the filter takes 6 + 2 measurements and the
    loop flies the slew; an unknown point name is refused, naming the key."""
    from flexsat.app.scenario import ScenarioError

    scenario = scenario_from_dict({"model": {"modes": 4}, "sensors": {"tip_accelerometers": ["tip_right", "tip_left"],
                                                                        "accelerometer_noise": 1e-4, "seed": 3},
                                   "simulation": {"method": "linear", "t_final": 100.0}})
    run = run_scenario(scenario)
    assert run.controller.design_summary()["estimator_measurements"] == 8
    assert run.metrics.final_pointing_error_deg < 0.01
    with pytest.raises(ScenarioError, match="tip_accelerometers"):
        scenario_from_dict({"sensors": {"tip_accelerometers": ["tip_top"]}})


def test_strain_is_minus_the_surface_height_times_the_span_curvature():
    """Kirchhoff: eps_x = -z_s d^2 w / dx^2, z_s = h_c / 2 + h_f; against a central difference of the
    deflection at mid-span, and the left gauge mirrors the right (S modes equal, AS opposite)."""
    from flexsat.app.run import build_model
    from flexsat.model.reduced import deflection_matrix, strain_matrix

    model = build_model(scenario_from_dict({"model": {"modes": 4}}))[1]
    craft = model.modes.spacecraft
    z_s = 0.5 * craft.honeycomb.core_height + craft.honeycomb.face_thickness
    length, h = craft.panel.length, 1e-3
    x = np.array([0.5 * length - h, 0.5 * length, 0.5 * length + h])
    w = deflection_matrix(model.modes, model.panel_coefficients, x, np.zeros(3), "right")
    curvature = (w[0] - 2 * w[1] + w[2]) / h**2
    strain = strain_matrix(model, (1, 3))  # mid_right, mid_left
    assert np.allclose(strain[0], -z_s * curvature, rtol=1e-5)
    sym = np.array([lab.startswith("S") for lab in model.mode_labels])
    assert np.allclose(strain[1][sym], strain[0][sym]) and np.allclose(strain[1][~sym], -strain[0][~sym])


def test_strain_gauges_feed_the_kalman_filter():
    scenario = scenario_from_dict({"model": {"modes": 4}, "sensors": {"strain_gauges": ["root_right", "root_left"],
                                                                        "seed": 3},
                                   "simulation": {"method": "linear", "t_final": 100.0}})
    run = run_scenario(scenario)
    assert run.controller.design_summary()["estimator_measurements"] == 8
    assert run.metrics.final_pointing_error_deg < 0.01
