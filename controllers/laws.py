"""The controllers' laws, each written once on an array namespace (:mod:`flexsat.hardware.arrays`: numpy or
casadi symbols): the controller's ``__call__`` evaluates a law on :data:`~flexsat.hardware.arrays.NUMPY` (the
Python loop), its compiled stage (:mod:`flexsat.controllers.stages`) on
:func:`~flexsat.hardware.arrays.casadi_arrays` (the compiled loop), so the two loops compute one formula.

Vectors are numpy 1-d arrays or casadi column vectors, matrices numpy 2-d arrays or casadi matrices (SX).

>>> import numpy as np
>>> from flexsat.hardware.arrays import NUMPY
>>> pd_feedback(NUMPY, np.eye(3), 2.0 * np.eye(3), np.array([0.1, 0.0, 0.0]), np.zeros(3)).tolist()
[-0.1, -0.0, -0.0]
"""

from __future__ import annotations

__all__ = ["pd_feedback", "kalman_update", "predicted", "lqr_feedback", "integral_step", "issued", "torque_rows",
           "rate_rows", "tip_rows", "within", "tip_bound_active", "quasi_static", "reference_state",
           "state_measurement", "sensor_measurement", "mapped_modes"]


def pd_feedback(ops, kp, kd, error, rate_error):
    """The PD's feedback torque v = -(K_p e + K_d (omega - omega_ref)), N m:
    :meth:`flexsat.controllers.pd.RigidPD.__call__` evaluates it on numpy, its compiled stage
    (:class:`flexsat.controllers.stages.PDStage`) on casadi symbols.

    Parameters
    ----------
    ops : namespace
        :data:`flexsat.hardware.arrays.NUMPY` or :func:`flexsat.hardware.arrays.casadi_arrays`.
    kp, kd : array, shape (3, 3)
        K_p = I omega_n^2 (N m/rad) and K_d = I 2 zeta omega_n (N m s/rad)
        (:attr:`flexsat.controllers.pd.RigidPD.gains`).
    error : array, shape (3,)
        The attitude error e (rotation vector of q_ref^-1 q), rad.
    rate_error : array, shape (3,)
        omega - omega_ref, rad/s.
    """
    return -(ops.mtimes(kp, error) + ops.mtimes(kd, rate_error))


def kalman_update(ops, phi, gamma, gain, h, feed, x_hat, applied, started, y, feedforward=None, step=None):
    """The steady-state Kalman filter's estimate x_k = x_k^- + L (y_k - H x_k^- - D v_applied) of the
    error state (:meth:`flexsat.controllers.design.Observer.estimate` on numpy, the LQR's and the MPC's compiled
    stages on casadi symbols), with the prior x_k^- = Phi x_k-1 + Gamma v_applied [+ Gamma I alpha_applied
    + Phi x_ref,k-1 - x_ref,k] once ``started``, zero before the first instant.

    Parameters
    ----------
    ops : namespace
        :data:`flexsat.hardware.arrays.NUMPY` or :func:`flexsat.hardware.arrays.casadi_arrays`.
    phi, gamma : array, shape (n, n), (n, 3)
        The design model's step (Phi, Gamma).
    gain, h, feed : array, shape (n, n_y), (n_y, n), (n_y, 3)
        The filter's gain L, measurement matrix H and feed-through D.
    x_hat : array, shape (n,)
        The last estimate x_k-1.
    applied : array, shape (3,)
        The feedback torque applied over the last interval, N m.
    started : bool or SX
        Whether there is a last estimate (False at the first instant: the prior is zero).
    y : array, shape (n_y,)
        The measurement vector y_k.
    feedforward : array, shape (3,), optional
        The feed-forward's linear part I alpha_ref applied over the last interval, N m (with ``step``).
    step : array, shape (n,), optional
        The reference's step Phi x_ref,k-1 - x_ref,k; None: the prior leaves the reference out.
    """
    prior = ops.dense(phi, x_hat) + ops.dense(gamma, applied)
    if step is not None:
        prior = prior + ops.dense(gamma, feedforward) + step
    prior = ops.where(started, prior, ops.zeros(phi.shape[0]))
    return prior + ops.dense(gain, y - ops.dense(h, prior) - ops.dense(feed, applied))


