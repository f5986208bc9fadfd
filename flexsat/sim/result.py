"""Simulation results (time along axis 0) and their metrics."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field, fields

import numpy as np

from ..common.params import ParameterError
from ..common.rotations import error_rotvec, quat_from_rotvec
from ..model.reduced import TIP_POINTS
from .pointing import PointingIndices, PointingSpec, pointing_indices

__all__ = ["SimulationResult", "Metrics", "window_samples"]


#: The unit of each ``timeseries.npz`` array ("-": a number, a name or a label).
UNITS = {
    "t": "s", "attitude": "rad (rotation vector)", "quaternion": "- (scalar-last unit quaternion)",
    "reference": "rad (rotation vector)", "attitude_error": "rad (rotation vector, body axes)",
    "body_rate": "rad/s (body axes)", "position": "m (inertial)", "velocity": "m/s (body axes)",
    "torque": "N m (body axes, applied)", "torque_command": "N m (body axes, commanded)",
    "modal": "kg^1/2 m", "modal_rate": "kg^1/2 m/s", "tip_deflection": "m", "tip_points": "m",
    "pointing_error_deg": "deg", "target": "rad (rotation vector)", "torque_limit": "N m", "maneuver_end": "s",
    "angular_momentum_inertial": "N m s (inertial, hub + panels + wheels, about the inertial origin)",
    "energy": "J (kinetic + elastic, hub + panels + wheels)", "wheel_speed": "rad/s (relative to the body)",
    "wheel_torque": "N m (motor torque on each rotor)", "wheel_speed_limit": "rad/s",
    "attitude_estimate": "- (scalar-last unit quaternion, MEKF)", "gyro_bias": "rad/s (body axes, true)",
    "gyro_bias_estimate": "rad/s (body axes, MEKF)",
    "estimate_sigma": "rad, rad/s (MEKF 1 sigma of [attitude error (3), bias error (3)])",
    "estimation_error": "rad (rotation vector, body axes: truth = estimate * exp(error))",
    "disturbance_torque": "N m (body axes, external, over [t_k, t_k+1))",
    "drive_angle": "rad (each panel's solar-array drive angle about body x: right, left)",
    "drive_torque": "N m (each drive motor's torque on its array about x at t_k; -tau e_x on the hub)",
    "controller_attitude_estimate": "rad (the controller's Kalman filter's estimate of the attitude error, rotation "
                                    "vector of R_ref^-1 R, body axes, at t_k)",
}
#: The optional series, present when the run has the hardware that makes them.
HARDWARE_SERIES = ("wheel_speed", "wheel_torque", "attitude_estimate", "gyro_bias", "gyro_bias_estimate",
                   "estimate_sigma", "disturbance_torque", "drive_angle",
                   "drive_torque", "controller_attitude_estimate")
INFO_UNITS = {"solve_time_s": "s", "fallback": "- (1: LQR fallback)", "tip_bound_active": "- (1: active)"}

#: |T| at or above this share of the limit counts as saturated (the applied torque is at its limit).
SATURATION_SHARE = 0.999


@dataclass(frozen=True)
class Metrics:
    """Slew performance, each recomputable from ``timeseries.npz`` (see the README's definitions).

    Attributes
    ----------
    final_pointing_error_deg : float or None
        Angle between the final attitude and the slew target, deg (None: the run has no target).
    max_tracking_error_deg : float or None
        Largest angle between the attitude and the reference during the maneuver, 0 <= t <= T, deg.
    settling_time_s : float or None
        Seconds after the end of the reference maneuver until the pointing error to the target
        enters and stays within the tolerance (0 if it already is; None if it never settles in the
        run, or the run ends before the maneuver), at the control instants.
    slew_settle_time_s : float or None
        The same instant counted from t = 0, s.
    residual_tip_amplitude_m : float or None
        Largest |elastic deflection| at any tip point after the maneuver ends, m (None if the run
        ends before the maneuver does).
    rms_pointing_error_deg : float or None
        RMS pointing error to the target over the window, deg.
    max_torque_nm : float
        Largest applied torque on any axis, N m.
    saturation_fraction : float
        Share of control intervals whose applied torque is at its limit on some axis,
        |T_i| >= 0.999 T_max,i, whatever the controller.
    pointing_tolerance_deg : float
        The settling tolerance used, deg.
    window_s : tuple of float
        The RMS window used, s.
    ape_deg, rpe_deg, pde_deg : float or None
        The boresight's absolute pointing error, relative pointing error over ``[pointing] window_s`` and drift
        error over ``drift_interval_s``, each its max over the evaluation span, deg (None: the span is too short;
        ``pointing.missing`` says why). ``ake_deg``, the knowledge error, is in ``extra`` where an estimator flies (an
        MEKF, else the controller's Kalman filter: :meth:`SimulationResult.knowledge_error`) and the span holds a
        sample.
    extra : dict
        Controller metrics (MPC solve times, fallbacks, overruns).
    pointing : PointingIndices or None
        Every pointing-error index, per axis and for the boresight (``summary.json`` ``pointing``).
    """

    final_pointing_error_deg: float | None
    max_tracking_error_deg: float | None
    settling_time_s: float | None
    slew_settle_time_s: float | None
    residual_tip_amplitude_m: float | None
    rms_pointing_error_deg: float | None
    max_torque_nm: float
    saturation_fraction: float
    pointing_tolerance_deg: float
    window_s: tuple[float, float]
    ape_deg: float | None = None
    rpe_deg: float | None = None
    pde_deg: float | None = None
    extra: dict[str, float] = field(default_factory=dict)
    pointing: PointingIndices | None = field(default=None, compare=False, repr=False)

    def to_dict(self) -> dict[str, object]:
        """The metrics as JSON-ready data (``summary.json`` ``metrics``).

        Returns
        -------
        dict
        """
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("extra", "pointing")}
        out["window_s"] = list(self.window_s)
        out.update(self.extra)
        return out


def settle_instant(t: np.ndarray, error: np.ndarray, tolerance: float) -> float | None:
    """The first control instant from which ``error`` stays below ``tolerance`` to the end of the
    run (None if the last sample is outside).

    Parameters
    ----------
    t : ndarray, shape (n,)
        s.
    error : ndarray, shape (n,)
    tolerance : float
    """
    outside = np.flatnonzero(error >= tolerance)
    if outside.size == 0:
        return float(t[0])
    if outside[-1] == t.size - 1:
        return None
    return float(t[outside[-1] + 1])


def window_samples(t: np.ndarray, window: tuple[float, float] | None, maneuver_end: float) -> np.ndarray:
    """Which samples of ``t`` (s) the metrics' RMS window holds: [t_start, t_end] = ``window`` (s), or [end of
    maneuver, end of run]; a ParameterError naming ``window`` when it holds none.

    Parameters
    ----------
    t : ndarray, shape (n,)
        The run's instants, s.
    window : tuple of float or None
    maneuver_end : float
        s.
    """
    lo, hi = window if window is not None else (min(maneuver_end, t[-1]), t[-1])
    inside = (t >= lo - 1e-9) & (t <= hi + 1e-9)
    if not np.any(inside):
        raise ParameterError("window", window, f"contains no sample of the run (0..{t[-1]:g} s)")
    return inside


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
    target : ndarray, shape (3,), or None
        Final target attitude (rotation vector), rad; None for a run with no maneuver.
    maneuver_end : float
        End of the reference maneuver, s.
    torque_limit : ndarray, shape (3,)
        Per-axis torque limit, N m.
    method : str
        The plant that produced the run.
    mode_labels : tuple of str
        Labels of the kept modes.
    angular_momentum_inertial : ndarray, shape (n, 3)
        Whole-system angular momentum (hub, panels, wheels) in the inertial frame about the inertial
        origin (the hub centre's initial position), N m s
        (:meth:`flexsat.dynamics.equations.Equations.momentum_energy`).
    energy : ndarray, shape (n,)
        Whole-system kinetic plus elastic energy, J.
    wheel_speed, wheel_torque : ndarray, shape (n, n_w), or None
        Reaction wheel speeds relative to the body (rad/s) and motor torques (N m).
    wheel_speed_limit : float or None
        rad/s.
    attitude_estimate : ndarray, shape (n, 4), or None
        The MEKF's attitude (scalar-last quaternion).
    gyro_bias, gyro_bias_estimate : ndarray, shape (n, 3), or None
        True and estimated gyro bias, rad/s, body axes.
    estimate_sigma : ndarray, shape (n, 6), or None
        The MEKF's 1 sigma of [attitude error (rad), bias error (rad/s)].
    disturbance_torque : ndarray, shape (n, 3), or None
        External torque over [t_k, t_k+1), N m, body axes.
    drive_angle : ndarray, shape (n, n_p), or None
        Each panel's drive angle beta (rad, right then left) while the arrays turn.
    drive_torque : ndarray, shape (n, n_p), or None
        Each drive motor's torque on its array about x at t_k, N m (its reaction -tau e_x acts on the hub).
    controller_attitude_estimate : ndarray, shape (n, 3), or None
        The controller's Kalman filter's estimate e_hat of the attitude error (the LQG's and the MPC's x_hat
        attitude block: the rotation vector of R_ref^-1 R, body axes) at each control instant, rad.
    loop : str
        Which loop ran: "compiled" (:mod:`flexsat.dynamics.loop`) or "python" (the reference loop).
    loop_reason : str
        Why the Python loop ran (e.g. "the MPC with a structural filter has no compiled stage"); empty on the
        compiled loop.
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
    target: np.ndarray | None
    maneuver_end: float
    torque_limit: np.ndarray
    method: str
    mode_labels: tuple[str, ...]
    angular_momentum_inertial: np.ndarray | None = None
    energy: np.ndarray | None = None
    wheel_speed: np.ndarray | None = None
    wheel_torque: np.ndarray | None = None
    wheel_speed_limit: float | None = None
    attitude_estimate: np.ndarray | None = None
    gyro_bias: np.ndarray | None = None
    gyro_bias_estimate: np.ndarray | None = None
    estimate_sigma: np.ndarray | None = None
    disturbance_torque: np.ndarray | None = None
    drive_angle: np.ndarray | None = None
    drive_torque: np.ndarray | None = None
    controller_attitude_estimate: np.ndarray | None = None
    loop: str = "python"
    loop_reason: str = ""

    @property
    def tip_deflection(self) -> np.ndarray:
        """Elastic deflection at the tip centre of the right and left panel, shape (n, 2), m."""
        return self.tip_points[:, [0, 3]]

    @property
    def saturated(self) -> np.ndarray:
        """True where an axis's applied torque is at its limit (|T| >= 0.999 T_max), shape (n, 3)."""
        return np.abs(self.torque) >= SATURATION_SHARE * self.torque_limit

    def _once(self, name: str, compute):
        """``compute()``, computed once per result (the metrics and the arrays both need the derived series;
        kept outside the fields, so ``dataclasses.replace`` starts afresh), a new array each call."""
        kept = self.__dict__.get(name)
        if kept is None:
            kept = compute()
            object.__setattr__(self, name, kept)
        return kept.copy()

    @property
    def estimation_error(self) -> np.ndarray | None:
        """Rotation vector e with truth = estimate * exp(e), rad, body axes, shape (n, 3) (None
        without an estimator)."""
        if self.attitude_estimate is None:
            return None
        return self._once("_estimation_error", lambda: error_rotvec(self.attitude_estimate, self.quaternion))

    @property
    def controller_knowledge_error(self) -> np.ndarray | None:
        """The controller's knowledge error e_k = e - e_hat: the true attitude error to the reference
        (:attr:`attitude_error`) minus its Kalman filter's estimate (:attr:`controller_attitude_estimate`), rad, body
        axes, shape (n, 3) (None without a Kalman filter in the controller)."""
        if self.controller_attitude_estimate is None:
            return None
        return self.attitude_error - self.controller_attitude_estimate

    def knowledge_error(self) -> np.ndarray | None:
        """The knowledge error the AKE is computed from, rad, shape (n, 3): the MEKF's :attr:`estimation_error` where
        an MEKF flies (it takes precedence: it is the attitude the controller is shown), else the controller's
        :attr:`controller_knowledge_error` (the LQG's or the MPC's Kalman filter), else None."""
        if self.estimation_error is not None:
            return self.estimation_error
        return self.controller_knowledge_error

    def pointing_error(self) -> np.ndarray:
        """The pointing error e(t): rotation vector of R_target^-1 R (body axes, rad, shape (n, 3)); without a
        target, the attitude error to the reference."""
        if self.target is None:
            return self.attitude_error.copy()
        return self._once("_pointing_error", lambda: error_rotvec(quat_from_rotvec(self.target), self.quaternion))

    def pointing_error_deg(self) -> np.ndarray:
        """Angle to the final target attitude, deg, shape (n,) (NaN where the run has no target)."""
        if self.target is None:
            return np.full(self.t.size, np.nan)
        return self._once("_pointing_error_deg", lambda: np.rad2deg(np.linalg.norm(self.pointing_error(), axis=-1)))

    def pointing_indices(self, spec: PointingSpec | None = None) -> PointingIndices:
        """The pointing-error indices (:func:`flexsat.sim.pointing.pointing_indices`) of :meth:`pointing_error`
        over t >= the maneuver's end + ``spec.start_after_s``; the knowledge error from :meth:`knowledge_error` (the
        MEKF's, else the controller's Kalman filter's; None without either).

        Parameters
        ----------
        spec : PointingSpec, optional
            The ``[pointing]`` section (default: its defaults).
        """
        spec = PointingSpec() if spec is None else spec
        return pointing_indices(self.t, self.pointing_error(), spec, self.maneuver_end + spec.start_after_s,
                                self.knowledge_error())

    def metrics(self, pointing_tolerance_deg: float = 0.01, window: tuple[float, float] | None = None,
                pointing: PointingSpec | None = None) -> Metrics:
        """Metrics over the run (see :class:`Metrics`); ``window`` (s) defaults to [end of maneuver, end of run].

        Parameters
        ----------
        pointing_tolerance_deg : float
            Settling tolerance, deg.
        window : tuple of float, optional
            [t_start, t_end] of the RMS window, s.
        pointing : PointingSpec, optional
            The line of sight and windows of the pointing-error indices (default: ``[pointing]``'s defaults).
        """
        if not pointing_tolerance_deg > 0:
            raise ParameterError("pointing_tolerance_deg", pointing_tolerance_deg, "must be > 0 deg")
        t, end = self.t, self.maneuver_end
        inside = window_samples(t, window, end)
        lo, hi = window if window is not None else (min(end, t[-1]), t[-1])
        final = tracking = settle = slew_settle = rms = None
        if self.target is not None:
            err = self.pointing_error_deg()
            final, rms = float(err[-1]), float(np.sqrt(np.mean(err[inside] ** 2)))
            during = t <= end + 1e-9
            tracking = float(np.rad2deg(np.linalg.norm(self.attitude_error[during], axis=1)).max())
            slew_settle = settle_instant(t, err, pointing_tolerance_deg)
            if slew_settle is not None and t[-1] >= end - 1e-9:
                settle = max(0.0, slew_settle - end)
        after = t >= end - 1e-9
        residual = float(np.abs(self.tip_points[after]).max()) if np.any(after) else None
        at_limit = np.any(self.saturated, axis=1)[:-1]
        indices = self.pointing_indices(pointing)
        extra = self._controller_metrics()
        if indices.metric("ake") is not None:  # an estimator flies and the span holds a sample (else pointing.missing)
            extra["ake_deg"] = indices.metric("ake")
        return Metrics(
            final_pointing_error_deg=final, max_tracking_error_deg=tracking, settling_time_s=settle,
            slew_settle_time_s=slew_settle, residual_tip_amplitude_m=residual, rms_pointing_error_deg=rms,
            max_torque_nm=float(np.abs(self.torque[:-1]).max()) if t.size > 1 else 0.0,
            saturation_fraction=float(np.mean(at_limit)) if at_limit.size else 0.0,
            pointing_tolerance_deg=float(pointing_tolerance_deg), window_s=(float(lo), float(hi)),
            ape_deg=indices.metric("ape"), rpe_deg=indices.metric("rpe"), pde_deg=indices.metric("pde"),
            extra=extra, pointing=indices,
        )

    def _controller_metrics(self) -> dict[str, float]:
        extra: dict[str, float] = {}
        if "solve_time_s" in self.info:
            st = self.info["solve_time_s"][:-1]
            dt = float(self.t[1] - self.t[0]) if self.t.size > 1 else np.inf
            extra["solve_time_median_s"] = float(np.median(st))
            extra["solve_time_max_s"] = float(np.max(st))
            extra["solve_overruns"] = int(np.sum(st > dt))
        if "fallback" in self.info:
            extra["fallback_steps"] = int(np.nansum(self.info["fallback"][:-1]))
        if "tip_bound_active" in self.info:
            extra["tip_bound_active_steps"] = int(np.nansum(self.info["tip_bound_active"][:-1]))
        return extra | self._hardware_metrics()

    def _hardware_metrics(self) -> dict[str, float]:
        extra: dict[str, float] = {}
        if self.wheel_speed is not None:
            extra["peak_wheel_speed_fraction"] = float(np.abs(self.wheel_speed).max() / self.wheel_speed_limit)
        if self.estimation_error is not None:
            err = np.rad2deg(np.linalg.norm(self.estimation_error, axis=1))
            extra["estimation_error_max_deg"] = float(err.max())
            extra["estimation_error_rms_deg"] = float(np.sqrt(np.mean(err**2)))
            bias = np.linalg.norm(self.gyro_bias_estimate[-1] - self.gyro_bias[-1])
            extra["final_bias_error_deg_per_h"] = float(np.rad2deg(bias) * 3600.0)
        return extra

    def arrays(self) -> dict[str, np.ndarray]:
        """Every series as a named array (the ``timeseries.npz`` content), time along axis 0.

        ``tip_point_names`` names the columns of ``tip_points``; ``units`` is a JSON object giving
        each array's unit (``json.loads(str(data["units"]))``).
        """
        target = self.target if self.target is not None else np.full(3, np.nan)
        out = {
            "t": self.t, "attitude": self.attitude, "quaternion": self.quaternion,
            "reference": self.reference, "attitude_error": self.attitude_error, "body_rate": self.body_rate,
            "position": self.position, "velocity": self.velocity, "torque": self.torque,
            "torque_command": self.torque_command, "modal": self.modal, "modal_rate": self.modal_rate,
            "tip_deflection": self.tip_deflection, "tip_points": self.tip_points,
            "pointing_error_deg": self.pointing_error_deg(), "target": target,
            "torque_limit": self.torque_limit, "maneuver_end": np.array(self.maneuver_end),
            "mode_labels": np.array(self.mode_labels, dtype=str),
            "tip_point_names": np.array([name for name, *_ in TIP_POINTS], dtype=str),
        }
        if self.angular_momentum_inertial is not None:
            out["angular_momentum_inertial"] = self.angular_momentum_inertial
            out["energy"] = self.energy
        for key in HARDWARE_SERIES:
            if getattr(self, key) is not None:
                out[key] = getattr(self, key)
        if self.wheel_speed_limit is not None:
            out["wheel_speed_limit"] = np.array(self.wheel_speed_limit)
        if self.attitude_estimate is not None:
            out["estimation_error"] = self.estimation_error
        for key, value in self.info.items():
            out[f"info_{key}"] = value
        units = {key: UNITS.get(key, "-") for key in out}
        units.update({f"info_{k}": INFO_UNITS.get(k, "-") for k in self.info})
        out["units"] = np.array(json.dumps(units))
        return out

    def write_npz(self, path: str | os.PathLike) -> None:
        """Write :meth:`arrays` to ``path`` (.npz, uncompressed: zlib took 1.2 s of a 3615 s run's 2.8 s, the
        stepping 1.1 s; about 0.3 MB per simulated minute at 12 modes and 10 Hz);
        ``flexsat.common.io.write_atomic`` makes it atomic.

        Parameters
        ----------
        path : str or path-like
        """
        np.savez(path, **self.arrays())
