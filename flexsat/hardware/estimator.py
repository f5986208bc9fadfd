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
from ..common.rotations import error_rotvec, quat_conjugate, quat_from_rotvec, quat_multiply, quat_to_matrix
from .sensors import DEG_PER_H

__all__ = ["Estimator", "MEKF", "ESTIMATOR_TYPES"]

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


class MEKF:
    """The multiplicative extended Kalman filter of the module docstring.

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
        """Initialise on the first star tracker attitude.

        Parameters
        ----------
        quaternion : ndarray, shape (4,)
        """
        self.quaternion = np.asarray(quaternion, dtype=float).copy()
        self.bias = np.zeros(3)
        self.covariance = np.diag([self.sigma_st**2] * 3 + [self.sigma_bias0**2] * 3)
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
        """Advance the estimate and covariance over dt (s) with the gyro output held.

        Parameters
        ----------
        gyro : ndarray, shape (3,)
            omega_m, rad/s.
        dt : float
            s.
        """
        w = self.rate(gyro)
        self.quaternion = quat_multiply(self.quaternion, quat_from_rotvec(w * dt))
        self.quaternion /= np.linalg.norm(self.quaternion)
        phi = np.eye(6)
        phi[:3, :3] = quat_to_matrix(quat_from_rotvec(-w * dt))  # exp(-[w x] dt)
        phi[:3, 3:] = -np.eye(3) * dt
        sv2, su2 = self.sigma_v**2, self.sigma_u**2
        q = np.zeros((6, 6))
        q[:3, :3] = (sv2 * dt + su2 * dt**3 / 3.0) * np.eye(3)
        q[:3, 3:] = q[3:, :3] = -(su2 * dt**2 / 2.0) * np.eye(3)
        q[3:, 3:] = su2 * dt * np.eye(3)
        self.covariance = phi @ self.covariance @ phi.T + q

    def update(self, measured: np.ndarray, estimate_then: np.ndarray | None = None) -> np.ndarray:
        """Fold in a star tracker attitude; returns the residual z (rad).

        A delayed attitude (taken when the estimate was ``estimate_then``) is compared with that
        estimate, and its residual carried into the current body frame by the estimated rotation
        since, z = R(q_then^-1 q_hat)' rotvec(q_then^-1 q_m): the error of the estimate then,
        without the rotation made while the measurement travelled.

        Parameters
        ----------
        measured : ndarray, shape (4,)
        estimate_then : ndarray, shape (4,), optional
            The filter's attitude at the measurement's time (default: now, no delay).
        """
        if estimate_then is None:
            z = error_rotvec(self.quaternion, measured)
        else:
            since = quat_multiply(quat_conjugate(estimate_then), self.quaternion)
            z = quat_to_matrix(since).T @ error_rotvec(estimate_then, measured)
        p = self.covariance
        s = p[:3, :3] + self.sigma_st**2 * np.eye(3)
        gain = np.linalg.solve(s, p[:3, :]).T  # P H' S^-1 (S symmetric)
        dx = gain @ z
        self.quaternion = quat_multiply(self.quaternion, quat_from_rotvec(dx[:3]))
        self.quaternion /= np.linalg.norm(self.quaternion)
        self.bias = self.bias + dx[3:]
        ikh = np.eye(6)
        ikh[:, :3] -= gain
        self.covariance = ikh @ p @ ikh.T + self.sigma_st**2 * gain @ gain.T
        return z

    @property
    def sigma(self) -> np.ndarray:
        """1 sigma of [dtheta (rad), dbeta (rad/s)], shape (6,)."""
        return np.sqrt(np.diag(self.covariance))
