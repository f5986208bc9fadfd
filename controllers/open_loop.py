"""Open-loop controller: a piecewise-constant torque profile."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexsat.common.params import ParameterError, between, magnitude, param, rows, validate
from flexsat.model.feedforward import reference_torque
from flexsat.model.interface import ControlContext, ControlOutput, Measurement
from flexsat.model.maneuver import ReferenceSample, Slew

from .base import Controller

__all__ = ["OpenLoop", "OpenLoopParams", "bang_bang_profile"]


def _ordered_rows(table: tuple[tuple[float, ...], ...]) -> str | None:
    arr = np.array(table)
    if np.any(arr[:, 1] <= arr[:, 0]):
        return "each row needs t_start < t_end"
    arr = arr[np.argsort(arr[:, 0])]
    if np.any(arr[1:, 0] < arr[:-1, 1] - 1e-12):
        return "rows overlap in time"
    return None


#: The profile's rows: each column's range and unit declared once (listed by describe()).
_profile_rows = rows(("t_start", "s", between(0, 1e9)), ("t_end", "s", between(0, 1e9)),
                     *((f"T{a}", "N m", magnitude(1e3)) for a in "xyz"), also=_ordered_rows)


@dataclass(frozen=True)
class OpenLoopParams:
    """Parameters of the open-loop controller.

    Parameters
    ----------
    torque_profile : tuple of tuple of float, optional
        Rows ``[t_start, t_end, Tx, Ty, Tz]`` (s, s, N m) that must not overlap; ``None``: the
        rigid spacecraft's bang-bang for the maneuver at the torque limit.
    """

    torque_profile: tuple[tuple[float, ...], ...] | None = param(
        None, "s, N m", "[[t_start, t_end, Tx, Ty, Tz], ...] (default: rigid-body bang-bang at the torque limit)",
        _profile_rows)

    def __post_init__(self) -> None:
        validate(self)


class OpenLoop(Controller):
    """Applies the profile: the torque of the row whose [t_start, t_end) contains t, zero outside
    every row. With no profile, :func:`bang_bang_profile` is made when the run starts. It has no feedback:
    ``[controller] filter_on = "feedback"`` is refused (its structural filters act on the profile).

    Parameters
    ----------
    params : OpenLoopParams, optional
        Or ``torque_profile=`` as a keyword.
    **fields
        The fields of ``OpenLoopParams``.
    """

    name = "open-loop"
    has_feedback = False
    Params = OpenLoopParams

    def reset(self, context: ControlContext) -> None:
        """Sort the profile's rows, or make the bang-bang one for this maneuver and limit.

        Parameters
        ----------
        context : ControlContext
            Model, control interval, torque limit and maneuver of the run.
        """
        self.reset_filter(context)
        rows = self.params.torque_profile
        if rows is None and context.maneuver.angle == 0.0:
            raise ParameterError("torque_profile", None, "give a torque profile: the maneuver has angle 0, "
                                 "so there is no bang-bang slew to make")
        if rows is None:
            rows = bang_bang_profile(context.maneuver, context.model.inertia_com, context.torque_limit)
        rows = np.asarray(rows, dtype=float)
        self.rows = rows[np.argsort(rows[:, 0])]

    def compiled_stage(self, run):
        """The profile as a :class:`flexsat.controllers.stages.ProfileStage` (the compiled closed loop).

        Parameters
        ----------
        run : flexsat.dynamics.loop.LoopContext
        """
        from .stages import ProfileStage

        return ProfileStage(self)

    def profile(self, t: float) -> np.ndarray:
        """The profile's torque, N m, before any structural filter.

        Parameters
        ----------
        t : float
            Time, s.
        """
        hit = np.flatnonzero((self.rows[:, 0] <= t + 1e-12) & (t + 1e-12 < self.rows[:, 1]))
        return self.rows[hit[0], 2:].copy() if hit.size else np.zeros(3)

    def __call__(self, t: float, measurement: Measurement, reference: ReferenceSample) -> ControlOutput:
        return ControlOutput(torque=self.filtered(self.profile(t)))


def bang_bang_profile(slew: Slew, inertia: np.ndarray, torque_limit: np.ndarray) -> list[list[float]]:
    """Rigid-body time-optimal rest-to-rest profile: +T then -T about the slew axis.

    The torque vector is the reference torque at rest, I n theta''
    (:func:`flexsat.model.feedforward.reference_torque` with omega = 0: the rows are constant, so the
    gyroscopic term, zero about a principal axis, is left to the profile's user), scaled so that no
    axis exceeds its limit; each half lasts t_b = sqrt(|angle| / a) with a the resulting angular
    acceleration (rad/s^2).

    Parameters
    ----------
    slew : Slew
    inertia : ndarray, shape (3, 3)
        kg m^2, about the centre of mass (:attr:`flexsat.model.reduced.ReducedModel.inertia_com`).
    torque_limit : ndarray, shape (3,)
        N m per axis.
    """
    n = np.asarray(slew.axis)
    direction = reference_torque(inertia, n, np.zeros(3))  # torque per unit acceleration
    active = np.abs(direction) > 0
    accel = float(np.min(np.asarray(torque_limit, dtype=float)[active] / np.abs(direction[active])))  # rad/s^2
    tb = float(np.sqrt(abs(slew.angle) / accel))
    torque = np.sign(slew.angle) * accel * direction
    return [[0.0, tb, *torque.tolist()], [tb, 2 * tb, *(-torque).tolist()]]
