"""The controller interface the simulator calls once per control interval.

A controller is any object with

    reset(context: ControlContext) -> None
    __call__(t: float, measurement: Measurement, reference: ReferenceSample) -> ControlOutput

The simulator holds the returned torque over the interval (zero-order hold), saturating each axis
at ``context.torque_limit`` and recording both the command and the applied torque.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from scipy.spatial.transform import Rotation

from .maneuver import ReferenceSample, Slew
from .reduced import ReducedModel

__all__ = ["Measurement", "ControlContext", "ControlOutput", "Controller"]


@dataclass(frozen=True)
class Measurement:
    """What the spacecraft's sensors (or a perfect observer) report at time t.

    Attributes
    ----------
    t : float
        s.
    attitude : Rotation
        Body attitude relative to the initial attitude.
    omega : ndarray, shape (3,)
        Body rates, rad/s.
    position : ndarray, shape (3,)
        Hub centre in the initial-attitude inertial frame, m.
    velocity : ndarray, shape (3,)
        Hub velocity, body axes, m/s.
    modal, modal_rate : ndarray, shape (N,)
        Modal coordinates eta and eta'.
    tip : ndarray, shape (6,)
        Elastic deflection at the reduced model's tip points, m.
    """

    t: float
    attitude: Rotation
    omega: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    modal: np.ndarray
    modal_rate: np.ndarray
    tip: np.ndarray

    def linear_state(self, reference: Rotation | None = None) -> np.ndarray:
        """The reduced model's state x = [r, eta, r', eta'] (shape (2 (6 + N),)).

        The attitude entries are the rotation vector of ``reference^-1 * attitude`` (the attitude
        error if a reference is given); position and velocity are taken as measured.
        """
        att = self.attitude if reference is None else reference.inv() * self.attitude
        q = np.concatenate([self.position, att.as_rotvec(), self.modal])
        qd = np.concatenate([self.velocity, self.omega, self.modal_rate])
        return np.concatenate([q, qd])


@dataclass(frozen=True)
class ControlContext:
    """What a controller may know before the run."""

    model: ReducedModel
    dt: float  # control interval, s
    torque_limit: np.ndarray  # (3,) N m per axis
    maneuver: Slew


@dataclass(frozen=True)
class ControlOutput:
    """A controller's command for one interval: hub torque (N m, body axes), optional hub force (N)
    and diagnostics (numbers recorded as time series, e.g. ``{"solve_time_s": 1e-3}``)."""

    torque: np.ndarray
    force: np.ndarray = field(default_factory=lambda: np.zeros(3))
    info: dict[str, float] = field(default_factory=dict)


class Controller(Protocol):
    name: str

    def reset(self, context: ControlContext) -> None: ...

    def __call__(self, t: float, measurement: Measurement, reference: ReferenceSample) -> ControlOutput: ...
