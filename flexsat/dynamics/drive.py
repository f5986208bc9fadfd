"""Sun-tracking arrays: the drive angles as an effector of :class:`flexsat.dynamics.equations.Equations` (#25, #36).

Each panel i turns about the body x axis at the prescribed drive rate beta_i' (a drive motor holds it), so its
angle beta_i(t) = beta_i0 + delta_i is a state (the effector's states are the angles turned since t = 0, delta_i,
so that at rest the mass matrix is the reduced model's). In the coordinates [V, omega, eta'] of the equations the
kinetic energy is T = T_hub + sum_i T_i with

    T_i = w_i' P_i(beta_i) w_i / 2 + w_i' D_i(beta_i) eta' + (panel i's share of eta' M_ee eta' / 2),
    w_i = [V, omega + beta_i' e_x],  P_i(beta) = B P_i(0) B',  D_i(beta) = B D_i(0),  B = B(beta_i)

(:func:`flexsat.structure.assembly.drive_block`): panel i sees the hub's velocity and the hub's angular velocity
plus its own drive rate; its share of M_rr (P_i) and its coupling with the flexible coordinates (D_i = M_rA,i Phi_i,
the panel's rows of the Ritz coupling times the panel's part of the modal matrix) turn with it, while M_ee, K and
C do not. The effector adds to the equations

* ``mass_change``: M(beta) - M(beta_0), i.e. sum_i (P_i(beta_i) - P_i(beta_i0)) and D_i(beta_i) - D_i(beta_i0);
* ``momentum``: (M(beta) - M(beta_0))[:6] nu + sum_i P_i r_i, r_i = beta_i' e_x on the rotation (the arrays' spin),
  so that [p, h] = sum dT/dw_i (the drive motor's torque is internal: in free motion the inertial momenta stay
  constant while the arrays turn);
* ``velocity_forces``: with dB/dbeta = G B, G = diag([e_x]x, [e_x]x) and beta_i'' = 0,
  d/dt (B P B') = beta' (G B P B' - B P B' G), d/dt (B D) = beta' G B D, so the momenta's rate beyond M nu' gives
  -sum_i beta_i' Q_i, Q_i = [(G P_i - P_i G) w_i + G D_i eta'; -D_i' G w_i] (the matrices at beta_i);
* ``energy``: T - nu' M(beta_0) nu / 2 (the arrays' spin included; not conserved: the drive does work);
* ``rates``: delta_i' = beta_i'.

Every other effector then sees the current mass properties (``Terms.inertia_change``: the gravity gradient's
inertia at the current drive angles) and is evaluated at every stage of the integrator. The drive motors' torques
(:meth:`TurningArrays.motor_torque`) come from Lagrange's equation for beta_i. The flexible coordinates are the kept
global modes of the starting angles, a fixed Ritz subspace.
"""

from __future__ import annotations

import numpy as np

from ..model.reduced import ReducedModel
from .effector import Effector, Terms

__all__ = ["TurningArrays"]


def _turn(ca, beta):
    """B(beta) = diag(R_x(beta), R_x(beta)) (:func:`flexsat.structure.assembly.drive_block`), SX, shape (6, 6)."""
    c, s = ca.cos(beta), ca.sin(beta)
    rot = ca.vertcat(ca.horzcat(1.0, 0.0, 0.0), ca.horzcat(0.0, c, -s), ca.horzcat(0.0, s, c))
    return ca.diagcat(rot, rot)


def _generator(ca, v):
    """G v, G = diag([e_x]x, [e_x]x): e_x x v on each 3-block of a 6-vector (SX)."""
    return ca.vertcat(0.0, -v[2], v[1], 0.0, -v[5], v[4])


