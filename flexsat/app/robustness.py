"""Robustness of one controller design over the solar-array drive angle (issue #25; application layer).

A controller is designed once, on the scenario's design model with both panels at ``design_at_deg``;
during an orbit the arrays turn, and the same gains fly at every angle beta. At each beta the truth
is the scenario's truth model with the panels' coupling turned to beta in the design angle's modal
coordinates (:meth:`flexsat.dynamics.drive.TurningArrays.turned_mass`, the coordinates the turning-array simulation
uses), frozen at that angle (the drive is slow against the modes: 0.06 deg/s against 0.3 Hz),
translation condensed (:meth:`flexsat.model.reduced.ReducedModel.attitude_matrices`) and sampled with a
zero-order hold at the control interval. The controller's linear feedback K (its
``full_state_gain()``) sees the truth's first N_design modal coordinates, as in the
simulator, so the sampled closed loop is

    x_{k+1} = (Phi(beta) - Gamma(beta) K S) x_k,

S picking [theta, eta_1..N_d, omega, eta_1..N_d'] from the truth's state. Its spectral radius
max |z| < 1 is the stability check; :attr:`DriveRobustness.stability_margin` is 1 - max |z| (set by
the slowest pole, usually the rigid attitude), and :attr:`DriveRobustness.min_damping` the smallest
damping ratio zeta = -Re s / |s| of the poles s = ln z / dt (set by the least damped flexible mode,
the one the drive angle moves). Loop
margins (gain and phase at the plant input) plug in at :func:`closed_loop_at` (it returns the open
loop's pieces too) once ``flexsat margins`` exists.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..common.params import ParameterError
from ..dynamics.drive import TurningArrays
from ..dynamics.equations import zoh_matrices
from ..dynamics.layout import AttitudeLayout
from ..model.interface import ControlContext
from ..model.maneuver import Slew
from ..model.reduced import ReducedModel, first_order
from .run import build_model
from .scenario import Scenario

__all__ = ["DriveRobustness", "drive_angle_robustness", "closed_loop_at"]


@dataclass(frozen=True)
class DriveRobustness:
    """One design's sampled closed loop over the drive angle.

    Attributes
    ----------
    design_at_deg : float
        The drive angle the controller was designed at, deg.
    angles_deg : ndarray, shape (n,)
        The angles evaluated, deg.
    spectral_radius : ndarray, shape (n,)
        max |z| of the sampled closed loop at each angle.
    min_damping : ndarray, shape (n,)
        The smallest closed-loop damping ratio -Re s / |s|, s = ln z / dt, at each angle.
    controller : str
        The controller's name.
    rate_hz : float
        The control rate, Hz.
    """

    design_at_deg: float
    angles_deg: np.ndarray
    spectral_radius: np.ndarray
    min_damping: np.ndarray
    controller: str
    rate_hz: float

    @property
    def stability_margin(self) -> np.ndarray:
        """1 - max |z| at each angle (> 0: stable)."""
        return 1.0 - self.spectral_radius

    @property
    def stable(self) -> np.ndarray:
        """max |z| < 1 - 1e-9 at each angle."""
        return self.spectral_radius < 1.0 - 1e-9

    def to_dict(self) -> dict[str, object]:
        """JSON-ready data."""
        return {"design_at_deg": self.design_at_deg, "controller": self.controller, "rate_hz": self.rate_hz,
                "angles_deg": self.angles_deg.tolist(), "spectral_radius": self.spectral_radius.tolist(),
                "min_damping": self.min_damping.tolist(),
                "stability_margin": self.stability_margin.tolist(), "stable": self.stable.tolist()}


def _at_angle(scenario: Scenario, beta_deg: float) -> Scenario:
    sc = scenario.spacecraft.replace(drive_angle_deg=beta_deg, drive_angle_left_deg=None)
    design = scenario.design
    if design is not None:
        design = dataclasses.replace(design, spacecraft=design.spacecraft.replace(drive_angle_deg=beta_deg,
                                                                                   drive_angle_left_deg=None))
    return dataclasses.replace(scenario, spacecraft=sc, design=design)


def closed_loop_at(truth: ReducedModel, gain: np.ndarray, n_design: int, beta_deg: float,
                   dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The sampled closed loop Phi - Gamma K S of ``truth`` with its panels turned to ``beta_deg``.

    Parameters
    ----------
    truth : ReducedModel
        The truth model at the design angle (its modal coordinates are the loop's).
    gain : ndarray, shape (3, 2 (3 + n_design))
        K on the design state [e_att, eta, omega, eta'].
    n_design : int
        N_design.
    beta_deg : float
        Both panels' drive angle, deg.
    dt : float
        Control interval, s.

    Returns
    -------
    closed : ndarray, shape (2 (3 + N), 2 (3 + N))
    phi, gamma : ndarray
        The truth's sampled open loop at beta (for margins).
    """
    n = truth.n_modes
    if n_design > n:
        raise ParameterError("modes", n_design, f"the design keeps more modes than the truth's {n}")
    arrays = TurningArrays.from_model(truth, 0.0)
    turned = dataclasses.replace(truth, mass=arrays.turned_mass(truth, np.radians(beta_deg)))
    a, b = first_order(*turned.attitude_matrices())
    phi, gamma = zoh_matrices(a, b, dt)
    lay = AttitudeLayout(n)
    pick = np.array(lay.indices(AttitudeLayout(n_design)), dtype=int)  # the design's states, by name
    select = np.zeros((pick.size, lay.size))
    select[np.arange(pick.size), pick] = 1.0
    return phi - gamma @ gain @ select, phi, gamma


