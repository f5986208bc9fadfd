"""Issue 36, "a controller is written once": each controller's law is one function on an array namespace
(controllers/laws.py, on flexsat.hardware.arrays' NUMPY or casadi_arrays), called by the controller's numpy
``__call__`` (the Python loop) and by its compiled stage's ``symbolic`` (the compiled loop): no second copy of the
formula in either, and the law on numpy equals the law on casadi evaluated numerically."""

from __future__ import annotations

import ast
import inspect
import textwrap

import casadi as ca
import numpy as np
import pytest
from flexsat.controllers import laws, stages
from flexsat.controllers.pd import RigidPD

from flexsat.hardware.arrays import NUMPY, casadi_arrays


def _calls(function) -> set[str]:
    """The names a function calls (``f(..)`` and ``x.f(..)``)."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(function)))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            f = node.func
            out.add(f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else "")
    return out


def _products(function) -> int:
    """The matrix products a function writes itself (``a @ b``, ``mtimes``, ``dense_product``)."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(function)))
    matmul = sum(isinstance(n, ast.BinOp) and isinstance(n.op, ast.MatMult) for n in ast.walk(tree))
    return matmul + len(_calls(function) & {"mtimes", "dense_product", "dense"})


def _on_casadi(law, *arrays):
    """``law`` built on casadi symbols of the shapes of ``arrays`` and evaluated at them (casadi's numbers)."""
    symbols = [ca.SX.sym(f"a{i}", *(a.shape if a.ndim == 2 else (a.size, 1))) for i, a in enumerate(arrays)]
    out = law(casadi_arrays(ca), *symbols)
    outs = list(out) if isinstance(out, tuple) else [out]
    f = ca.Function("law", symbols, outs)
    return [np.asarray(v).ravel() for v in f(*arrays)] if len(outs) > 1 else np.asarray(f(*arrays)).ravel()


def test_the_pd_law_is_one_function_called_by_the_python_call_and_the_compiled_stage():
    assert "pd_feedback" in _calls(RigidPD.__call__)
    assert "pd_feedback" in _calls(stages.PDStage.symbolic)
    # neither writes a product of its own: the gains act only inside the law
    assert _products(RigidPD.__call__) == 0
    assert _products(stages.PDStage.symbolic) == 0


@pytest.mark.parametrize("seed", range(5))
def test_the_pd_law_on_numpy_equals_the_law_on_casadi(seed):
    rng = np.random.default_rng(seed)
    kp, kd = rng.normal(size=(3, 3)) * 100, rng.normal(size=(3, 3)) * 300
    e, de = rng.normal(size=3) * 0.1, rng.normal(size=3) * 0.01
    np.testing.assert_allclose(laws.pd_feedback(NUMPY, kp, kd, e, de), _on_casadi(laws.pd_feedback, kp, kd, e, de),
                               rtol=1e-15, atol=1e-15 * np.abs(kp).max())
    # and it is the PD's law: -(I wn^2 e + I 2 zeta wn (omega - omega_ref))
    inertia, wn, z = np.diag([3e3, 4e3, 5e3]), 0.2, 0.7
    np.testing.assert_allclose(laws.pd_feedback(NUMPY, inertia * wn**2, inertia * (2 * z * wn), e, de),
                               -inertia @ (wn**2 * e + 2 * z * wn * de), rtol=1e-14)


