"""Reaction wheels as an effector of the equations of motion (:mod:`flexsat.dynamics.effector`).

Wheel i spins about the body-fixed unit axis a_i (the columns of A, 3 x n_w) with speed Omega_i
relative to the body and rotor inertia J (the hub's mass properties include the wheels as if
locked; :mod:`flexsat.hardware.actuators` has the wheel set and its torque distribution). The
effector adds

* the states Omega (``wheel_speed``, rad/s) and the inputs tau (motor torques, N m);
* the momentum dh = J A Omega, so h = h_M + J A Omega;
* the kinetic energy J sum_i (Omega_i^2 / 2 + Omega_i a_i . omega);
* the mass-matrix term -J A A^T on the omega block (M_f = M - J A A^T, the free-wheel mass matrix);
* the torque -A (tau - f) on the hub, f_i = b Omega_i + c tanh(Omega_i / s) the bearing friction
  (viscous b, Coulomb c smoothed over s = 0.01 rad/s);
* Omega' = (tau - f) / J - A^T omega'  (each rotor: J (Omega_i' + a_i . omega') = tau_i - f_i).

Motors, friction and bearings are internal: with no external torque the whole system's inertial
angular momentum is constant (a test).

Imbalance (``[actuators] static_imbalance_kg_m``, ``dynamic_imbalance_kg_m2``), as Basilisk's
``reactionWheelStateEffector`` models it in its simple jitter model ``JitterSimple``
(src/simulation/dynamics/reactionWheels/reactionWheelStateEffector.cpp, ``updateContributions``: "imbalance
torque (simplified external)"): wheel i carries its angle theta_i (``wheel_angle``, rad, theta_i' = Omega_i,
theta_i(0) = 0) and its transverse axes turn with it,

    w2_i = cos(theta_i) w2_0,i + sin(theta_i) w3_0,i,   w2_0,i = a_i x e_x / |a_i x e_x|
    (a_i x e_y when |a_i x e_x| < 0.01),   w3_0,i = a_i x w2_0,i

(Basilisk's ``dcm_BW = dcm_BW0 M1(theta)^T`` and the axes of src/utilities/simIncludeRW.py ``create``); the static
imbalance U_s,i (kg m) puts the force F_i = U_s,i Omega_i^2 w2_i on the hub and the dynamic imbalance U_d,i
(kg m^2) the torque U_d,i Omega_i^2 w2_i, with the force's moment r_i x F_i about the hub centre (r_i the wheel's
position, ``wheel_positions_m``; zero by default). As in Basilisk these act on the hub as if external: the
imbalance's own momentum (U_s Omega w3 and U_d Omega w3 + r x U_s Omega w3, the offset mass's and the product of
inertia's) is not in the momentum bookkeeping, so the recorded momentum of hub and balanced wheels swings by
minus it, and their sum is constant to second order in the imbalance (a test). Balanced wheels carry no angles.
"""

from __future__ import annotations

import numpy as np

from ..dynamics.effector import Effector, Terms
from .actuators import ReactionWheels, bearing_friction

__all__ = ["ReactionWheelEffector", "transverse_axes"]


