"""Issue 37, the plant step: Krogstad's exponential RK4 keeps the exp-rk4 stepper's accuracy whatever the highest kept
mode, so the nonlinear slew runs at 48 to 200 modes on the compiled path (against DOP853; Noether in free motion)."""

from __future__ import annotations

import numpy as np
import pytest

from flexsat import (
    ControlLoop,
    InitialState,
    RunOptions,
    SimulationOptions,
    Slew,
    reduced_model,
    simulate,
    solve_global_modes,
)
from flexsat.dynamics import stepper
from flexsat.dynamics.stepper import H_ANGLE, remainder_frequency, substeps_for

from .conftest import ZeroTorque


def _peak_error(fast, ref, key) -> float:
    a, b = getattr(fast, key), getattr(ref, key)
    return float(np.abs(a - b).max() / np.abs(b).max())


def test_remainder_frequency_of_one_ringing_mode_is_that_mode_s(modes_11x7):
    """The fourth-power mean of one mode is its frequency, whatever its amplitude; none at rest."""
    model = reduced_model(modes_11x7, 12)
    for i in (0, 5, 11):
        eta = np.zeros(12)
        eta[i] = 0.01 * (i + 1)
        assert remainder_frequency(model, eta, np.zeros(12)) == pytest.approx(model.omega[i], rel=1e-12)
        assert remainder_frequency(model, np.zeros(12), eta) == pytest.approx(model.omega[i], rel=1e-12)
    assert remainder_frequency(model, np.zeros(12), np.zeros(12)) == 0.0


def test_a_slew_from_rest_takes_substeps_of_its_rate_not_of_the_highest_mode(modes_11x7):
    """At rest the substeps follow h rate <= H_ANGLE: 2 at 12 and at 48 modes (101 Hz) for the default slew's
    0.014 rad/s, where the bound-free rule (h omega_max <= H_OMEGA) takes 68 at 48 modes."""
    for n in (12, 48):
        model = reduced_model(modes_11x7, n)
        assert substeps_for(model, 0.1, rate=0.014, frequency=0.0) == 2
    assert substeps_for(model, 0.1) == 68
    assert substeps_for(model, 0.1, rate=1.0, frequency=0.0) == int(np.ceil(0.1 / H_ANGLE))


@pytest.mark.slow
def test_the_error_of_a_ringing_tumble_does_not_follow_the_highest_kept_mode(modes_11x7):
    """A free tumble at 0.11 rad/s with the first four modes ringing, 20 s, every interval at 4 substeps: the peak
    modal error against DOP853 at rtol 1e-12 is the same with 12 modes kept (11.9 Hz) and with 48 (101 Hz):
    measured 9.3e-6 and 9.4e-6 (the Lawson RK4 before: 1.1e-5 and, at 48 modes, 1.6e-4 even at 8 substeps 3.5e-5)."""
    from .test_stepper import _tumble

    errors = {}
    orig = stepper.substeps_for
    for n in (12, 48):
        ref = _tumble(modes_11x7, n, 20.0, integrator="DOP853", rtol=1e-12, atol=1e-14)
        stepper.substeps_for = lambda model, dt, rate=None, frequency=None, forcing=0.0: 4
        try:
            fast = _tumble(modes_11x7, n, 20.0, compile="always")
        finally:
            stepper.substeps_for = orig
        errors[n] = _peak_error(fast, ref, "modal")
    assert errors[12] < 2e-5 and errors[48] < 1.2 * errors[12], errors


def _slew(model, t_final=40.0, **sim):
    """The default LQR (on its Kalman filter) slewing 30 deg about y in 30 s, then 10 s at rest, 10 Hz."""
    from flexsat.controllers.lqr import LQR

    return simulate(model, LQR(), Slew(axis=(0.0, 1.0, 0.0), angle_deg=30.0, duration=30.0),
                    RunOptions(simulation=SimulationOptions(t_final=t_final, **sim),
                               loop=ControlLoop(rate_hz=10.0, torque_limit=1.0)))


def test_the_nonlinear_slew_at_48_modes_runs_exp_rk4_within_the_issue_s_tolerances(modes_11x7):
    """48 modes (101 Hz; refused before, 'too stiff for its 64 substeps'), on the compiled path: attitude within
    1e-6 (relative) and tip within 1e-5 of its peak against DOP853 at rtol 1e-10 (measured 1e-14 and 4e-11 at 1 to
    4 substeps; at 96 modes, 2 substeps: 6.4e-14 and 2.2e-9; at 200 modes, 496 Hz: 4.9e-15 and 8.5e-11)."""
    model = reduced_model(modes_11x7, 48)
    fast = _slew(model)
    ref = _slew(model, integrator="DOP853", rtol=1e-10, atol=1e-13)
    assert _peak_error(fast, ref, "attitude") < 1e-6 and _peak_error(fast, ref, "tip_points") < 1e-5


@pytest.mark.slow
def test_free_motion_at_200_modes_conserves_angular_momentum_1e10():
    """Noether at 200 modes (496 Hz, m_t = 20, n_t = 14): a free tumble at 0.11 rad/s with the first four modes
    ringing, 20 s on the compiled stepper, keeps the inertial angular momentum to 1e-10 of its size."""
    from flexsat import Spacecraft

    model = reduced_model(solve_global_modes(Spacecraft.table2(), 20, 14), 200, damping=0.0)
    init = InitialState(body_rate=(0.05, -0.08, 0.06), modal=tuple([0.02, -0.03, 0.01, 0.02] + [0.0] * 196))
    res = simulate(model, ZeroTorque(), None, RunOptions(simulation=SimulationOptions(t_final=20.0, compile="always"),
                                                          loop=ControlLoop(rate_hz=10.0), initial=init))
    h = res.angular_momentum_inertial
    assert np.abs(res.modal).max() > 0.01
    assert np.abs(h - h[0]).max() < 1e-10 * np.linalg.norm(h[0])
