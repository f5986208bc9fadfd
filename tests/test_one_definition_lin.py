"""Issue 36, "the linear plant is Equations linearised": its A, B are the Jacobians of the equations' right-hand
side at rest (no second state space), its disturbances are effectors evaluated as on the nonlinear plant (a
sinusoid's phase a state of the linear part, a time-varying torque at each stage's time and state), not a torque
held at the control instant; the held-torque path (``holds_disturbance``, ``_with_disturbance``,
``Hardware.held_torque``) is gone."""

import numpy as np
import pytest

from flexsat import ControlLoop, RunOptions, SimulationOptions, Spacecraft, reduced_model, simulate, solve_global_modes
from flexsat.app.controller_types import CONTROLLERS
from flexsat.common.rotations import quat_from_rotvec
from flexsat.dynamics.equations import Equations, Forces, zoh_matrices
from flexsat.hardware.disturbances import ConstantTorque, Disturbances, GravityGradient, SinusoidalTorque
from flexsat.sim.plants import InitialState, LinearPlant


@pytest.fixture(scope="module")
def model3():
    return reduced_model(solve_global_modes(Spacecraft.table2(), 7, 3), 3)


def _jacobians_at_rest(eq):
    """A, B, c of the equations' f (y, u, t, q) by casadi's jacobian at y = 0, u = 0, t = 0, R = I, written here."""
    import casadi as ca

    f = eq.function(ca, "f")
    y, u = ca.SX.sym("y", eq.n_states), ca.SX.sym("u", eq.n_inputs)
    data = [ca.DM(np.atleast_2d(d)) if np.ndim(d) else ca.DM(d) for d in eq.data]
    out = f(y, u, 0.0, ca.DM([0.0, 0.0, 0.0, 1.0]), *data)
    rest = {"y": np.zeros(eq.n_states), "u": np.zeros(eq.n_inputs)}
    jac = ca.Function("j", [y, u], [ca.jacobian(out, y), ca.jacobian(out, u), out])
    a, b, c = (np.array(m) for m in jac(rest["y"], rest["u"]))
    return a, b, c.ravel()


@pytest.mark.parametrize("effectors", [[], [ConstantTorque((0.01, -0.02, 0.03))],
                                       [SinusoidalTorque((0.0, 0.5, 0.1), 10.0)]], ids=["free", "constant", "sinusoid"])
def test_the_linear_plants_matrices_are_the_equations_jacobians_at_rest(model3, effectors):
    """Phi, Gamma of the linear plant are the ZOH of [A, B, c], A, B, c casadi's Jacobians of Equations' f at rest
    (1e-12), and without effectors A, B are the reduced model's state space (Sect. 2.1) to 1e-12."""
    plant = LinearPlant(model3, 0.1, effectors=effectors)
    a, b, c = _jacobians_at_rest(Equations(model3, effectors))
    phi, gamma = zoh_matrices(a, np.column_stack([b, c]), 0.1)
    assert np.abs(plant.phi - phi).max() <= 1e-12 * np.abs(phi).max()
    assert np.abs(plant.gamma - gamma).max() <= 1e-12 * np.abs(gamma).max()
    if not effectors:
        a_ref, b_ref, _, _ = model3.state_space_matrices()
        assert np.abs(a - a_ref).max() <= 1e-12 * np.abs(a_ref).max() and np.abs(b - b_ref).max() <= 1e-12 * \
            np.abs(b_ref).max()


def _runs(model, disturbances, t_final=8.0):
    """A small slew back from 0.5 deg on the Python and compiled linear loops and the nonlinear plant."""
    initial, out = InitialState(attitude_deg=(0.0, 0.5, 0.0)), {}
    for method, compile in (("linear", "never"), ("linear", "always"), ("nonlinear", "auto")):
        opts = RunOptions(simulation=SimulationOptions(t_final=t_final, method=method, compile=compile),
                          loop=ControlLoop(rate_hz=10.0), initial=initial, disturbances=disturbances)
        out[method, compile] = simulate(model, CONTROLLERS["pd"](), None, opts)
    return out


