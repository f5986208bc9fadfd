"""The controller interface the simulator calls once per control interval.

A controller is any object with

    name: str
    reset(context: ControlContext) -> None
    __call__(t: float, measurement: Measurement, reference: ReferenceSample) -> ControlOutput

The simulator holds the returned torque over the interval (zero-order hold), saturating each axis
at ``context.torque_limit`` and recording both the command and the applied torque. Everything a
controller receives is plain arrays (attitudes as scalar-last quaternions, :mod:`flexsat.common.rotations`);
``flexsat.controllers.base.Controller`` is a base class that declares its parameters.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from .maneuver import ReferenceSample, Slew
from .reduced import ReducedModel

__all__ = ["Measurement", "ControlContext", "ControlOutput", "Controller"]


@dataclass(frozen=True, slots=True)
class Measurement:
    """What the spacecraft's sensors (or a perfect observer) report at time t.

    Parameters
    ----------
    t : float
        s.
    quaternion : ndarray, shape (4,)
        Body attitude relative to the initial attitude (scalar-last unit quaternion).
    body_rate : ndarray, shape (3,)
        Body angular rates, rad/s.
    position : ndarray, shape (3,)
        Hub centre in the initial-attitude inertial frame, m.
    velocity : ndarray, shape (3,)
        Hub velocity, body axes, m/s.
    modal, modal_rate : ndarray, shape (N,)
        Modal coordinates eta (kg^1/2 m) and eta' (kg^1/2 m/s).
    tip : ndarray, shape (6,)
        Elastic deflection at the reduced model's tip points, m.
    acceleration : ndarray, shape (n_accelerometers,)
        The ``[sensors] tip_accelerometers``: mean elastic acceleration at those tip points over the
        last control interval, m/s^2 (empty without them).
    strain : ndarray, shape (n_strain_gauges,)
        The ``[sensors] strain_gauges``: surface strain at those points (-, empty without them).
    wheel_momentum : ndarray, shape (3,)
        h_w = J A Omega, the reaction wheels' angular momentum relative to the body (from their
        tachometers), N m s, body axes; zeros on ideal torque. The feed-forward's internal momentum
        (:func:`flexsat.model.feedforward.reference_torque`).

    What a controller is given is flight-like: attitude and rate from the ``[estimator]``, the
    accelerometers, and the tip deflections; ``modal`` and ``modal_rate`` are NaN unless the
    controller declares ``reads_modal_state`` (full-state feedback on the truth, matched by shape).
    """

    t: float
    quaternion: np.ndarray
    body_rate: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    modal: np.ndarray
    modal_rate: np.ndarray
    tip: np.ndarray
    acceleration: np.ndarray = field(default_factory=lambda: np.zeros(0))
    strain: np.ndarray = field(default_factory=lambda: np.zeros(0))
    wheel_momentum: np.ndarray = field(default_factory=lambda: np.zeros(3))


@dataclass(frozen=True)
class ControlContext:
    """What a controller may know before the run.

    Parameters
    ----------
    model : ReducedModel
        The model the controller designs on.
    dt : float
        Control interval, s.
    torque_limit : ndarray, shape (3,)
        Per-axis torque limit, N m.
    maneuver : Slew
        The slew being flown.
    delay_steps : int
        Control intervals between a command and its application (the loop's computation delay).
    accelerometers : tuple of int
        The tip points (indices of :data:`flexsat.model.reduced.TIP_POINTS`) whose accelerations the
        measurement carries, in its order.
    accelerometer_noise : float
        Their noise, 1 sigma, m/s^2.
    strain_gauges : tuple of int
        The strain points (indices of :data:`flexsat.model.reduced.STRAIN_POINTS`) the measurement carries.
    strain_noise : float
        Their noise, 1 sigma (strain).
    filters : tuple of FilterSpec
        The structural filters on the torque command (:mod:`flexsat.controllers.filters`): a controller
        of :class:`flexsat.controllers.base.Controller` applies them to its command (and feeds its
        estimator the filtered command).
    filter_on : str
        Where they act (``[controller] filter_on``): "command", T_k = F(T_ff,k + v_k), or "feedback",
        T_k = T_ff,k + F(v_k) (the feed-forward bypassing them).
    """

    model: ReducedModel
    dt: float
    torque_limit: np.ndarray
    maneuver: Slew
    delay_steps: int = 0
    accelerometers: tuple[int, ...] = ()
    accelerometer_noise: float = 1e-4
    strain_gauges: tuple[int, ...] = ()
    strain_noise: float = 1e-7
    filters: tuple = ()
    filter_on: str = "command"


@dataclass(frozen=True, slots=True)
class ControlOutput:
    """A controller's command for one interval.

    Parameters
    ----------
    torque : ndarray, shape (3,)
        Hub torque, N m, body axes.
    force : ndarray, shape (3,)
        Hub force, N, body axes (zero by default).
    info : dict of float
        Diagnostics recorded as time series, e.g. ``{"solve_time_s": 1e-3}``.
    wheel_torque : ndarray, shape (n_w,), optional
        Motor torques per reaction wheel, N m (their hub reaction replaces ``torque``'s
        distribution; with the ideal torque actuator the hub torque -A tau is applied).
    """

    torque: np.ndarray
    force: np.ndarray = field(default_factory=lambda: np.zeros(3))
    info: dict[str, float] = field(default_factory=dict)
    wheel_torque: np.ndarray | None = None


class Controller(Protocol):
    """What :func:`flexsat.simulate` calls (see the module docstring)."""

    name: str

    def reset(self, context: ControlContext) -> None:
        """Design for ``context`` and clear any state from a previous run.

        Parameters
        ----------
        context : ControlContext
            Model, control interval, torque limit and maneuver of the run.
        """

    def __call__(self, t: float, measurement: Measurement, reference: ReferenceSample) -> ControlOutput:
        """The command for the interval starting at ``t`` (s)."""
