"""The cross-section rules live in one table (flexsat.sim.rules, issue 36): every rule, the effectors' own
inactive rules too, has a trigger here that makes exactly that rule refuse, with its text; the refusals keep
their texts, and the exp-rk4 substep refusals of a scenario name [simulation] (they said [controller])."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from flexsat.app.run import run_scenario
from flexsat.app.scenario import ScenarioError, inactive_rules, scenario_from_dict
from flexsat.hardware.actuators import Actuators
from flexsat.hardware.estimator import Estimator
from flexsat.hardware.sensors import Sensors
from flexsat.model.maneuver import Slew
from flexsat.sim import rules as rules_mod
from flexsat.sim.plants import InitialState
from flexsat.sim.rules import RULES, STAGES, rules
from flexsat.sim.simulator import RunOptions, SimulationOptions

LQR = {"type": "lqr"}


def _table(tmp_path) -> str:
    """A slew given as a table of attitudes (a CSV file), its path."""
    t = np.linspace(0.0, 40.0, 81)
    q, w, _ = Slew(axis=(0, 1, 0), angle_deg=20.0, duration=40.0).references(t)
    path = tmp_path / "ref.csv"
    np.savetxt(path, np.column_stack([t, q, w]), delimiter=",", header="t,qx,qy,qz,qw,wx,wy,wz", comments="")
    return str(path)


def _file(data):
    return lambda tmp_path: scenario_from_dict(data(tmp_path) if callable(data) else data, source="f.toml")


def _options(**sections):
    return lambda tmp_path: RunOptions(**sections)


def _run(data):
    return lambda tmp_path: run_scenario(scenario_from_dict(data, source="f.toml"))


MEKF = Estimator(type="mekf")
WHEELS = Actuators(type="reaction_wheels")

#: Rule name -> (what triggers it, the start of its refusal, a part of its reason).
TRIGGERS = {
    "reaction_wheels: 0": (_file({"actuators": {"max_torque": 0.1}}), "f.toml: [actuators] max_torque = 0.1: has no "
                           "effect: type = 'torque' applies the command to the hub", "(or remove max_torque)"),
    "reaction_wheels: 1": (_file({"actuators": {"type": "reaction_wheels", "wheel_bias_time_constant_s": 10.0}}),
                           "f.toml: [actuators] wheel_bias_time_constant_s = 10.0: has no effect:",
                           "no wheel_speed_bias_rpm"),
    "sinusoidal_torque: 0": (_file({"disturbances": {"sinusoid_amplitude": [0.1, 0.0, 0.0]}}),
                             "f.toml: [disturbances] sinusoid_amplitude = [0.1, 0.0, 0.0]: has no effect:",
                             "A sin(0) is no torque"),
    "sinusoidal_torque: 1": (_file({"disturbances": {"sinusoid_frequency_hz": 0.1}}),
                             "f.toml: [disturbances] sinusoid_frequency_hz = 0.1: has no effect:",
                             "sinusoid_amplitude is zero"),
    "the bias prior needs an MEKF": (_file({"estimator": {"initial_bias_sigma_deg_per_h": 1.0}}),
                                     "f.toml: [estimator] initial_bias_sigma_deg_per_h = 1.0: has no effect:",
                                     "type = 'truth' runs no filter"),
    "the star tracker and gyro need an MEKF": (_file({"sensors": {"star_tracker_noise_deg": 0.123}}),
                                               "f.toml: [sensors] star_tracker_noise_deg = 0.123: has no effect:",
                                               "only an MEKF reads the star tracker"),
    "the modal sensors need a Kalman filter": (_file({"controller": {"type": "pd"},
                                                      "sensors": {"tip_accelerometers": ["tip_right"]}}),
                                               "f.toml: [sensors] tip_accelerometers = ['tip_right']: has no effect:",
                                               "type = 'pd' reads no tip accelerometer"),
    "accelerometer noise needs accelerometers": (_file({"controller": LQR, "sensors": {"accelerometer_noise": 0.01}}),
                                                 "f.toml: [sensors] accelerometer_noise = 0.01: has no effect:",
                                                 "there are no tip_accelerometers"),
    "strain noise needs strain gauges": (_file({"controller": LQR, "sensors": {"strain_noise": 1e-6}}),
                                         "f.toml: [sensors] strain_noise = 1e-06: has no effect:",
                                         "there are no strain_gauges"),
    "tip accelerometers on a flown panel": (_file({"spacecraft": {"panels": "right"}, "controller": LQR,
                                                   "sensors": {"tip_accelerometers": ["tip_left"]}}),
                                            "f.toml: [sensors] tip_accelerometers = ['tip_left']: has no effect:",
                                            "tip_left on the left panel"),
    "strain gauges on a flown panel": (_file({"spacecraft": {"panels": "right"}, "controller": LQR,
                                              "sensors": {"strain_gauges": ["root_left"]}}),
                                       "f.toml: [sensors] strain_gauges = ['root_left']: has no effect:",
                                       "root_left on the left panel"),
    "the linear method has no integrator": (_file({"simulation": {"method": "linear", "integrator": "DOP853"}}),
                                            "f.toml: [simulation] integrator = 'DOP853': has no effect:",
                                            "method = 'linear' integrates the linear model exactly"),
    "exp-rk4 has no tolerances": (_file({"simulation": {"rtol": 1e-6}}),
                                  "f.toml: [simulation] rtol = 1e-06: has no effect:", "has a fixed step"),
    "only exp-rk4 is compiled": (_file({"simulation": {"integrator": "DOP853", "compile": "always"}}),
                                 "f.toml: [simulation] compile = 'always': has no effect:",
                                 "only integrator = 'exp-rk4' is compiled"),
    "the integral weight needs an integral state": (_file({"controller": {"type": "lqr", "integral_weight": 1.0}}),
                                                    "f.toml: [controller] integral_weight = 1.0: has no effect:",
                                                    "integral = false has no integral state"),
    "the Kalman filter's keys need it on": (_file({"controller": {"type": "lqr", "modal_feedback": "truth",
                                                                  "rate_noise": 1e-5}}),
                                            "f.toml: [controller] rate_noise = 1e-05: has no effect:",
                                            "the controller's Kalman filter is off"),
    "tip noise needs a measured tip": (_file({"controller": {"type": "lqr", "measure_tip": False, "tip_noise": 1e-4}}),
                                       "f.toml: [controller] tip_noise = 0.0001: has no effect:",
                                       "measure_tip = false measures no tip"),
    "filter_on needs filters": (_file({"controller": {"filter_on": "feedback"}}),
                                "f.toml: [controller] filter_on = 'feedback': has no effect:",
                                "there are no filters to place"),
    "delay compensation needs a delay": (_file({"controller": {"type": "lqr", "delay_compensation": False}}),
                                         "f.toml: [controller] delay_compensation = False: has no effect:",
                                         "delay_steps = 0: there is no delay to compensate"),
    "an open loop needs a slew or a torque profile": (_file({"controller": {"type": "open-loop"},
                                                             "maneuver": {"angle_deg": 0.0}}),
                                                      "f.toml: [maneuver] angle_deg = 0 with an open-loop controller "
                                                      "and no [controller] torque_profile:", "a non-zero angle"),
    "a torque profile alone needs t_final": (_file({"controller": {"type": "open-loop",
                                                                   "torque_profile": [[0, 5, 0, 1, 0]]}}),
                                             "f.toml: [simulation] t_final: give the run length (s);",
                                             "no slew duration to default it from"),
    "a previewing controller needs an eigenaxis slew": (
        _file(lambda tmp_path: {"controller": {"type": "mpc"},
                                "maneuver": {"profile": "table", "table": _table(tmp_path)}}),
        "f.toml: [maneuver] profile = 'table' with [controller] type = 'mpc': the mpc controller previews",
        "an eigenaxis profile"),
    "one initial wheel speed per wheel": (_options(initial=InitialState(wheel_speed_rpm=(100.0,))),
                                          "[initial] wheel_speed_rpm = [100.0]: need 0 values, one per [actuators] "
                                          "wheel", "(there are none: type = 'torque')"),
    "initial wheel speeds within the wheels' limit": (_options(actuators=WHEELS,
                                                               initial=InitialState(wheel_speed_rpm=(1e5,) * 4)),
                                                      "[initial] wheel_speed_rpm = [100000.0, 100000.0, 100000.0, "
                                                      "100000.0]: beyond the [actuators] max_speed_rpm", "rpm)"),
    "reaction wheels need the nonlinear plant": (_options(actuators=WHEELS,
                                                          simulation=SimulationOptions(method="linear")),
                                                 "[actuators] type = 'reaction_wheels': reaction wheels need "
                                                 "[simulation] method = 'nonlinear'", "no wheel states"),
    "turning arrays need the nonlinear plant": (_options(actuators=Actuators(array_drive_rate_deg_s=0.1),
                                                         simulation=SimulationOptions(method="linear")),
                                                "[actuators] array_drive_rate_deg_s = 0.1: turning arrays need "
                                                "[simulation] method = 'nonlinear'", "frozen at one drive angle"),
    "the commands in flight within the delay queue": (_options(actuators=Actuators(transport_delay_s=20.0)),
                                                      "[actuators] transport_delay_s = 20: 200 control intervals at "
                                                      "the [controller] rate_hz (10 Hz)", "at most 100 intervals"),
    "sensors need a reader": (_options(sensors=Sensors(star_tracker_noise_deg=0.123)),
                              "[sensors] star_tracker_noise_deg = 0.123: has no effect: only an MEKF reads the star "
                              "tracker", "(or leave [sensors] out)"),
    "the star tracker reports every whole number of control intervals": (
        _options(estimator=MEKF, sensors=Sensors(star_tracker_rate_hz=3.0)),
        "[sensors] star_tracker_rate_hz = 3:", "[controller] rate_hz"),
    "the star tracker's first attitude within the run": (
        _options(estimator=MEKF, sensors=Sensors(star_tracker_rate_hz=0.1),
                 simulation=SimulationOptions(t_final=5.0)),
        "[sensors] star_tracker_rate_hz = 0.1: its first attitude (delay 0 s) arrives at t = 10 s", "gyro alone"),
    "exp-rk4's substeps for the model": (_run({"controller": {"rate_hz": 0.05}, "simulation": {"t_final": 100.0},
                                               "actuators": {"array_drive_rate_deg_s": 0.01}}),
                                         "f.toml: [simulation] integrator = 'exp-rk4': the model is too stiff for "
                                         "its 64 substeps per interval", "fewer modes"),
    "an explicit integrator on a stiff model": (_run({"controller": {"rate_hz": 0.1},
                                                      "simulation": {"integrator": "DOP853", "t_final": 2e6}}),
                                                "f.toml: [simulation] integrator = 'DOP853': the model is stiff for "
                                                "an explicit integrator", "or fewer modes"),
    "an explicit integrator on a long run": (_run({"model": {"mt": 4, "nt": 2, "modes": 0},
                                                   "simulation": {"integrator": "DOP853", "t_final": 3e5}}),
                                             "f.toml: [simulation] integrator = 'DOP853': the run's 3000000 control "
                                             "intervals take about 1.4 h", "a rigid model, not stiff"),
    "exp-rk4's substeps for the run's rates": (_run({"controller": {"rate_hz": 2.0},
                                                     "initial": {"body_rate": [1, 0, 0]},
                                                     "simulation": {"t_final": 4.0}}),
                                               "f.toml: [simulation] integrator = 'exp-rk4': the run can reach 1.01 "
                                               "rad/s", "needs 128 substeps per interval, more than its 64"),
    "reaction_wheels: 2": (_file({"actuators": {"type": "reaction_wheels", "wheel_positions_m": [[0, 0, 0]] * 4}}),
                           "f.toml: [actuators] wheel_positions_m = [[0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0]]: has "
                           "no effect:", "no static_imbalance_kg_m"),
    "exp-rk4's substeps for the wheels' imbalance": (
        _run({"actuators": {"type": "reaction_wheels", "dynamic_imbalance_kg_m2": [1e-6, 0, 0, 0]},
              "simulation": {"t_final": 1.0}}),
        "f.toml: [simulation] integrator = 'exp-rk4': the wheels' imbalance forces the hub at up to 100 Hz",
        "needs 126 substeps per interval, more than its 64"),
}


def test_every_rule_is_named_once_and_has_a_trigger():
    """The table and the effectors' rules, each named once, each with a trigger below (a new rule needs one)."""
    every = [r.name for stage in STAGES for r in rules(stage)]
    assert len(every) == len(set(every)) and {r.stage for r in RULES} == set(STAGES)
    assert sorted(TRIGGERS) == sorted(every)