def test_a_sinusoid_at_the_loop_rate_acts_on_the_linear_plant_as_on_the_nonlinear_one(model3):
    """0.5 N m at 10 Hz on a 10 Hz loop: held at the control instants it was sampled at its zeros and vanished on
    the linear plant (and was refused, "it would alias"); its phase is now a state of the linear part, so the small
    slew's rates and modal motion follow the nonlinear plant's (Python and compiled linear loops alike)."""
    dist = Disturbances(sinusoid_amplitude=(0.0, 0.5, 0.0), sinusoid_frequency_hz=10.0)
    runs, quiet = _runs(model3, dist), _runs(model3, Disturbances())
    assert runs["linear", "always"].loop == "compiled"
    nonlinear = "nonlinear", "auto"
    for signal in ("modal", "body_rate"):
        ref = getattr(runs[nonlinear], signal) - getattr(quiet[nonlinear], signal)  # the sinusoid's response
        assert np.abs(ref).max() > 0.02 * np.abs(getattr(quiet[nonlinear], signal)).max(), signal
        for key in (("linear", "never"), ("linear", "always")):
            response = getattr(runs[key], signal) - getattr(quiet[key], signal)
            assert np.abs(response - ref).max() <= 0.02 * np.abs(ref).max(), (signal, key)


def test_a_time_varying_torque_is_evaluated_at_the_current_time_and_state(model3):
    """The gravity gradient on the linear plant (tumbling at 0.02 rad/s) against y' = A y + B u + c + B_T T_gg(t,
    y) integrated by DOP853 at 1e-12 with the torque at every instant: Lawson's RK4 within 1e-9 of the motion's
    peak, where the torque held at the control instant is off by more than 1e-6 (the old plant's hold)."""
    from scipy.integrate import solve_ivp

    gg = GravityGradient(Disturbances(orbit_altitude_km=400.0).orbit_rate,
                         np.array([[900.0, 15.0, 0.0], [15.0, 700.0, -8.0], [0.0, -8.0, 1600.0]]))
    dt, steps = 0.1, 200
    plant = LinearPlant(model3, dt, effectors=[gg])
    plant.reset(InitialState(attitude_deg=(5.0, -3.0, 2.0), body_rate=(0.01, 0.02, -0.015)))
    y0 = plant.z.copy()
    for _ in range(steps):
        plant.step(np.zeros(6))
    lay, forces = plant.layout, Forces([gg], model3.n_modes)
    a, b, c = Equations(model3).linear_part()

    def torque(t, y):
        return forces(t, quat_from_rotvec(y[lay.attitude]))[1]

    def rhs(t, y):
        return a @ y + c + b[:, :3] @ torque(t, y)

    exact = solve_ivp(rhs, (0.0, steps * dt), y0, method="DOP853", rtol=1e-12, atol=1e-15).y[:, -1]
    held = y0.copy()
    phi, gamma = zoh_matrices(a, b[:, :3], dt)
    for k in range(steps):
        held = phi @ held + gamma @ torque(k * dt, held)
    scale = np.abs(exact[lay.body_rate]).max()
    assert np.abs(plant.z[lay.body_rate] - exact[lay.body_rate]).max() <= 1e-9 * scale
    assert np.abs(held[lay.body_rate] - exact[lay.body_rate]).max() > 1e-6 * scale


def test_the_held_torque_path_is_gone():
    from flexsat.hardware.suite import Hardware
    from flexsat.sim import plants
    from flexsat.sim.plants import NonlinearPlant

    assert not hasattr(plants, "_with_disturbance") and not hasattr(Hardware, "held_torque")
    assert not any(hasattr(cls, "holds_disturbance") for cls in (LinearPlant, NonlinearPlant))
