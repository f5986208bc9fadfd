"""Run a scenario end to end: modes, reduced model, controller, simulation, metrics (application layer)."""

from __future__ import annotations

import dataclasses
import functools
import os
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..common.params import ParameterError, field_names, require
from ..model.reduced import ReducedModel
from ..sim.plan import RunPlan
from ..sim.pointing import PointingSpec
from ..sim.result import Metrics, SimulationResult, window_samples
from ..sim.rules import MAX_EXPLICIT_SECONDS
from ..sim.simulator import plan_run, simulate
from ..structure.modes import GlobalModes
from .requirements import evaluate
from .scenario import Scenario, ScenarioError

#: A run estimated to take longer than this gets a warning with the estimate, s.
SLOW_RUN_SECONDS = 60.0

__all__ = ["RunOutput", "run_scenario", "designed_controller", "scenario_margins", "scenario_robustness",
           "flown_loop", "loop_criteria"]


def preflight_warnings(scenario: Scenario, model: ReducedModel, plan: RunPlan | None = None) -> list[str]:
    """What the run cannot meet, known before it starts: the rigid torque the reference needs
    (:func:`flexsat.model.feedforward.reference_torque` with the whole spacecraft's inertia about its
    centre of mass and, on reaction wheels, the wheel momentum the reference predicts,
    :func:`predicted_wheel_momentum`) against the limit and the wheels' torque, the slew's momentum
    against the wheels' capacity, and a run estimated to take longer than a minute.

    Parameters
    ----------
    scenario : Scenario
    model : ReducedModel
    plan : RunPlan, optional
        The run's plan (:func:`flexsat.sim.simulator.plan_run`: its cost and its reference sampled once); default:
        planned here.
    """
    out = []
    sim = scenario.simulation
    if plan is None:
        plan = plan_run(model, scenario.maneuver, scenario.options)
    cost = plan.explicit_cost
    if cost is not None and SLOW_RUN_SECONDS < cost <= MAX_EXPLICIT_SECONDS:  # beyond, simulate refuses it
        top = model.omega.max(initial=0.0) / (2 * np.pi)
        why = (f"highest kept mode {top:.3g} Hz sets its step); integrator = 'Radau' or method = 'linear' is "
               "faster for a stiff model") if model.n_modes else "a rigid model: its length sets it)"
        out.append(f"the nonlinear run is estimated at {cost / 60:.3g} min with {sim.integrator} ({why}")
    wheels = scenario.actuators.wheels
    slew = scenario.maneuver
    if slew is None:
        return out
    inertia = model.inertia_com
    if slew.profile == "step":
        return out  # a step asks for no reference torque: the controller regulates to the target
    total = None if wheels is None else initial_momentum(scenario, inertia)
    t = plan.check_t
    peak = _peak_torque(slew, inertia, total, scenario.controller.loop.dt, t)
    limit = scenario.controller.loop.torque_limit
    over = [i for i in range(3) if peak[i] > limit[i]]
    if over:
        shortest = shortest_feasible(slew, inertia, limit, total, t)
        out += [f"peak reference torque {peak[i]:.3g} N m about {'xyz'[i]} exceeds the {limit[i]:.3g} N m limit: "
                f"the {slew.duration:g} s {slew.profile} slew cannot be followed" for i in over]
        out[-1] += f"; {_feasible_text(slew, shortest)} (or raise torque_limit)"
    if wheels is not None:
        torque, momentum = wheels.authority()
        need = np.abs(predicted_wheel_momentum(slew, inertia, t, total)).max(axis=0)  # h_w, N m s
        over = [i for i in range(3) if peak[i] > torque[i]]
        out += [f"peak reference torque {peak[i]:.3g} N m about {'xyz'[i]} exceeds the wheels' {torque[i]:.3g} N m "
                f"about that axis (max_torque {wheels.max_torque:g} N m per wheel)" for i in over]
        if over:
            out[-1] += f"; {_feasible_text(slew, shortest_feasible(slew, inertia, torque, total, t))}"
        out += [f"the slew's peak momentum {need[i]:.3g} N m s about {axis} exceeds the wheels' {momentum[i]:.3g} "
                f"N m s about that axis (max_speed_rpm {scenario.actuators.max_speed_rpm:g})"
                for i, axis in enumerate("xyz") if need[i] > momentum[i]]
        out += wheel_zero_warnings(scenario, inertia, t)
    return out