@pytest.mark.parametrize("name", sorted(TRIGGERS))
def test_each_rule_refuses_its_trigger_with_its_text(name, tmp_path, monkeypatch):
    """The trigger is refused with the rule's text, and by that rule: marking the rule's text shows it in the
    refusal (the other rules unmarked)."""
    trigger, start, reason = TRIGGERS[name]
    with pytest.raises(ValueError) as err:
        trigger(tmp_path)
    text = str(err.value)
    assert text.startswith(start) and reason in text, text
    if text.startswith("f.toml"):
        assert isinstance(err.value, ScenarioError)
    else:
        keys = {r.name: r.keys for stage in STAGES for r in rules(stage)}
        assert getattr(err.value, "key", None) in keys[name]
    real = rules_mod.rules

    def marked(stage):
        return tuple(dataclasses.replace(r, text="MARK " + r.text) if r.name == name else r for r in real(stage))

    monkeypatch.setattr(rules_mod, "rules", marked)
    with pytest.raises(ValueError, match="MARK "):
        trigger(tmp_path)


def test_inactive_rules_unpack_as_before():
    """``inactive_rules()`` (the scenario's public name) still gives ``section, keys, why`` per rule."""
    for section, keys, why in inactive_rules():
        assert isinstance(section, str) and keys and callable(why)


def test_the_exp_rk4_substep_refusals_name_the_simulation_section():
    """A scenario's exp-rk4 refusals are ParameterErrors naming integrator: '[simulation] integrator = ...' (they
    were plain ValueErrors, put under [controller])."""
    for name in ("exp-rk4's substeps for the model", "exp-rk4's substeps for the run's rates",
                 "exp-rk4's substeps for the wheels' imbalance"):
        with pytest.raises(ScenarioError, match=r"^f\.toml: \[simulation\] integrator = 'exp-rk4': "):
            TRIGGERS[name][0](None)