def test_the_lqr_and_its_observer_are_one_set_of_functions_called_by_the_python_call_and_the_compiled_stage():
    from flexsat.controllers.design import Observer
    from flexsat.controllers.lqr import LQR
    from flexsat.controllers.mpc import MPC

    # the Kalman update and the Smith predictor: the Observer's numpy methods and the stage's estimate
    assert "kalman_update" in _calls(Observer.estimate) and "kalman_update" in _calls(stages.LQRStage._estimate)
    assert "predicted" in _calls(Observer.ahead) and "predicted" in _calls(stages.LQRStage._estimate)
    assert _products(Observer.estimate) == _products(Observer.ahead) == 0
    assert not _calls(stages.LQRStage._estimate) & {"dense_product", "dense"}  # the observer's products: the laws'
    # the feedback, the integral and what the observer records of the command
    for name in ("lqr_feedback", "integral_step", "issued"):
        assert name in _calls(LQR.__call__), name
    assert {"lqr_feedback", "integral_step"} <= _calls(stages.LQRStage.symbolic)
    assert "issued" in _calls(stages.LQRStage._issue) and "issued" in _calls(MPC.__call__)
    assert _products(LQR.__call__) == _products(stages.LQRStage.symbolic) == _products(stages.LQRStage._issue) == 0


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("started", [True, False])
def test_the_observer_laws_on_numpy_equal_the_laws_on_casadi(seed, started):
    rng = np.random.default_rng(seed)
    n, ny, d = 12, 6, 2
    phi, gamma = np.eye(n) + 0.01 * rng.normal(size=(n, n)), rng.normal(size=(n, 3))
    gain, h, feed = rng.normal(size=(n, ny)), rng.normal(size=(ny, n)), rng.normal(size=(ny, 3))
    x_hat, applied, ff, step, y = (rng.normal(size=k) for k in (n, 3, 3, n, ny))

    def update(ops, *a):
        return laws.kalman_update(ops, *a[:7], started, *a[7:])

    arrays = (phi, gamma, gain, h, feed, x_hat, applied, y, ff, step)
    expected = update(NUMPY, *arrays)
    np.testing.assert_allclose(_on_casadi(update, *arrays), expected, rtol=1e-14, atol=1e-14 * np.abs(expected).max())
    if not started:  # the first instant: no prior
        np.testing.assert_array_equal(expected, gain @ (y - feed @ applied))
    phi_d, inputs, older = rng.normal(size=(n, n)), rng.normal(size=(n, 3 * d)), rng.normal(size=3 * d)
    np.testing.assert_allclose(_on_casadi(laws.predicted, phi_d, inputs, x_hat, older),
                               laws.predicted(NUMPY, phi_d, inputs, x_hat, older), rtol=1e-14, atol=1e-13)
    k, ki, z, e = rng.normal(size=(3, n)), rng.normal(size=(3, 3)), rng.normal(size=3), rng.normal(size=3)
    np.testing.assert_allclose(_on_casadi(laws.lqr_feedback, k, x_hat), laws.lqr_feedback(NUMPY, k, x_hat),
                               rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(_on_casadi(laws.lqr_feedback, k, x_hat, ki, z),
                               laws.lqr_feedback(NUMPY, k, x_hat, ki, z), rtol=1e-14, atol=1e-14)
    np.testing.assert_array_equal(_on_casadi(lambda ops, z, dt, e: laws.integral_step(ops, z, dt, e), z,
                                             np.array([0.1]), e), laws.integral_step(NUMPY, z, 0.1, e))
    torque, limit, inertia = 2 * rng.normal(size=3), np.array([1.0, 0.5, 2.0]), rng.normal(size=(3, 3))
    got = _on_casadi(laws.issued, torque, z, limit, inertia, e)
    want = laws.issued(NUMPY, torque, z, limit, inertia, e)
    np.testing.assert_array_equal(got[0], want[0])  # saturation: exact
    np.testing.assert_allclose(got[1], want[1], rtol=1e-15, atol=1e-15)


def test_compiled_stage_is_written_once_for_the_lqr_and_the_mpc():
    from flexsat.controllers.lqr import LQR, ObserverStaged
    from flexsat.controllers.mpc import MPC

    assert LQR.compiled_stage is MPC.compiled_stage is ObserverStaged.compiled_stage
    assert "compiled_stage" not in vars(LQR) and "compiled_stage" not in vars(MPC)
    assert "python_loop_reason" not in vars(LQR)  # the MPC adds the structural filter to the observer's reasons
    assert (getattr(stages, LQR.stage), getattr(stages, MPC.stage)) == (stages.LQRStage, stages.MPCStage)


def test_the_mpc_bounds_check_is_one_set_of_functions_called_by_the_python_call_and_the_compiled_stage():
    from flexsat.controllers.mpc import MPC

    for name in ("torque_rows", "rate_rows", "tip_rows", "within", "tip_bound_active"):
        assert name in _calls(MPC.__call__) and name in _calls(stages.MPCStage.symbolic), name
    # neither writes a bound's comparison itself (np.all, mmax, logic_and): the laws do
    assert not _calls(MPC.__call__) & {"all", "mmax", "logic_and"}
    assert not _calls(stages.MPCStage.symbolic) & {"all", "mmax", "logic_and"}


@pytest.mark.parametrize("seed", range(4))
def test_the_mpc_bounds_on_numpy_equal_the_bounds_on_casadi_and_mean_every_entry_within(seed):
    rng = np.random.default_rng(seed)
    big = 3 * 4
    v, ff, lim, last = 0.3 * rng.normal(size=big), 0.3 * rng.normal(size=big), np.full(big, 0.6), rng.normal(size=3)
    tip_v, base = 0.4 * rng.normal(size=6 * 4), 0.4 * rng.normal(size=6 * 4)
    step = np.array([0.4 + 0.2 * seed])

    def check(ops, v, ff, lim, last, step, tip_v, base):
        rows = (laws.torque_rows(ops, v, ff, lim), laws.rate_rows(ops, v, ff, last, step[0]),
                laws.tip_rows(ops, tip_v, base))
        return ops.where(laws.within(ops, *rows), 1.0, 0.0), laws.tip_bound_active(ops, tip_v, base)

    arrays = (v, ff, lim, last, step, tip_v, base)
    got = [float(g[0]) for g in _on_casadi(check, *arrays)]
    assert got == [float(w) for w in check(NUMPY, *arrays)]
    # what "within" means: every row's lower <= value <= upper
    dv = v - np.r_[np.zeros(3), v[:-3]]
    shift = ff - np.r_[last, ff[:-3]]
    every = (np.all(np.abs(v + ff) <= lim) and np.all(np.abs(dv + shift) <= step[0] * (1 + 1e-12))
             and np.all(np.abs(tip_v + base) <= 1.0))
    assert got[0] == float(every) or np.isclose(np.max(np.abs(dv + shift)), step[0])
    assert got[1] == float(np.max(np.abs(tip_v + base)) >= 0.999)
    for scale, expected in ((0.0, True), (10.0, False)):  # all inside and far outside, on both backends
        arrays = (scale * v, 0 * ff, lim, 0 * last, step, scale * tip_v, 0 * base)
        assert check(NUMPY, *arrays)[0] == float(expected) == float(_on_casadi(check, *arrays)[0][0])
    assert not laws.within(NUMPY, (np.array([np.nan]), np.zeros(1), np.ones(1)))  # a NaN is never within


def test_the_measurement_vector_is_one_set_of_functions_called_by_the_python_call_and_the_compiled_stage():
    from flexsat.controllers.design import DesignModel
    from flexsat.controllers.lqr import measurement_vector

    assert "sensor_measurement" in _calls(measurement_vector)
    assert "state_measurement" in _calls(DesignModel.error_state)
    assert {"reference_state", "quasi_static"} <= _calls(DesignModel.reference_state) | _calls(DesignModel.quasi_static)
    assert {"sensor_measurement", "state_measurement", "reference_state", "quasi_static"} <= _calls(
        stages.LQRStage._estimate)
    src = inspect.getsource(stages.LQRStage._estimate)
    assert "zeros(3), eta_qs" not in src and "modal - eta_qs" not in src  # no second x_ref or y of its own


@pytest.mark.parametrize("seed", range(3))
def test_the_measurement_laws_on_numpy_equal_the_laws_on_casadi(seed):
    from flexsat.dynamics.layout import AttitudeLayout

    rng = np.random.default_rng(seed)
    nm = 4
    lay = AttitudeLayout(nm)
    coupling, stiffness, acc = rng.normal(size=(3, nm)), 1.0 + rng.random(nm), rng.normal(size=3)
    rate, e, de = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
    modal, modal_rate, tip = rng.normal(size=nm), rng.normal(size=nm), rng.normal(size=6)
    tipm = rng.normal(size=(6, 6 + 2 * nm))

    def measured(ops, coupling, stiffness, acc, rate, e, de, modal, modal_rate, tip, tipm):
        eta = laws.quasi_static(ops, coupling, stiffness, acc)
        x_ref = laws.reference_state(ops, lay, eta, rate)
        return (eta, x_ref, laws.state_measurement(ops, lay, e, de, modal, modal_rate, eta),
                laws.sensor_measurement(ops, e, de), laws.sensor_measurement(ops, e, de, tip, tipm, x_ref))

    arrays = (coupling, stiffness, acc, rate, e, de, modal, modal_rate, tip, tipm)
    want = measured(NUMPY, *arrays)
    for got, w in zip(_on_casadi(measured, *arrays), want, strict=True):
        np.testing.assert_allclose(got, w, rtol=1e-14, atol=1e-14 * max(np.abs(w).max(), 1.0))
    eta, x_ref, y_state, y_sensors, y_tip = want
    np.testing.assert_array_equal(eta, -(acc @ coupling) / stiffness)  # the design model's formula, bit for bit
    assert np.array_equal(x_ref[lay.modal], eta) and np.array_equal(x_ref[lay.body_rate], rate)
    assert not x_ref[lay.attitude].any() and not x_ref[lay.modal_rate].any()
    np.testing.assert_array_equal(y_state, np.r_[e, modal - eta, de, modal_rate])
    np.testing.assert_array_equal(y_sensors, np.r_[e, de])
    np.testing.assert_array_equal(y_tip, np.r_[e, de, tip - tipm @ x_ref])