def initial_momentum(scenario: Scenario, inertia: np.ndarray) -> np.ndarray:
    """H_0 = I omega_0 + J A Omega_0, the whole spacecraft's angular momentum at t = 0 (rigid part:
    the initial modal rates are left out), N m s, initial body axes; None without wheels.

    Parameters
    ----------
    scenario : Scenario
    inertia : ndarray, shape (3, 3)
        kg m^2, about the centre of mass.
    """
    wheels = scenario.actuators.wheels
    if wheels is None:
        return None
    initial = scenario.initial
    return inertia @ np.asarray(initial.body_rate, dtype=float) + wheels.momentum(initial.wheel_speed(wheels.count))


def predicted_wheel_momentum(slew, inertia: np.ndarray, t: np.ndarray, total: np.ndarray | None) -> np.ndarray:
    """The wheels' momentum along the reference: with no external torque the total momentum H_0 is
    fixed in inertial space, so h_w(t) = R_ref(t)^T H_0 - I omega_ref(t), N m s, body axes, shape
    (n_times, 3) (zeros on ideal torque, ``total`` None).

    Parameters
    ----------
    slew : Slew
    inertia : ndarray, shape (3, 3)
        kg m^2.
    t : ndarray, shape (n_times,)
        s.
    total : ndarray, shape (3,) or None
        H_0 (:func:`initial_momentum`), N m s.
    """
    from ..common.rotations import quat_to_matrix

    if total is None:
        return np.zeros((np.size(t), 3))
    q, rate, _ = slew.references(t)
    return np.einsum("nji,j->ni", quat_to_matrix(q), total) - rate @ inertia.T


def _peak_torque(slew, inertia: np.ndarray, total: np.ndarray | None = None, dt: float | None = None,
                 t: np.ndarray | None = None) -> np.ndarray:
    """max over the slew of |I alpha_ref + omega_ref x (I omega_ref + h_w)| per axis, N m (h_w from
    :func:`predicted_wheel_momentum`), at ``t`` (s; default the slew's check times, as the run's plan holds them).
    A table's rate may step (from rest onto its first sample's rate at its
    first time, from its last back to rest, between samples closer than a control interval): with the control
    interval ``dt`` (s) given, alpha_ref is also taken as the change of rate over each interval, as the loop
    meets it (a step of d omega asks for I d omega / dt)."""
    t = slew.check_times() if t is None else t
    peak = np.abs(slew.required_torque(inertia, t, predicted_wheel_momentum(slew, inertia, t, total))).max(axis=0)
    if dt is None or slew.profile != "table":
        return peak
    from ..model.feedforward import reference_torque

    grid = np.arange(-1, int(np.ceil(slew.duration / dt)) + 2) * dt  # one interval at rest on either side
    _, rate, _ = slew.references(grid)
    stepped = reference_torque(inertia, np.diff(rate, axis=0) / dt, rate[1:],
                               predicted_wheel_momentum(slew, inertia, grid[1:], total))
    return np.maximum(peak, np.abs(stepped).max(axis=0))


def shortest_feasible(slew, inertia: np.ndarray, limit: np.ndarray, total: np.ndarray | None = None,
                      t: np.ndarray | None = None) -> float | None:
    """The shortest duration of the same profile whose rigid reference torque stays within ``limit``, s.

    Quintic: with no stored momentum (ideal torque, or wheels with H_0 = 0) every term of the
    reference torque scales as 1 / T^2, so T* = T sqrt(max_i peak_i / limit_i) exactly; with H_0 != 0
    the term omega_ref x R^T H_0 scales as 1 / T: T* by bisection (to 1e-6 relative) over the
    duration. Bang-coast-bang: the largest acceleration limit within ``limit`` (bisection, to 1e-6
    relative) at the given rate limit, and its duration. A table or a step: None (not rescalable).

    Parameters
    ----------
    slew : Slew
    inertia : ndarray, shape (3, 3)
        kg m^2.
    limit : ndarray, shape (3,)
        N m per axis.
    total : ndarray, shape (3,), optional
        H_0 on reaction wheels (:func:`initial_momentum`), N m s.
    t : ndarray, optional
        ``slew``'s check times (s), when sampled already.
    """
    limit = np.asarray(limit, dtype=float)
    if slew.profile == "quintic" and (total is None or not np.any(total)):
        return float(slew.duration * np.sqrt(np.max(_peak_torque(slew, inertia, total, t=t) / limit)))
    if slew.profile == "quintic":
        def fits(duration: float) -> bool:
            return bool(np.all(_peak_torque(dataclasses.replace(slew, duration=duration), inertia, total) <= limit))

        lo, hi = 0.0, slew.duration
        for _ in range(60):  # the torque falls as 1 / T at least: some doubling fits
            if fits(hi):
                break
            lo, hi = hi, 2.0 * hi
        while hi - lo > 1e-6 * hi:
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if fits(mid) else (mid, hi)
        return float(hi)
    if slew.profile != "bang-coast-bang":
        return None
    lo, hi = 0.0, slew.max_accel_deg_s2
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        trial = dataclasses.replace(slew, max_accel_deg_s2=mid)
        lo, hi = (mid, hi) if np.all(_peak_torque(trial, inertia, total) <= limit) else (lo, mid)
        if hi - lo <= 1e-6 * hi:
            break
    return dataclasses.replace(slew, max_accel_deg_s2=lo).duration if lo > 0 else None


