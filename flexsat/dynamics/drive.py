"""Sun-tracking arrays: the hybrid-coordinate equations with the drive angles turning (issue #25).

Each panel i turns about the body x axis at the prescribed drive rate beta_i' (a drive motor holds
it), so its angle beta_i(t) is a state. In the coordinates [V, omega, eta'] of :mod:`flexsat.dynamics.equations`
the kinetic energy is T = T_hub + sum_i T_i with

    T_i = w_i' P_i(beta_i) w_i / 2 + w_i' D_i(beta_i) eta' + (panel i's share of eta' M_ee eta' / 2),
    w_i = [V, omega + beta_i' e_x],  P_i(beta) = B P_i(0) B',  D_i(beta) = B D_i(0),  B = B(beta_i)

(:func:`flexsat.structure.assembly.drive_block`): panel i sees the hub's velocity and the hub's angular velocity
plus its own drive rate; its share of M_rr (P_i) and its coupling with the flexible coordinates
(D_i = M_rA,i Phi_i, the panel's rows of the Ritz coupling times the panel's part of the modal
matrix) turn with it, while M_ee (the panels' own mass in the flexible coordinates), K and C do
not. The momenta [p, h] = sum of dT/dw_i (h includes the arrays' spin) and pi_eta = dT/deta' obey

    p' + omega x p = F,   h' + omega x h + V x p = T,   pi_eta' = -C eta' - K eta,

the first two because the motor torque is internal, so with F = T = 0 the inertial momenta R p and
R h + r_o x R p stay constant while the arrays turn (the drive's reaction on the hub is in h).
With dB/dbeta = G B, G = diag([e_x]x, [e_x]x), and beta_i'' = 0,

    d/dt (B P B') = beta' (G B P B' - B P B' G),   d/dt (B D) = beta' G B D,

so M(beta) nu' = [F - omega x p, T - omega x h - V x p, -C eta' - K eta] - sum_i beta_i' Q_i with
Q_i = [(G P_i - P_i G) w_i + G D_i eta'; -D_i' G w_i] (the matrices at beta_i).

Two sets of flexible coordinates use these equations: the kept global modes of a reduced model
(:meth:`DriveDynamics.from_model`: a fixed Ritz subspace, the modes at the initial angles) and all the
panels' constrained Ritz coefficients A of Eq. (28) (:meth:`DriveDynamics.from_matrices`: the exact
hybrid-coordinate equations of the Ritz model, the reference the reduced model is checked against).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..common.rotations import quat_from_rotvec, quat_multiply, quat_to_matrix
from ..model.reduced import ReducedModel
from ..structure.assembly import SystemMatrices, drive_block
from .equations import bortz_rate, generalized_forces, rotate_by_rotvec
from .layout import StateLayout

__all__ = ["DriveDynamics"]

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
