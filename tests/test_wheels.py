"""Per-wheel commands, the replaceable distribution and null-space momentum management (issue #22)."""

import dataclasses

import numpy as np
import pytest
from flexsat.controllers.lqr import LQR

from flexsat import Spacecraft, solve_global_modes
from flexsat.app.run import preflight_warnings
from flexsat.app.scenario import scenario_from_dict
from flexsat.hardware.actuators import RPM, Actuators, ReactionWheels, minimum_norm, null_space
from flexsat.model.interface import ControlOutput
from flexsat.model.maneuver import Slew
from flexsat.model.reduced import reduced_model
from flexsat.sim.simulator import ControlLoop, InitialState, RunOptions, SimulationOptions, simulate

from .conftest import ZeroTorque


@pytest.fixture(scope="module")
def rigid():
    return reduced_model(solve_global_modes(Spacecraft.table2(), 7, 3), 0)


def test_null_space_torque_has_no_hub_reaction_and_the_pyramid_bias_is_plus_minus():
    wheels = Actuators(type="reaction_wheels", wheel_speed_bias_rpm=1000.0).wheels
    n = null_space(wheels.axes)
    assert n.shape == (4, 1) and np.abs(wheels.axes @ n).max() < 1e-15
    assert np.allclose(wheels.bias_target / RPM, [1000.0, -1000.0, 1000.0, -1000.0])
    command = np.array([0.01, -0.03, 0.02])
    tau = wheels.distribute(command, np.zeros(4))
    assert np.allclose(-wheels.axes @ tau, command, atol=1e-15)  # the bias adds no hub torque
    assert not np.allclose(tau, minimum_norm(wheels, command, np.zeros(4)))  # but it is there


def test_bias_drives_the_wheels_to_the_bias_without_moving_the_body(rigid):
    """Frictionless wheels from rest, no feedback: the null-space torque spins them to +-1000 rpm
    (time constant 20 s, torque-limited at first) while the body stays at rest to 1e-9 deg."""
    act = Actuators(type="reaction_wheels", wheel_speed_bias_rpm=1000.0, wheel_bias_time_constant_s=20.0)
    res = simulate(rigid, ZeroTorque(), None,
                   RunOptions(simulation=SimulationOptions(t_final=200.0, integrator="DOP853"),
                              loop=ControlLoop(rate_hz=2.0), actuators=act))
    assert np.degrees(np.abs(res.attitude).max()) < 1e-9
    assert np.abs(res.body_rate).max() < 1e-12
    final = res.wheel_speed[-1] / RPM
    assert np.allclose(final, [1000.0, -1000.0, 1000.0, -1000.0], rtol=2e-3)
    assert np.abs(res.wheel_speed[0]).max() == 0.0


class NullSpin(ZeroTorque):
    """Commands its own motor torques: a constant null-space pattern (no hub torque)."""

    def __call__(self, t, measurement, reference):
        return ControlOutput(torque=np.zeros(3), wheel_torque=0.01 * np.array([1.0, -1.0, 1.0, -1.0]))


def test_a_controller_commands_the_wheels_directly(rigid):
    res = simulate(rigid, NullSpin(), None, RunOptions(simulation=SimulationOptions(t_final=10.0, integrator="DOP853"),
                                                       loop=ControlLoop(rate_hz=2.0),
                                                       actuators=Actuators(type="reaction_wheels")))
    assert np.allclose(res.wheel_torque[:-1], 0.01 * np.array([1.0, -1.0, 1.0, -1.0]))
    # rotor speed J Omega' = tau (the body does not turn): 0.01 / 0.05 * 10 s = 2 rad/s
    assert np.allclose(np.abs(res.wheel_speed[-1]), 2.0, rtol=1e-9)
    assert np.abs(res.attitude).max() < 1e-12
    with pytest.raises(ValueError, match="no reaction wheels"):
        simulate(rigid, NullSpin(), None, RunOptions(simulation=SimulationOptions(t_final=1.0, method="linear"),
                                                     loop=ControlLoop(rate_hz=2.0)))


def test_the_distribution_is_replaceable(rigid):
    """A distribution that loads the first three wheels only: the plant uses it."""
    def three_wheels(wheels, command, speed):
        tau = np.zeros(wheels.count)
        tau[:3] = -np.linalg.solve(wheels.axes[:, :3], command)
        return tau

    wheels = dataclasses.replace(ReactionWheels(), distribution=three_wheels)
    tau = wheels.distribute(np.array([0.0, 0.05, 0.0]), np.zeros(4))
    assert tau[3] == 0.0 and np.allclose(-wheels.axes @ tau, [0.0, 0.05, 0.0])


def _wheel_scenario(**actuators):
    return scenario_from_dict({"actuators": {"type": "reaction_wheels", "coulomb_friction": 2e-3, **actuators},
                               "model": {"mt": 7, "nt": 3, "modes": 2}})


def test_a_slew_through_zero_wheel_speed_with_coulomb_friction_is_a_warning():
    """From rest every wheel must pass zero to carry the 30 deg slew's momentum (I_y omega_max = 19.5 N m s,
    2276 rpm on the most loaded wheel); biased to 3000 rpm none does."""
    from flexsat.app.run import build_model

    scenario = _wheel_scenario()
    model = build_model(scenario)[1]
    warned = [w for w in preflight_warnings(scenario, model) if "through zero speed" in w]
    assert warned and "wheel_speed_bias_rpm" in warned[0]
    biased = _wheel_scenario(wheel_speed_bias_rpm=3000.0)
    assert not [w for w in preflight_warnings(biased, model) if "through zero speed" in w]


def test_bias_with_the_lqr_slew_keeps_the_wheels_off_zero(rigid):
    """A 2 deg slew (284 rpm on the most loaded wheel) on wheels biased to 1000 rpm (reached before):
    tracking as without the bias, and no wheel crosses zero."""
    act = Actuators(type="reaction_wheels", wheel_speed_bias_rpm=1000.0)
    start = InitialState(wheel_speed_rpm=(1000.0, -1000.0, 1000.0, -1000.0))
    slew = Slew.from_degrees([0, 1, 0], 2.0, 40.0)
    plain = simulate(rigid, LQR(), slew, RunOptions(simulation=SimulationOptions(t_final=50.0, integrator="DOP853"),
                                                    loop=ControlLoop(rate_hz=2.0), initial=start,
                                                    actuators=Actuators(type="reaction_wheels"))).metrics()
    res = simulate(rigid, LQR(), slew, RunOptions(simulation=SimulationOptions(t_final=50.0, integrator="DOP853"),
                                                  loop=ControlLoop(rate_hz=2.0), initial=start, actuators=act))
    assert res.metrics().max_tracking_error_deg < 1.5 * plain.max_tracking_error_deg + 1e-6
    assert np.all(np.sign(res.wheel_speed) == np.sign(res.wheel_speed[0]))