def _feasible_text(slew, shortest: float | None) -> str:
    if shortest is None:
        return ("no shorter or longer table fits: slow the table down (and start and end it at rest: a rate step "
                "asks for I d omega / dt within one control interval)")
    if slew.profile == "bang-coast-bang":
        return (f"the shortest feasible bang-coast-bang slew at {slew.max_rate_deg_s:g} deg/s takes {shortest:.4g} s "
                "(lower max_accel_deg_s2)")
    return f"the shortest feasible quintic slew takes {shortest:.4g} s (lengthen duration to it)"


def predicted_wheel_speeds(wheels, inertia: np.ndarray, rate: np.ndarray, start: np.ndarray) -> np.ndarray:
    """The wheel speeds (rad/s) that carry the reference's body momentum: with the whole system's
    momentum zero from rest, I omega_ref = -J A (Omega - Omega_0), the minimum-norm Omega - Omega_0 =
    -A^+ I omega_ref / J, shape (n_times, n_w).

    Parameters
    ----------
    wheels : ReactionWheels
    inertia : ndarray, shape (3, 3)
        kg m^2.
    rate : ndarray, shape (n_times, 3)
        Reference body rates, rad/s.
    start : ndarray, shape (n_w,)
        Omega_0, rad/s.
    """
    return start + (-(rate @ inertia.T) @ np.linalg.pinv(wheels.axes).T) / wheels.inertia


def wheel_zero_warnings(scenario: Scenario, inertia: np.ndarray, t: np.ndarray) -> list[str]:
    """With Coulomb friction on: the wheels the slew would drive through zero speed (where the
    friction torque flips sign), from :func:`predicted_wheel_speeds`, starting at the initial speeds
    (their null-space part at the bias target when ``wheel_speed_bias_rpm`` is set).

    Parameters
    ----------
    scenario : Scenario
    inertia : ndarray, shape (3, 3)
    t : ndarray
        Times over the slew, s.
    """
    from ..hardware.actuators import null_space, zero_crossings

    wheels = scenario.actuators.wheels
    if wheels is None or wheels.coulomb <= 0.0 or scenario.maneuver is None:
        return []
    start = scenario.initial.wheel_speed(wheels.count)
    if wheels.bias_speed is not None:
        n = null_space(wheels.axes)
        start = start - n @ (n.T @ start) + wheels.bias_target
    speed = predicted_wheel_speeds(wheels, inertia, scenario.maneuver.references(t)[1], start)
    out = []
    for i in zero_crossings(speed):
        k = int(np.flatnonzero((np.sign(speed[:-1, i]) != np.sign(speed[1:, i])) | (np.abs(speed[:-1, i]) < 1e-9))[0])
        out.append(f"the slew drives wheel {i + 1} through zero speed (near t = {t[k]:.3g} s) with coulomb_friction "
                   f"{wheels.coulomb:g} N m on: set [actuators] wheel_speed_bias_rpm (or initial wheel speeds) to "
                   "keep it away from zero")
    return out


def modal_feedback_warnings(scenario: Scenario, design: ReducedModel | None, model: ReducedModel,
                            plan: RunPlan | None = None) -> list[str]:
    """With ``modal_feedback = "truth"`` on a design model that is not the truth: the design modes
    whose shape match in the truth (:func:`flexsat.model.reduced.match_modes`) has MAC below 0.9.

    Parameters
    ----------
    scenario : Scenario
    design : ReducedModel or None
        The controller's model (None: the truth itself).
    model : ReducedModel
        The truth.
    plan : RunPlan, optional
        The run's plan: its mode matching, made once per run.
    """
    from ..model.reduced import MAC_MATCH, match_modes

    params = scenario.controller.params
    if design is None or design is model or getattr(params, "modal_feedback", None) != "truth":
        return []  # the design model built as the truth's own (the same object): every MAC is 1
    match = plan.match if plan is not None else match_modes(design, model)
    poor = [f"{lab} (MAC {mac:.2f})" for lab, mac, i in zip(match.labels, match.mac, match.index, strict=True)
            if 0 <= i and mac < MAC_MATCH]
    if not poor:
        return []
    return [f"modal_feedback = 'truth': design mode(s) {', '.join(poor)} match the truth's shapes below MAC 0.9: "
            "the gain acts on the wrong motion there; modal_feedback = 'kalman' estimates them instead"]


