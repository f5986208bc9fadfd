"""Open-loop controller: a piecewise-constant torque profile."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from flexsat.interface import ControlContext, ControlOutput, Measurement
from flexsat.maneuver import ReferenceSample, Slew

__all__ = ["OpenLoop", "bang_bang_profile"]


class OpenLoop:
    """Applies ``torque_profile`` rows ``[t_start, t_end, Tx, Ty, Tz]`` (s, s, N m): the torque of
    the row whose [t_start, t_end) contains t, zero outside every row. Rows must not overlap.

    With ``torque_profile=None`` the profile is the rigid spacecraft's time-optimal bang-bang for
    the maneuver at the torque limit (:func:`bang_bang_profile`), made when the run starts.
    """

    name = "open-loop"

    def __init__(self, torque_profile: Sequence[Sequence[float]] | None) -> None:
        self.rows = None if torque_profile is None else self._check(torque_profile)

    @staticmethod
    def _check(torque_profile: Sequence[Sequence[float]]) -> np.ndarray:
        rows = np.asarray(torque_profile, dtype=float)
        if rows.ndim != 2 or rows.shape[1] != 5 or rows.shape[0] == 0:
            raise ValueError("torque_profile: must be a list of [t_start, t_end, Tx, Ty, Tz] rows")
        if not np.all(np.isfinite(rows)):
            raise ValueError("torque_profile: every entry must be a finite number")
        if np.any(rows[:, 1] <= rows[:, 0]) or np.any(rows[:, 0] < 0):
            raise ValueError("torque_profile: each row needs 0 <= t_start < t_end (s)")
        order = np.argsort(rows[:, 0])
        rows = rows[order]
        if np.any(rows[1:, 0] < rows[:-1, 1] - 1e-12):
            raise ValueError("torque_profile: rows overlap in time")
        return rows

    def reset(self, context: ControlContext) -> None:
        if self.rows is None:
            inertia = context.model.mass[3:6, 3:6]
            self.rows = self._check(bang_bang_profile(context.maneuver, inertia, context.torque_limit))

    def __call__(self, t: float, measurement: Measurement, reference: ReferenceSample) -> ControlOutput:
        hit = np.flatnonzero((self.rows[:, 0] <= t + 1e-12) & (t + 1e-12 < self.rows[:, 1]))
        torque = self.rows[hit[0], 2:].copy() if hit.size else np.zeros(3)
        return ControlOutput(torque=torque)


def bang_bang_profile(slew: Slew, inertia: np.ndarray, torque_limit: np.ndarray) -> list[list[float]]:
    """Rigid-body time-optimal rest-to-rest profile: +T then -T about the slew axis.

    The torque vector is I n theta'' scaled so that no axis exceeds its limit; each half lasts
    t_b = sqrt(|angle| / a) with a the resulting angular acceleration (rad/s^2).
    """
    n = np.asarray(slew.axis)
    direction = np.asarray(inertia, dtype=float) @ n  # torque per unit acceleration
    active = np.abs(direction) > 0
    accel = float(np.min(np.asarray(torque_limit, dtype=float)[active] / np.abs(direction[active])))  # rad/s^2
    tb = float(np.sqrt(abs(slew.angle) / accel))
    scale = accel
    torque = np.sign(slew.angle) * scale * direction
    return [[0.0, tb, *torque.tolist()], [tb, 2 * tb, *(-torque).tolist()]]
