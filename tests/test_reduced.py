"""The reduced model: eigenvalues, gains, truncation, modal identities (issue: reduced model)."""

import numpy as np
import pytest
import scipy.linalg

from flexsat import solve_global_modes
from flexsat.dynamics.equations import zoh_matrices
from flexsat.model.reduced import reduced_model
from flexsat.structure.modal_identities import modal_identities, select_by_inertia_fraction


@pytest.fixture(scope="module")
def modes_9x5(table2):
    return solve_global_modes(table2, 9, 5)


def test_linearised_model_has_six_rigid_modes_and_the_kept_ritz_frequencies(modes_11x7):
    model = reduced_model(modes_11x7, 12, damping=0.0)
    w2 = scipy.linalg.eigh(model.stiffness, model.mass, eigvals_only=True)
    assert np.all(np.abs(w2[:6]) < 1e-9)
    assert np.allclose(np.sqrt(w2[6:]), modes_11x7.omega[:12], rtol=1e-10)
    a, *_ = model.state_space_matrices()
    ev = np.linalg.eigvals(a)
    imag = np.sort(np.abs(ev.imag))[12::2]  # the 12 zero eigenvalues first, then conjugate pairs
    assert np.allclose(imag, modes_11x7.omega[:12], rtol=1e-7)


def test_modal_damping_ratio_is_recovered(modes_9x5):
    zeta = np.linspace(0.001, 0.05, 6)
    model = reduced_model(modes_9x5, 6, damping=zeta)
    a, *_ = model.state_space_matrices()
    ev = np.linalg.eigvals(a)
    ev = ev[ev.imag > 1e-6]
    ev = ev[np.argsort(np.abs(ev))]
    assert np.allclose(-ev.real / np.abs(ev), zeta, rtol=1e-8)


def test_low_frequency_torque_to_attitude_gain_is_rigid_inertia(table2, modes_11x7):
    """theta_i / T_i -> 1 / (I_i s^2) as s -> 0, with I_i the whole spacecraft's inertia."""
    sys = reduced_model(modes_11x7, 12).to_statespace()
    inertia = table2.total_inertia
    s = 1e-4j
    g = sys(s)
    for axis, name in enumerate("xyz"):
        out = sys.output_labels.index(f"theta_{name}")
        inp = sys.input_labels.index(f"T_{name}")
        assert (g[out, inp] * s**2).real == pytest.approx(1.0 / inertia[axis], rel=1e-6)


def test_statespace_named_signals_work_with_python_control(modes_9x5):
    import control

    sys = reduced_model(modes_9x5, 4).to_statespace()
    assert sys.ninputs == 6 and sys.noutputs == 18 + 4 and sys.nstates == 2 * (6 + 4)
    assert "theta_y" in sys.state_labels and "eta_4_dot" in sys.state_labels
    # a subsystem by signal name equals python-control's signals found by name
    sub = reduced_model(modes_9x5, 4).to_statespace(inputs=["T_y"], outputs=["theta_y", "tip_right"])
    assert sub.output_labels == ["theta_y", "tip_right"] and sub.input_labels == ["T_y"]
    rows, col = [sys.find_output("theta_y"), sys.find_output("tip_right")], sys.find_input("T_y")
    assert np.array_equal(sub.C, sys.C[rows]) and np.array_equal(sub.B, sys.B[:, [col]])
    k = control.tf(1, 1, inputs="e", outputs="T_y", name="gain")
    loop = control.interconnect([sys, k], inputs="e", outputs="theta_y", check_unused=False)
    assert loop.ninputs == 1 and loop.noutputs == 1


def _full_order_response(modes, torque_axis, pulse, dt, steps, tip_xy):
    """Independent full Ritz model (Eqs. 27-37 in coordinates X) under a torque pulse."""
    k, m = modes.matrices.full()
    n = k.shape[0]
    a = np.zeros((2 * n, 2 * n))
    a[:n, n:] = np.eye(n)
    a[n:, :n] = -np.linalg.solve(m, k)
    b = np.zeros((2 * n, 1))
    b[n:, 0] = np.linalg.solve(m, np.eye(n)[:, 3 + torque_axis])
    phi, gam = zoh_matrices(a, b, dt)
    basis = modes.basis
    px = basis.x.values(np.array([tip_xy[0]]), 0)[0][:, 0]
    py = basis.y.values(np.array([tip_xy[1]]), 0)[0][:, 0]
    tip_row = np.kron(px, py)
    x = np.zeros(2 * n)
    theta, tip = [], []
    for step in range(steps):
        theta.append(x[3 + torque_axis])
        tip.append(tip_row @ x[6 : 6 + basis.size])
        x = phi @ x + gam[:, 0] * pulse(step * dt)
    return np.array(theta), np.array(tip)


