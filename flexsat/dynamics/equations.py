"""Equations of motion of the reduced model: large-angle nonlinear and exact linear stepping.

Nonlinear model (quasi-velocities, Boltzmann–Hamel form). With nu = [V, omega, eta'] (hub velocity
and angular velocity in body axes, modal rates) the kinetic energy is T = nu' M nu / 2 with the
reduced model's constant mass matrix M (zero-order approximate coupling, as in Sect. 2.1), so

    p = dT/dV,  h = dT/domega  (linear momentum; angular momentum about the hub centre o),
    p' + omega x p = F,
    h' + omega x h + V x p = T,
    M_eta,nu nu' + C eta' + K eta = 0,

i.e. M nu' = [F - omega x p, T - omega x h - V x p, -C eta' - K eta]. The hub position r_o (inertial)
follows r_o' = R V. The attitude is R = R_k exp([phi]x) with R_k the attitude at the start of the
control interval (a unit quaternion) and phi the rotation vector since then,
integrated with Bortz's equation (:func:`bortz_rate`, the one implementation)
phi' = omega + phi x omega / 2 + c(|phi|) phi x (phi x omega),
c(a) = (1 - (a/2) cot(a/2)) / a^2. phi stays small within an interval, so no singularity arises,
and the intervals are composed as quaternion products.

This Lagrangian is invariant under rotations and translations, so the inertial linear momentum
R p and angular momentum R h + r_o x R p are conserved in free motion, as is T + eta' K eta / 2
when C = 0.

Linear model: x' = A x + B u (``ReducedModel.state_space_matrices``) stepped exactly under a
zero-order hold, x_{k+1} = Phi x_k + Gamma u_k with [Phi Gamma] from one matrix exponential.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..common.rotations import quat_from_rotvec, quat_multiply, quat_to_matrix
from ..model.reduced import ReducedModel, zoh_matrices

__all__ = ["NonlinearDynamics", "zoh_matrices"]


def bortz_rate(phi: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """phi' for R = R_k exp([phi]x) and body rate omega: Bortz's equation (the inverse right Jacobian).

    phi' = omega + phi x omega / 2 + c(|phi|) phi x (phi x omega), c(a) = (1 - (a/2) cot(a/2)) / a^2.

    Parameters
    ----------
    phi : ndarray, shape (3,)
        Rotation vector since the start of the interval, rad.
    omega : ndarray, shape (3,)
        Body rate, rad/s.

    Returns
    -------
    ndarray, shape (3,)
        rad/s.
    """
    ax, ay, az = np.asarray(phi, dtype=float).tolist()
    wx, wy, wz = np.asarray(omega, dtype=float).tolist()
    a2 = ax * ax + ay * ay + az * az
    if a2 < 1e-8:
        c = 1.0 / 12.0 + a2 / 720.0
    else:
        a = math.sqrt(a2)
        c = (1.0 - 0.5 * a / math.tan(0.5 * a)) / a2
    cx, cy, cz = ay * wz - az * wy, az * wx - ax * wz, ax * wy - ay * wx  # phi x omega
    return np.array([wx + 0.5 * cx + c * (ay * cz - az * cy), wy + 0.5 * cy + c * (az * cx - ax * cz),
                     wz + 0.5 * cz + c * (ax * cy - ay * cx)])


def rotate_by_rotvec(phi: np.ndarray, v: np.ndarray) -> np.ndarray:
    """exp([phi]x) v by Rodrigues' formula: v + (sin a / a) phi x v + ((1 - cos a) / a^2) phi x (phi x v).

    Parameters
    ----------
    phi : ndarray, shape (3,)
        Rotation vector, rad.
    v : ndarray, shape (3,)
    """
    ax, ay, az = np.asarray(phi, dtype=float).tolist()
    a2 = ax * ax + ay * ay + az * az
    if a2 < 1e-8:
        sa, ca = 1.0 - a2 / 6.0, 0.5 - a2 / 24.0
    else:
        a = math.sqrt(a2)
        sa, ca = math.sin(a) / a, (1.0 - math.cos(a)) / a2
    vx, vy, vz = np.asarray(v, dtype=float).tolist()
    dx, dy, dz = ay * vz - az * vy, az * vx - ax * vz, ax * vy - ay * vx  # phi x v
    return np.array([vx + sa * dx + ca * (ay * dz - az * dy), vy + sa * dy + ca * (az * dx - ax * dz),
                     vz + sa * dz + ca * (ax * dy - ay * dx)])


def generalized_forces(nu: np.ndarray, momenta: np.ndarray, torque, force, modal: np.ndarray) -> np.ndarray:
    """The right-hand side of M nu' = [F - omega x p, T - omega x h - V x p, modal] (the module
    docstring's Boltzmann–Hamel equations), with scalar cross products (np.cross costs ~10 us a call).

    Parameters
    ----------
    nu : ndarray, shape (6 + N,)
        [V (m/s), omega (rad/s), eta'].
    momenta : ndarray, shape (6,)
        [p (kg m/s), h (kg m^2/s)], body axes (h including any wheel momentum).
    torque, force : array_like, shape (3,)
        N m and N, body axes.
    modal : ndarray, shape (N,)
        The modal rows, -C eta' - K eta.
    """
    vx, vy, vz, wx, wy, wz = nu[:6].tolist()
    px, py, pz, hx, hy, hz = momenta.tolist()
    fx, fy, fz = force
    tx, ty, tz = torque
    gen = np.empty(6 + modal.size)
    gen[0] = fx - (wy * pz - wz * py)
    gen[1] = fy - (wz * px - wx * pz)
    gen[2] = fz - (wx * py - wy * px)
    gen[3] = tx - (wy * hz - wz * hy) - (vy * pz - vz * py)
    gen[4] = ty - (wz * hx - wx * hz) - (vz * px - vx * pz)
    gen[5] = tz - (wx * hy - wy * hx) - (vx * py - vy * px)
    gen[6:] = modal
    return gen


@dataclass(frozen=True)
class NonlinearDynamics:
    """Right-hand side of the large-angle model for one control interval.

    State layout y = [r_o (3, m, inertial), phi (3, rad), eta (N), V (3, m/s, body),
    omega (3, rad/s, body), eta' (N)], shape (12 + 2 N,): the reduced model's [q, q'] order, so
    that at rest the Jacobian is its A matrix.

    Parameters
    ----------
    mass, mass_inv : ndarray, shape (6 + N, 6 + N)
        M and M^-1 of the reduced model.
    modal_stiffness : ndarray, shape (N,)
        omega_k^2, 1/s^2.
    modal_damping : ndarray, shape (N,)
        2 zeta_k omega_k, 1/s.
    """

    mass: np.ndarray
    mass_inv: np.ndarray
    modal_stiffness: np.ndarray  # (N,) omega_k^2
    modal_damping: np.ndarray  # (N,) 2 zeta_k omega_k

    @classmethod
    def from_model(cls, model: ReducedModel) -> NonlinearDynamics:
        """The right-hand side of ``model`` (M, its inverse, the modal stiffness and damping).

        Parameters
        ----------
        model : ReducedModel
        """
        return cls(model.mass, np.linalg.inv(model.mass), np.diag(model.stiffness)[6:].copy(),
                   np.diag(model.damping_matrix)[6:].copy())

    @property
    def n_modes(self) -> int:
        return self.modal_stiffness.size

    def momenta(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Body-frame linear momentum p (kg m/s) and angular momentum h about o (kg m^2/s).

        Parameters
        ----------
        y : ndarray, shape (12 + 2 N,)
            State.
        """
        pm = self.mass[:6] @ y[6 + self.n_modes :]
        return pm[:3], pm[3:]

    def rhs(self, t: float, y: np.ndarray, rot_start: np.ndarray, torque: np.ndarray,
            force: np.ndarray) -> np.ndarray:
        """dy/dt at time t (s), with R_k = ``rot_start`` (3x3) and the torque (N m) and force (N)
        held, body axes. Written with scalar cross products: it is called ~10^5 times a run.

        Parameters
        ----------
        t : float
            s (the equations are autonomous).
        y : ndarray, shape (12 + 2 N,)
            State.
        rot_start : ndarray, shape (3, 3)
            R_k.
        torque : ndarray, shape (3,)
            N m, body axes.
        force : ndarray, shape (3,)
            N, body axes.
        """
        n = self.n_modes
        nu = y[6 + n :]
        eta_dot = nu[6:]
        gen = generalized_forces(nu, self.mass[:6] @ nu, torque, force,
                                 -self.modal_damping * eta_dot - self.modal_stiffness * y[6 : 6 + n])
        out = np.empty_like(y)
        out[6 + n :] = self.mass_inv @ gen
        out[6 : 6 + n] = eta_dot
        phi = y[3:6]
        out[3:6] = bortz_rate(phi, nu[3:6])
        out[0:3] = rot_start @ rotate_by_rotvec(phi, nu[:3])  # r_o' = R_k exp([phi]x) V
        return out

    def energy(self, y: np.ndarray) -> float:
        """T + U, J.

        Parameters
        ----------
        y : ndarray, shape (12 + 2 N,)
            State.
        """
        n = self.n_modes
        nu = y[6 + n :]
        eta = y[6 : 6 + n]
        return 0.5 * float(nu @ self.mass @ nu) + 0.5 * float(eta @ (self.modal_stiffness * eta))

    def inertial_momenta(self, y: np.ndarray, quaternion: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Inertial linear momentum R p (kg m/s) and angular momentum R h + r_o x R p about the
        origin (kg m^2/s), with R = R_k exp([phi]x) and R_k given as a quaternion.

        Parameters
        ----------
        y : ndarray, shape (12 + 2 N,)
            State.
        quaternion : ndarray, shape (4,)
            R_k, the attitude at the start of the interval.
        """
        p, h = self.momenta(y)
        rot = quat_to_matrix(quat_multiply(quaternion, quat_from_rotvec(y[3:6])))
        rp = rot @ p
        return rp, rot @ h + np.cross(y[0:3], rp)


def system_momentum_energy(model: ReducedModel, quaternion: np.ndarray, position: np.ndarray, velocity: np.ndarray,
                           body_rate: np.ndarray, modal: np.ndarray, modal_rate: np.ndarray,
                           wheel_axes: np.ndarray | None = None, wheel_inertia: float = 0.0,
                           wheel_speed: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Whole-system inertial angular momentum and mechanical energy along a run (time along axis 0).

    H = R (h_M + J A Omega) + r_o x R p about the inertial origin (the hub centre's initial
    position), with [p, h_M] = M[:6] nu, nu = [V, omega, eta'] (the module docstring; the wheel
    term of :mod:`flexsat.hardware.actuators`), and
    E = nu' M nu / 2 + sum_k omega_k^2 eta_k^2 / 2 + J sum_i (Omega_i^2 / 2 + Omega_i a_i . omega).

    Parameters
    ----------
    model : ReducedModel
    quaternion : ndarray, shape (n, 4)
        Attitude R, scalar-last.
    position : ndarray, shape (n, 3)
        r_o, m (inertial).
    velocity, body_rate : ndarray, shape (n, 3)
        V (m/s) and omega (rad/s), body axes.
    modal, modal_rate : ndarray, shape (n, N)
    wheel_axes : ndarray, shape (3, n_w), optional
    wheel_inertia : float
        J, kg m^2.
    wheel_speed : ndarray, shape (n, n_w), optional
        Omega, rad/s.

    Returns
    -------
    H : ndarray, shape (n, 3)
        N m s (kg m^2/s), inertial.
    E : ndarray, shape (n,)
        J.
    """
    nu = np.column_stack([velocity, body_rate, modal_rate])
    pm = nu @ model.mass[:6].T
    p, h = pm[:, :3], pm[:, 3:].copy()
    energy = 0.5 * np.einsum("ij,ij->i", nu @ model.mass, nu)
    energy += 0.5 * (modal**2) @ np.diag(model.stiffness)[6:]
    if wheel_axes is not None and wheel_speed is not None:
        h += wheel_inertia * wheel_speed @ wheel_axes.T
        energy += wheel_inertia * np.sum(0.5 * wheel_speed**2 + wheel_speed * (body_rate @ wheel_axes), axis=1)
    rot = quat_to_matrix(quaternion)
    rp = np.einsum("nij,nj->ni", rot, p)
    return np.einsum("nij,nj->ni", rot, h) + np.cross(position, rp), energy