def run_warnings(scenario: Scenario, result: SimulationResult, metrics: Metrics) -> list[str]:
    """What the run did not meet: settling, MPC solve-time overruns, fallbacks, active tip bounds.

    Parameters
    ----------
    scenario : Scenario
    result : SimulationResult
    metrics : Metrics
    """
    out = []
    dt = 1.0 / scenario.controller.loop.rate_hz
    extra = metrics.extra
    tol = metrics.pointing_tolerance_deg
    if scenario.maneuver is not None and metrics.settling_time_s is None and result.t[-1] >= result.maneuver_end:
        out.append(f"pointing never settled within {tol:g} deg in the {result.t[-1]:g} s run "
                   f"(final pointing error {metrics.final_pointing_error_deg:.3g} deg)")
    if extra.get("solve_overruns"):
        out.append(f"MPC solve time exceeded the {dt:g} s control period at {extra['solve_overruns']} steps "
                   f"(max {1e3 * extra['solve_time_max_s']:.3g} ms)")
    if extra.get("peak_wheel_speed_fraction", 0.0) >= 0.999:
        out.append(f"a reaction wheel reached its {scenario.actuators.max_speed_rpm:g} rpm limit: it delivered no "
                   "more torque in that direction")
    wheels = scenario.actuators.wheels
    if wheels is not None and wheels.coulomb > 0.0 and result.wheel_speed is not None:
        from ..hardware.actuators import zero_crossings

        for i in zero_crossings(result.wheel_speed):
            out.append(f"wheel {i + 1} crossed zero speed during the run with coulomb_friction {wheels.coulomb:g} N m "
                       "on (the friction torque flips sign there)")
    if extra.get("fallback_steps"):
        out.append(f"MPC fell back to saturated LQR at {extra['fallback_steps']} steps (QP not solved)")
    if extra.get("tip_bound_active_steps"):
        end = int(np.searchsorted(result.t, result.maneuver_end - 1e-9))
        lag = float(np.rad2deg(np.linalg.norm(result.attitude_error[min(end, result.t.size - 1)])))
        out.append(f"tip bound {1e3 * scenario.controller.params.tip_bound:g} mm active at "
                   f"{extra['tip_bound_active_steps']} steps; attitude lags the reference by {lag:.3g} deg at "
                   f"the maneuver end, residual tip {1e3 * (metrics.residual_tip_amplitude_m or 0):.3g} mm")
    return out + pointing_warnings(scenario, metrics)


def pointing_warnings(scenario: Scenario, metrics: Metrics) -> list[str]:
    """A pointing-error index the run's evaluation span is too short for (``summary.json`` ``pointing.missing``
    says it always): a ``warning:`` where the scenario asks for it, by a ``[pointing]`` section that differs
    from the defaults or a requirement that bounds it (the default run's 60 s after its slew holds no two windows
    60 s apart, and asks for no drift error).

    Parameters
    ----------
    scenario : Scenario
    metrics : Metrics
    """
    from ..sim.pointing import NO_ESTIMATE

    if metrics.pointing is None:
        return []
    return [f"{key} has no value: {why}" for key, why in metrics.pointing.missing.items()
            if why != NO_ESTIMATE and asks_for(scenario, key)]


def asks_for(scenario: Scenario, index: str) -> bool:
    """Whether the scenario asks for the pointing-error index ``index`` (``ape_deg`` ...): by a ``[pointing]`` that
    differs from the defaults (every index), or a requirement that bounds it. An index it asks for and cannot get
    is a warning (or, before the run, a refusal); any other is only in ``summary.json``'s ``pointing.missing``."""
    return scenario.pointing != PointingSpec() or any(r.metric == index for r in scenario.requirements.items)