def transverse_axes(axes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(w2_0, w3_0), each wheel's transverse unit axes at theta = 0 (Basilisk's simIncludeRW ``create``: w2_0 =
    a x e_x normalized, a x e_y when |a x e_x| < 0.01; w3_0 = a x w2_0), shape (3, n_w) each.

    Parameters
    ----------
    axes : ndarray, shape (3, n_w)
        The spin axes A, unit columns.
    """
    a = np.asarray(axes, dtype=float).T
    w2 = np.cross(a, [1.0, 0.0, 0.0])
    small = np.linalg.norm(w2, axis=1) < 0.01
    w2[small] = np.cross(a[small], [0.0, 1.0, 0.0])
    w2 /= np.linalg.norm(w2, axis=1)[:, None]
    return w2.T, np.cross(a, w2).T


class ReactionWheelEffector(Effector):
    """A reaction-wheel set in the equations of motion (the module docstring).

    Parameters
    ----------
    wheels : ReactionWheels
        :class:`flexsat.hardware.actuators.ReactionWheels` (axes, J, friction b and c, smoothing s).
    """

    name = "reaction_wheels"
    block = "wheel_speed"
    section = "actuators"
    keys = ("type", "axes", "wheel_inertia", "max_torque", "max_speed_rpm", "viscous_friction", "coulomb_friction",
            "wheel_speed_bias_rpm", "wheel_bias_time_constant_s", "static_imbalance_kg_m", "dynamic_imbalance_kg_m2",
            "wheel_positions_m")
    drivers = ("wheel_inertia", "max_torque")
    inactive = (
        (keys[1:], lambda s: None if s["actuators"].type == "reaction_wheels" else
         "type = 'torque' applies the command to the hub and has no wheels; set type = 'reaction_wheels'"),
        (("wheel_bias_time_constant_s",), lambda s: None if s["actuators"].wheel_speed_bias_rpm is not None else
         "no wheel_speed_bias_rpm: the wheels are not biased; give wheel_speed_bias_rpm"),
        (("wheel_positions_m",), lambda s: None if s["actuators"].static_imbalance_kg_m is not None else
         "no static_imbalance_kg_m: the wheels' positions only give the static imbalance's moment arm; give "
         "static_imbalance_kg_m"),
    )

    @classmethod
    def from_settings(cls, settings, sections, inertia):
        """The wheels of ``[actuators] type = 'reaction_wheels'`` (:attr:`Actuators.wheels`), else None.

        Parameters
        ----------
        settings : Actuators
        sections : mapping
        inertia : ndarray
            Unused.
        """
        wheels = settings.wheels
        return None if wheels is None else cls(wheels)

    @classmethod
    def example(cls):
        """The default pyramid with viscous and Coulomb friction."""
        return cls(ReactionWheels(viscous=1e-3, coulomb=2e-3))

    def __init__(self, wheels) -> None:
        self.wheels = wheels

    def _speed_names(self) -> tuple[str, ...]:
        return tuple(f"wheel_speed_{i + 1}" for i in range(self.wheels.count))

    def _angle_names(self) -> tuple[str, ...]:
        return tuple(f"wheel_angle_{i + 1}" for i in range(self.wheels.count)) if self.wheels.imbalanced else ()

    def state_names(self) -> tuple[str, ...]:
        """The wheel speeds Omega_i (rad/s, relative to the body), then with an imbalance the wheel angles theta_i
        (rad)."""
        return self._speed_names() + self._angle_names()

    def blocks(self) -> tuple[tuple[str, tuple[str, ...]], ...]:
        """``wheel_speed``, then with an imbalance ``wheel_angle``."""
        angles = self._angle_names()
        return (("wheel_speed", self._speed_names()),) + ((("wheel_angle", angles),) if angles else ())

    def forcing_frequency(self) -> float:
        """The imbalance's frequency bound: the wheel speed limit (rad/s) with an imbalance, else 0."""
        return float(self.wheels.max_speed) if self.wheels.imbalanced else 0.0

    def input_names(self) -> tuple[str, ...]:
        """The motor torques tau_i (N m)."""
        return tuple(f"wheel_torque_{i + 1}" for i in range(self.wheels.count))

    def data(self) -> list[np.ndarray]:
        """The spin axes A (3 x n_w) and [J, b, c, s] (rotor inertia, viscous and Coulomb friction, smoothing speed);
        with an imbalance also [U_s; U_d] (2 x n_w), w2_0 and w3_0 (3 x n_w each, :func:`transverse_axes`) and the
        wheels' positions (3 x n_w, m)."""
        w = self.wheels
        out = [np.asarray(w.axes, dtype=float), np.array([[w.inertia], [w.viscous], [w.coulomb], [w.smoothing]])]
        if w.imbalanced:
            out += [np.vstack([w.static_imbalance, w.dynamic_imbalance]), *transverse_axes(w.axes),
                    np.asarray(w.positions, dtype=float)]
        return out

    def linear_data(self) -> list[np.ndarray]:
        """Friction left out of the stepper's linear part (tanh(Omega / s) linearized at rest would put
        c / s of damping on wheels spinning far from zero): the remainder carries all of it (and the imbalance,
        whose force is zero to first order at rest)."""
        out = self.data()
        out[1] = np.array([[self.wheels.inertia], [0.0], [0.0], [self.wheels.smoothing]])
        return out

    def mass(self, n_dof: int) -> np.ndarray:
        """-J A A^T on the omega block: the free-wheel mass matrix M - J A A^T.

        Parameters
        ----------
        n_dof : int
            6 + N.
        """
        w = self.wheels
        out = np.zeros((n_dof, n_dof))
        out[3:6, 3:6] = -w.inertia * w.axes @ w.axes.T
        return out

    def _speed(self, s: Terms):
        return s.x[: self.wheels.count]

    def _friction(self, s: Terms):
        coef = s.p[1]
        return bearing_friction(self._speed(s), coef[1], coef[2], coef[3], s.ca.tanh)

    def _imbalance(self, s: Terms):
        """(F, T): sum_i U_s,i Omega_i^2 w2_i and sum_i (r_i x U_s,i Omega_i^2 w2_i + U_d,i Omega_i^2 w2_i)."""
        ca, n = s.ca, self.wheels.count
        u, w2_0, w3_0, r = s.p[2:6]
        speed, angle = s.x[:n], s.x[n:]
        w2 = w2_0 * ca.repmat(ca.cos(angle).T, 3, 1) + w3_0 * ca.repmat(ca.sin(angle).T, 3, 1)
        square = ca.repmat((speed * speed).T, 3, 1)
        f = w2 * square * ca.repmat(u[0, :], 3, 1)
        t = w2 * square * ca.repmat(u[1, :], 3, 1)
        torque = ca.sum2(ca.cross(r, f) + t)
        return ca.sum2(f), torque

    def momentum(self, s: Terms):
        """(None, J A Omega): the rotors' momentum relative to the body, about the hub centre.

        Parameters
        ----------
        s : Terms
            The symbols of this evaluation of f.
        """
        axes, coef = s.p[:2]
        return None, coef[0] * s.ca.mtimes(axes, self._speed(s))

    def force(self, s: Terms):
        """(None, -A (tau - f)): the motors' and bearings' reaction on the hub; with an imbalance (F_u, -A (tau - f)
        + T_u), the imbalance's force and torque (the module docstring).

        Parameters
        ----------
        s : Terms
            The symbols of this evaluation of f.
        """
        axes = s.p[0]
        torque = -s.ca.mtimes(axes, s.u - self._friction(s))
        if not self.wheels.imbalanced:
            return None, torque
        force, imbalance = self._imbalance(s)
        return force, torque + imbalance

    def rates(self, s: Terms, acceleration):
        """Omega' = (tau - f) / J - A^T omega' (and with an imbalance theta' = Omega).

        Parameters
        ----------
        s : Terms
            The symbols of this evaluation of f.
        acceleration : SX, shape (6 + N,)
            nu'.
        """
        axes, coef = s.p[:2]
        speed = (s.u - self._friction(s)) / coef[0] - s.ca.mtimes(axes.T, acceleration[3:6])
        return s.ca.vertcat(speed, self._speed(s)) if self.wheels.imbalanced else speed

    def energy(self, s: Terms):
        """J sum_i (Omega_i^2 / 2 + Omega_i a_i . omega), J.

        Parameters
        ----------
        s : Terms
            The symbols of this evaluation of f.
        """
        axes, coef = s.p[:2]
        ca, speed = s.ca, self._speed(s)
        return coef[0] * (0.5 * ca.dot(speed, speed) + ca.dot(speed, ca.mtimes(axes.T, s.body_rate)))