def predicted(ops, phi_d, inputs, x, older):
    """The Smith predictor's state d intervals ahead, x_k+d = Phi^d x_k + sum_j Phi^(d-1-j) Gamma v_k-d+j
    (:meth:`flexsat.controllers.design.Observer.ahead`, the stages' ``_estimate``).

    Parameters
    ----------
    ops : namespace
    phi_d, inputs : array, shape (n, n), (n, 3 d)
        :class:`flexsat.controllers.design.StatePredictor`'s Phi^d and input map.
    x : array, shape (n,)
        The estimate x_k.
    older : array, shape (3 d,)
        The issued feedback torques [v_k-d, ..., v_k-1] (oldest first), N m.
    """
    return ops.dense(phi_d, x) + ops.dense(inputs, older)


def lqr_feedback(ops, gain, x, integral_gain=None, z=None):
    """The LQR's feedback torque v_k = -K x_k [- K_i z_k], N m (:meth:`flexsat.controllers.lqr.LQR.__call__`,
    :class:`flexsat.controllers.stages.LQRStage`).

    Parameters
    ----------
    ops : namespace
    gain : array, shape (3, n)
        K, on the (predicted) error state.
    x : array, shape (n,)
    integral_gain : array, shape (3, 3), optional
        K_i, with integral action.
    z : array, shape (3,), optional
        The attitude-error integral z_k, rad s.
    """
    v = -ops.dense(gain, x)
    if integral_gain is not None:
        v = v - ops.mtimes(integral_gain, z)
    return v


def integral_step(ops, z, dt, error):
    """z_k+1 = z_k + dt e_k, the integral of the measured attitude error (rad s; ``dt`` s, ``error`` rad).

    Parameters
    ----------
    ops : namespace
    z, error : array, shape (3,)
    dt : float or SX
    """
    return z + dt * error


def issued(ops, torque, feedforward, limit, inertia, acceleration):
    """What the observer records of the command just issued (:meth:`flexsat.controllers.design.Observer.issue`):
    its feedback part after saturation, clip(T_k, -limit, limit) - T_ff,k (N m), and the feed-forward's linear
    part I alpha_ref (N m; its gyroscopic part cancels the plant's, which the linear model does not have).

    Parameters
    ----------
    ops : namespace
    torque, feedforward, limit : array, shape (3,)
        The command T_k, its feed-forward T_ff,k and the torque limit, N m.
    inertia : array, shape (3, 3)
        kg m^2.
    acceleration : array, shape (3,)
        The (aimed) reference's acceleration alpha_ref, rad/s^2.
    """
    return ops.clip(torque, -limit, limit) - feedforward, ops.mtimes(inertia, acceleration)


def torque_rows(ops, v, feedforward, limit):
    """The torque limits of the MPC's condensed QP on its plan V (N m, 3 N): (V, -limit - T_ff, limit - T_ff), the
    bounds about the feed-forward (``limit`` tiled over the horizon), as :func:`within` reads them.

    Parameters
    ----------
    ops : namespace
    v, feedforward, limit : array, shape (3 N,)
        N m.
    """
    return v, -limit - feedforward, limit - feedforward


def rate_rows(ops, v, feedforward, last_torque, step):
    """The torque-rate rows of the MPC's QP: (D V, lower, upper), D V = v_k - v_k-1 (the first row v_0), about the
    feed-forward's own steps shift = T_ff,k - T_ff,k-1 (the first from the last applied torque): -step - shift
    <= D V <= step - shift, ``step`` = torque_rate_limit dt (N m).

    Parameters
    ----------
    ops : namespace
    v, feedforward : array, shape (3 N,)
        N m.
    last_torque : array, shape (3,)
        The torque applied over the last interval, N m.
    step : float or SX
        N m.
    """
    shift = feedforward - ops.cat(last_torque, feedforward[:-3])
    return v - ops.cat(ops.zeros(3), v[:-3]), -step - shift, step - shift


def tip_rows(ops, tip_v, base):
    """The tip rows of the MPC's QP, scaled by the bound: (S_u V, -1 - base, 1 - base), ``base`` the predicted
    tips' part that V does not move (S_x x_0 + S_w w + the reference's).

    Parameters
    ----------
    ops : namespace
    tip_v, base : array, shape (6 N,)
    """
    return tip_v, -1.0 - base, 1.0 - base


def within(ops, *rows):
    """Whether lower <= value <= upper in every entry of every (value, lower, upper) of ``rows``
    (:func:`torque_rows`, :func:`rate_rows`, :func:`tip_rows`): the MPC's unconstrained minimiser is the QP's
    optimum when it is (:meth:`flexsat.controllers.mpc.MPC.__call__`, :class:`flexsat.controllers.stages.MPCStage`);
    a bool on numpy, a 0/1 expression on casadi.

    Parameters
    ----------
    ops : namespace
    *rows : tuple of 3 arrays
    """
    ok = None
    for value, lower, upper in rows:  # max(lower - value) <= 0 iff lower <= value (a NaN fails)
        met = ops.both(ops.vmax(lower - value) <= 0, ops.vmax(value - upper) <= 0)
        ok = met if ok is None else ops.both(ok, met)
    return ok