@dataclass(frozen=True)
class RunOutput:
    """Everything one run made.

    Parameters
    ----------
    scenario : Scenario
    modes : GlobalModes
    model : ReducedModel
    controller : object
        The controller after the run (its design is inspectable).
    result : SimulationResult
    metrics : Metrics
    warnings : tuple of str
        What the run could not meet (each printed as a ``warning:`` line by the CLI).
    requirements : tuple of dict
        Each ``[[requirements]]`` entry judged on the run (:func:`flexsat.app.requirements.evaluate`): all
        failed with ``reason = "unstable"`` when the truth loop is unstable.
    truth_loop : dict or None
        The flown loop linearised (:func:`flexsat.controllers.margins.truth_loop`: its spectral radius with
        the transport delay, the least stable eigenvalue); None for an open loop.
    plan : RunPlan or None
        The run's plan (:func:`flexsat.sim.simulator.plan_run`): the summary's margins and robustness read its
        design model and its mode matching (None: derived again).
    """

    scenario: Scenario
    modes: GlobalModes
    model: ReducedModel
    controller: object
    result: SimulationResult
    metrics: Metrics
    warnings: tuple[str, ...] = ()
    requirements: tuple[dict, ...] = ()
    truth_loop: dict | None = None
    plan: RunPlan | None = None

    @property
    def truth_spectral_radius(self) -> float | None:
        """max |z| of the flown loop linearised (``runs.csv``'s ``truth_spectral_radius``), None for an open loop."""
        return None if self.truth_loop is None else self.truth_loop["spectral_radius"]

    @property
    def design_model(self) -> ReducedModel:
        """The model the controller designed on (``[design]``'s, built once per process), the truth without one."""
        if self.plan is not None:
            return self.plan.design
        return build_model(self.scenario, design=True)[1] if self.scenario.design is not None else self.model

    def margins(self) -> dict:
        """The loop margins of the controller on its design model and the truth
        (:func:`flexsat.controllers.margins.design_and_truth_margins`)."""
        from ..controllers.margins import design_and_truth_margins

        loop = self.scenario.controller.loop
        return design_and_truth_margins(self.controller, self.design_model, self.model, loop.dt, loop.delay_steps,
                                        self.scenario, self._match)

    def robustness(self) -> dict:
        """The intervals of modal frequency and damping scale over which the loop as flown on the truth stays
        stable (:func:`flexsat.app.modal_robustness.modal_robustness`; cached, so computed once per design), as
        ``[output] modal_robustness`` asks (its "auto" skips the search of a large loop)."""
        from .modal_robustness import modal_robustness

        loop = self.scenario.controller.loop
        return modal_robustness(self.controller, self.design_model, self.model, loop.dt, loop.delay_steps,
                                self._match, self.scenario.output.modal_robustness)

    @property
    def _match(self):
        """The plan's mode matching (None without a plan: matched where needed)."""
        return None if self.plan is None else self.plan.match

    @property
    def integrator(self) -> str:
        """The integrator that flew: the linear plant's exact ZOH ("exact"), else ``[simulation] integrator``."""
        sim = self.scenario.simulation
        if sim.method == "linear":
            return "exact"
        return sim.integrator

    def summary(self) -> dict:
        """``summary.json``: the resolved scenario, the model, the metrics and what ran (``run``: the loop,
        "compiled" or "python", the ``reason`` the Python loop ran (None on the compiled loop), and the
        integrator); its ``warnings`` the run's and the margins'
        (:func:`flexsat.controllers.margins.margin_warnings`)."""
        margins = self.margins()
        robustness = self.robustness()
        criteria = loop_criteria(self.scenario, self.controller, self.design_model, self.model, margins, robustness)
        return {
            "scenario": self.scenario.to_dict(),
            "model": {"modes": self.model.n_modes, "labels": list(self.model.mode_labels),
                      "frequencies_hz": (self.model.omega / (2 * np.pi)).tolist(),
                      "states": self.model.n_states, "basis": basis_choice(self.scenario).to_dict()},
            "design_model": _design_info(self.scenario),
            "controller_design": {**self.controller.design_summary(), "margins": margins,
                                  "robustness": robustness, "criteria": criteria, "truth_loop": self.truth_loop},
            "metrics": self.metrics.to_dict(),
            "pointing": self.metrics.pointing.to_dict() if self.metrics.pointing is not None else None,
            "run": {"loop": self.result.loop, "reason": self.result.loop_reason or None, "integrator": self.integrator},
            "requirements": [dict(r) for r in self.requirements],
            "warnings": list(self.warnings) + list(margins.get("warnings", ())) + list(criteria.get("warnings", ())),
        }


@functools.lru_cache(maxsize=16)
def _built(spacecraft, spec) -> tuple[GlobalModes, ReducedModel]:
    """Memoised per process (a campaign builds each distinct model once per worker), the eigen-solution
    on disk across runs (the artefact cache)."""
    return spec.build(spacecraft, cache=True)


def _design_info(scenario: Scenario) -> dict | None:
    if scenario.design is None:
        return None
    _, model = build_model(scenario, design=True)
    return {"overrides": dict(scenario.design.overrides), "modes": model.n_modes,
            "frequencies_hz": (model.omega / (2 * np.pi)).tolist()}


def basis_choice(scenario: Scenario, design: bool = False):
    """The Ritz basis the scenario's model (or, with ``design``, its ``[design]`` model) is built on and how
    well it resolves the kept modes (:meth:`flexsat.model.reduced.ModelSpec.basis`, cached as the modes are).

    Parameters
    ----------
    scenario : Scenario
    design : bool
    """
    source = scenario.design if design and scenario.design is not None else scenario
    return source.model.basis(source.spacecraft, cache=True)


