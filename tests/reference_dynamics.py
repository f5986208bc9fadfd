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
from functools import cached_property

import numpy as np

from flexsat.common.rotations import quat_from_rotvec, quat_multiply, quat_to_matrix
from flexsat.dynamics.layout import StateLayout
from flexsat.model.reduced import ReducedModel
from flexsat.structure.assembly import SystemMatrices, drive_block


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


# -- turning arrays (issue #25): the numpy hybrid-coordinate equations flexsat.dynamics.drive had until issue 36 ------
#
# Each panel turns about body x at beta_i'; T_i = w_i' P_i(beta_i) w_i / 2 + w_i' D_i(beta_i) eta' + ...,
# w_i = [V, omega + beta_i' e_x], P_i(beta) = B P_i(0) B', D_i(beta) = B D_i(0); M(beta) nu' = [F - omega x p,
# T - omega x h - V x p, -C eta' - K eta] - sum_i beta_i' Q_i, Q_i = [(G P_i - P_i G) w_i + G D_i eta'; -D_i' G w_i].
# Kept here as the independent check of the TurningArrays effector (and, with from_matrices, the exact equations
# of the panels' Ritz coefficients the reduced model is checked against).


#: G = diag([e_x]x, [e_x]x): dB/dbeta = G B.
_GEN = np.zeros((6, 6))
_GEN[1, 2], _GEN[2, 1], _GEN[4, 5], _GEN[5, 4] = -1.0, 1.0, -1.0, 1.0


