"""Simulation results (time along axis 0) and their metrics."""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from .rotations import error_rotvec, quat_from_rotvec

__all__ = ["SimulationResult", "Metrics"]


@dataclass(frozen=True)
class Metrics:
    """Slew performance.

    Attributes
    ----------
    final_pointing_error_deg : float
        Angle between the final attitude and the slew target, deg.
    max_torque_nm : float
        Largest applied torque on any axis, N m.
    settling_time_s : float or None
        Earliest time after which the pointing error to the target stays below the tolerance
        (None if it never settles within the run), s.
    residual_tip_amplitude_m : float or None
        Largest |elastic deflection| at any tip point after the maneuver ends, m (None if the run
        ends before the maneuver does).
    rms_pointing_error_deg : float
        RMS pointing error to the target over the window, deg.
    saturation_fraction : float
        Share of control intervals in which some axis saturated.
    pointing_tolerance_deg : float
        The settling tolerance used, deg.
    window_s : tuple of float
        The RMS window used, s.
    extra : dict
        Controller metrics (MPC solve times, fallbacks).
    """

    final_pointing_error_deg: float
    max_torque_nm: float
    settling_time_s: float | None
    residual_tip_amplitude_m: float | None
    rms_pointing_error_deg: float
    saturation_fraction: float
    pointing_tolerance_deg: float
    window_s: tuple[float, float]
    extra: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, object]:
        """The metrics as JSON-ready data (``summary.json`` ``metrics``).

        Returns
        -------
        dict
        """
        out = {
            "final_pointing_error_deg": self.final_pointing_error_deg,
            "max_torque_nm": self.max_torque_nm,
            "settling_time_s": self.settling_time_s,
            "residual_tip_amplitude_m": self.residual_tip_amplitude_m,
            "rms_pointing_error_deg": self.rms_pointing_error_deg,
            "saturation_fraction": self.saturation_fraction,
            "pointing_tolerance_deg": self.pointing_tolerance_deg,
            "window_s": list(self.window_s),
        }
        out.update(self.extra)
        return out