def basis_warnings(scenario: Scenario) -> list[str]:
    """A ``warning:`` text for each given ``[model]`` (or ``[design]``) mt, nt that does not resolve the kept
    modes (:meth:`flexsat.structure.convergence.BasisChoice.warning`); a chosen basis resolves them (or is refused),
    so only a given one is checked."""
    texts = [basis_choice(scenario).warning("model")] if scenario.model.basis_given else []
    if scenario.design is not None and scenario.design.model.basis_given and (
            scenario.design.spacecraft, scenario.design.model) != (scenario.spacecraft, scenario.model):
        texts.append(basis_choice(scenario, design=True).warning("design"))
    return [t for t in texts if t]


def build_model(scenario: Scenario, design: bool = False) -> tuple[GlobalModes, ReducedModel]:
    """The global modes and reduced model a scenario's ``[spacecraft]`` and ``[model]`` ask for
    (or, with ``design``, its ``[design]`` model).

    Parameters
    ----------
    scenario : Scenario
    design : bool
        Build the model the controller designs on.
    """
    source = scenario.design if design and scenario.design is not None else scenario
    try:
        return _built(source.spacecraft, source.model)
    except ParameterError as exc:
        section = "design" if design and scenario.design is not None else "model"
        raise ScenarioError(f"{scenario.source}: [{section}] {exc}") from None


def run_scenario(scenario: Scenario, progress: Callable[[int, int], None] | None = None,
                 warn: Callable[[str], None] | None = None) -> RunOutput:
    """Build everything the scenario names and simulate it.

    Parameters
    ----------
    scenario : Scenario
    progress : callable, optional
        ``progress(done, total)`` after each control interval.
    warn : callable, optional
        Called with each warning (what the reference asks: once the run is accepted, as its stepping
        starts, so a refused design is its error alone; what the run did not meet: after it); all are
        also in ``RunOutput.warnings``.
    """
    if isinstance(scenario, (str, os.PathLike)):
        raise ParameterError("scenario", scenario, "must be a Scenario, not a file name: "
                             "run_scenario(load_scenario(path))")
    require("scenario", scenario, Scenario)
    for name, fn in (("progress", progress), ("warn", warn)):
        if fn is not None and not callable(fn):
            raise ParameterError(name, fn, "must be a callable or None")
    modes, model = build_model(scenario)
    design = build_model(scenario, design=True)[1] if scenario.design is not None else None
    try:  # the run planned once: what the pre-flight checks, the run and its summary read
        plan = plan_run(model, scenario.maneuver, scenario.options, design)
    except ValueError as exc:
        raise ScenarioError(_located(scenario, exc)) from None
    early = (scenario.requirements.window_warnings(scenario)  # the run as it flies (--t-final, draws)
             + basis_warnings(scenario) + preflight_warnings(scenario, model, plan)
             + modal_feedback_warnings(scenario, design, model, plan))
    pending = list(early) if warn is not None else []

    def said():  # the early warnings, once the run is accepted: a refused design is one error line alone
        while pending:
            warn(pending.pop(0))

    def stepping(done, total):
        said()
        if progress is not None:
            progress(done, total)

    controller = scenario.controller.build()
    try:
        if scenario.output.window is not None:  # refused before the run and its warnings: one line
            window_samples(plan.t, scenario.output.window, 0.0)
        if asks_for(scenario, "rpe_deg") or asks_for(scenario, "pde_deg"):  # refused; else missing, summary says why
            scenario.pointing.check_sampling(plan.t)
        result = _simulate(scenario, model, controller, design, stepping if pending else progress, plan)
        said()
    except ValueError as exc:  # a design or combination refused at run time: name the file and section
        raise ScenarioError(_located(scenario, exc)) from None
    except RuntimeError as exc:
        if "no longer finite" not in str(exc):
            raise
        raise RuntimeError(f"{scenario.source}: {exc}; the keys that drive the state: {_drivers(scenario)}") from None
    try:  # e.g. an [output] window that holds no sample of the run: named with the file and section
        metrics = result.metrics(scenario.output.pointing_tolerance_deg, scenario.output.window, scenario.pointing)
    except ValueError as exc:
        raise ScenarioError(_located(scenario, exc)) from None
    loop = flown_loop(scenario, controller, design, model, plan)
    late = run_warnings(scenario, result, metrics) + unstable_truth_warnings(scenario, loop)
    if warn is not None:
        for text in late:
            warn(text)
    judged = tuple(evaluate(scenario.requirements, result, metrics, unstable=loop is not None and not loop["stable"]))
    return RunOutput(scenario, modes, model, controller, result, metrics, tuple(early + late), judged, loop, plan)


