"""Attitude estimation: the truth, or a multiplicative extended Kalman filter (``[estimator]``).

The MEKF (Markley 2003; Markley & Crassidis 2014, Sect. 6.2.4, Table 6.3) estimates the attitude
q and the gyro bias beta. The attitude error is a body-frame rotation vector dtheta with
q = q_hat * exp(dtheta), so the filter stays valid at any attitude; the error state is
x = [dtheta, dbeta] (6). Per control interval dt, with omega_m the mean of the gyro samples at
its two ends (second-order accurate while the spacecraft accelerates):

    omega_hat = omega_m - beta_hat,   q_hat <- q_hat * exp(omega_hat dt),
    Phi = [[exp(-[omega_hat x] dt), -I dt], [0, I]],
    Q = [[(sigma_v^2 dt + sigma_u^2 dt^3 / 3) I, -(sigma_u^2 dt^2 / 2) I], [-(sigma_u^2 dt^2 / 2) I, sigma_u^2 dt I]],
    P <- Phi P Phi' + Q.

A star tracker attitude q_m gives the residual z = rotvec(q_hat^-1 q_m), H = [I 0], R = sigma_st^2 I:

    K = P H' (H P H' + R)^-1,  dx = K z,  q_hat <- q_hat * exp(dx[:3]),  beta_hat <- beta_hat + dx[3:],
    P <- (I - K H) P (I - K H)' + K R K'  (Joseph form).

A star tracker attitude d intervals old is compared with the estimate of its time (kept d intervals)
and its residual rotated into the current body frame (:meth:`MEKF.update`).

Each formula is written once on an array namespace (:mod:`flexsat.hardware.arrays`: numpy, or casadi
symbols for the compiled loop's stage, :mod:`flexsat.hardware.stages`): :func:`mekf_start`,
:func:`mekf_propagate`, :func:`mekf_residual`, :func:`mekf_update`; :class:`MEKF` holds the numpy state.

The filter starts at the first star tracker attitude with beta_hat = 0 and
P0 = diag(sigma_st^2 I, sigma_beta0^2 I). The controller is given q_hat and omega_m - beta_hat;
the flexible states keep coming from the plant (or the LQR's own modal Kalman filter).

>>> import numpy as np
>>> f = MEKF(sigma_v=1e-6, sigma_u=1e-9, sigma_st=1e-5, sigma_bias0=1e-5)
>>> f.start(np.array([0.0, 0.0, 0.0, 1.0]))
>>> f.propagate(np.array([0.0, 0.0, 0.01]), 0.1)
>>> bool(np.isclose(f.quaternion[2], np.sin(0.0005)))
True
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..common.params import between, param, validate
from ..common.rotations import exp_components, hamilton, matrix_rows, rotvec_components
from .arrays import NUMPY
from .sensors import DEG_PER_H

__all__ = ["Estimator", "MEKF", "ESTIMATOR_TYPES", "mekf_start", "mekf_propagate", "mekf_residual", "mekf_update"]

#: ``[estimator] type`` names.
ESTIMATOR_TYPES = ("truth", "mekf")


@dataclass(frozen=True)
class Estimator:
    """What the controller's attitude and rate come from: the ``[estimator]`` section.

    Parameters
    ----------
    type : str
        "truth" (the plant's state) or "mekf" (the filter on the ``[sensors]``).
    initial_bias_sigma_deg_per_h : float
        The filter's initial bias uncertainty, 1 sigma per axis, deg/h.
    """

    type: str = param("truth", "", "attitude estimator", choices=ESTIMATOR_TYPES)
    initial_bias_sigma_deg_per_h: float = param(5.0, "deg/h", "MEKF initial bias uncertainty, 1 sigma",
                                                 between(0, 1e4, open_lo=True))

    def __post_init__(self) -> None:
        validate(self)

    @property
    def sigma_bias0(self) -> float:
        """sigma_beta0, rad/s."""
        return self.initial_bias_sigma_deg_per_h * DEG_PER_H


def _conjugate(q) -> tuple:
    return (-q[0], -q[1], -q[2], q[3])


def _exp(ops, phi):
    """q(phi) as an ``ops`` vector (phi an ``ops`` vector, rad)."""
    return ops.vec(exp_components(ops.elements(phi), ops.scalar))


def _times(ops, p, q):
    """p * q of two ``ops`` quaternions."""
    return ops.vec(hamilton(ops.elements(p), ops.elements(q)))


def mekf_start(ops, measured, sigma_st, sigma_bias0):
    """The filter's state on its first star tracker attitude: (q_hat, beta_hat, P0), P0 =
    diag(sigma_st^2 I, sigma_beta0^2 I).

    Parameters
    ----------
    ops : namespace
        :data:`flexsat.hardware.arrays.NUMPY` or :func:`~flexsat.hardware.arrays.casadi_arrays`.
    measured : vector (4,)
    sigma_st, sigma_bias0 : scalar
        rad, rad/s.
    """
    s2, b2 = sigma_st**2, sigma_bias0**2
    return measured, ops.zeros(3), ops.diag(ops.vec([s2, s2, s2, b2, b2, b2]))


def mekf_propagate(ops, q, bias, p, gyro, dt, sigma_v, sigma_u):
    """One interval of the module docstring's propagation: q_hat <- q_hat exp(omega_hat dt) (normalised),
    P <- Phi P Phi' + Q, omega_hat = omega_m - beta_hat. Returns (q_hat, P).

    Parameters
    ----------
    ops : namespace
    q : vector (4,)
    bias : vector (3,)
        beta_hat, rad/s.
    p : matrix (6, 6)
    gyro : vector (3,)
        omega_m held over the interval, rad/s.
    dt : scalar
        s.
    sigma_v, sigma_u : scalar
        rad/sqrt(s), rad/s^(3/2).
    """
    w = gyro - bias
    q = _times(ops, q, _exp(ops, w * dt))
    q = q / ops.norm(q)
    rot = ops.mat(matrix_rows(exp_components(ops.elements(-w * dt), ops.scalar)))  # exp(-[w x] dt)
    eye, zero = ops.eye(3), ops.zeros(3, 3)
    phi = ops.block([[rot, -eye * dt], [zero, eye]])
    sv2, su2 = sigma_v**2, sigma_u**2
    qa, qb, qc = (sv2 * dt + su2 * dt**3 / 3.0) * eye, -(su2 * dt**2 / 2.0) * eye, su2 * dt * eye
    noise = ops.block([[qa, qb], [qb, qc]])
    return q, ops.mtimes(ops.mtimes(phi, p), ops.T(phi)) + noise


def mekf_residual(ops, q, measured, then=None):
    """z = rotvec(q_hat^-1 q_m), or for a delayed attitude z = R(q_then^-1 q_hat)' rotvec(q_then^-1 q_m)
    (:meth:`MEKF.update`), rad.

    Parameters
    ----------
    ops : namespace
    q, measured : vector (4,)
    then : vector (4,), optional
        The estimate at the measurement's time.
    """
    if then is None:
        return ops.vec(rotvec_components(hamilton(_conjugate(ops.elements(q)), ops.elements(measured)), ops.scalar))
    back = _conjugate(ops.elements(then))
    since = ops.mat(matrix_rows(hamilton(back, ops.elements(q))))
    error = ops.vec(rotvec_components(hamilton(back, ops.elements(measured)), ops.scalar))
    return ops.mtimes(ops.T(since), error)


def mekf_update(ops, q, bias, p, z, sigma_st):
    """The module docstring's update with the residual z (Joseph form). Returns (q_hat, beta_hat, P).

    Parameters
    ----------
    ops : namespace
    q : vector (4,)
    bias : vector (3,)
    p : matrix (6, 6)
    z : vector (3,)
        rad.
    sigma_st : scalar
        rad.
    """
    r = sigma_st**2
    s = p[:3, :3] + r * ops.eye(3)
    gain = ops.T(ops.solve(s, p[:3, :]))  # P H' S^-1 (S symmetric)
    dx = ops.mtimes(gain, z)
    q = _times(ops, q, _exp(ops, dx[:3]))
    q = q / ops.norm(q)
    ikh = ops.eye(6) - ops.block([[gain, ops.zeros(6, 3)]])
    p = ops.mtimes(ops.mtimes(ikh, p), ops.T(ikh)) + ops.mtimes(r * gain, ops.T(gain))
    return q, bias + dx[3:], p


class MEKF:
    """The multiplicative extended Kalman filter of the module docstring (numpy state, the formulas of
    :func:`mekf_propagate` and :func:`mekf_update`).

    Parameters
    ----------
    sigma_v : float
        Gyro angle random walk, rad/sqrt(s).
    sigma_u : float
        Gyro rate random walk, rad/s^(3/2).
    sigma_st : float
        Star tracker noise per axis, rad.
    sigma_bias0 : float
        Initial bias uncertainty per axis, rad/s.
    """

    def __init__(self, sigma_v: float, sigma_u: float, sigma_st: float, sigma_bias0: float) -> None:
        self.sigma_v, self.sigma_u, self.sigma_st = float(sigma_v), float(sigma_u), float(sigma_st)
        self.sigma_bias0 = float(sigma_bias0)
        self.quaternion = np.array([0.0, 0.0, 0.0, 1.0])
        self.bias = np.zeros(3)
        self.covariance = np.eye(6)
        self.started = False

    def start(self, quaternion: np.ndarray) -> None:
        """Initialise on the first star tracker attitude (:func:`mekf_start`).

        Parameters
        ----------
        quaternion : ndarray, shape (4,)
        """
        measured = np.asarray(quaternion, dtype=float).copy()
        self.quaternion, self.bias, self.covariance = mekf_start(NUMPY, measured, self.sigma_st, self.sigma_bias0)
        self.started = True

    def rate(self, gyro: np.ndarray) -> np.ndarray:
        """omega_m - beta_hat, rad/s.

        Parameters
        ----------
        gyro : ndarray, shape (3,)
            rad/s.
        """
        return np.asarray(gyro, dtype=float) - self.bias

    def propagate(self, gyro: np.ndarray, dt: float) -> None:
        """Advance the estimate and covariance over dt (s) with the gyro output held (:func:`mekf_propagate`).

        Parameters
        ----------
        gyro : ndarray, shape (3,)
            omega_m, rad/s.
        dt : float
            s.
        """
        self.quaternion, self.covariance = mekf_propagate(NUMPY, self.quaternion, self.bias, self.covariance,
                                                          np.asarray(gyro, dtype=float), float(dt), self.sigma_v,
                                                          self.sigma_u)

    def update(self, measured: np.ndarray, estimate_then: np.ndarray | None = None) -> np.ndarray:
        """Fold in a star tracker attitude; returns the residual z (rad).

        A delayed attitude (taken when the estimate was ``estimate_then``) is compared with that
        estimate, and its residual carried into the current body frame by the estimated rotation
        since, z = R(q_then^-1 q_hat)' rotvec(q_then^-1 q_m): the error of the estimate then,
        without the rotation made while the measurement travelled (:func:`mekf_residual`,
        :func:`mekf_update`).

        Parameters
        ----------
        measured : ndarray, shape (4,)
        estimate_then : ndarray, shape (4,), optional
            The filter's attitude at the measurement's time (default: now, no delay).
        """
        z = mekf_residual(NUMPY, self.quaternion, np.asarray(measured, dtype=float), estimate_then)
        self.quaternion, self.bias, self.covariance = mekf_update(NUMPY, self.quaternion, self.bias, self.covariance,
                                                                  z, self.sigma_st)
        return z

    @property
    def sigma(self) -> np.ndarray:
        """1 sigma of [dtheta (rad), dbeta (rad/s)], shape (6,)."""
        return np.sqrt(np.diag(self.covariance))