@dataclass(frozen=True)
class SimulationResult:
    """Time series of one run, sampled at the control instants.

    Attributes
    ----------
    t : ndarray, shape (n,)
        s.
    attitude : ndarray, shape (n, 3)
        Rotation vector of the hub relative to its initial attitude, rad.
    quaternion : ndarray, shape (n, 4)
        Same attitude as a scalar-last unit quaternion (scipy convention).
    reference : ndarray, shape (n, 3)
        Reference attitude (rotation vector), rad.
    attitude_error : ndarray, shape (n, 3)
        Rotation vector of reference^-1 * attitude, body axes, rad.
    body_rate : ndarray, shape (n, 3)
        Body angular rates, rad/s.
    position, velocity : ndarray, shape (n, 3)
        Hub centre, m (inertial) and m/s (body).
    torque, torque_command : ndarray, shape (n, 3)
        Applied (saturated) and commanded torque over [t_k, t_k+1), N m.
    modal, modal_rate : ndarray, shape (n, N)
        Modal coordinates (kg^1/2 m) and rates (kg^1/2 m/s).
    tip_points : ndarray, shape (n, 6)
        Elastic deflection at the model's TIP_POINTS, m.
    info : dict of ndarray, shape (n,)
        Controller diagnostics.
    target : ndarray, shape (3,)
        Final target attitude (rotation vector), rad.
    maneuver_end : float
        End of the reference maneuver, s.
    torque_limit : ndarray, shape (3,)
        Per-axis torque limit, N m.
    method : str
        The plant that produced the run.
    mode_labels : tuple of str
        Labels of the kept modes.
    """

    t: np.ndarray
    attitude: np.ndarray
    quaternion: np.ndarray
    reference: np.ndarray
    attitude_error: np.ndarray
    body_rate: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    torque: np.ndarray
    torque_command: np.ndarray
    modal: np.ndarray
    modal_rate: np.ndarray
    tip_points: np.ndarray
    info: dict[str, np.ndarray]
    target: np.ndarray
    maneuver_end: float
    torque_limit: np.ndarray
    method: str
    mode_labels: tuple[str, ...]

    @property
    def tip_deflection(self) -> np.ndarray:
        """Elastic deflection at the tip centre of the right and left panel, shape (n, 2), m."""
        return self.tip_points[:, [0, 3]]

    @property
    def saturated(self) -> np.ndarray:
        """True where an axis's command was clipped at the torque limit, shape (n, 3)."""
        return np.abs(self.torque_command - self.torque) > 1e-12

    def pointing_error_deg(self) -> np.ndarray:
        """Angle to the final target attitude, deg, shape (n,)."""
        err = error_rotvec(quat_from_rotvec(self.target), self.quaternion)
        return np.rad2deg(np.linalg.norm(err, axis=-1))

    def metrics(self, pointing_tolerance_deg: float = 0.01, window: tuple[float, float] | None = None) -> Metrics:
        """Metrics over the run; ``window`` (s) defaults to [end of maneuver, end of run].

        Parameters
        ----------
        pointing_tolerance_deg : float
            Settling tolerance, deg.
        window : tuple of float, optional
            [t_start, t_end] of the RMS window, s.
        """
        if not pointing_tolerance_deg > 0:
            raise ValueError(f"pointing_tolerance_deg={pointing_tolerance_deg!r}: must be > 0 deg")
        err = self.pointing_error_deg()
        lo, hi = window if window is not None else (min(self.maneuver_end, self.t[-1]), self.t[-1])
        inside = (self.t >= lo - 1e-9) & (self.t <= hi + 1e-9)
        if not np.any(inside):
            raise ValueError(f"window={window!r}: contains no sample of the run (0..{self.t[-1]:g} s)")
        outside = np.flatnonzero(err >= pointing_tolerance_deg)
        if outside.size == 0:
            settle: float | None = float(self.t[0])
        elif outside[-1] == self.t.size - 1:
            settle = None
        else:
            settle = float(self.t[outside[-1] + 1])
        after = self.t >= self.maneuver_end - 1e-9
        residual = float(np.abs(self.tip_points[after]).max()) if np.any(after) else None
        saturated = np.any(self.saturated, axis=1)[:-1]
        extra: dict[str, float] = {}
        if "solve_time_s" in self.info:
            st = self.info["solve_time_s"][:-1]
            extra["solve_time_median_s"] = float(np.median(st))
            extra["solve_time_max_s"] = float(np.max(st))
        if "fallback" in self.info:
            extra["fallback_steps"] = int(np.sum(self.info["fallback"][:-1]))
        return Metrics(
            final_pointing_error_deg=float(err[-1]),
            max_torque_nm=float(np.abs(self.torque[:-1]).max()) if self.t.size > 1 else 0.0,
            settling_time_s=settle,
            residual_tip_amplitude_m=residual,
            rms_pointing_error_deg=float(np.sqrt(np.mean(err[inside] ** 2))),
            saturation_fraction=float(np.mean(saturated)) if saturated.size else 0.0,
            pointing_tolerance_deg=float(pointing_tolerance_deg),
            window_s=(float(lo), float(hi)),
            extra=extra,
        )

    def arrays(self) -> dict[str, np.ndarray]:
        """Every series as a named array (the ``timeseries.npz`` content)."""
        out = {
            "t": self.t, "attitude": self.attitude, "quaternion": self.quaternion,
            "reference": self.reference, "attitude_error": self.attitude_error, "body_rate": self.body_rate,
            "position": self.position, "velocity": self.velocity, "torque": self.torque,
            "torque_command": self.torque_command, "modal": self.modal, "modal_rate": self.modal_rate,
            "tip_deflection": self.tip_deflection, "tip_points": self.tip_points,
            "pointing_error_deg": self.pointing_error_deg(), "target": self.target,
            "torque_limit": self.torque_limit, "maneuver_end": np.array(self.maneuver_end),
            "mode_labels": np.array(self.mode_labels, dtype=str),
        }
        for key, value in self.info.items():
            out[f"info_{key}"] = value
        return out

    def write_npz(self, path: str | os.PathLike) -> None:
        """Write :meth:`arrays` to ``path`` (.npz); ``flexsat.io.write_atomic`` makes it atomic.

        Parameters
        ----------
        path : str or path-like
        """
        np.savez_compressed(path, **self.arrays())