def flown_loop(scenario: Scenario, controller, design: ReducedModel | None, model: ReducedModel,
               plan: RunPlan | None = None) -> dict | None:
    """The run's truth loop linearised (:func:`flexsat.controllers.margins.truth_loop`): the controller (after
    its reset) on the truth ``model`` as flown (its wheels, gyro and MEKF linearised) with ``[controller]
    delay_steps`` and ``[actuators] transport_delay_s``.

    Parameters
    ----------
    scenario : Scenario
    controller : Controller
    design : ReducedModel or None
        The controller's model (None: the truth).
    model : ReducedModel
        The truth.
    plan : RunPlan, optional
        The run's plan: its mode matching, made once per run.
    """
    from ..controllers.margins import truth_loop

    loop = scenario.controller.loop
    return truth_loop(controller, design if design is not None else model, model, loop.dt, loop.delay_steps,
                      scenario.actuators.transport_delay_s, hardware=scenario,
                      match=plan.match if plan is not None and design is not None else None)


def unstable_truth_warnings(scenario: Scenario, loop: dict | None) -> list[str]:
    """A truth loop that is not stable (:func:`flown_loop`): its spectral radius and least stable eigenvalue.

    Parameters
    ----------
    scenario : Scenario
    loop : dict or None
        :func:`flown_loop`.
    """
    if loop is None or loop["stable"]:
        return []
    worst = loop["least_stable"]
    mode = "" if worst["mode"] is None else (f", mostly {worst['mode']} ({100 * worst['modal_energy_fraction']:.0f} % "
                                              "of its energy in the flexible modes)")
    delay = scenario.actuators.transport_delay_s
    return [f"the truth loop is unstable: spectral radius {loop['spectral_radius']:.6g} (max |z| of the flown loop "
            f"linearised{f', with the {delay:g} s transport delay' if delay else ''}); least stable mode "
            f"{worst['frequency_hz']:.4g} Hz{mode}: its motion grows past the run's end"
            + ("; every requirement fails (reason 'unstable')" if scenario.requirements.names else "")]


def _simulate(scenario: Scenario, model: ReducedModel, controller, design, progress, plan=None) -> SimulationResult:
    return simulate(model, controller, scenario.maneuver, scenario.options, design_model=design, progress=progress,
                    plan=plan)


def _located(scenario: Scenario, exc: ValueError) -> str:
    """``exc``'s message with the scenario's file and the section of the key it names in front (the
    controller's section for a design the controller refused)."""
    text = " ".join(str(exc).split())
    if text.startswith(scenario.source) or scenario.source == "<built-in>" and text.startswith("["):
        return text
    if not text.startswith("["):
        key = getattr(exc, "key", None)
        section = next((name for name, obj in _sections(scenario) if key in field_names(type(obj))), "controller")
        text = f"[{section}] {text}"
    return f"{scenario.source}: {text}"


def _sections(scenario: Scenario):
    yield from (("controller", scenario.controller.loop), ("controller", scenario.controller.params),
                ("simulation", scenario.simulation), ("initial", scenario.initial),
                ("actuators", scenario.actuators), ("sensors", scenario.sensors), ("estimator", scenario.estimator),
                ("disturbances", scenario.disturbances), ("output", scenario.output), ("pointing", scenario.pointing))
    if scenario.maneuver is not None:
        yield "maneuver", scenario.maneuver


#: The keys whose size drives the state, by section (named when an integration fails), besides each registered
#: effector's ``drivers`` (:func:`drivers`).
DRIVERS = {"initial": ("body_rate", "modal", "modal_rate"), "controller": ("torque_limit", "rate_hz")}


def drivers() -> list[tuple[str, str | None, tuple[str, ...]]]:
    """(section, effector name or None, keys): every registered effector's ``drivers`` (in its section), then
    :data:`DRIVERS`."""
    from ..hardware.effectors import registered

    own = [(cls.section, name, tuple(cls.drivers)) for name, cls in registered().items() if cls.drivers]
    return own + [(section, None, keys) for section, keys in DRIVERS.items()]


def _drivers(scenario: Scenario) -> str:
    """The :func:`drivers` keys this scenario sets away from their defaults (or all of them), as text."""
    from .scenario import default_scenario

    default = default_scenario()
    own = dict(scenario.effector_settings)
    found = []
    for section, name, keys in drivers():
        if name is not None and name in own:
            ours, base = own[name], type(own[name])()
        elif section == "controller":
            ours, base = scenario.controller.loop, default.controller.loop
        else:
            ours, base = getattr(scenario, section), getattr(default, section)
        found += [f"[{section}] {k} = {getattr(ours, k)!r}" for k in keys if getattr(ours, k) != getattr(base, k)]
    return ", ".join(found) or ", ".join(f"[{s}] {'/'.join(k)}" for s, _, k in drivers())


