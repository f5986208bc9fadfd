"""Robustness of one controller design over the solar-array drive angle (issue #25; application layer).

A controller is designed once, on the scenario's design model with both panels at ``design_at_deg``;
during an orbit the arrays turn, and the same gains fly at every angle beta. At each beta the truth
is the scenario's truth model with the panels' coupling turned to beta in the design angle's modal
coordinates (:meth:`flexsat.dynamics.drive.DriveDynamics.mass`, the coordinates the turning-array simulation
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

Robustness to the modal structure (issue #35, :func:`modal_robustness`, ``flexsat robustness``): the design
exactly as flown (the controller's whole linear feedback, estimator included, on the truth, the command
``delay_steps`` late: :func:`flexsat.controllers.margins.closed_loop_matrix`, zero-order hold at the control
interval) with the truth's modal frequencies or damping ratios scaled
(:meth:`flexsat.model.reduced.ReducedModel.with_modal`: omega_k -> s omega_k with zeta_k held, shapes
unchanged). For each kept mode alone, all modes together, and all damping ratios together, the connected
interval of s containing 1 over which max |z| < 1: a log grid over :data:`SCALE_BOUNDS` (neighbours a ratio
:data:`GRID_RATIO` apart) walked outward from s = 1 to its first unstable point, then bisection between it
and the last stable one to :data:`SCALE_TOL`; the reported end is the stable side of the bracket.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..common.params import ParameterError
from ..dynamics.drive import DriveDynamics
from ..dynamics.equations import zoh_matrices
from ..model.interface import ControlContext
from ..model.maneuver import Slew
from ..model.reduced import ReducedModel, first_order
from .run import build_model
from .scenario import Scenario

__all__ = ["DriveRobustness", "drive_angle_robustness", "closed_loop_at", "modal_robustness", "robustness_curves",
           "ModalLoop", "SCALE_BOUNDS", "GRID_RATIO", "SCALE_TOL"]

#: The range of scale searched, for the frequencies and the damping ratios, -.
SCALE_BOUNDS = (0.5, 2.0)
#: The ratio between neighbouring scales of the search grid (1 %: an unstable band narrower than this may be
#: stepped over; the default's narrowest, S(1,2) at 0.933-0.958, is 2.6 % wide).
GRID_RATIO = 1.01
#: The bisection's bracket on each end of an interval, in scale.
SCALE_TOL = 1e-4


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
    drive = DriveDynamics.from_model(truth, 0.0)
    beta = np.radians([beta_deg] * drive.n_panels)
    turned = dataclasses.replace(truth, mass=drive.mass(beta))
    a, b = first_order(*turned.attitude_matrices())
    phi, gamma = zoh_matrices(a, b, dt)
    nd = 3 + n
    pick = np.r_[0:3, 3 : 3 + n_design, nd : nd + 3, nd + 3 : nd + 3 + n_design]
    select = np.zeros((pick.size, 2 * nd))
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
                                    maneuver=maneuver, delay_steps=0))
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


class ModalLoop:
    """The sampled closed loop of a designed controller flown on a truth whose modal frequencies and damping
    ratios are scaled (module docstring): :meth:`radius` is its spectral radius.

    Parameters
    ----------
    controller : Controller
        After ``reset``, with ``feedback()``.
    design, truth : ReducedModel
        The model it designs on and the one it flies (the one scaled).
    dt : float
        Control interval, s.
    delay : int
        Control intervals between a command and its application.
    """

    def __init__(self, controller, design: ReducedModel, truth: ReducedModel, dt: float, delay: int = 0) -> None:
        from ..controllers.design import design_model
        from ..controllers.margins import truth_modal_map

        self.fb = controller.feedback()
        self.truth, self.dt, self.delay = truth, float(dt), int(delay)
        self.modal_map = truth_modal_map(self.fb, design, truth)
        self.nominal = design_model(truth, self.dt)

    def matrix(self, frequency_scale=1.0, damping_scale=1.0) -> np.ndarray:
        """The closed loop's matrix on the truth :meth:`~flexsat.model.reduced.ReducedModel.with_modal` scaled."""
        from ..controllers.design import with_modal_dynamics
        from ..controllers.margins import closed_loop_matrix

        model = self.truth.with_modal(frequency_scale, damping_scale)
        return closed_loop_matrix(with_modal_dynamics(self.nominal, model), self.fb, self.delay, self.modal_map)

    def radius(self, frequency_scales, damping_scales) -> np.ndarray:
        """max |z| of the loop at each pair of scales (each a scalar or one per mode), shape (n,)."""
        from ..common.cache import unsaved

        with unsaved(("zoh",)):  # each scaled truth's hold is used once: kept off the disk
            mats = np.stack([self.matrix(f, d) for f, d in zip(frequency_scales, damping_scales, strict=True)])
        return np.max(np.abs(np.linalg.eigvals(mats)), axis=1)

    def scales(self, which: int | str, s: np.ndarray) -> tuple[list, list]:
        """The (frequency, damping) scale arguments of :meth:`radius` for the scales ``s`` applied to ``which``:
        a mode's index (0-based), ``"all_modes"`` or ``"damping"``."""
        n = self.truth.n_modes
        if which == "all_modes":
            return list(s), [1.0] * len(s)
        if which == "damping":
            return [1.0] * len(s), list(s)
        freq = []
        for value in s:
            f = np.ones(n)
            f[which] = value
            freq.append(f)
        return freq, [1.0] * len(s)

    def radius_at(self, which: int | str, s) -> np.ndarray:
        """max |z| with the scales ``s`` (array_like) applied to ``which`` (see :meth:`scales`)."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        return self.radius(*self.scales(which, s))


def scale_grid(bounds: tuple[float, float] = SCALE_BOUNDS, ratio: float = GRID_RATIO) -> tuple[np.ndarray, np.ndarray]:
    """The search grid's two halves walked outward from s = 1: down to ``bounds[0]`` and up to ``bounds[1]``,
    neighbours at most ``ratio`` apart (log-spaced), each starting at 1 and ending at its bound."""
    lo, hi = bounds
    down = np.geomspace(1.0, lo, int(np.ceil(np.log(1.0 / lo) / np.log(ratio))) + 1)
    up = np.geomspace(1.0, hi, int(np.ceil(np.log(hi) / np.log(ratio))) + 1)
    return down, up


def _walk(loop: ModalLoop, which, side: np.ndarray, chunk: int = 24) -> tuple[float, bool]:
    """The stable end of the interval along ``side`` (from 1 outward): (scale, limited by the search)."""
    start = 1
    while start < side.size:
        part = side[start : start + chunk]
        radius = loop.radius_at(which, part)
        bad = np.flatnonzero(radius >= 1.0)
        if bad.size:
            k = start + int(bad[0])
            good, worse = float(side[k - 1]), float(side[k])
            while abs(worse - good) > SCALE_TOL:
                mid = 0.5 * (good + worse)
                if loop.radius_at(which, mid)[0] < 1.0:
                    good = mid
                else:
                    worse = mid
            return good, False
        start += chunk
    return float(side[-1]), True


def _interval(loop: ModalLoop, which, down: np.ndarray, up: np.ndarray) -> dict:
    lo, lo_limited = _walk(loop, which, down)
    hi, hi_limited = _walk(loop, which, up)
    return {"stable_scale": [lo, hi], "lo_limited_by_search": lo_limited, "hi_limited_by_search": hi_limited}


def modal_robustness(controller, design: ReducedModel, truth: ReducedModel, dt: float, delay: int = 0) -> dict:
    """``flexsat robustness`` and ``summary.json`` ``controller_design.robustness``: the intervals of modal
    frequency and damping scale over which the loop as flown stays stable (module docstring).

    Parameters
    ----------
    controller : Controller
        After ``reset``; one without ``feedback()`` (open loop) has no loop to check.
    design, truth : ReducedModel
        The models it designs on and flies.
    dt : float
        Control interval, s.
    delay : int
        Control intervals between a command and its application.

    Returns
    -------
    dict
        ``{"nominal_stable", "nominal_spectral_radius", "modes": [{"mode", "label", "frequency_hz",
        "stable_scale", "stable_frequency_hz", "lo_limited_by_search", "hi_limited_by_search"}, ...],
        "all_modes": {...}, "damping": {...}, "search": {...}, "delay_steps"}``; ``stable_scale`` is
        ``[lo, hi]`` (null when the nominal loop is unstable); read from the artefact cache when computed
        before (keyed by the truth's sampled model, its modes, the feedback and the delay).
    """
    if not hasattr(controller, "feedback"):
        return {"note": "no feedback loop (open loop): no robustness to check"}
    from ..common.cache import memoized
    from ..controllers import design as design_module
    from ..controllers import margins as margins_module
    from ..model import reduced as reduced_module

    loop = ModalLoop(controller, design, truth, dt, delay)
    inputs = (loop.nominal, truth.omega, truth.zeta, loop.fb, loop.delay, loop.modal_map,
              SCALE_BOUNDS, GRID_RATIO, SCALE_TOL)
    files = (__file__, margins_module.__file__, design_module.__file__, reduced_module.__file__)
    return memoized("robustness", inputs, lambda: {"robustness": _modal_robustness(loop)}, files,
                    ("scipy",))["robustness"]


def _modal_robustness(loop: ModalLoop) -> dict:
    truth = loop.truth
    nominal = float(loop.radius_at("all_modes", 1.0)[0])
    search = {"scale_bounds": list(SCALE_BOUNDS), "grid_ratio": GRID_RATIO, "tolerance": SCALE_TOL}
    out: dict = {"nominal_stable": nominal < 1.0, "nominal_spectral_radius": nominal, "delay_steps": loop.delay,
                 "search": search}
    hz = truth.omega / (2 * np.pi)
    modes = [{"mode": k + 1, "label": label, "frequency_hz": float(hz[k])}
             for k, label in enumerate(truth.mode_labels)]
    if nominal >= 1.0:
        out["note"] = (f"the nominal loop on the truth is unstable (max |z| = {nominal:.6g}): no stable interval "
                       "of scale contains 1")
        empty = {"stable_scale": None, "lo_limited_by_search": None, "hi_limited_by_search": None}
        out["modes"] = [{**m, **empty, "stable_frequency_hz": None} for m in modes]
        out["all_modes"], out["damping"] = dict(empty), dict(empty)
        return out
    down, up = scale_grid()
    out["modes"] = []
    for k, m in enumerate(modes):
        found = _interval(loop, k, down, up)
        band = [s * m["frequency_hz"] for s in found["stable_scale"]]
        out["modes"].append({**m, **found, "stable_frequency_hz": band})
    out["all_modes"] = _interval(loop, "all_modes", down, up)
    out["damping"] = _interval(loop, "damping", down, up)
    return out


def robustness_curves(loop: ModalLoop, bounds: tuple[float, float] = SCALE_BOUNDS,
                      ratio: float = GRID_RATIO) -> dict:
    """max |z| on the whole search grid (the plot's curves), for each mode, all modes and the damping.

    Returns
    -------
    dict
        ``{"scale": ndarray (n,), "modes": [ndarray (n,), ...], "all_modes": ndarray, "damping": ndarray}``.
    """
    down, up = scale_grid(bounds, ratio)
    grid = np.concatenate([down[::-1], up[1:]])
    return {"scale": grid, "modes": [loop.radius_at(k, grid) for k in range(loop.truth.n_modes)],
            "all_modes": loop.radius_at("all_modes", grid), "damping": loop.radius_at("damping", grid)}