class TurningArrays(Effector):
    """The panels turning at constant drive rates (module docstring); states delta_i = beta_i - beta_i0, rad.

    Parameters
    ----------
    rigid : sequence of ndarray, shape (6, 6)
        Each panel's share of M_rr at beta = 0, kg and kg m^2.
    coupling : sequence of ndarray, shape (6, N)
        Each panel's coupling D_i(0) with the flexible coordinates at beta = 0.
    start : sequence of float
        beta_i0, rad.
    rates : sequence of float
        beta_i', rad/s.
    """

    name = "turning_arrays"
    block = "drive_turned"

    def __init__(self, rigid, coupling, start, rates) -> None:
        self.rigid = tuple(np.array(p, dtype=float) for p in rigid)
        self.coupling = tuple(np.array(d, dtype=float).reshape(6, -1) for d in coupling)
        self.start = np.array(start, dtype=float)
        self.drive_rates = np.array(rates, dtype=float)
        if not (len(self.rigid) == len(self.coupling) == self.start.size == self.drive_rates.size):
            raise ValueError("turning arrays: one rigid share, coupling, start angle and rate per panel")

    @classmethod
    def from_model(cls, model: ReducedModel, rate: float) -> TurningArrays:
        """The kept global modes as the flexible coordinates, every panel at ``rate`` (rad/s) from its drive angle.

        D_i(0) = M_rA,i(0) Phi_i: the panel's coupling at beta = 0 times its part of the modal matrix.

        Parameters
        ----------
        model : ReducedModel
        rate : float
            beta', rad/s.
        """
        mats = model.modes.matrices
        phi = model.modes.vectors[6:, : model.n_modes]
        coupling = [mats.coupling(side, beta=0.0) @ phi[sl.start - 6 : sl.stop - 6] for side, sl, _ in mats.blocks()]
        n_p = len(coupling)
        return cls(mats.panel_rigid[:n_p], coupling, mats.drive_angles[:n_p], (float(rate),) * n_p)

    @property
    def n_panels(self) -> int:
        return len(self.rigid)

    def state_names(self) -> tuple[str, ...]:
        return tuple(f"drive_turned_{i + 1}" for i in range(self.n_panels))

    def tag(self) -> str:
        return f"{self.name}{self.n_panels}"

    def data(self) -> list[np.ndarray]:
        """[beta_i0, beta_i'] per panel (n_p x 2), then each panel's [P_i(0) D_i(0)] (6 x (6 + N))."""
        return [np.column_stack([self.start, self.drive_rates])] + [np.hstack([p, d]) for p, d in
                                                              zip(self.rigid, self.coupling, strict=True)]

    def angles(self, turned: np.ndarray) -> np.ndarray:
        """beta_i = beta_i0 + delta_i, rad, from the states (any leading shape).

        Parameters
        ----------
        turned : ndarray, shape (..., n_p)
        """
        return self.start + np.asarray(turned, dtype=float)

    def _panels(self, s: Terms):
        """Per panel (beta_i', P_i(beta_i), D_i(beta_i), P_i(beta_i0), D_i(beta_i0)), SX."""
        ca, table = s.ca, s.p[0]
        out = []
        for i, both in enumerate(s.p[1:]):
            p0, d0 = both[:, :6], both[:, 6:]
            now, then = _turn(ca, table[i, 0] + s.x[i]), _turn(ca, table[i, 0])
            out.append((table[i, 1], ca.mtimes([now, p0, now.T]), ca.mtimes(now, d0), ca.mtimes([then, p0, then.T]),
                        ca.mtimes(then, d0)))
        return out

    def mass_change(self, s: Terms):
        """M(beta) - M(beta_0) over [V, omega, eta'] (zero on the modal block)."""
        ca = s.ca
        n = s.modal.shape[0]
        change = ca.SX.zeros(6 + n, 6 + n)
        for _, p, d, p0, d0 in self._panels(s):
            change[:6, :6] += p - p0
            if n:
                change[:6, 6:] += d - d0
                change[6:, :6] += (d - d0).T
        return change

    def _spin(self, s: Terms, rate):
        return s.ca.vertcat(0.0, 0.0, 0.0, rate, 0.0, 0.0)

    def momentum(self, s: Terms):
        """(dp, dh): (M(beta) - M(beta_0))[:6] nu + sum_i P_i r_i (the arrays' spin)."""
        ca = s.ca
        nu6 = ca.vertcat(s.velocity, s.body_rate)
        total = ca.SX.zeros(6)
        for rate, p, d, p0, d0 in self._panels(s):
            total += ca.mtimes(p - p0, nu6) + ca.mtimes(p, self._spin(s, rate))
            if s.modal.shape[0]:
                total += ca.mtimes(d - d0, s.modal_rate)
        return total[:3], total[3:]

    def velocity_forces(self, s: Terms):
        """-sum_i beta_i' Q_i (module docstring), on [F, T, modal]."""
        ca = s.ca
        n = s.modal.shape[0]
        nu6 = ca.vertcat(s.velocity, s.body_rate)
        out = ca.SX.zeros(6 + n)
        for rate, p, d, _, _ in self._panels(s):
            w = nu6 + self._spin(s, rate)
            gw = _generator(ca, w)
            rigid = _generator(ca, ca.mtimes(p, w)) - ca.mtimes(p, gw)
            if n:
                rigid += _generator(ca, ca.mtimes(d, s.modal_rate))
                out[6:] += rate * ca.mtimes(d.T, gw)
            out[:6] -= rate * rigid
        return out

    def energy(self, s: Terms):
        """T - nu' M(beta_0) nu / 2: nu' dM nu / 2 + sum_i (r_i' P_i nu6 + r_i' P_i r_i / 2 + r_i' D_i eta'), J."""
        ca = s.ca
        nu6 = ca.vertcat(s.velocity, s.body_rate)
        total = 0.0
        for rate, p, d, p0, d0 in self._panels(s):
            r = self._spin(s, rate)
            total += 0.5 * ca.dot(nu6, ca.mtimes(p - p0, nu6)) + ca.dot(r, ca.mtimes(p, nu6)) \
                + 0.5 * ca.dot(r, ca.mtimes(p, r))
            if s.modal.shape[0]:
                total += ca.dot(nu6, ca.mtimes(d - d0, s.modal_rate)) + ca.dot(r, ca.mtimes(d, s.modal_rate))
        return total

    def state_at(self, t: float) -> np.ndarray:
        """delta_i(t) = beta_i' t, rad: the angles turned at the constant drive rates (a function of the time alone).

        Parameters
        ----------
        t : float
            s.
        """
        return self.drive_rates * float(t)

    def rates(self, s: Terms, acceleration):
        """delta_i' = beta_i'."""
        return s.p[0][:, 1]

    def motor_torque(self, s: Terms, acceleration):
        """The motor torque on each array about x that holds its rate, N m (its reaction -tau e_x acts on the hub):
        Lagrange's equation for beta_i, tau_i = d/dt (dT/dbeta_i') - dT/dbeta_i with dT/dbeta_i' =
        [P_i w_i + D_i eta']_theta_x, so (beta_i'' = 0)
        tau_i = [P_i w_i' - beta_i' P_i G w_i + D_i eta'']_theta_x - w_i' G (P_i w_i + D_i eta').

        Parameters
        ----------
        s : Terms
        acceleration : SX, shape (6 + N,)
            nu'.

        Returns
        -------
        SX, shape (n_p,)
        """
        ca = s.ca
        n = s.modal.shape[0]
        nu6 = ca.vertcat(s.velocity, s.body_rate)
        out = []
        for rate, p, d, _, _ in self._panels(s):
            w = nu6 + self._spin(s, rate)
            gw = _generator(ca, w)
            momentum = ca.mtimes(p, w)
            rate_of = ca.mtimes(p, acceleration[:6]) - rate * ca.mtimes(p, gw)
            if n:
                momentum += ca.mtimes(d, s.modal_rate)
                rate_of += ca.mtimes(d, acceleration[6:])
            out.append(rate_of[3] + ca.dot(gw, momentum))
        return ca.vertcat(*out)

    def torque_function(self, eq):
        """The casadi Function (y, u, t, q, *data) -> :meth:`motor_torque` (N m, shape (n_p, 1)) of the equations
        ``eq`` this effector is among (:meth:`flexsat.dynamics.equations.Equations.effector_output`: built once per
        process and structure), at the accelerations of the state and the held input.

        Parameters
        ----------
        eq : Equations
        """
        return eq.effector_output("drive_torque", self, lambda terms, parts: self.motor_torque(terms,
                                                                                               parts.acceleration()))

    def turned_mass(self, model: ReducedModel, beta) -> np.ndarray:
        """The reduced model's mass matrix with the panels at the drive angles ``beta`` (rad, one per panel, or one
        for all), M(beta_0) + :meth:`mass_change` evaluated, shape (6 + N, 6 + N).

        Parameters
        ----------
        model : ReducedModel
            The model this effector was built from.
        beta : float or array_like, shape (n_p,)
        """
        from .equations import mass_change_at

        turned = np.broadcast_to(np.asarray(beta, dtype=float), (self.n_panels,)) - self.start
        mass = model.mass + mass_change_at(self, model.n_modes, turned)
        return 0.5 * (mass + mass.T)
