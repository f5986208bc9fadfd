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
"""

from __future__ import annotations

import numpy as np

from ..dynamics.effector import Effector, Terms
from .actuators import ReactionWheels, bearing_friction

__all__ = ["ReactionWheelEffector"]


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
            "wheel_speed_bias_rpm", "wheel_bias_time_constant_s")
    drivers = ("wheel_inertia", "max_torque")
    inactive = (
        (keys[1:], lambda s: None if s["actuators"].type == "reaction_wheels" else
         "type = 'torque' applies the command to the hub and has no wheels; set type = 'reaction_wheels'"),
        (("wheel_bias_time_constant_s",), lambda s: None if s["actuators"].wheel_speed_bias_rpm is not None else
         "no wheel_speed_bias_rpm: the wheels are not biased; give wheel_speed_bias_rpm"),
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

    def state_names(self) -> tuple[str, ...]:
        """The wheel speeds Omega_i (rad/s, relative to the body)."""
        return tuple(f"wheel_speed_{i + 1}" for i in range(self.wheels.count))

    def input_names(self) -> tuple[str, ...]:
        """The motor torques tau_i (N m)."""
        return tuple(f"wheel_torque_{i + 1}" for i in range(self.wheels.count))

    def data(self) -> list[np.ndarray]:
        """The spin axes A (3 x n_w) and [J, b, c, s] (rotor inertia, viscous and Coulomb friction, smoothing speed)."""
        w = self.wheels
        return [np.asarray(w.axes, dtype=float), np.array([[w.inertia], [w.viscous], [w.coulomb], [w.smoothing]])]

    def linear_data(self) -> list[np.ndarray]:
        """Friction left out of the stepper's linear part (tanh(Omega / s) linearized at rest would put
        c / s of damping on wheels spinning far from zero): the remainder carries all of it."""
        w = self.wheels
        return [np.asarray(w.axes, dtype=float), np.array([[w.inertia], [0.0], [0.0], [w.smoothing]])]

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

    def _friction(self, s: Terms):
        coef = s.p[1]
        return bearing_friction(s.x, coef[1], coef[2], coef[3], s.ca.tanh)

    def momentum(self, s: Terms):
        """(None, J A Omega): the rotors' momentum relative to the body, about the hub centre.

        Parameters
        ----------
        s : Terms
            The symbols of this evaluation of f.
        """
        axes, coef = s.p
        return None, coef[0] * s.ca.mtimes(axes, s.x)

    def force(self, s: Terms):
        """(None, -A (tau - f)): the motors' and bearings' reaction on the hub.

        Parameters
        ----------
        s : Terms
            The symbols of this evaluation of f.
        """
        axes = s.p[0]
        return None, -s.ca.mtimes(axes, s.u - self._friction(s))

    def rates(self, s: Terms, acceleration):
        """Omega' = (tau - f) / J - A^T omega'.

        Parameters
        ----------
        s : Terms
            The symbols of this evaluation of f.
        acceleration : SX, shape (6 + N,)
            nu'.
        """
        axes, coef = s.p
        return (s.u - self._friction(s)) / coef[0] - s.ca.mtimes(axes.T, acceleration[3:6])

    def energy(self, s: Terms):
        """J sum_i (Omega_i^2 / 2 + Omega_i a_i . omega), J.

        Parameters
        ----------
        s : Terms
            The symbols of this evaluation of f.
        """
        axes, coef = s.p
        ca = s.ca
        return coef[0] * (0.5 * ca.dot(s.x, s.x) + ca.dot(s.x, ca.mtimes(axes.T, s.body_rate)))