def tip_bound_active(ops, tip_v, base):
    """1.0 when the plan's predicted tip deflection is within 0.1 % of the bound somewhere in the horizon
    (max |base + S_u V| >= 0.999, scaled by the bound), else 0.0.

    Parameters
    ----------
    ops : namespace
    tip_v, base : array, shape (6 N,)
    """
    return ops.where(ops.vmax(ops.abs(base + tip_v)) >= 0.999, 1.0, 0.0)


def quasi_static(ops, coupling, stiffness, acceleration):
    """eta_qs = -K_eta^-1 M_eta,theta' alpha_ref, the modal deflection the reference's acceleration holds
    (kg^1/2 m; :meth:`flexsat.controllers.design.DesignModel.reference_state`, the stages' measurement).

    Parameters
    ----------
    ops : namespace
    coupling : array, shape (3, N)
        M_eta,theta' of the design model (``DesignModel.coupling``).
    stiffness : array, shape (N,)
        The modal stiffnesses K_eta (``DesignModel.modal_stiffness``).
    acceleration : array, shape (3,)
        alpha_ref, rad/s^2.
    """
    return -ops.T(ops.mtimes(ops.T(acceleration), coupling)) / stiffness


def reference_state(ops, layout, eta_qs, rate):
    """x_ref = [0, eta_qs, omega_ref, 0] on the design state's blocks (``layout``,
    :class:`flexsat.dynamics.layout.AttitudeLayout`): the error frame's attitude, the quasi-static deflection
    (:func:`quasi_static`), the reference rate (rad/s), no modal rate.

    Parameters
    ----------
    ops : namespace
    layout : AttitudeLayout
    eta_qs : array, shape (N,)
    rate : array, shape (3,)
    """
    x = ops.zeros(layout.size)
    x[layout.body_rate] = rate
    if layout.n_modes:
        x[layout.modal] = eta_qs
    return x


def state_measurement(ops, layout, error, rate_error, modal, modal_rate, eta_qs):
    """The measurement vector of ``modal_feedback = "truth"``: the whole error state x_c - x_ref =
    [e, eta - eta_qs, omega - omega_ref, eta'] on ``layout``'s blocks.

    Parameters
    ----------
    ops : namespace
    layout : AttitudeLayout
    error, rate_error : array, shape (3,)
        The attitude error (rad) and omega - omega_ref (rad/s).
    modal, modal_rate, eta_qs : array, shape (N,)
        The (mapped) modal coordinates and rates of the truth, the quasi-static deflection.
    """
    x = ops.zeros(layout.size)
    x[layout.attitude] = error
    x[layout.body_rate] = rate_error
    if layout.n_modes:
        x[layout.modal] = modal - eta_qs
        x[layout.modal_rate] = modal_rate
    return x


def mapped_modes(ops, mapping, modal, modal_rate):
    """The truth's modal coordinates and rates in the design's modes, (M eta, M eta') with ``mapping`` M the
    modal map (:func:`flexsat.model.reduced.match_modes`, ``ModeMatch.map``; the identity when they match): a dense
    data product (``ops.dense``), so the compiled stage calls the product instead of writing N^2 multiply-adds.

    Parameters
    ----------
    ops : namespace
    mapping : array, shape (N_design, N)
    modal, modal_rate : array, shape (N,)
        The truth's modal coordinates (-) and rates (1/s).
    """
    return ops.dense(mapping, modal), ops.dense(mapping, modal_rate)


def sensor_measurement(ops, error, rate_error, tip=None, tip_matrix=None, x_ref=None):
    """The measurement vector of the Kalman filter's sensors (:func:`flexsat.controllers.design.measurement_matrices`'
    order): [e (rad), omega - omega_ref (rad/s)], then, with ``tip``, the six tip deflections less their quasi-static
    reference, tip - T x_ref (m); the Python loop's accelerometers and strain gauges follow.

    Parameters
    ----------
    ops : namespace
    error, rate_error : array, shape (3,)
    tip : array, shape (6,), optional
        m.
    tip_matrix : array, shape (6, n), optional
        The design model's tip rows T.
    x_ref : array, shape (n,), optional
        :func:`reference_state`.
    """
    if tip is None:
        return ops.cat(error, rate_error)
    return ops.cat(error, rate_error, tip - ops.mtimes(tip_matrix, x_ref))
