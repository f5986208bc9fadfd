"""Plants by name: the equations the simulator steps between control instants.

``PLANTS`` maps each ``[simulation] method`` name to its class; the CLI's choices and the
scenario's validation come from this table.

``"nonlinear"``
    Large-angle attitude and translation coupled with the flexible coordinates
    (:class:`flexsat.dynamics.NonlinearDynamics`), one ``scipy.integrate.solve_ivp`` call per
    control interval with the input held; the attitude is a quaternion composed interval by
    interval with the rotation vector integrated inside it.
``"linear"``
    The reduced model's state space stepped exactly with the matrix exponential
    (:func:`flexsat.dynamics.zoh_matrices`): the fast path, valid for small angles.

The implementer's contract (what :func:`flexsat.simulate` relies on): a plant is built once per
run as ``cls(model, dt, integrator=..., rtol=..., atol=...)`` (a plant uses the integrator
settings it needs); ``reset(initial)`` puts it at the initial state at rest at the
identity attitude; ``step(u)`` advances it by ``dt`` with the input u = [T (3, N m), F (3, N)]
(body axes) held; ``measure(t)`` returns the :class:`~flexsat.interface.Measurement` of its
current state. The state stays plain arrays in the [q, q'] layout of the reduced model, so a
compiled stepper can replace ``step`` without touching the loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from .dynamics import NonlinearDynamics, zoh_matrices
from .interface import Measurement
from .params import ParameterError, param, validate
from .reduced import ReducedModel
from .rotations import quat_from_rotvec, quat_multiply, quat_to_matrix

__all__ = ["PLANTS", "InitialState"]


@dataclass(frozen=True)
class InitialState:
    """Initial rates and modal state (attitude: the identity; position: the origin). Rest by default.

    Parameters
    ----------
    body_rate : tuple of float
        Body angular rates, rad/s.
    velocity : tuple of float
        Hub velocity, body axes, m/s.
    modal, modal_rate : tuple of float
        Modal coordinates and rates, one per kept mode (empty: zero).
    """

    body_rate: tuple[float, float, float] = param((0.0, 0.0, 0.0), "rad/s", "initial body rates")
    velocity: tuple[float, float, float] = param((0.0, 0.0, 0.0), "m/s", "initial hub velocity, body axes")
    modal: tuple[float, ...] | None = param(None, "kg^1/2 m", "initial modal coordinates, one per mode")
    modal_rate: tuple[float, ...] | None = param(None, "kg^1/2 m/s", "initial modal rates, one per mode")

    def __post_init__(self) -> None:
        validate(self)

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
    """The :class:`~flexsat.interface.Measurement` of a state y = [r_o, attitude, eta, V, omega, eta'].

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


class NonlinearPlant(_Plant):
    """Large-angle plant, ``solve_ivp`` per interval.

    Parameters
    ----------
    model : ReducedModel
    dt : float
        Control interval, s.
    integrator : str
        "exp-rk4" (the compiled stepper of :mod:`flexsat.stepper`) or a ``solve_ivp`` method.
    rtol, atol : float
        ``solve_ivp`` tolerances.
    expected_steps : int
        Intervals the run will take (whether compiling the stepper pays).
    compile : str
        "auto", "always" or "never" (see :class:`flexsat.stepper.IntervalStepper`).
    """

    def __init__(self, model: ReducedModel, dt: float, integrator: str = "exp-rk4", rtol: float = 1e-9,
                 atol: float = 1e-12, expected_steps: int = 0, compile: str = "auto") -> None:
        super().__init__(model, dt)
        self.dynamics = NonlinearDynamics.from_model(model)
        self.integrator, self.rtol, self.atol = integrator, rtol, atol
        self.stepper = None
        if integrator == "exp-rk4":
            from .stepper import IntervalStepper

            self.stepper = IntervalStepper(model, dt, expected_steps, compile)

    def reset(self, initial: InitialState) -> None:
        """Start at ``initial``, identity attitude (phi = 0 in y).

        Parameters
        ----------
        initial : InitialState
        """
        self.y = initial.state(self.n)
        self.q = np.array([0.0, 0.0, 0.0, 1.0])
        self.t = 0.0

    def quaternion(self) -> np.ndarray:
        """The current attitude (scalar-last quaternion).

        Returns
        -------
        ndarray, shape (4,)
        """
        return self.q.copy()

    def step(self, u: np.ndarray) -> None:
        """Advance by dt with u = [T, F] held; raises RuntimeError if the integration fails.

        Parameters
        ----------
        u : ndarray, shape (6,)
            [T (N m), F (N)], body axes.
        """
        t0, t1 = self.t, self.t + self.dt
        if self.stepper is not None:
            y, q = self.stepper.step(self.y, self.q, u)
            if not math.isfinite(float(y @ y)):
                raise RuntimeError(f"integration failed on [{t0:g}, {t1:g}] s: the state is no longer finite")
            self.y, self.q, self.t = y, q, t1
            return
        sol = solve_ivp(self.dynamics.rhs, (t0, t1), self.y, method=self.integrator, rtol=self.rtol,
                        atol=self.atol, args=(quat_to_matrix(self.q), u[:3], u[3:]))
        if not sol.success:
            raise RuntimeError(f"integration failed on [{t0:g}, {t1:g}] s: {sol.message}")
        y = sol.y[:, -1].copy()
        self.q = quat_multiply(self.q, quat_from_rotvec(y[3:6]))
        self.q /= np.linalg.norm(self.q)
        y[3:6] = 0.0
        self.y, self.t = y, t1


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
        """Start at ``initial`` (attitude rotation vector 0).

        Parameters
        ----------
        initial : InitialState
        """
        self.y = initial.state(self.n)

    def quaternion(self) -> np.ndarray:
        """The attitude (scalar-last quaternion) of the rotation-vector state.

        Returns
        -------
        ndarray, shape (4,)
        """
        return quat_from_rotvec(self.y[3:6])

    def step(self, u: np.ndarray) -> None:
        """Advance by dt with u = [T, F] held.

        Parameters
        ----------
        u : ndarray, shape (6,)
            [T (N m), F (N)], body axes.
        """
        self.y = self.phi @ self.y + self.gamma @ u


#: ``[simulation] method`` name -> plant class.
PLANTS: dict[str, type] = {"nonlinear": NonlinearPlant, "linear": LinearPlant}