@dataclass(frozen=True)
class DriveDynamics:
    """Right-hand side with the arrays turning; state y = [r_o (3), phi (3), eta (N), V (3), omega (3),
    eta' (N), beta (n_p)], the layout of :class:`flexsat.dynamics.equations.NonlinearDynamics` with each panel's
    drive angle (rad) appended.

    Parameters
    ----------
    hub : ndarray, shape (6, 6)
        The hub's share of M_rr, kg and kg m^2.
    panel_rigid : tuple of ndarray, shape (6, 6)
        Each panel's share of M_rr at beta = 0.
    panel_coupling : tuple of ndarray, shape (6, N)
        Each panel's coupling D_i(0) with the flexible coordinates at beta = 0.
    flexible_mass, stiffness, damping : ndarray, shape (N, N)
        M_ee, K and C of the flexible coordinates (independent of beta).
    rates : tuple of float
        Each panel's drive rate beta_i', rad/s.
    """

    hub: np.ndarray
    panel_rigid: tuple[np.ndarray, ...]
    panel_coupling: tuple[np.ndarray, ...]
    flexible_mass: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray
    rates: tuple[float, ...]

    @classmethod
    def from_model(cls, model: ReducedModel, rate: float) -> DriveDynamics:
        """The kept global modes as the flexible coordinates (eta), both panels at ``rate`` (rad/s).

        D_i(0) = B(beta_i0)' M_rA,i(beta_i0) Phi_i: the panel's coupling at its initial angle turned back.

        Parameters
        ----------
        model : ReducedModel
        rate : float
            beta', rad/s.
        """
        mats = model.modes.matrices
        phi = model.modes.vectors[6:, : model.n_modes]
        coupling = []
        for side, sl, _ in mats.blocks():
            c0 = mats.coupling(side, beta=0.0)
            coupling.append(c0 @ phi[sl.start - 6 : sl.stop - 6])
        return cls(mats.hub_mass, mats.panel_rigid, tuple(coupling), model.mass[6:, 6:].copy(),
                   model.stiffness[6:, 6:].copy(), model.damping_matrix[6:, 6:].copy(),
                   (float(rate),) * len(coupling))

    @classmethod
    def from_matrices(cls, mats: SystemMatrices, rate: float) -> DriveDynamics:
        """All the panels' Ritz coefficients A as the flexible coordinates (no damping): the exact
        hybrid-coordinate equations of the Ritz model.

        Parameters
        ----------
        mats : SystemMatrices
        rate : float
            beta', rad/s.
        """
        k, m = mats.full()
        coupling = []
        for side, sl, _ in mats.blocks():
            c = np.zeros((6, mats.size - 6))
            c[:, sl.start - 6 : sl.stop - 6] = mats.coupling(side, beta=0.0)
            coupling.append(c)
        return cls(mats.hub_mass, mats.panel_rigid, tuple(coupling), m[6:, 6:].copy(), k[6:, 6:].copy(),
                   np.zeros_like(k[6:, 6:]), (float(rate),) * len(coupling))

    @property
    def n_modes(self) -> int:
        """N, the flexible coordinates."""
        return self.flexible_mass.shape[0]

    @property
    def n_panels(self) -> int:
        return len(self.panel_rigid)

    @cached_property
    def layout(self) -> StateLayout:
        """The state's named slices ([r_o, phi, eta, V, omega, eta'] then the block ``drive_angle``)."""
        names = tuple(f"drive_angle_{i + 1}" for i in range(self.n_panels))
        return StateLayout(self.n_modes, extra=(("drive_angle", names),))

    def _parts(self, beta: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
        rigid, coupling = [], []
        for p0, d0, b in zip(self.panel_rigid, self.panel_coupling, beta.tolist(), strict=True):
            blk = drive_block(b)
            rigid.append(blk @ p0 @ blk.T)
            coupling.append(blk @ d0)
        return rigid, coupling

    def _assemble(self, nu: np.ndarray, beta: np.ndarray):
        """M(beta), the momenta [p, h] and pi_eta, and the drive terms sum_i beta_i' Q_i at (nu, beta)."""
        n = self.n_modes
        rigid, coupling = self._parts(beta)
        mass = np.empty((6 + n, 6 + n))
        mass[:6, :6] = self.hub
        mass[:6, 6:] = 0.0
        eta_dot = nu[6:]
        pr = self.hub @ nu[:6]
        pe = self.flexible_mass @ eta_dot
        drive = np.zeros(6 + n)
        for p_b, d_b, rate in zip(rigid, coupling, self.rates, strict=True):
            mass[:6, :6] += p_b
            mass[:6, 6:] += d_b
            w = nu[:6].copy()
            w[3] += rate
            d_eta = d_b @ eta_dot
            pw = p_b @ w
            pr += pw + d_eta
            pe += d_b.T @ w
            if rate != 0.0:
                gw = _GEN @ w
                drive[:6] += rate * (_GEN @ pw - p_b @ gw + _GEN @ d_eta)
                drive[6:] -= rate * (d_b.T @ gw)
        mass[6:, :6] = mass[:6, 6:].T
        mass[6:, 6:] = self.flexible_mass
        return mass, pr, pe, drive

    def mass(self, beta: np.ndarray) -> np.ndarray:
        """M(beta) over [V, omega, eta'], shape (6 + N, 6 + N).

        Parameters
        ----------
        beta : array_like, shape (n_p,)
            Drive angles, rad.
        """
        mass = self._assemble(np.zeros(6 + self.n_modes), np.asarray(beta, dtype=float))[0]
        return 0.5 * (mass + mass.T)

    def momenta(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Body-frame p (kg m/s), h about o including the arrays' spin (kg m^2/s) and pi_eta.

        Parameters
        ----------
        y : ndarray, shape (12 + 2 N + n_p,)
        """
        lay = self.layout
        _, pr, pe, _ = self._assemble(y[lay.nu], y[lay.drive_angle])
        return pr[:3], pr[3:], pe

    def rhs(self, t: float, y: np.ndarray, rot_start: np.ndarray, torque: np.ndarray,
            force: np.ndarray) -> np.ndarray:
        """dy/dt (module docstring) with R_k = ``rot_start`` and the torque (N m) and force (N) held.

        Parameters
        ----------
        t : float
            s.
        y : ndarray, shape (12 + 2 N + n_p,)
        rot_start : ndarray, shape (3, 3)
        torque, force : ndarray, shape (3,)
            Body axes.
        """
        lay = self.layout
        eta, nu, beta = y[lay.modal], y[lay.nu], y[lay.drive_angle]
        mass, pr, _, drive = self._assemble(nu, beta)
        gen = generalized_forces(nu, pr, torque, force, -self.damping @ nu[6:] - self.stiffness @ eta)
        out = np.empty_like(y)
        out[lay.nu] = np.linalg.solve(mass, gen - drive)
        out[lay.modal] = nu[6:]
        phi = y[lay.attitude]
        out[lay.attitude] = bortz_rate(phi, nu[3:6])
        out[lay.position] = rot_start @ rotate_by_rotvec(phi, nu[:3])
        out[lay.drive_angle] = self.rates
        return out

    def drive_torque(self, y: np.ndarray, y_dot: np.ndarray) -> np.ndarray:
        """The motor torque on each array about x that holds its rate, N m (its reaction -tau e_x acts on
        the hub): Lagrange's equation for beta_i, tau_i = d/dt (dT/dbeta_i') - dT/dbeta_i with
        dT/dbeta_i' = [P_i w_i + D_i eta']_theta_x, so (beta_i'' = 0)
        tau_i = [P_i w_i' - beta_i' P_i G w_i + D_i eta'']_theta_x - w_i' G (P_i w_i + D_i eta').

        Parameters
        ----------
        y : ndarray, shape (12 + 2 N + n_p,)
            State.
        y_dot : ndarray, shape (12 + 2 N + n_p,)
            Its derivative (:meth:`rhs`).

        Returns
        -------
        ndarray, shape (n_p,)
        """
        lay = self.layout
        nu, beta = y[lay.nu], y[lay.drive_angle]
        nu_dot = y_dot[lay.nu]
        rigid, coupling = self._parts(beta)
        out = np.empty(self.n_panels)
        for i, (p_b, d_b, rate) in enumerate(zip(rigid, coupling, self.rates, strict=True)):
            w = nu[:6].copy()
            w[3] += rate
            gw = _GEN @ w
            momentum = p_b @ w + d_b @ nu[6:]
            rate_of = p_b @ nu_dot[:6] - rate * (p_b @ gw) + d_b @ nu_dot[6:]
            out[i] = rate_of[3] + gw @ momentum  # (G w) . m = -w' G m
        return out

    def inertial_momenta(self, y: np.ndarray, quaternion: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Inertial R p (kg m/s) and R h + r_o x R p about the origin (kg m^2/s), R = R_k exp([phi]x).

        Parameters
        ----------
        y : ndarray, shape (12 + 2 N + n_p,)
        quaternion : ndarray, shape (4,)
            R_k.
        """
        p, h, _ = self.momenta(y)
        lay = self.layout
        rot = quat_to_matrix(quat_multiply(quaternion, quat_from_rotvec(y[lay.attitude])))
        rp = rot @ p
        return rp, rot @ h + np.cross(y[lay.position], rp)

    def energy(self, y: np.ndarray) -> float:
        """T + U, J: T = nu_ext' M_ext nu_ext / 2 over [V, omega, eta', beta'] (the arrays' spin
        included), U = eta' K eta / 2. Not conserved while the arrays turn: the drive does work.

        Parameters
        ----------
        y : ndarray, shape (12 + 2 N + n_p,)
        """
        lay = self.layout
        nu, beta = y[lay.nu], y[lay.drive_angle]
        rigid, coupling = self._parts(beta)
        eta_dot = nu[6:]
        kinetic = 0.5 * (nu[:6] @ self.hub @ nu[:6] + eta_dot @ self.flexible_mass @ eta_dot)
        for p_b, d_b, rate in zip(rigid, coupling, self.rates, strict=True):
            w = nu[:6].copy()
            w[3] += rate
            kinetic += 0.5 * w @ p_b @ w + w @ d_b @ eta_dot
        eta = y[lay.modal]
        return float(kinetic + 0.5 * eta @ self.stiffness @ eta)

    def system_momentum_energy(self, quaternion: np.ndarray, position: np.ndarray, velocity: np.ndarray,
                               body_rate: np.ndarray, modal: np.ndarray, modal_rate: np.ndarray,
                               beta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Whole-system inertial angular momentum (N m s) and energy (J) along a run (time along axis 0).

        Parameters
        ----------
        quaternion : ndarray, shape (n, 4)
        position, velocity, body_rate : ndarray, shape (n, 3)
        modal, modal_rate : ndarray, shape (n, N)
        beta : ndarray, shape (n, n_p)
            rad.
        """
        out = np.empty((quaternion.shape[0], 3))
        energy = np.empty(quaternion.shape[0])
        zero = np.zeros(3)
        for k in range(out.shape[0]):
            y = np.concatenate([position[k], zero, modal[k], velocity[k], body_rate[k], modal_rate[k], beta[k]])
            out[k] = self.inertial_momenta(y, quaternion[k])[1]
            energy[k] = self.energy(y)
        return out, energy
