"""Reliability round 4 (issue 34), dispersions and requirements: what is recorded is what flew; what
cannot take effect is refused (the scenario's INACTIVE table applied to dispersions too), and the
campaign's verification numbers are right at every confidence."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flexsat.app.campaign import Campaign, success_runs
from flexsat.app.dispersions import SECTIONS, Dispersions, draw_inertia_tensor, nominal_value
from flexsat.app.requirements import WINDOW_AFTER_END, Requirements
from flexsat.app.scenario import ScenarioError, inactive_rules, scenario_from_dict
from flexsat.cli.main import main

SMALL = {"model": {"mt": 7, "nt": 3, "modes": 4}, "maneuver": {"angle_deg": 10.0, "duration": 20.0},
         "simulation": {"t_final": 40.0, "method": "linear"}}
SMALL_TOML = """
[model]
mt = 7
nt = 3
modes = 4
[maneuver]
angle_deg = 10.0
duration = 20.0
[simulation]
t_final = 40.0
method = "linear"
"""


def _merge(*tables: dict) -> dict:
    out: dict = {}
    for t in tables:
        for section, value in t.items():
            out[section] = {**out.get(section, {}), **value} if isinstance(value, dict) else value
    return out


def _one_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


# --------------------------------------------------------------- 1. hub_inertia tensor + products


def test_an_inertia_tensor_and_a_products_of_inertia_dispersion_together_are_refused():
    """Both set the hub's products of inertia: the later one flew while runs.csv recorded both."""
    sc = scenario_from_dict(SMALL)
    table = {"spacecraft.hub_inertia": {"dist": "inertia_tensor", "std": 0.05, "misalignment_deg": 1.0},
             "spacecraft.hub_products_of_inertia": {"dist": "normal", "std": 1.0}}
    with pytest.raises(ValueError, match="hub_products_of_inertia") as info:
        Dispersions.from_table(table, sc)
    assert "inertia_tensor" in str(info.value) and "misalignment_deg" in str(info.value)
    with pytest.raises(ValueError, match="hub_products_of_inertia"):  # in either order
        Dispersions.from_table(dict(reversed(list(table.items()))), sc)


def test_per_axis_moments_and_products_dispersed_together_both_fly_as_recorded():
    """Not the tensor: the diagonal and the products are separate keys, each flown as drawn."""
    sc = scenario_from_dict(SMALL)
    d = Dispersions.from_table({"spacecraft.hub_inertia": {"dist": "normal", "std": 0.02, "relative": True},
                                "spacecraft.hub_products_of_inertia": {"dist": "normal", "std": 0.5}}, sc)
    sc = dataclasses.replace(sc, dispersions=d)
    camp = Campaign(sc, runs=3, seed=2)
    draws = camp.draw(1)
    hub = camp.scenario_for(1).spacecraft.hub
    assert hub.inertia == pytest.approx(draws["spacecraft.hub_inertia"])
    assert hub.products == pytest.approx(draws["spacecraft.hub_products_of_inertia"])


# --------------------------------------------------------------- 2. a tensor std that distorts itself


def test_an_inertia_tensor_std_whose_draws_are_mostly_redrawn_is_refused():
    """std = 5: ~93 % of the draws broke positivity or the triangle inequality and were drawn again,
    so the moments flown averaged ~5x nominal with no word."""
    sc = scenario_from_dict(SMALL)
    rng = np.random.default_rng(0)
    j = np.array([draw_inertia_tensor(rng, sc.spacecraft.hub.tensor, 5.0, 0.0)[1] for _ in range(300)])
    assert j.mean() > 3 * 100.0  # the distortion itself (no fix changes the sampler)
    with pytest.raises(ValueError, match=r"spacecraft\.hub_inertia") as info:
        Dispersions.from_table({"spacecraft.hub_inertia": {"dist": "inertia_tensor", "std": 5.0}}, sc)
    text = str(info.value)
    assert "std" in text and "drawn again" in text and "%" in text


def test_a_moderate_inertia_tensor_std_is_kept():
    sc = scenario_from_dict(SMALL)
    d = Dispersions.from_table({"spacecraft.hub_inertia": {"dist": "inertia_tensor", "std": 0.1}}, sc)
    assert d.keys == ("spacecraft.hub_inertia",)


