"""What the pointing-error indices measure: the ``[pointing]`` section.

The indices themselves (absolute, relative, drift and knowledge errors after ECSS-E-ST-60-10C) are computed from
a run's time series by the functions of this module; this is where their windows and the line of sight are
stated.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..common.params import between, param, validate

__all__ = ["PointingSpec"]


def _nonzero(value: tuple[float, float, float]) -> str | None:
    return None if any(value) else "must be a non-zero 3-vector in body axes"


@dataclass(frozen=True)
class PointingSpec:
    """The line of sight and the windows of the pointing-error indices: the ``[pointing]`` section.

    Parameters
    ----------
    boresight : tuple of float
        The payload's line of sight, body frame (normalised where used), -.
    window_s : float
        The window Delta t of the relative pointing error RPE(Delta t) and of the drift error's windowed
        means, s.
    drift_interval_s : float
        The interval between the two windows whose means the performance drift error compares, s.
    start_after_s : float
        The indices are evaluated from this long after the maneuver's end, s.
    """

    boresight: tuple[float, float, float] = param((0.0, 0.0, 1.0), "-", "line of sight, body frame",
                                                  between(-1e3, 1e3, also=_nonzero))
    window_s: float = param(10.0, "s", "window of the relative pointing error", between(0, 1e6, open_lo=True))
    drift_interval_s: float = param(60.0, "s", "interval between the windows of the drift error",
                                    between(0, 1e7, open_lo=True))
    start_after_s: float = param(0.0, "s", "evaluation starts this long after the maneuver", between(0, 1e7))

    def __post_init__(self) -> None:
        validate(self)
