"""Issue 36: the Observer's controller state by name (no literal offsets left), and the summary's margins and
robustness on the run plan's mode matching."""

import numpy as np
import pytest


@pytest.mark.parametrize("n_prior, d, integral, nf", [(0, 0, False, 0), (14, 0, True, 0), (14, 3, False, 2),
                                                      (0, 2, True, 4)])
def test_the_controller_state_layout_has_the_sizes_the_literals_had(n_prior, d, integral, nf):
    """[x_k^- (n_prior), v_k-1 .. v_k-1-d (3 each), z (3 with integral), x_f (nf)]: the offsets
    Observer.feedback wrote as npri + 3 j, npri + 3 (d + 1), nc - nf."""
    from flexsat.controllers.design import controller_state

    lay = controller_state(n_prior, d, integral, nf)
    assert lay.size == n_prior + 3 * (d + 1) + 3 * integral + nf
    assert lay["prior"] == slice(0, n_prior)
    for j in range(d + 1):
        assert lay[f"v_k-{j + 1}"] == slice(n_prior + 3 * j, n_prior + 3 * j + 3)
    assert lay["integral"] == slice(n_prior + 3 * (d + 1), n_prior + 3 * (d + 1) + 3 * integral)
    assert lay["filter"] == slice(lay.size - nf, lay.size)


@pytest.mark.parametrize("controller", [
    {"type": "lqr", "delay_steps": 2, "modal_feedback": "kalman", "integral": True},
    {"type": "lqr", "delay_steps": 3, "modal_feedback": "truth"},
    {"type": "mpc", "delay_steps": 1, "modal_feedback": "kalman",
     "filters": [{"type": "notch", "frequency_hz": 1.3, "width_hz": 0.4, "depth_db": 17.0}]},
])
def test_the_feedback_queue_is_the_history_block(controller):
    """Feedback.queue (start, slots) points at the layout's v_k-1 .. v_k-1-d, whose first slot's rows are c and d and
    each next slot the one before (what margins.controller_response reads)."""
    from flexsat.controllers.design import controller_state

    from flexsat.app.run import designed_controller
    from flexsat.app.scenario import scenario_from_dict

    ctl, _, _ = designed_controller(scenario_from_dict({"model": {"modes": 3}, "controller": controller}))
    fb, obs = ctl.feedback(), ctl.observer
    d = obs.delay
    nf = 0 if ctl.command_filter is None else ctl.command_filter.a.shape[0]
    lay = controller_state(obs.dm.n_states if obs.kf is not None else 0, d, controller.get("integral", False), nf)
    assert fb.a.shape == (lay.size, lay.size) and fb.queue == (lay["v_k-1"].start, d + 1)
    first = lay["v_k-1"]
    assert np.array_equal(fb.a[first], fb.c) and np.array_equal(fb.b[first], fb.d)
    for j in range(d):
        shift = np.zeros((3, lay.size))
        shift[:, lay[f"v_k-{j + 1}"]] = np.eye(3)
        assert np.array_equal(fb.a[lay[f"v_k-{j + 2}"]], shift)