def drive_angle_robustness(scenario: Scenario, angles_deg, design_at_deg: float = 0.0) -> DriveRobustness:
    """The scenario's controller designed with the arrays at ``design_at_deg``, its sampled closed loop
    evaluated with the arrays at each of ``angles_deg`` (module docstring).

    Parameters
    ----------
    scenario : Scenario
        Spacecraft, model, [design] model and controller (type, rate, delay).
    angles_deg : array_like, shape (n,)
        Drive angles, deg.
    design_at_deg : float
        The design's drive angle, deg.
    """
    angles = np.asarray(angles_deg, dtype=float)
    if angles.ndim != 1 or angles.size < 1 or not np.all(np.isfinite(angles)):
        raise ParameterError("angles_deg", angles_deg, "must be finite drive angles, deg")
    if scenario.controller.loop.delay_steps:
        raise ParameterError("delay_steps", scenario.controller.loop.delay_steps,
                             "the robustness check over the drive angle takes the undelayed loop (delay_steps = 0)")
    at = _at_angle(scenario, float(design_at_deg))
    _, truth = build_model(at)
    design = build_model(at, design=True)[1] if at.design is not None else truth
    loop = scenario.controller.loop
    spec = scenario.controller
    if getattr(spec.params, "modal_feedback", None) == "kalman":
        # the regulator of the LQG: its full-state gain on the truth frozen at each angle (the
        # estimator's poles are left out; on the design model they are the regulator's plus the
        # filter's by the separation principle)
        import dataclasses

        spec = dataclasses.replace(spec, params=dataclasses.replace(spec.params, modal_feedback="truth"))
    controller = spec.build()
    maneuver = scenario.maneuver or Slew(angle_deg=0.0, duration=scenario.t_final)
    controller.reset(ControlContext(model=design, dt=loop.dt, torque_limit=np.array(loop.torque_limit),
                                    maneuver=maneuver, delay_steps=0, filters=loop.filters,
                                    filter_on=loop.filter_on))
    gain = getattr(controller, "full_state_gain", lambda: None)()
    if gain is None:
        raise ParameterError("type", scenario.controller.type, "the robustness check needs a linear full-state "
                             "feedback (lqr without kalman or integral action, pd)")
    radius, damping = np.empty(angles.size), np.empty(angles.size)
    for k, b in enumerate(angles):
        z = np.linalg.eigvals(closed_loop_at(truth, gain, design.n_modes, float(b), loop.dt)[0])
        s = np.log(z.astype(complex)) / loop.dt
        radius[k] = np.max(np.abs(z))
        damping[k] = np.min(-s.real / np.abs(s))
    return DriveRobustness(float(design_at_deg), angles, radius, damping,
                           getattr(controller, "name", scenario.controller.type), float(loop.rate_hz))
