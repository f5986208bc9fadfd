"""Plants by name: the equations the simulator steps between control instants.

``PLANTS`` maps each ``[simulation] method`` name to its class; the CLI's choices and the
scenario's validation come from this table.

``"nonlinear"``
    Large-angle attitude and translation coupled with the flexible coordinates
    (:class:`flexsat.dynamics.equations.NonlinearDynamics`), one ``scipy.integrate.solve_ivp`` call per
    control interval with the input held; the attitude is a quaternion composed interval by
    interval with the rotation vector integrated inside it.
``"linear"``
    The same equations linearised about rest, the disturbances with them, the linear part stepped exactly with the
    matrix exponential (:func:`flexsat.dynamics.equations.zoh_matrices`): the fast path, valid for small angles.

The implementer's contract (what :func:`flexsat.simulate` relies on): a plant is built once per
run as ``cls(model, dt, integrator=..., rtol=..., atol=...)`` (a plant uses the integrator
settings it needs, ``effectors``: the run's, the disturbances among them); ``reset(initial)`` puts it at the
initial state; ``step(u)`` advances it by ``dt`` with the input u = [T (3, N m), F (3, N)] (body axes) held, the
disturbances evaluated by the plant itself; ``delivers(T)`` is the hub torque its actuators make of a command;
``measure(t)`` returns the :class:`~flexsat.model.interface.Measurement` of its current state. A plant built
with ``fraction`` f > 0 (the part of an interval of ``[actuators] transport_delay_s``) holds its previous
interval's input over [t_k, t_k + f dt) and the new one after (``step`` splits the interval there). The state
stays plain arrays in the [q, q'] layout of the reduced model (then the effectors' states), so a compiled stepper
can replace ``step`` without touching the loop.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..common.params import ParameterError, between, magnitude, param, validate
from ..common.rotations import quat_from_rotvec, quat_multiply
from ..dynamics.equations import zoh_matrices
from ..dynamics.layout import StateLayout
from ..hardware.actuators import RPM
from ..model.interface import Measurement
from ..model.reduced import ReducedModel

__all__ = ["PLANTS", "InitialState", "NonlinearPlant", "LinearPlant", "DrivePlant"]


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
        lay = StateLayout(n_modes)
        x = np.zeros(lay.reduced.stop)
        for key, values, block in (("modal", self.modal, lay.modal), ("modal_rate", self.modal_rate, lay.modal_rate)):
            if values is not None:
                if len(values) != n_modes:
                    raise ParameterError(key, values, f"need {n_modes} values (one per kept mode)")
                x[block] = values
        x[lay.velocity] = self.velocity
        x[lay.body_rate] = self.body_rate
        return x


def measurement(y: np.ndarray, quaternion: np.ndarray, t: float, n_modes: int, tips: np.ndarray) -> Measurement:
    """The :class:`~flexsat.model.interface.Measurement` of a state y = [r_o, attitude, eta, V, omega, eta', ...]
    (:class:`flexsat.dynamics.layout.StateLayout`).

    Parameters
    ----------
    y : ndarray, shape (12 + 2 N [+ effector states],)
    quaternion : ndarray, shape (4,)
        The attitude.
    t : float
        s.
    n_modes : int
        N.
    tips : ndarray, shape (6, N)
        Tip deflection per unit modal coordinate, m.
    """
    lay = StateLayout(n_modes)
    eta = y[lay.modal].copy()
    return Measurement(t, quaternion, y[lay.body_rate].copy(), y[lay.position].copy(), y[lay.velocity].copy(), eta,
                       y[lay.modal_rate].copy(), tips @ eta)


class _Plant:
    """The shared part: state y = [r_o, attitude, eta, V, omega, eta'] and its measurement."""

    def __init__(self, model: ReducedModel, dt: float) -> None:
        self.n = model.n_modes
        self.dt = float(dt)
        self.tips = model.tip_matrix
        self.layout = StateLayout(self.n)
        self.y = np.zeros(model.n_states)

    def quaternion(self) -> np.ndarray:  # pragma: no cover - each plant defines it
        raise NotImplementedError

    def measure(self, t: float) -> Measurement:
        """The measurement of the current state at time ``t`` (s)."""
        return measurement(self.y, self.quaternion(), t, self.n, self.tips)

    def _interval(self) -> tuple[float, float]:
        """The interval the next step covers, [k dt, (k + 1) dt] (s), and the clock moved on to its end: the run's
        sample times (:func:`flexsat.sim.simulator.sample_times`) exactly, where a sum of dt drifts (1.5e-8 s after
        88,900 intervals at 10 Hz)."""
        k = self.k
        self.k, self.t = k + 1, (k + 1) * self.dt
        return k * self.dt, self.t

    def delivers(self, torque: np.ndarray) -> np.ndarray:
        """The hub torque the actuators deliver for the command ``torque`` (N m): all of it.

        Parameters
        ----------
        torque : ndarray, shape (3,)
        """
        return np.array(torque, dtype=float)

    def carried_states(self) -> dict:
        """Effector -> its states now, for the effectors whose mass changes with them (the external forces'
        inertia, :meth:`flexsat.hardware.suite.Hardware.torque_at`): none but the turning arrays'
        (:class:`DrivePlant`)."""
        return {}


class NonlinearPlant(_Plant):
    """The large-angle plant: the reduced model and its effectors (:class:`flexsat.dynamics.equations.Equations`),
    stepped one control interval at a time by the exp-rk4 stepper (:mod:`flexsat.dynamics.stepper`) or one
    ``solve_ivp`` call on the generated right-hand side, the input held; the attitude is a quaternion
    composed interval by interval with the rotation vector integrated inside it.

    With a :class:`~flexsat.hardware.reaction_wheels.ReactionWheelEffector` among the effectors the hub
    torque command is distributed to the wheels at each step (:meth:`delivers`); disturbance effectors
    (:meth:`flexsat.hardware.disturbances.Disturbances.effectors`) act inside the integrator, at every
    stage's time and attitude.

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
    effectors : sequence of Effector
        :mod:`flexsat.dynamics.effector` (reaction wheels, disturbances).
    rate : float, optional
        A bound on the run's body rate, rad/s: the stepper's substeps (:func:`flexsat.dynamics.stepper.substeps_for`).
    frequency : float, optional
        The remainder's frequency with ``rate``, rad/s (:func:`flexsat.dynamics.stepper.remainder_frequency`).
    fraction : float
        f, 0 <= f < 1: the input (after the wheels' distribution) arrives f dt late; each interval is stepped
        in two pieces, [t_k, t_k + f dt) under the previous interval's input, then the rest (the exp-rk4
        stepper's pieces take the whole interval's substeps).
    """

    def __init__(self, model: ReducedModel, dt: float, integrator: str = "exp-rk4", rtol: float = 1e-9,
                 atol: float = 1e-12, expected_steps: int = 0, compile: str = "auto", effectors=(),
                 rate: float | None = None, fraction: float = 0.0, frequency: float | None = None) -> None:
        from ..dynamics.equations import Equations
        from ..hardware.reaction_wheels import ReactionWheelEffector

        super().__init__(model, dt)
        self.equations = Equations(model, effectors)
        self.layout = self.equations.layout
        self.integrator, self.rtol, self.atol = integrator, rtol, atol
        wheel = [e for e in self.equations.effectors if isinstance(e, ReactionWheelEffector)]
        self.wheels = wheel[0].wheels if wheel else None
        self.stepper = self.rhs = None
        self.fraction = float(fraction)
        if integrator == "exp-rk4":
            from ..dynamics.stepper import IntervalStepper

            self.stepper = IntervalStepper(model, dt, expected_steps, compile, self.equations.effectors, rate,
                                           frequency=frequency)
            if self.fraction:  # the two pieces of a split interval, at the whole interval's substeps (its library)
                self.pieces = [IntervalStepper(model, h, expected_steps, compile, self.equations.effectors, rate,
                                               substeps=self.stepper.substeps)
                               for h in (self.fraction * dt, (1.0 - self.fraction) * dt)]
        else:
            self.rhs = self.equations.rhs()
        self.u = np.zeros(self.equations.n_inputs)
        self.u_previous = np.zeros_like(self.u)
        self.speed = np.zeros(0 if self.wheels is None else self.wheels.count)
        self.motor = np.zeros_like(self.speed)

    def reset(self, initial: InitialState) -> None:
        """Start at ``initial`` (phi = 0 in y, the attitude in the quaternion; the wheels at its
        ``wheel_speed_rpm``).

        Parameters
        ----------
        initial : InitialState
        """
        self.z = np.zeros(self.layout.size)
        for e in self.equations.effectors:
            self.z[self.layout.effector(e)] = e.initial_state()
        self.z[self.layout.reduced] = initial.state(self.n)
        if self.wheels is not None:
            self.z[self.layout.wheel_speed] = initial.wheel_speed(self.wheels.count)
            self.motor = np.zeros(self.wheels.count)
        self._split()
        self.q = initial.quaternion
        self.k, self.t = 0, 0.0
        self.u_previous = np.zeros_like(self.u)

    def _split(self) -> None:
        self.y = self.z[self.layout.reduced].copy()
        self.speed = self.z[self.layout.wheel_speed].copy()

    def quaternion(self) -> np.ndarray:
        """The current attitude (scalar-last quaternion).

        Returns
        -------
        ndarray, shape (4,)
        """
        return self.q.copy()

    def measure(self, t: float) -> Measurement:
        """The measurement of the current state at time ``t`` (s), with reaction wheels their momentum
        J A Omega (N m s, body axes: the tachometers).

        Parameters
        ----------
        t : float
            s.
        """
        meas = super().measure(t)
        if self.wheels is None:
            return meas
        return dataclasses.replace(meas, wheel_momentum=self.wheels.momentum(self.speed))

    def delivers(self, torque: np.ndarray, wheel_torque: np.ndarray | None = None) -> np.ndarray:
        """The hub torque the actuators deliver for the command (N m): all of it on the ideal actuator;
        with reaction wheels -A tau, tau distributed within their torque and speed limits
        (:meth:`flexsat.hardware.actuators.ReactionWheels.distribute`), or the controller's own motor
        torques (:meth:`~flexsat.hardware.actuators.ReactionWheels.commanded`).

        Parameters
        ----------
        torque : ndarray, shape (3,)
        wheel_torque : ndarray, shape (n_w,), optional
            Motor torques, N m (replace the distribution of ``torque``).
        """
        if self.wheels is None:
            return np.array(torque, dtype=float)
        if wheel_torque is not None:
            self.motor = self.wheels.commanded(wheel_torque, self.speed)
        else:
            self.motor = self.wheels.distribute(np.asarray(torque, dtype=float), self.speed)
        return -self.wheels.axes @ self.motor

    def step(self, u: np.ndarray, disturbance: np.ndarray | None = None,
             wheel_torque: np.ndarray | None = None) -> None:
        """Advance by dt with u = [T, F] held (N m, N, body axes: the actuators' command); with
        reaction wheels they take the hub torque within their limits (or the motor torques
        ``wheel_torque``). The disturbances are the plant's effectors; raises RuntimeError if the
        integration fails.

        Parameters
        ----------
        u : ndarray, shape (6,)
        disturbance : None
            Not taken: this plant evaluates its disturbance effectors inside the integrator.
        wheel_torque : ndarray, shape (n_w,), optional
            Motor torques, N m.
        """
        if disturbance is not None:
            raise ValueError("the nonlinear plant takes its disturbances as effectors (inside the integrator), "
                             "not as a held torque")
        self.delivered = self.delivers(u[:3], wheel_torque)
        inputs = self.equations.inputs
        self.u[:] = 0.0
        self.u[inputs["force"]] = u[inputs["force"]]
        if self.wheels is None:
            self.u[inputs["torque"]] = u[inputs["torque"]]
        else:
            self.u[inputs["reaction_wheels"]] = self.motor
        self.z = self._advance(self.z, self.u)
        self.u_previous = self.u.copy()
        self._split()

    def _advance(self, z: np.ndarray, u: np.ndarray) -> np.ndarray:
        """One interval of the state z (phi = 0 at its start) with u held (with a ``fraction``, the previous
        interval's input over its first f dt): by the compiled stepper or by ``solve_ivp`` on the generated
        right-hand side. Composes the attitude quaternion and returns z at t_k + dt with phi = 0 again;
        raises RuntimeError on failure."""
        t0, t1 = self._interval()
        mid = t0 + self.fraction * self.dt
        if self.stepper is not None:
            q = self.q
            pieces = zip(self.pieces, (self.u_previous, u), (t0, mid), strict=True) if self.fraction else \
                ((self.stepper, u, t0),)
            for stepper, held, start in pieces:
                z, q = stepper.step(z, q, held, start)
            if not math.isfinite(float(z @ z)):
                raise RuntimeError(f"integration failed on [{t0:g}, {t1:g}] s: the state is no longer finite")
        else:
            from scipy.integrate import solve_ivp  # scipy only for the solve_ivp methods

            pieces = ((self.u_previous, t0, mid), (u, mid, t1)) if self.fraction else ((u, t0, t1),)
            for held, start, end in pieces:  # the rotation vector carries on from R_k across the pieces
                self.rhs.hold(self.q, held)
                sol = solve_ivp(self.rhs, (start, end), z, method=self.integrator, rtol=self.rtol, atol=self.atol)
                if not sol.success:
                    raise RuntimeError(f"integration failed on [{start:g}, {end:g}] s: {sol.message}")
                z = sol.y[:, -1].copy()
            att = self.layout.attitude
            q = quat_multiply(self.q, quat_from_rotvec(z[att]))
            q /= np.linalg.norm(q)
            z[att] = 0.0
        self.q = q
        return z


class LinearPlant(_Plant):
    """:class:`~flexsat.dynamics.equations.Equations` linearised about rest (y = 0, u = 0, R = I, t = 0), its
    effectors with it: y' = A y + B u + c + g(t, y), with A, B, c its linear part
    (:meth:`~flexsat.dynamics.equations.Equations.linear_part`: the reduced model's state space, the effectors'
    states such as a sinusoid's phase, the constant forces in c; with no effector the reduced model's state space,
    equal to it to 1e-12 and built without casadi) stepped exactly under the held input, and g the
    time-varying effectors' force and torque on the hub (e.g. the gravity gradient) evaluated at each stage's time
    and state (the attitude the rotation-vector state's), integrated by Lawson's RK4 over the interval: the
    disturbances act as on the nonlinear plant, not held at the control instant.

    Parameters
    ----------
    model : ReducedModel
    dt : float
        Control interval, s.
    fraction : float
        f, 0 <= f < 1: the input arrives f dt late, x_{k+1} = Phi x_k + Gamma_early u_k-1 + Gamma_late u_k
        (:func:`flexsat.model.reduced.split_zoh`; the forces c act over the whole interval).
    effectors : sequence of Effector
        The run's effectors (:attr:`flexsat.hardware.suite.Hardware.effectors`); those with inputs (the reaction
        wheels) are left out: the linear plant has no wheel states.
    **integrator_settings
        Accepted and unused: the linear part is stepped exactly.
    """

    def __init__(self, model: ReducedModel, dt: float, fraction: float = 0.0, effectors=(),
                 **integrator_settings: object) -> None:
        from ..dynamics.equations import Forces, linear_plant
        from ..model.reduced import split_zoh

        super().__init__(model, dt)
        eq, a, w = linear_plant(model, effectors)  # W = [B, c], the held inputs [T, F, 1]
        b, self.equations, self.layout = w[:, :-1], eq, eq.layout
        self.phi, self.gamma = zoh_matrices(a, w, self.dt)
        self.fraction = float(fraction)
        _, self.gamma_early, self.gamma_late = split_zoh(a, w, self.dt, self.fraction)
        varying = [e for e in effectors if e.time_varying and not e.input_names()]
        self.forces = Forces(varying, self.n) if varying else None
        if self.forces is not None:  # the remainder's hub columns and the flows of the pieces Lawson's RK4 steps
            self.hub = np.column_stack([b[:, eq.inputs["force"]], b[:, eq.inputs["torque"]]])
            pieces = (self.fraction * self.dt, (1.0 - self.fraction) * self.dt) if self.fraction else (self.dt,)
            self.flows = {h: (*zoh_matrices(a, w, h), *zoh_matrices(a, w, h / 2)) for h in pieces}
        self.u_previous = self._rest_input()

    def _rest_input(self) -> np.ndarray:
        """[T, F, 1] before the first command: no input, the constant forces on."""
        return np.append(np.zeros(6), 1.0)

    def reset(self, initial: InitialState) -> None:
        """Start at ``initial`` (the attitude as the rotation-vector state, each effector at its initial state).

        Parameters
        ----------
        initial : InitialState
        """
        self.z = np.zeros(self.layout.size)
        for e in self.equations.effectors:
            self.z[self.layout.effector(e)] = e.initial_state()
        self.z[self.layout.reduced] = initial.state(self.n)
        self.z[self.layout.attitude] = np.deg2rad(initial.attitude_deg)
        self.y = self.z[self.layout.reduced].copy()
        self.k, self.t = 0, 0.0
        self.u_previous = self._rest_input()

    def quaternion(self) -> np.ndarray:
        """The attitude (scalar-last quaternion) of the rotation-vector state.

        Returns
        -------
        ndarray, shape (4,)
        """
        return quat_from_rotvec(self.y[self.layout.attitude])

    def _remainder(self, t: float, z: np.ndarray) -> np.ndarray:
        """g(t, z): the time-varying effectors' force and torque at t and the state z, as state rates."""
        from types import SimpleNamespace

        lay = self.layout
        motion = SimpleNamespace(velocity=z[lay.velocity], body_rate=z[lay.body_rate], modal=z[lay.modal],
                                 modal_rate=z[lay.modal_rate])
        force, torque = self.forces(t, quat_from_rotvec(z[lay.attitude]), motion)
        return self.hub @ np.concatenate([force, torque])

    def _piece(self, z: np.ndarray, w: np.ndarray, t0: float, h: float) -> np.ndarray:
        """z after h (s) from t0 with the inputs w held: Lawson's RK4 on the remainder, the linear flow exact
        (z' = A z + W w + g: k1 = g(t0, z), k2 = g(t0 + h/2, Phi_h/2 (z + h k1 / 2) + Gamma_h/2 w), k3 = g(t0 + h/2,
        Phi_h/2 z + Gamma_h/2 w + h k2 / 2), k4 = g(t0 + h, Phi_h z + Gamma_h w + h Phi_h/2 k3), z+ = Phi_h z +
        Gamma_h w + h (Phi_h k1 + 2 Phi_h/2 (k2 + k3) + k4) / 6)."""
        phi, gamma, half, gamma_half = self.flows[h]
        free, free_half = phi @ z + gamma @ w, half @ z + gamma_half @ w
        k1 = self._remainder(t0, z)
        k2 = self._remainder(t0 + h / 2, half @ (z + h / 2 * k1) + gamma_half @ w)
        k3 = self._remainder(t0 + h / 2, free_half + h / 2 * k2)
        k4 = self._remainder(t0 + h, free + h * (half @ k3))
        return free + h / 6 * (phi @ k1 + 2.0 * (half @ (k2 + k3)) + k4)

    def step(self, u: np.ndarray, disturbance: None = None) -> None:
        """Advance by dt with u = [T, F] held (N m, N, body axes: the actuators' command); the disturbances are
        the plant's effectors.

        Parameters
        ----------
        u : ndarray, shape (6,)
            [T (N m), F (N)], body axes: the actuators' command.
        disturbance : None
            Not taken: this plant evaluates its disturbance effectors itself.
        """
        if disturbance is not None:
            raise ValueError("the linear plant takes its disturbances as effectors, not as a held torque")
        self.delivered = np.array(u[:3], dtype=float)
        w = np.append(np.asarray(u, dtype=float), 1.0)
        t0, _ = self._interval()
        if self.forces is not None:
            z = self.z
            pieces = ((self.u_previous, t0, self.fraction * self.dt),
                      (w, t0 + self.fraction * self.dt, (1.0 - self.fraction) * self.dt)) if self.fraction else \
                ((w, t0, self.dt),)
            for held, start, h in pieces:
                z = self._piece(z, held, start, h)
            self.z = z
        elif self.fraction:
            self.z = self.phi @ self.z + self.gamma_early @ self.u_previous + self.gamma_late @ w
        else:
            self.z = self.phi @ self.z + self.gamma @ w
        self.u_previous = w
        self.y = self.z[self.layout.reduced].copy()


#: The rate bound the exp-rk4 stepper's substeps take with turning arrays (:class:`DrivePlant`, the compiled loop's):
#: None, the bound-free h omega_max <= ``H_OMEGA`` (:func:`flexsat.dynamics.stepper.substeps_for`). The remainder
#: then holds the mass matrix's change with the angle turned (the linear part is the starting angle's), which the
#: rate bound's error model (the remainder proportional to the body rate) does not cover: the README's sun-tracking
#: slew (8 deg turned, 12 modes, 10 Hz) at the rate bound's 4 substeps is 2.4e-6 of its peak modal motion off DOP853
#: at rtol 1e-10 (still arrays 1.3e-8), 5.8e-7 at 6, 4.1e-8 at 12; the bound-free rule takes 9.
TURNING_SUBSTEPS_RATE = None


class DrivePlant(NonlinearPlant):
    """The large-angle plant with the solar arrays turning at a constant drive rate: the reduced model's
    :class:`~flexsat.dynamics.equations.Equations` with the :class:`~flexsat.dynamics.drive.TurningArrays`
    effector (the drive angles as states, the mass matrix turning with them) after the run's own effectors, so
    that the disturbances act inside the integrator at every stage's time and attitude and with the current
    drive angles' inertia; stepped by the exp-rk4 stepper (its remainder with the mass matrix of each stage's drive
    angles, :mod:`flexsat.dynamics.stepper`) or one ``solve_ivp`` call per interval.

    Parameters
    ----------
    model : ReducedModel
        Its global modes' spacecraft gives the initial drive angles.
    dt : float
        Control interval, s.
    rate : float
        beta', rad/s, both panels.
    integrator : str
        "exp-rk4" or a ``solve_ivp`` method (:class:`NonlinearPlant`).
    rtol, atol : float
        ``solve_ivp`` tolerances.
    fraction : float
        f, 0 <= f < 1: the input [T, F] arrives f dt late (the previous interval's input over the first f dt).
    effectors : sequence of Effector
        The run's own effectors (:attr:`flexsat.hardware.suite.Hardware.effectors`: the disturbances).
    expected_steps, compile : int, str
        The exp-rk4 stepper's (:class:`NonlinearPlant`). Its substeps are those of an unknown body rate
        (:func:`flexsat.dynamics.stepper.substeps_for` without a rate bound, :data:`TURNING_SUBSTEPS_RATE`).
    """

    def __init__(self, model: ReducedModel, dt: float, rate: float, integrator: str = "DOP853", rtol: float = 1e-9,
                 atol: float = 1e-12, fraction: float = 0.0, effectors=(), expected_steps: int = 0,
                 compile: str = "auto") -> None:
        from ..dynamics.drive import TurningArrays

        self.arrays = TurningArrays.from_model(model, rate)
        super().__init__(model, dt, integrator=integrator, rtol=rtol, atol=atol, expected_steps=expected_steps,
                         compile=compile, effectors=[*effectors, self.arrays], fraction=fraction,
                         rate=TURNING_SUBSTEPS_RATE)
        self._torque = None

    def carried_states(self) -> dict:
        """{turning arrays: the angles turned since t = 0 now} (rad)."""
        return {self.arrays: self.z[self.layout.effector(self.arrays)].copy()}

    @property
    def drive_angle(self) -> np.ndarray:
        """The panels' drive angles now, rad, shape (n_p,)."""
        return self.arrays.angles(self.z[self.layout.effector(self.arrays)])

    def drive_torque(self, u: np.ndarray, disturbance: np.ndarray | None = None) -> np.ndarray:
        """The drive motors' torques on the arrays now (N m, :meth:`flexsat.dynamics.drive.TurningArrays.motor_torque`)
        with u = [T, F] on the hub and the effectors (the disturbances) at the current state.

        Parameters
        ----------
        u : ndarray, shape (6,)
        disturbance : None
            Not taken (the disturbances are effectors); accepted for the loop's call.
        """
        from ..dynamics.equations import evaluate

        eq = self.equations
        if self._torque is None:
            self._torque = self.arrays.torque_function(eq)
        held = np.zeros(eq.n_inputs)
        held[eq.inputs["force"]] = u[3:6]
        if self.wheels is None:
            held[eq.inputs["torque"]] = u[:3]
        else:
            held[eq.inputs["reaction_wheels"]] = self.motor
        return evaluate(self._torque, self.z, held, self.t, self.q, *eq.data)[0].ravel()


#: ``[simulation] method`` name -> plant class.
PLANTS: dict[str, type] = {"nonlinear": NonlinearPlant, "linear": LinearPlant}
