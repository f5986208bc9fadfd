"""The reference torque: Euler's equation with internal (wheel) momentum, the one feed-forward.

A rigid spacecraft of inertia I about its centre of mass carrying wheels of angular momentum h_w
(relative to the body, body axes) obeys (Wie, *Space Vehicle Dynamics and Control*, 2nd ed., the
rigid body with momentum wheels; Schaub & Junkins, *Analytical Mechanics of Space Systems*, the
reaction-wheel equations of motion; Basilisk ``mrpFeedback``'s [Gs] h_s term)

    d/dt (I omega + h_w) + omega x (I omega + h_w) = T_ext,

so the hub torque T = -h_w' that makes the body follow a reference of rate omega_ref and
acceleration alpha_ref is

    T_ff = I alpha_ref + omega x (I omega + h_w).                                            (1)

On ideal torque h_w = 0 and (1) is Euler's equation. With wheels that carry the slew's momentum
(h_w = H - I omega, H the total momentum, zero for a slew from rest on a null-space bias) the
gyroscopic term nearly vanishes: the ``omega x I omega`` an ideal-torque feed-forward adds is then a
torque the plant does not need. :func:`reference_torque` is the one implementation; every
controller, the compiled closed loop and every pre-run warning call it.

Which omega: the controllers pass the measured body rate (the wheels' momentum is measured too, from
the tachometers: ``Measurement.wheel_momentum``), as Basilisk's ``mrpFeedback`` control law 1 does:
omega x (I omega + h_w) then cancels the rigid part of the plant's gyroscopic torque exactly,
whatever the tracking error (with a net stored momentum h_w, at rest too, where omega_ref x (...)
is zero while the plant's omega x h_w couples the axes). Measured on the 60 deg slew about [1, 1, 0]
with 20 m panels under the LQR, on wheels: 0.00980 deg of tracking with omega_ref in both places,
0.00978 deg with Basilisk's default omega_ref x (I omega + h_w) and with the measured rate, against
0.00912 deg on ideal torque for all three (0.216 deg on wheels with the old omega_ref x I omega).
The pre-run warnings, which know only the reference, pass omega_ref and the wheel momentum the
reference predicts.
"""

from __future__ import annotations

import numpy as np

from ..common.rotations import cross3

__all__ = ["reference_torque"]


def reference_torque(inertia: np.ndarray, acceleration: np.ndarray, rate: np.ndarray,
                     wheel_momentum: np.ndarray | None = None) -> np.ndarray:
    """T_ff = I alpha + omega x (I omega + h_w), Eq. (1) of :mod:`flexsat.model.feedforward`, N m.

    Parameters
    ----------
    inertia : ndarray, shape (3, 3)
        I, the whole spacecraft's inertia about its centre of mass
        (:attr:`flexsat.model.reduced.ReducedModel.inertia_com`), kg m^2, body axes.
    acceleration : ndarray, shape (3,) or (n, 3)
        alpha, the reference's angular acceleration, rad/s^2, body axes (time along axis 0).
    rate : ndarray, shape (3,) or (n, 3)
        omega of the gyroscopic term, rad/s, body axes (the measured body rate, or the reference's).
    wheel_momentum : ndarray, shape (3,) or (n, 3), optional
        h_w = J A Omega, the wheels' angular momentum relative to the body, N m s, body axes
        (None: zero, ideal torque).

    Returns
    -------
    ndarray, shape of ``acceleration`` broadcast with ``rate``

    Object arrays of casadi scalars give the symbolic torque (the compiled closed loop,
    :mod:`flexsat.dynamics.loop`, builds its laws from this function so).
    """
    inertia, acceleration, rate = np.asarray(inertia), np.asarray(acceleration), np.asarray(rate)
    momentum = rate @ inertia.T
    if wheel_momentum is not None:
        momentum = momentum + wheel_momentum
    if acceleration.ndim == 1 and rate.ndim == 1 and rate.dtype != object:  # np.cross costs ~10 us a call
        return inertia @ acceleration + cross3(rate, momentum)
    return acceleration @ inertia.T + np.cross(rate, momentum)  # (object arrays of casadi scalars too)