def _reduced_response(model, torque_axis, pulse, dt, steps):
    a, b, c, _ = model.state_space_matrices()
    phi, gam = zoh_matrices(a, b, dt)
    x = np.zeros(a.shape[0])
    out = []
    for step in range(steps):
        out.append(c @ x)
        x = phi @ x + gam[:, torque_axis] * pulse(step * dt)
    out = np.array(out)
    return out[:, torque_axis], out[:, 12]  # theta_axis, tip_right


def pulse(t):
    return 1.0 if t < 5.0 else 0.0


def test_all_modes_kept_equals_full_ritz_model(modes_9x5):
    model = reduced_model(modes_9x5, modes_9x5.omega.size, damping=0.0)
    th_r, tip_r = _reduced_response(model, 1, pulse, 0.05, 400)
    th_f, tip_f = _full_order_response(modes_9x5, 1, pulse, 0.05, 400, (8.0, 0.0))
    assert np.allclose(th_r, th_f, rtol=1e-8, atol=1e-12)
    assert np.allclose(tip_r, tip_f, rtol=1e-7, atol=1e-10)


def test_twelve_modes_agree_with_full_order_within_one_percent(modes_11x7):
    model = reduced_model(modes_11x7, 12, damping=0.0)
    th_r, tip_r = _reduced_response(model, 1, pulse, 0.05, 800)
    th_f, tip_f = _full_order_response(modes_11x7, 1, pulse, 0.05, 800, (8.0, 0.0))
    assert np.abs(th_r - th_f).max() < 0.01 * np.abs(th_f).max()
    assert np.abs(tip_r - tip_f).max() < 0.01 * np.abs(tip_f).max()


def test_hablani_modal_identity_completeness(modes_9x5):
    """Sum over all flexible modes of r_k r_k' = (M_rr - M_rA M_AA^-1 M_Ar)^-1 - M_rr^-1."""
    k, m = modes_9x5.matrices.full()
    mrr, mra, maa = m[:6, :6], m[:6, 6:], m[6:, 6:]
    lhs = modes_9x5.vectors[:6] @ modes_9x5.vectors[:6].T
    rhs = np.linalg.inv(mrr - mra @ np.linalg.solve(maa, mra.T)) - np.linalg.inv(mrr)
    assert np.allclose(lhs, rhs, atol=1e-12 * np.abs(rhs).max())


def test_modal_momentum_coefficients_are_minus_M_rr_times_rigid_amplitudes(modes_9x5):
    """Free-mode momentum conservation: delta_k = M_rA a_k = -M_rr r_k (Hablani)."""
    ident = modal_identities(modes_9x5)
    mrr = modes_9x5.matrices.rigid_mass
    r = modes_9x5.vectors[:6].T
    assert np.allclose(ident.momentum, -(r @ mrr)[:, 2], atol=1e-12)
    assert np.allclose(ident.angular_momentum, -(r @ mrr)[:, 3:5], atol=1e-10)


def test_inertia_fraction_criterion(modes_11x7):
    ident = modal_identities(modes_11x7)
    # completeness: all modes together capture exactly what the elastic coordinates can carry,
    # diag(M_rA M_AA^-1 M_Ar) of the panels' mass and inertia (and never more than all of it)
    _, m = modes_11x7.matrices.full()
    mra, maa = m[:6, 6:], m[6:, 6:]
    carried = np.diag(mra @ np.linalg.solve(maa, mra.T))[[2, 3, 4]]
    assert np.allclose(ident.cumulative_fraction[-1], carried / ident.panel_mass_and_inertia, rtol=1e-8)
    assert np.all(carried <= ident.panel_mass_and_inertia)
    assert ident.cumulative_fraction[-1, 2] > 0.99  # y inertia: AS(m,1) modes
    n = select_by_inertia_fraction(modes_11x7, 0.9)
    assert np.all(ident.cumulative_fraction[n - 1, 1:] >= 0.9)
    assert not np.all(ident.cumulative_fraction[n - 2, 1:] >= 0.9)
    assert reduced_model(modes_11x7, inertia_fraction=0.9).n_modes == n


@pytest.mark.parametrize("kwargs,needle", [
    ({"n_modes": -1}, "n_modes"), ({"n_modes": 10_000}, "n_modes"),
    ({"n_modes": 4, "damping": 1.5}, "damping"), ({"n_modes": 4, "damping": [0.1, 0.2]}, "damping"),
    ({"inertia_fraction": 1.2}, "inertia_fraction"), ({}, "n_modes"),
])
def test_bad_reduced_model_arguments(modes_9x5, kwargs, needle):
    with pytest.raises(ValueError, match=needle):
        reduced_model(modes_9x5, **kwargs)