def designed_controller(scenario: Scenario):
    """The scenario's controller designed as a run would design it (no simulation), with the model it
    designs on and the truth model.

    Parameters
    ----------
    scenario : Scenario

    Returns
    -------
    controller, design, truth
    """
    from ..model.interface import ControlContext
    from ..model.maneuver import Slew

    _, model = build_model(scenario)
    design = build_model(scenario, design=True)[1] if scenario.design is not None else model
    loop = scenario.controller.loop
    controller = scenario.controller.build()
    maneuver = scenario.maneuver if scenario.maneuver is not None else Slew(angle_deg=0.0,
                                                                             duration=scenario.t_final)
    sensors = scenario.sensors
    try:
        controller.reset(ControlContext(model=design, dt=loop.dt, torque_limit=np.array(loop.torque_limit),
                                        maneuver=maneuver, delay_steps=loop.delay_steps, filters=loop.filters,
                                        filter_on=loop.filter_on,
                                        accelerometers=sensors.accelerometer_points,
                                        accelerometer_noise=sensors.accelerometer_noise,
                                        strain_gauges=sensors.strain_points, strain_noise=sensors.strain_noise))
    except ValueError as exc:  # a design refused (a ParameterError too): named with the file and section, as a run
        raise ScenarioError(_located(scenario, exc)) from None
    return controller, design, model


def scenario_margins(scenario: Scenario) -> dict:
    """``flexsat margins``: the loop margins of the scenario's controller on its design model and the
    truth (:func:`flexsat.controllers.margins.design_and_truth_margins`).

    Parameters
    ----------
    scenario : Scenario
    """
    from ..controllers.margins import design_and_truth_margins

    controller, design, model = designed_controller(scenario)
    loop = scenario.controller.loop
    return design_and_truth_margins(controller, design, model, loop.dt, loop.delay_steps, scenario)


def loop_criteria(scenario: Scenario, controller, design: ReducedModel, model: ReducedModel, margins: dict,
                  robustness: dict | None = None) -> dict:
    """``summary.json`` ``controller_design.criteria`` and ``flexsat margins``' criteria: the verdicts of
    ``[controller] criteria`` (:func:`flexsat.controllers.criteria.criteria_verdicts`) from the loop's
    ``margins`` and its modal robustness on the truth (``robustness``, computed when not given) and on the design
    model (the same when the controller designs on the truth), each as ``[output] modal_robustness`` asks; their
    ``warnings``, one per failed criterion and one per criterion the scenario names that a skipped search leaves
    not evaluated.

    Parameters
    ----------
    scenario : Scenario
    controller : Controller
        Designed (:func:`designed_controller`).
    design, model : ReducedModel
        The model it designs on and the truth.
    margins : dict
        :func:`flexsat.controllers.margins.design_and_truth_margins` of the same loop.
    robustness : dict, optional
        :func:`flexsat.app.modal_robustness.modal_robustness` on the truth.
    """
    from ..controllers.criteria import criteria_verdicts
    from .modal_robustness import modal_robustness

    spec = scenario.controller
    if "design" not in margins:
        return criteria_verdicts(margins, None, None, spec.loop.dt, spec.criteria)
    loop, setting = spec.loop, scenario.output.modal_robustness
    if robustness is None:
        robustness = modal_robustness(controller, design, model, loop.dt, loop.delay_steps, setting=setting)
    on_design = robustness if design is model else modal_robustness(controller, design, design, loop.dt,
                                                                     loop.delay_steps, setting=setting)
    return criteria_verdicts(margins, robustness, on_design, loop.dt, spec.criteria, spec.criteria_given)


def scenario_robustness(scenario: Scenario, progress=None, announce=None) -> tuple[dict, object]:
    """``flexsat robustness``: the intervals of modal frequency and damping scale over which the scenario's
    controller, designed as a run designs it, stays stable on the truth
    (:func:`flexsat.app.modal_robustness.modal_robustness`), and the loop it checked
    (:class:`flexsat.app.modal_robustness.ModalLoop`, None for an open loop) for the curves of a plot. It searches
    whatever ``[output] modal_robustness`` says (the on-demand analysis).

    Parameters
    ----------
    scenario : Scenario
    progress, announce : callable, optional
        :func:`~flexsat.app.modal_robustness.modal_robustness`'s: after each interval, and the estimated cost
        before a large loop's search.
    """
    from .modal_robustness import ModalLoop, modal_robustness

    controller, design, model = designed_controller(scenario)
    loop = scenario.controller.loop
    out = modal_robustness(controller, design, model, loop.dt, loop.delay_steps, progress=progress,
                           announce=announce)
    checked = ModalLoop(controller, design, model, loop.dt, loop.delay_steps) if "modes" in out else None
    return out, checked
