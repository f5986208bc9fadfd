"""The slew simulator: a controller in the loop, zero-order hold at the controller rate.

Two plants share one loop:

``"nonlinear"``
    Large-angle attitude and translation coupled with the flexible coordinates
    (:class:`flexsat.dynamics.NonlinearDynamics`), one ``scipy.integrate.solve_ivp`` call per
    control interval with the input held.
``"linear"``
    The reduced model's state space stepped exactly with the matrix exponential
    (:func:`flexsat.dynamics.zoh_matrices`): the fast path.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from .dynamics import NonlinearDynamics, zoh_matrices
from .interface import ControlContext, Controller, Measurement
from .maneuver import Slew
from .reduced import ReducedModel
from .result import SimulationResult

__all__ = ["simulate", "InitialState", "METHODS"]

METHODS = ("nonlinear", "linear")


@dataclass(frozen=True)
class InitialState:
    """Initial body rates (rad/s), hub velocity (m/s, body) and modal coordinates; rest by default."""

    omega: tuple[float, float, float] = (0.0, 0.0, 0.0)
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    modal: tuple[float, ...] = ()
    modal_rate: tuple[float, ...] = ()

    def vectors(self, n_modes: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        eta = np.zeros(n_modes) if not self.modal else np.asarray(self.modal, dtype=float)
        eta_d = np.zeros(n_modes) if not self.modal_rate else np.asarray(self.modal_rate, dtype=float)
        if eta.shape != (n_modes,) or eta_d.shape != (n_modes,):
            raise ValueError(f"initial modal state: need {n_modes} values (one per kept mode)")
        return np.asarray(self.omega, float), np.asarray(self.velocity, float), eta, eta_d


def simulate(
    model: ReducedModel,
    controller: Controller,
    maneuver: Slew,
    t_final: float,
    rate_hz: float,
    torque_limit: float | np.ndarray,
    method: str = "nonlinear",
    initial: InitialState | None = None,
    integrator: str = "DOP853",
    rtol: float = 1e-9,
    atol: float = 1e-12,
    disturbance_torque: tuple[float, float, float] = (0.0, 0.0, 0.0),
    progress: Callable[[int, int], None] | None = None,
) -> SimulationResult:
    """Run a closed-loop (or open-loop) slew.

    Parameters
    ----------
    model : ReducedModel
    controller : Controller
        Called once per interval, see :mod:`flexsat.interface`.
    maneuver : Slew
        Reference passed to the controller; the metrics use its final attitude.
    t_final : float
        Run length, s.
    rate_hz : float
        Controller rate, Hz; the input is held between calls.
    torque_limit : float or ndarray, shape (3,)
        Per-axis saturation, N m (``inf`` for none).
    method : {"nonlinear", "linear"}
    initial : InitialState, optional
    integrator, rtol, atol
        ``solve_ivp`` settings for the nonlinear path.
    disturbance_torque : tuple of float
        Constant external torque on the hub, body axes, N m (e.g. solar pressure), added to the
        controller's; not seen by the controller and not part of the recorded torque.
    """
    if method not in METHODS:
        raise ValueError(f"method={method!r}: must be one of {', '.join(METHODS)}")
    if not (np.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"rate_hz={rate_hz!r}: must be > 0 Hz")
    if not (np.isfinite(t_final) and t_final > 0):
        raise ValueError(f"t_final={t_final!r}: must be > 0 s")
    limit = np.broadcast_to(np.asarray(torque_limit, dtype=float), (3,)).copy()
    if np.any(~(limit > 0)):
        raise ValueError(f"torque_limit={torque_limit!r}: must be > 0 N m per axis")
    dist = np.asarray(disturbance_torque, dtype=float)
    if dist.shape != (3,) or not np.all(np.isfinite(dist)):
        raise ValueError(f"disturbance_torque={disturbance_torque!r}: must be three finite values (N m)")
    dt = 1.0 / rate_hz
    steps = int(round(t_final / dt))
    if steps < 1:
        raise ValueError(f"t_final={t_final!r}: shorter than one control interval ({dt:g} s)")
    n = model.n_modes
    omega0, vel0, eta0, etad0 = (initial or InitialState()).vectors(n)
    controller.reset(ControlContext(model=model, dt=dt, torque_limit=limit, maneuver=maneuver))

    t = np.arange(steps + 1) * dt
    rec = _Recorder(steps + 1, n)
    tips = model.tip_matrix

    if method == "nonlinear":
        dyn = NonlinearDynamics.from_model(model)
        attitude = Rotation.identity()
        y = np.concatenate([np.zeros(6), eta0, vel0, omega0, etad0])
    else:
        a, b, _, _ = model.state_space_matrices()
        phi_d, gamma_d = zoh_matrices(a, b, dt)
        nd = model.n_dof
        x = np.zeros(2 * nd)
        x[nd : nd + 3] = vel0
        x[nd + 3 : nd + 6] = omega0
        x[6 : 6 + n] = eta0
        x[nd + 6 :] = etad0

    for k in range(steps + 1):
        # both plants keep [position, attitude, eta, velocity, omega, eta'] (the reduced model's [q, q']);
        # the nonlinear one holds its attitude as a Rotation, the linear one as the rotation vector
        state, att = (y, attitude) if method == "nonlinear" else (x, Rotation.from_rotvec(x[3:6]))
        meas = Measurement(t[k], att, state[9 + n : 12 + n].copy(), state[0:3].copy(), state[6 + n : 9 + n].copy(),
                           state[6 : 6 + n].copy(), state[12 + n :].copy(), tips @ state[6 : 6 + n])
        ref = maneuver.at(t[k])
        out = controller(float(t[k]), meas, ref)
        command = np.asarray(out.torque, dtype=float)
        if command.shape != (3,) or not np.all(np.isfinite(command)):
            raise ValueError(f"controller {getattr(controller, 'name', controller)!r} returned torque "
                             f"{out.torque!r}: need three finite values (N m)")
        applied = np.clip(command, -limit, limit)
        force = np.asarray(out.force, dtype=float)
        rec.store(k, meas, ref.attitude, command, applied, out.info)
        if k == steps:
            break
        if method == "nonlinear":
            sol = solve_ivp(dyn.rhs, (t[k], t[k + 1]), y, method=integrator, rtol=rtol, atol=atol,
                            args=(attitude.as_matrix(), applied + dist, force))
            if not sol.success:
                raise RuntimeError(f"integration failed on [{t[k]:g}, {t[k + 1]:g}] s: {sol.message}")
            y = sol.y[:, -1].copy()
            attitude = attitude * Rotation.from_rotvec(y[3:6])
            y[3:6] = 0.0
        else:
            x = phi_d @ x + gamma_d @ np.concatenate([applied + dist, force])
        if progress is not None:
            progress(k + 1, steps)

    return rec.result(t, maneuver, limit, method, model.mode_labels)


class _Recorder:
    def __init__(self, n_samples: int, n_modes: int) -> None:
        self.quat = np.zeros((n_samples, 4))
        self.ref = np.zeros((n_samples, 3))
        self.err = np.zeros((n_samples, 3))
        self.omega = np.zeros((n_samples, 3))
        self.pos = np.zeros((n_samples, 3))
        self.vel = np.zeros((n_samples, 3))
        self.torque = np.zeros((n_samples, 3))
        self.command = np.zeros((n_samples, 3))
        self.modal = np.zeros((n_samples, n_modes))
        self.modal_rate = np.zeros((n_samples, n_modes))
        self.tips = np.zeros((n_samples, 6))
        self.info: dict[str, np.ndarray] = {}
        self.n = n_samples

    def store(self, k, meas: Measurement, ref: Rotation, command, applied, info) -> None:
        self.quat[k] = meas.attitude.as_quat()
        self.ref[k] = ref.as_rotvec()
        self.err[k] = (ref.inv() * meas.attitude).as_rotvec()
        self.omega[k] = meas.omega
        self.pos[k] = meas.position
        self.vel[k] = meas.velocity
        self.torque[k] = applied
        self.command[k] = command
        self.modal[k] = meas.modal
        self.modal_rate[k] = meas.modal_rate
        self.tips[k] = meas.tip
        for key, value in info.items():
            if key not in self.info:
                self.info[key] = np.full(self.n, np.nan)
            self.info[key][k] = value

    def result(self, t, maneuver: Slew, limit, method, labels) -> SimulationResult:
        att = Rotation.from_quat(self.quat).as_rotvec()
        return SimulationResult(
            t=t, attitude=att, quaternion=self.quat, reference=self.ref, attitude_error=self.err,
            omega=self.omega, position=self.pos, velocity=self.vel, torque=self.torque,
            torque_command=self.command, modal=self.modal, modal_rate=self.modal_rate,
            tip_points=self.tips, info=self.info, target=maneuver.final_attitude.as_rotvec(),
            maneuver_end=maneuver.duration, torque_limit=limit, method=method, mode_labels=labels,
        )