def test_an_inertia_tensor_that_disperses_nothing_is_refused():
    """std = 0 and no misalignment_deg: every run flew the nominal tensor, recorded as dispersed."""
    sc = scenario_from_dict(SMALL)
    with pytest.raises(ValueError, match="nothing is dispersed"):
        Dispersions.from_table({"spacecraft.hub_inertia": {"dist": "inertia_tensor", "std": 0.0}}, sc)
    d = Dispersions.from_table({"spacecraft.hub_inertia": {"dist": "inertia_tensor", "std": 0.0,
                                                            "misalignment_deg": 1.0}}, sc)
    assert d.keys == ("spacecraft.hub_inertia",)


def test_a_nominal_tensor_at_the_triangle_limit_is_refused_at_any_std():
    """Principal moments (100, 100, 200) sit on j_max = j_a + j_b: half of every draw's neighbourhood
    is not physical, so even a small std truncates the distribution at the nominal."""
    sc = scenario_from_dict(_merge(SMALL, {"spacecraft": {"hub_inertia": [100.0, 100.0, 199.9]}}))
    with pytest.raises(ValueError, match="drawn again"):
        Dispersions.from_table({"spacecraft.hub_inertia": {"dist": "inertia_tensor", "std": 0.01}}, sc)


# --------------------------------------------------------------- 3. INACTIVE applied to dispersions

#: Scenarios in which each INACTIVE rule's reason holds (on top of SMALL).
CONDITIONS = (
    {},  # the defaults: exp-rk4, integral = false, measure_tip = false, sinusoid at 0 Hz, no wheels, truth
    {"simulation": {"method": "linear"}},
    {"controller": {"modal_feedback": "truth"}},
    {"controller": {"type": "pd"}},
    {"controller": {"integral": True, "measure_tip": True}, "simulation": {"method": "nonlinear"},
     "sensors": {"tip_accelerometers": ["tip_right"]}, "estimator": {"type": "mekf"},
     "actuators": {"type": "reaction_wheels"}},
)


def _sections(sc) -> dict:
    return {name: getattr(sc, name) for name in SECTIONS}


def _inactive_dispersible():
    """Every (condition, key) where an INACTIVE rule's reason holds and the key can be dispersed
    (its nominal value is a number, three of them, or the wheel axes)."""
    out = []
    for i, extra in enumerate(CONDITIONS):
        sc = scenario_from_dict(_merge(SMALL, extra))
        for section, keys, why in inactive_rules():
            if not why(_sections(sc)):
                continue
            for name in keys:
                key = f"{section}.{name}"
                try:
                    nominal_value(sc, key)
                except ValueError:
                    continue  # not a number: refused as such
                if (i, key) not in out:
                    out.append((i, key))
    return out


INACTIVE_DISPERSIBLE = _inactive_dispersible()


def test_the_walk_finds_the_dispersions_that_passed():
    """The nine the issue counted, among others (each of them passed before the fix)."""
    keys = {k for _, k in INACTIVE_DISPERSIBLE}
    assert {"simulation.rtol", "simulation.atol", "controller.integral_weight", "controller.tip_noise",
            "controller.attitude_noise", "controller.rate_noise", "controller.torque_noise",
            "disturbances.sinusoid_amplitude"} <= keys


def _spec(sc, key):
    nominal = nominal_value(sc, key)
    if key == "actuators.axes":
        return {"dist": "misalignment", "angle_deg": 0.5}
    if isinstance(nominal, tuple):
        return {"dist": "normal", "mean": [0.1, 0.1, 0.1], "std": 0.01}
    return {"dist": "uniform", "low": float(nominal) * 0.9 + 0.0, "high": float(nominal) * 1.1 + 1e-3}


@pytest.mark.parametrize("condition,key", INACTIVE_DISPERSIBLE, ids=[f"{c}-{k}" for c, k in INACTIVE_DISPERSIBLE])
def test_a_dispersion_of_a_key_that_cannot_take_effect_is_refused(condition, key):
    sc = scenario_from_dict(_merge(SMALL, CONDITIONS[condition]))
    with pytest.raises(ValueError, match="no effect") as info:
        Dispersions.from_table({key: _spec(sc, key)}, sc)
    assert key in str(info.value) and "None" not in str(info.value).split(":")[0]


