"""The independent hand-written numpy equations of motion: the check on the generated ones.

flexsat's equations are written once, symbolically (:class:`flexsat.dynamics.equations.Equations`);
these are the earlier numpy implementations, kept here, in the tests only, as the independent check
(the generated right-hand side, linear part, momentum and energy must agree with them).

Nonlinear model (Boltzmann–Hamel, quasi-velocities nu = [V, omega, eta']): M nu' = [F - omega x p,
T - omega x h - V x p, -C eta' - K eta], [p, h] = M[:6] nu; phi' by Bortz's equation; r_o' = R_k exp([phi]x) V.
Reaction wheels: h += J A Omega, (M - J A A^T on the omega block) nu' = [..., T - omega x h - V x p - A (tau - f),
...], Omega' = (tau - f) / J - A^T omega'.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flexsat.common.rotations import quat_from_rotvec, quat_multiply, quat_to_matrix
from flexsat.model.reduced import ReducedModel


def bortz_rate(phi: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """phi' = omega + phi x omega / 2 + c(|phi|) phi x (phi x omega), c(a) = (1 - (a/2) cot(a/2)) / a^2."""
    phi, omega = np.asarray(phi, dtype=float), np.asarray(omega, dtype=float)
    a = float(np.linalg.norm(phi))
    c = 1.0 / 12.0 + a * a / 720.0 if a < 1e-4 else (1.0 - 0.5 * a / math.tan(0.5 * a)) / (a * a)
    return omega + 0.5 * np.cross(phi, omega) + c * np.cross(phi, np.cross(phi, omega))


def rotate_by_rotvec(phi: np.ndarray, v: np.ndarray) -> np.ndarray:
    """exp([phi]x) v (Rodrigues)."""
    phi, v = np.asarray(phi, dtype=float), np.asarray(v, dtype=float)
    a = float(np.linalg.norm(phi))
    if a < 1e-4:
        sa, ca = 1.0 - a * a / 6.0, 0.5 - a * a / 24.0
    else:
        sa, ca = math.sin(a) / a, (1.0 - math.cos(a)) / (a * a)
    return v + sa * np.cross(phi, v) + ca * np.cross(phi, np.cross(phi, v))


def generalized_forces(nu, momenta, torque, force, modal):
    """[F - omega x p, T - omega x h - V x p, modal] with np.cross."""
    v, w = nu[:3], nu[3:6]
    p, h = momenta[:3], momenta[3:]
    return np.concatenate([np.asarray(force) - np.cross(w, p), np.asarray(torque) - np.cross(w, h) - np.cross(v, p),
                           modal])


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

class WheelDynamics:
    """Right-hand side of the large-angle model with reaction wheels, for one control interval.

    State [y, Omega]: y in the layout of :class:`flexsat.dynamics.equations.NonlinearDynamics`
    ([r_o, phi, eta, V, omega, eta']) and the wheel speeds Omega (rad/s, relative to the body).

    Parameters
    ----------
    model : ReducedModel
    wheels : ReactionWheels
    """

    def __init__(self, model: ReducedModel, wheels) -> None:
        self.n = model.n_modes
        self.wheels = wheels
        self.mass = model.mass
        free = model.mass.copy()
        free[3:6, 3:6] -= wheels.inertia * wheels.axes @ wheels.axes.T
        if np.min(np.linalg.eigvalsh(0.5 * (free + free.T))) <= 0.0:
            raise ValueError("too large: the hub with free wheels has no "
                                 "positive inertia left (J A A^T must stay below the hub's inertia)")
        self.free_inv = np.linalg.inv(free)
        self.stiffness = np.diag(model.stiffness)[6:].copy()
        self.damping = np.diag(model.damping_matrix)[6:].copy()

    def rhs(self, t: float, z: np.ndarray, rot_start: np.ndarray, motor: np.ndarray, torque: np.ndarray,
            force: np.ndarray) -> np.ndarray:
        """d[y, Omega]/dt with the motor torques (N m per wheel), the external torque (N m) and force
        (N, body axes) held; ``rot_start`` is R_k (3 x 3).

        Parameters
        ----------
        t : float
            s (autonomous).
        z : ndarray, shape (12 + 2 N + n_w,)
        rot_start : ndarray, shape (3, 3)
        motor : ndarray, shape (n_w,)
        torque, force : ndarray, shape (3,)
        """
        n, w = self.n, self.wheels
        y, speed = z[: 12 + 2 * n], z[12 + 2 * n :]
        nu = y[6 + n :]
        pm = self.mass[:6] @ nu
        pm[3:] += w.inertia * (w.axes @ speed)  # h = h_M + J A Omega
        net = motor - (w.viscous * speed + w.coulomb * np.tanh(speed / 0.01))  # written here: independent
        gen = generalized_forces(nu, pm, torque - w.axes @ net, force,
                                 -self.damping * nu[6:] - self.stiffness * y[6 : 6 + n])
        out = np.empty_like(z)
        acc = self.free_inv @ gen
        out[6 + n : 12 + 2 * n] = acc
        out[6 : 6 + n] = nu[6:]
        out[3:6] = bortz_rate(y[3:6], nu[3:6])
        out[0:3] = rot_start @ rotate_by_rotvec(y[3:6], nu[:3])
        out[12 + 2 * n :] = net / w.inertia - w.axes.T @ acc[3:6]
        return out


def wheel_linear_system(model: ReducedModel, wheels) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The linear part of the model with reaction wheels, state [q, q', Omega], input [T, F, tau]:
    M_f q'' + C q' + K q = B_q [T - A tau, F] with M_f the free-wheel mass matrix (M - J A A' on the
    omega block), and Omega' = tau / J - A' omega' (:mod:`flexsat.hardware.actuators`).

    Parameters
    ----------
    model : ReducedModel
    wheels : ReactionWheels

    Returns
    -------
    A : ndarray, shape (2 (6 + N) + n_w, same)
    B : ndarray, shape (same, 6 + n_w)
    M_f^-1 : ndarray, shape (6 + N, 6 + N)
    """
    from flexsat.model.reduced import first_order

    axes, inertia = wheels.axes, wheels.inertia
    nw, nd = axes.shape[1], model.n_dof
    free = model.mass.copy()
    free[3:6, 3:6] -= inertia * axes @ axes.T
    bq = np.zeros((nd, 6 + nw))
    bq[:, :6] = model.input_matrix
    bq[:, 6:] = -model.input_matrix[:, 0:3] @ axes  # the motors' reaction on the hub, -A tau
    a_q, b_q = first_order(free, model.damping_matrix, model.stiffness, bq)
    ns = 2 * nd
    a = np.zeros((ns + nw, ns + nw))
    b = np.zeros((ns + nw, 6 + nw))
    a[:ns, :ns], b[:ns] = a_q, b_q
    omega_rows = slice(nd + 3, nd + 6)
    a[ns:, :ns] = -axes.T @ a_q[omega_rows]
    b[ns:] = -axes.T @ b_q[omega_rows]
    b[ns:, 6:] += np.eye(nw) / inertia
    return a, b, np.linalg.inv(free)


