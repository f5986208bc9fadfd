"""Plants by name: the equations the simulator steps between control instants.

``PLANTS`` maps each ``[simulation] method`` name to its class; the CLI's choices and the
scenario's validation come from this table.

``"nonlinear"``
    Large-angle attitude and translation coupled with the flexible coordinates
    (:class:`flexsat.dynamics.equations.NonlinearDynamics`), one ``scipy.integrate.solve_ivp`` call per
    control interval with the input held; the attitude is a quaternion composed interval by
    interval with the rotation vector integrated inside it.
``"linear"``
    The reduced model's state space stepped exactly with the matrix exponential
    (:func:`flexsat.dynamics.equations.zoh_matrices`): the fast path, valid for small angles.

The implementer's contract (what :func:`flexsat.simulate` relies on): a plant is built once per
run as ``cls(model, dt, integrator=..., rtol=..., atol=...)`` (a plant uses the integrator
settings it needs); ``reset(initial)`` puts it at the initial state; ``step(u, disturbance)``
advances it by ``dt`` with the input u = [T (3, N m), F (3, N)] (body axes) and the external torque
held; ``delivers(T)`` is the hub torque its actuators make of a command; ``measure(t)`` returns
the :class:`~flexsat.model.interface.Measurement` of its current state. The state stays plain arrays
in the [q, q'] layout of the reduced model, so a compiled stepper can replace ``step`` without touching the loop.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from ..common.params import ParameterError, between, magnitude, param, validate
from ..common.rotations import quat_from_rotvec, quat_multiply, quat_to_matrix
from ..dynamics.equations import NonlinearDynamics, zoh_matrices
from ..hardware.actuators import RPM, WheelDynamics
from ..model.interface import Measurement
from ..model.reduced import ReducedModel

__all__ = ["PLANTS", "InitialState", "DrivePlant"]


def _half_turn(value: tuple[float, float, float]) -> str | None:
    return None if np.linalg.norm(value) <= 180.0 else "must have |attitude_deg| <= 180 deg"


@dataclass(frozen=True)
class InitialState:
    """The state at t = 0: the ``[initial]`` section (rest at the identity attitude by default;
    the hub centre starts at the origin).

    Parameters
    ----------
    attitude_deg : tuple of float
        Initial attitude as a rotation vector from the reference frame (the slew's start), deg.
    body_rate : tuple of float
        Body angular rates, rad/s.
    velocity : tuple of float
        Hub velocity, body axes, m/s.
    modal, modal_rate : tuple of float
        Modal coordinates and rates, one per kept mode (empty: zero).
    wheel_speed_rpm : tuple of float, optional
        Reaction wheel speeds relative to the body, one per wheel, rpm (None: zero).
    """

    attitude_deg: tuple[float, float, float] = param((0.0, 0.0, 0.0), "deg", "initial attitude (rotation vector)",
                                                     between(-180, 180, also=_half_turn))
    body_rate: tuple[float, float, float] = param((0.0, 0.0, 0.0), "rad/s", "initial body rates", magnitude(1))
    velocity: tuple[float, float, float] = param((0.0, 0.0, 0.0), "m/s", "initial hub velocity, body axes",
                                                  magnitude(100))
    modal: tuple[float, ...] | None = param(None, "kg^1/2 m", "initial modal coordinates, one per mode",
                                              magnitude(10))
    modal_rate: tuple[float, ...] | None = param(None, "kg^1/2 m/s", "initial modal rates, one per mode",
                                                   magnitude(100))
    wheel_speed_rpm: tuple[float, ...] | None = param(None, "rpm", "initial wheel speeds, one per wheel",
                                                        magnitude(1e5))

    def __post_init__(self) -> None:
        validate(self)

    @property
    def quaternion(self) -> np.ndarray:
        """The initial attitude, scalar-last unit quaternion, shape (4,)."""
        return quat_from_rotvec(np.deg2rad(np.array(self.attitude_deg)))

    def wheel_speed(self, count: int) -> np.ndarray:
        """Initial wheel speeds, rad/s, shape (count,).

        Parameters
        ----------
        count : int
            n_w, the wheels.
        """
        if self.wheel_speed_rpm is None:
            return np.zeros(count)
        if len(self.wheel_speed_rpm) != count:
            raise ParameterError("wheel_speed_rpm", self.wheel_speed_rpm, f"need {count} values (one per wheel)")
        return np.array(self.wheel_speed_rpm) * RPM

    def state(self, n_modes: int) -> np.ndarray:
        """The [q, q'] vector of the reduced model, shape (2 (6 + N),).

        Parameters
        ----------
        n_modes : int
            N, the kept modes.
        """
        x = np.zeros(2 * (6 + n_modes))
        nd = 6 + n_modes
        for key, values, start in (("modal", self.modal, 6), ("modal_rate", self.modal_rate, nd + 6)):
            if values is not None:
                if len(values) != n_modes:
                    raise ParameterError(key, values, f"need {n_modes} values (one per kept mode)")
                x[start : start + n_modes] = values
        x[nd : nd + 3] = self.velocity
        x[nd + 3 : nd + 6] = self.body_rate
        return x


def measurement(y: np.ndarray, quaternion: np.ndarray, t: float, n_modes: int, tips: np.ndarray) -> Measurement:
    """The :class:`~flexsat.model.interface.Measurement` of a state y = [r_o, attitude, eta, V, omega, eta'].

    Parameters
    ----------
    y : ndarray, shape (12 + 2 N,)
    quaternion : ndarray, shape (4,)
        The attitude.
    t : float
        s.
    n_modes : int
        N.
    tips : ndarray, shape (6, N)
        Tip deflection per unit modal coordinate, m.
    """
    n = n_modes
    eta = y[6 : 6 + n].copy()
    return Measurement(t, quaternion, y[9 + n : 12 + n].copy(), y[0:3].copy(), y[6 + n : 9 + n].copy(), eta,
                       y[12 + n :].copy(), tips @ eta)


def _with_disturbance(u: np.ndarray, disturbance: np.ndarray | None) -> np.ndarray:
    """u = [T, F] with the external torque added to T (ideal actuators: both act on the hub)."""
    return u if disturbance is None else np.concatenate([u[:3] + disturbance, u[3:]])


class _Plant:
    """The shared part: state y = [r_o, attitude, eta, V, omega, eta'] and its measurement."""

    def __init__(self, model: ReducedModel, dt: float) -> None:
        self.n = model.n_modes
        self.dt = float(dt)
        self.tips = model.tip_matrix
        self.y = np.zeros(model.n_states)

    def quaternion(self) -> np.ndarray:  # pragma: no cover - each plant defines it
        raise NotImplementedError

    def measure(self, t: float) -> Measurement:
        """The measurement of the current state at time ``t`` (s)."""
        return measurement(self.y, self.quaternion(), t, self.n, self.tips)

    def delivers(self, torque: np.ndarray) -> np.ndarray:
        """The hub torque the actuators deliver for the command ``torque`` (N m): all of it.

        Parameters
        ----------
        torque : ndarray, shape (3,)
        """
        return np.array(torque, dtype=float)


class NonlinearPlant(_Plant):
    """Large-angle plant, ``solve_ivp`` per interval.

    Parameters
    ----------
    model : ReducedModel
    dt : float
        Control interval, s.
    integrator : str
        "exp-rk4" (the compiled stepper of :mod:`flexsat.dynamics.stepper`) or a ``solve_ivp`` method.
    rtol, atol : float
        ``solve_ivp`` tolerances.
    expected_steps : int
        Intervals the run will take (whether compiling the stepper pays).
    compile : str
        "auto", "always" or "never" (see :class:`flexsat.dynamics.stepper.IntervalStepper`).
    """

    def __init__(self, model: ReducedModel, dt: float, integrator: str = "exp-rk4", rtol: float = 1e-9,
                 atol: float = 1e-12, expected_steps: int = 0, compile: str = "auto") -> None:
        super().__init__(model, dt)
        self.dynamics = NonlinearDynamics.from_model(model)
        self.integrator, self.rtol, self.atol = integrator, rtol, atol
        self.stepper = None
        if integrator == "exp-rk4":
            from ..dynamics.stepper import IntervalStepper

            self.stepper = IntervalStepper(model, dt, expected_steps, compile)

    def reset(self, initial: InitialState) -> None:
        """Start at ``initial`` (phi = 0 in y, the attitude in the quaternion).

        Parameters
        ----------
        initial : InitialState
        """
        self.y = initial.state(self.n)
        self.q = initial.quaternion
        self.t = 0.0

    def quaternion(self) -> np.ndarray:
        """The current attitude (scalar-last quaternion).

        Returns
        -------
        ndarray, shape (4,)
        """
        return self.q.copy()

    def step(self, u: np.ndarray, disturbance: np.ndarray | None = None) -> None:
        """Advance by dt with u = [T, F] and the external torque held; raises RuntimeError if the
        integration fails.

        Parameters
        ----------
        u : ndarray, shape (6,)
            [T (N m), F (N)], body axes: the actuators' command.
        disturbance : ndarray, shape (3,), optional
            External torque, N m, body axes.
        """
        self.delivered = u[:3].copy()
        u = _with_disturbance(u, disturbance)
        self.y = self._advance(self.y, u, self.dynamics.rhs, (u[:3], u[3:]))

    def _advance(self, z: np.ndarray, stepper_input: np.ndarray, rhs, args: tuple) -> np.ndarray:
        """One interval of the state z (phi = 0 at its start): by the compiled stepper with
        ``stepper_input`` held, or by ``solve_ivp`` on ``rhs(t, z, R_k, *args)``. Composes the attitude
        quaternion and returns z at t_k + dt with phi = 0 again; raises RuntimeError on failure."""
        t0, t1 = self.t, self.t + self.dt
        if self.stepper is not None:
            z, q = self.stepper.step(z, self.q, stepper_input)
            if not math.isfinite(float(z @ z)):
                raise RuntimeError(f"integration failed on [{t0:g}, {t1:g}] s: the state is no longer finite")
        else:
            sol = solve_ivp(rhs, (t0, t1), z, method=self.integrator, rtol=self.rtol, atol=self.atol,
                            args=(quat_to_matrix(self.q), *args))
            if not sol.success:
                raise RuntimeError(f"integration failed on [{t0:g}, {t1:g}] s: {sol.message}")
            z = sol.y[:, -1].copy()
            q = quat_multiply(self.q, quat_from_rotvec(z[3:6]))
            q /= np.linalg.norm(q)
            z[3:6] = 0.0
        self.q, self.t = q, t1
        return z


class LinearPlant(_Plant):
    """The reduced model's state space under an exact zero-order hold, x_{k+1} = Phi x_k + Gamma u_k.

    Parameters
    ----------
    model : ReducedModel
    dt : float
        Control interval, s.
    **integrator_settings
        Accepted and unused: the step is exact.
    """

    def __init__(self, model: ReducedModel, dt: float, **integrator_settings: object) -> None:
        super().__init__(model, dt)
        a, b, _, _ = model.state_space_matrices()
        self.phi, self.gamma = zoh_matrices(a, b, self.dt)

    def reset(self, initial: InitialState) -> None:
        """Start at ``initial`` (the attitude as the rotation-vector state).

        Parameters
        ----------
        initial : InitialState
        """
        self.y = initial.state(self.n)
        self.y[3:6] = np.deg2rad(initial.attitude_deg)

    def quaternion(self) -> np.ndarray:
        """The attitude (scalar-last quaternion) of the rotation-vector state.

        Returns
        -------
        ndarray, shape (4,)
        """
        return quat_from_rotvec(self.y[3:6])

    def step(self, u: np.ndarray, disturbance: np.ndarray | None = None) -> None:
        """Advance by dt with u = [T, F] and the external torque held.

        Parameters
        ----------
        u : ndarray, shape (6,)
            [T (N m), F (N)], body axes: the actuators' command.
        disturbance : ndarray, shape (3,), optional
            External torque, N m, body axes.
        """
        self.delivered = u[:3].copy()
        self.y = self.phi @ self.y + self.gamma @ _with_disturbance(u, disturbance)


class WheelPlant(NonlinearPlant):
    """The large-angle plant with reaction wheels (:mod:`flexsat.hardware.actuators`), state [y, Omega]: the
    exp-rk4 stepper with the wheel states (compiled, :func:`flexsat.dynamics.stepper.wheel_linear_system`)
    or ``solve_ivp`` per interval; the hub torque command is distributed to the wheels at each step.

    Parameters
    ----------
    model : ReducedModel
    dt : float
        Control interval, s.
    wheels : ReactionWheels
    integrator : str
        "exp-rk4" or a ``solve_ivp`` method.
    rtol, atol : float
        ``solve_ivp`` tolerances.
    expected_steps : int
        Intervals the run will take (whether compiling the stepper pays).
    compile : str
        "auto", "always" or "never" (see :class:`flexsat.dynamics.stepper.IntervalStepper`).
    """

    def __init__(self, model: ReducedModel, dt: float, wheels, integrator: str = "exp-rk4", rtol: float = 1e-9,
                 atol: float = 1e-12, expected_steps: int = 0, compile: str = "auto") -> None:
        super().__init__(model, dt, integrator="DOP853" if integrator == "exp-rk4" else integrator,
                         rtol=rtol, atol=atol)
        self.integrator = integrator
        self.wheels = wheels
        self.wheel_dynamics = WheelDynamics(model, wheels)
        if integrator == "exp-rk4":
            from ..dynamics.stepper import IntervalStepper

            self.stepper = IntervalStepper(model, dt, expected_steps, compile, wheels=wheels)
        self.speed = np.zeros(wheels.count)
        self.motor = np.zeros(wheels.count)

    def reset(self, initial: InitialState) -> None:
        """Start at ``initial``, the wheels at its ``wheel_speed_rpm``.

        Parameters
        ----------
        initial : InitialState
        """
        super().reset(initial)
        self.speed = initial.wheel_speed(self.wheels.count)
        self.motor = np.zeros(self.wheels.count)

    def delivers(self, torque: np.ndarray, wheel_torque: np.ndarray | None = None) -> np.ndarray:
        """The hub torque -A tau the wheels deliver for the command (N m), tau distributed within
        their torque and speed limits (:meth:`flexsat.hardware.actuators.ReactionWheels.distribute`), or the
        controller's own motor torques (:meth:`~flexsat.hardware.actuators.ReactionWheels.commanded`).

        Parameters
        ----------
        torque : ndarray, shape (3,)
        wheel_torque : ndarray, shape (n_w,), optional
            Motor torques, N m (replace the distribution of ``torque``).
        """
        if wheel_torque is not None:
            self.motor = self.wheels.commanded(wheel_torque, self.speed)
        else:
            self.motor = self.wheels.distribute(np.asarray(torque, dtype=float), self.speed)
        return -self.wheels.axes @ self.motor

    def step(self, u: np.ndarray, disturbance: np.ndarray | None = None,
             wheel_torque: np.ndarray | None = None) -> None:
        """Advance by dt: the wheels take the hub torque u[:3] (N m) within their torque and speed
        limits (or the motor torques ``wheel_torque``); the force u[3:] (N) and the external torque
        act on the hub.

        Parameters
        ----------
        u : ndarray, shape (6,)
        disturbance : ndarray, shape (3,), optional
            External torque, N m, body axes.
        wheel_torque : ndarray, shape (n_w,), optional
            Motor torques, N m.
        """
        self.delivered = self.delivers(u[:3], wheel_torque)
        ext = np.zeros(3) if disturbance is None else np.asarray(disturbance, dtype=float)
        z = self._advance(np.concatenate([self.y, self.speed]), np.concatenate([ext, u[3:6], self.motor]),
                          self.wheel_dynamics.rhs, (self.motor, ext, u[3:]))
        n = self.y.size
        self.y, self.speed = z[:n], z[n:]

    def measure(self, t: float) -> Measurement:
        """The measurement of the current state, with the wheels' momentum J A Omega (tachometers).

        Parameters
        ----------
        t : float
            s.
        """
        return dataclasses.replace(super().measure(t), wheel_momentum=self.wheels.momentum(self.speed))


class DrivePlant(NonlinearPlant):
    """The large-angle plant with the solar arrays turning at a constant drive rate
    (:class:`flexsat.dynamics.drive.DriveDynamics`), state [y, beta], ``solve_ivp`` per interval (DOP853 where
    exp-rk4 is asked for: the stepper has no drive terms).

    Parameters
    ----------
    model : ReducedModel
        Its global modes' spacecraft gives the initial drive angles.
    dt : float
        Control interval, s.
    rate : float
        beta', rad/s, both panels.
    integrator : str
        A ``solve_ivp`` method ("exp-rk4" means DOP853 here).
    rtol, atol : float
        ``solve_ivp`` tolerances.
    **settings
        The other plants' settings (``expected_steps``, ``compile``): accepted and unused.
    """

    def __init__(self, model: ReducedModel, dt: float, rate: float, integrator: str = "DOP853", rtol: float = 1e-9,
                 atol: float = 1e-12, **settings: object) -> None:
        super().__init__(model, dt, integrator="DOP853" if integrator == "exp-rk4" else integrator,
                         rtol=rtol, atol=atol)
        from ..dynamics.drive import DriveDynamics

        self.dynamics = DriveDynamics.from_model(model, rate)
        self.start_angles = np.array(model.modes.matrices.drive_angles[: self.dynamics.n_panels])

    def reset(self, initial: InitialState) -> None:
        """Start at ``initial``, each panel at its drive angle.

        Parameters
        ----------
        initial : InitialState
        """
        super().reset(initial)
        self.y = np.concatenate([self.y, self.start_angles])

    @property
    def drive_angle(self) -> np.ndarray:
        """The panels' drive angles now, rad, shape (n_p,)."""
        return self.y[12 + 2 * self.n :].copy()

    def drive_torque(self, u: np.ndarray, disturbance: np.ndarray | None = None) -> np.ndarray:
        """The drive motors' torques on the arrays now (N m, :meth:`flexsat.dynamics.drive.DriveDynamics.drive_torque`)
        with u = [T, F] and the external torque acting on the hub.

        Parameters
        ----------
        u : ndarray, shape (6,)
        disturbance : ndarray, shape (3,), optional
        """
        u = _with_disturbance(np.asarray(u, dtype=float), disturbance)
        y_dot = self.dynamics.rhs(self.t, self.y, quat_to_matrix(self.q), u[:3], u[3:])
        return self.dynamics.drive_torque(self.y, y_dot)

    def measure(self, t: float) -> Measurement:
        """The measurement of the current state (the drive angles are not measured).

        Parameters
        ----------
        t : float
            s.
        """
        return measurement(self.y[: 12 + 2 * self.n], self.quaternion(), t, self.n, self.tips)


#: ``[simulation] method`` name -> plant class.
PLANTS: dict[str, type] = {"nonlinear": NonlinearPlant, "linear": LinearPlant}