def test_the_same_keys_take_effect_where_their_rule_does_not_hold():
    """integral_weight with integral = true, tip_noise with measure_tip, the tolerances with DOP853."""
    sc = scenario_from_dict(_merge(SMALL, {"controller": {"integral": True, "measure_tip": True},
                                           "simulation": {"method": "nonlinear", "integrator": "DOP853"}}))
    d = Dispersions.from_table({k: {"dist": "normal", "std": 0.1, "relative": True} for k in (
        "controller.integral_weight", "controller.tip_noise", "simulation.rtol")}, sc)
    assert len(d.keys) == 3


def test_a_dispersed_accelerometer_noise_read_by_the_kalman_filter_is_kept():
    """[sensors] keys of the modal sensors are read without an MEKF: not refused as '[sensors] has no effect'."""
    sc = scenario_from_dict(_merge(SMALL, {"sensors": {"tip_accelerometers": ["tip_right"]}}))
    d = Dispersions.from_table({"sensors.accelerometer_noise": {"dist": "normal", "std": 0.1, "relative": True}}, sc)
    assert d.keys == ("sensors.accelerometer_noise",)


def test_cli_campaign_refuses_an_inactive_dispersion_before_anything_starts(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text(SMALL_TOML + '[dispersions]\n"controller.integral_weight" = { dist = "normal", std = 1.0 }\n')
    assert main(["campaign", str(path), "--runs", "3", "--out", str(tmp_path / "c")]) == 2
    err = _one_line(capsys)
    assert "controller.integral_weight" in err and "integral = true" in err and not (tmp_path / "c").exists()


# --------------------------------------------------------------- 4. wheel bias, modal sensors


@pytest.mark.parametrize("extra,needle", [
    ({"actuators": {"wheel_speed_bias_rpm": 500.0}}, "[actuators] wheel_speed_bias_rpm"),
    ({"actuators": {"wheel_bias_time_constant_s": 30.0}}, "[actuators] wheel_bias_time_constant_s"),
    ({"actuators": {"type": "reaction_wheels",
                    "wheel_bias_time_constant_s": 30.0}, "simulation": {"method": "nonlinear"}},
     "wheel_speed_bias_rpm"),
    ({"sensors": {"tip_accelerometers": ["tip_right"]}, "controller": {"type": "pd"}}, "[sensors] tip_accelerometers"),
    ({"sensors": {"strain_gauges": ["root_right"]}, "controller": {"type": "shaped"}}, "[sensors] strain_gauges"),
    ({"sensors": {"tip_accelerometers": ["tip_right"]}, "controller": {"modal_feedback": "truth"}},
     "modal_feedback = 'kalman'"),
    ({"sensors": {"accelerometer_noise": 1e-3}}, "[sensors] accelerometer_noise"),
    ({"sensors": {"strain_noise": 1e-6}}, "[sensors] strain_noise"),
    ({"sensors": {"tip_accelerometers": ["tip_left"]}, "spacecraft": {"panels": "right"}}, "tip_left"),
    ({"sensors": {"strain_gauges": ["mid_right", "root_left"]}, "spacecraft": {"panels": "right"}}, "root_left"),
])
def test_hardware_keys_nothing_reads_are_refused(extra, needle):
    with pytest.raises(ScenarioError, match="has no effect") as info:
        scenario_from_dict(_merge(SMALL, extra))
    assert needle in str(info.value)


def test_modal_sensors_the_kalman_filter_reads_are_kept():
    sc = scenario_from_dict(_merge(SMALL, {"sensors": {"tip_accelerometers": ["tip_right", "tip_left"],
                                                       "accelerometer_noise": 1e-3, "strain_gauges": ["mid_left"],
                                                       "strain_noise": 1e-6}}))
    assert sc.sensors.accelerometer_points == (0, 3)
    sc = scenario_from_dict(_merge(SMALL, {"sensors": {"tip_accelerometers": ["tip_right"]},
                                           "spacecraft": {"panels": "right"}}))
    assert sc.sensors.tip_accelerometers == ("tip_right",)


def test_a_dispersed_wheel_bias_under_ideal_torque_is_refused():
    sc = scenario_from_dict(SMALL)
    with pytest.raises(ValueError, match="wheel"):
        Dispersions.from_table({"actuators.wheel_bias_time_constant_s": {"dist": "normal", "std": 1.0}}, sc)


# --------------------------------------------------------------- 5. zero nominal, no dispersions, non-numeric


@pytest.mark.parametrize("key,spec", [
    ("spacecraft.hub_products_of_inertia", {"dist": "normal", "std": 0.1, "relative": True}),
    ("disturbances.torque", {"dist": "uniform", "low": 0.5, "high": 1.5, "relative": True}),
    ("controller.delay_steps", {"dist": "normal", "std": 0.5, "relative": True}),
])
def test_a_relative_dispersion_of_a_zero_nominal_is_refused(key, spec):
    sc = scenario_from_dict(SMALL)
    with pytest.raises(ValueError, match=re_escape(key)) as info:
        Dispersions.from_table({key: spec}, sc)
    assert "relative" in str(info.value) and "0" in str(info.value)


def re_escape(text: str) -> str:
    import re

    return re.escape(text)


def test_a_relative_dispersion_of_a_vector_with_one_zero_axis_is_refused_naming_the_axis():
    sc = scenario_from_dict(_merge(SMALL, {"disturbances": {"torque": [1e-4, 0.0, 2e-4]}}))
    with pytest.raises(ValueError, match="disturbances.torque") as info:
        Dispersions.from_table({"disturbances.torque": {"dist": "normal", "std": 0.1, "relative": True}}, sc)
    assert "its y axis is 0" in str(info.value)


@pytest.mark.parametrize("key,needle", [
    ("simulation.integrator", "'exp-rk4'"),
    ("simulation.t_final", "not set"),
    ("output.window", "not set"),
    ("estimator.type", "'truth'"),
])
def test_a_non_numeric_dispersed_key_is_named_with_what_can_be_dispersed(key, needle):
    sc = scenario_from_dict({**SMALL, "simulation": {"method": "linear"}} if key == "simulation.t_final" else SMALL)
    with pytest.raises(ValueError) as info:
        Dispersions.from_table({key: {"dist": "normal", "std": 0.1}}, sc)
    text = str(info.value)
    assert text.startswith(f"{key} = {{'dist': 'normal'")  # the entry as given, not "= None"
    assert needle in text and "can be dispersed" in text


def test_an_unknown_dispersed_key_shows_the_entry_not_none():
    sc = scenario_from_dict(SMALL)
    with pytest.raises(ValueError) as info:
        Dispersions.from_table({"controller.torque_profile": {"dist": "normal", "std": 0.1}}, sc)
    assert "= None" not in str(info.value) and "controller.torque_profile" in str(info.value)


def test_cli_campaign_of_identical_runs_is_refused(tmp_path, capsys):
    """No [dispersions] and no sensor noise: N identical runs, whose verification would count one run N times."""
    path = tmp_path / "s.toml"
    path.write_text(SMALL_TOML)
    assert main(["campaign", str(path), "--runs", "4", "--out", str(tmp_path / "c")]) == 2
    err = _one_line(capsys)
    assert "[dispersions]" in err and "identical" in err and not (tmp_path / "c").exists()


def test_runs_without_dispersions_differ_by_their_noise_when_they_have_some():
    sc = scenario_from_dict(_merge(SMALL, {"estimator": {"type": "mekf"}}))
    camp = Campaign(sc, runs=3, seed=1)
    assert camp.varies and camp.scenario_for(0).sensors.seed != camp.scenario_for(1).sensors.seed
    assert not Campaign(scenario_from_dict(SMALL), runs=3, seed=1).varies


def test_modal_sensor_noise_differs_run_to_run_without_an_mekf():
    """The accelerometers' noise is seeded from [sensors] seed, which only MEKF runs got their own of."""
    sc = scenario_from_dict(_merge(SMALL, {"sensors": {"tip_accelerometers": ["tip_right"]}}))
    camp = Campaign(sc, runs=3, seed=1)
    assert camp.varies and camp.scenario_for(0).sensors.seed != camp.scenario_for(1).sensors.seed


# --------------------------------------------------------------- 6. requirements


WINDOWED = [{"name": "settled", "metric": "pointing_error_deg", "max": 0.5, "after_maneuver_s": 15.0}]


def test_a_requirement_window_past_t_final_from_the_command_line_warns_and_fails_it(tmp_path, capsys):
    """--t-final 30 moves the window (from 35 s) past the run's end: not silent any more, a warning naming the
    requirement, where its window starts and where the run ends, and the requirement failed with that reason."""
    path = tmp_path / "s.toml"
    path.write_text(SMALL_TOML + '[[requirements]]\nname = "settled"\nmetric = "pointing_error_deg"\nmax = 0.5\n'
                    'after_maneuver_s = 15.0\n')
    assert main(["simulate", str(path), "--t-final", "30", "--out", str(tmp_path / "o")]) == 0
    lines = [x for x in capsys.readouterr().err.splitlines() if "[[requirements]] settled" in x]
    assert len(lines) == 1 and lines[0].startswith("warning:") and "35 s" in lines[0] and "30 s" in lines[0]
    (judged,) = json.loads((tmp_path / "o" / "summary.json").read_text())["requirements"]
    assert judged["pass"] is False and judged["value"] is None and judged["reason"] == WINDOW_AFTER_END


def test_a_requirement_window_past_a_dispersed_runs_end_fails_that_requirement_naming_why():
    sc = scenario_from_dict({**SMALL, "requirements": WINDOWED})
    d = Dispersions.from_table({"maneuver.duration": {"dist": "uniform", "low": 26.0, "high": 30.0}}, sc)
    camp = Campaign(dataclasses.replace(sc, dispersions=d), runs=2, seed=0)
    row = camp.row(0)
    assert row["status"] == "ok" and row["req_settled"] is None and row["pass_settled"] == 0
    drawn = camp.scenario_for(0)
    assert drawn.maneuver.duration + 15.0 > drawn.t_final  # the draw moved the window past the run's end
    (warned,) = drawn.requirements.window_warnings(drawn)
    assert "settled" in warned and "40 s" in warned


def test_the_window_check_is_one_function():
    sc = scenario_from_dict({**SMALL, "requirements": WINDOWED})
    short = dataclasses.replace(sc, simulation=dataclasses.replace(sc.simulation, t_final=30.0))
    sc.requirements.check(sc)
    assert sc.requirements.window_warnings(sc) == []
    with pytest.raises(ValueError, match="settled") as info:
        short.requirements.check(short)
    (warned,) = short.requirements.window_warnings(short)
    assert str(info.value).split(": ", 1)[1] in warned  # the same text: one function, _window_problem


@pytest.mark.parametrize("metric", ["pointing_error_deg", "final_pointing_error_deg", "settling_time_s",
                                    "rms_pointing_error_deg", "max_tracking_error_deg"])
def test_pointing_requirements_on_a_run_with_no_target_are_refused(metric):
    """An open-loop torque profile without [maneuver]: nothing points, so these always failed."""
    data = {"model": SMALL["model"], "simulation": SMALL["simulation"],
            "controller": {"type": "open-loop", "torque_profile": [[0.0, 1.0, 0.0, 0.1, 0.0]]},
            "requirements": [{"name": "p", "metric": metric, "max": 1.0}]}
    with pytest.raises(ScenarioError, match="no target") as info:
        scenario_from_dict(data)
    assert metric in str(info.value)


def test_a_tip_requirement_on_a_run_with_no_target_is_kept():
    data = {"model": SMALL["model"], "simulation": SMALL["simulation"],
            "controller": {"type": "open-loop", "torque_profile": [[0.0, 1.0, 0.0, 0.1, 0.0]]},
            "requirements": [{"name": "tip", "metric": "tip_deflection_m", "max": 1.0}]}
    assert scenario_from_dict(data).requirements.names == ("tip",)


def test_pointing_requirements_on_an_open_loop_slew_are_kept():
    """The open-loop bang-bang slews to a target (the shipped scenario settles to 0.003 deg): it points."""
    sc = scenario_from_dict(_merge(SMALL, {"controller": {"type": "open-loop"}}) | {
        "requirements": [{"name": "p", "metric": "final_pointing_error_deg", "max": 1.0}]})
    assert isinstance(sc.requirements, Requirements) and len(sc.requirements) == 1


@pytest.mark.parametrize("confidence,reliability,expected", [
    (1e-300, 0.99, 1), (1e-12, 0.99, 1), (0.95, 0.99, 299), (0.75, 0.5, 2), (0.5, 0.5, 1), (0.9, 0.9, 22)])
def test_success_runs_at_any_confidence(confidence, reliability, expected):
    """The least n with R^n <= 1 - C: at least 1 for any C > 0 (R^0 = 1 > 1 - C); 1e-300 said 0."""
    assert success_runs(reliability, confidence) == expected


@settings(max_examples=300, deadline=None)
@given(st.floats(1e-300, 1 - 1e-9), st.floats(1e-6, 1 - 1e-9))
def test_success_runs_is_the_least_n_of_the_closed_form(confidence, reliability):
    n = success_runs(reliability, confidence)
    log_r, log_q = math.log(reliability), math.log1p(-confidence)
    assert n >= 1
    slack = 1e-12 * max(1.0, abs(n * log_r))
    assert n * log_r <= log_q + slack  # R^n <= 1 - C
    assert (n - 1) * log_r > log_q - slack  # and n - 1 runs do not suffice


def test_cli_campaign_warns_of_a_confidence_below_one_half(tmp_path, capsys, monkeypatch):
    import flexsat.cli.campaign as cc

    path = tmp_path / "s.toml"
    path.write_text(SMALL_TOML + '[dispersions]\n"maneuver.angle_deg" = { dist = "uniform", low = 8.0, high = 12.0 }\n')

    def stop(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(cc, "_stream", stop)
    assert main(["campaign", str(path), "--runs", "2", "--confidence", "1e-300", "--out", str(tmp_path / "c")]) == 130
    err = capsys.readouterr().err
    assert "warning: --confidence=1e-300" in err


# --------------------------------------------------------------- property: dispersion specs


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(key=st.sampled_from(["maneuver.angle_deg", "spacecraft.youngs_modulus", "model.damping", "model.modes",
                            "spacecraft.hub_inertia", "disturbances.torque", "controller.integral_weight",
                            "simulation.rtol", "spacecraft.hub_products_of_inertia", "controller.delay_steps"]),
       dist=st.sampled_from(["normal", "uniform", "inertia_tensor"]),
       a=st.floats(-3.0, 3.0), b=st.floats(1e-3, 10.0), relative=st.booleans(), seed=st.integers(0, 2**32 - 1))
def test_every_accepted_dispersion_flies_what_it_records(key, dist, a, b, relative, seed):
    """A spec is refused with a ValueError naming the key, or every draw applied flies as recorded:
    each dispersed scenario key of the run's scenario equals its runs.csv columns."""
    sc = scenario_from_dict(SMALL)
    spec = {"dist": dist}
    if dist == "normal":
        spec |= {"mean": a, "std": b, "relative": relative}
    elif dist == "uniform":
        spec |= {"low": a, "high": a + b, "relative": relative}
    else:
        spec |= {"std": b / 10}
    try:
        d = Dispersions.from_table({key: spec}, sc)
    except ValueError as exc:
        assert key in str(exc)
        return
    camp = Campaign(dataclasses.replace(sc, dispersions=d), runs=1, seed=seed % 1000)
    draws = camp.draw(0)
    flat = d.flat(draws)
    try:
        run = camp.scenario_for(0)
    except ValueError:
        return  # an invalid draw (e.g. a negative length): that run fails, recorded as failed
    if dist == "inertia_tensor":
        tensor = run.spacecraft.hub.tensor
        assert np.allclose(tensor, np.asarray(draws[key]))
        assert np.all(np.linalg.eigvalsh(tensor) > 0)
        return
    flown = nominal_value(run, key)
    recorded = [flat[c] for c in d.columns]
    assert np.allclose(np.atleast_1d(np.asarray(flown, dtype=float)), recorded)
