"""Run a scenario end to end: modes, reduced model, controller, simulation, metrics (application layer)."""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .modes import GlobalModes
from .params import ParameterError
from .reduced import ReducedModel
from .result import Metrics, SimulationResult
from .scenario import Scenario, ScenarioError
from .simulator import EXPLICIT, MAX_EXPLICIT_SECONDS, explicit_seconds, simulate

#: A run estimated to take longer than this gets a warning with the estimate, s.
SLOW_RUN_SECONDS = 60.0

__all__ = ["RunOutput", "run_scenario"]


def preflight_warnings(scenario: Scenario, model: ReducedModel) -> list[str]:
    """What the run cannot meet, known before it starts: the rigid torque the reference needs
    (Euler's equation with the whole spacecraft's inertia about its centre of mass) against the
    limit and the wheels' torque, the slew's momentum against the wheels' capacity, and a run
    estimated to take longer than a minute.

    Parameters
    ----------
    scenario : Scenario
    model : ReducedModel
    """
    out = []
    loop, sim = scenario.controller.loop, scenario.simulation
    if sim.method == "nonlinear" and sim.integrator in EXPLICIT:
        cost = explicit_seconds(model, loop.dt, int(round(scenario.t_final / loop.dt)))
        if SLOW_RUN_SECONDS < cost <= MAX_EXPLICIT_SECONDS:  # beyond, simulate refuses it as stiff
            out.append(f"the nonlinear run is estimated at {cost / 60:.3g} min with {sim.integrator} (highest kept "
                       f"mode {model.omega.max() / (2 * np.pi):.3g} Hz sets its step); integrator = 'Radau' or "
                       "method = 'linear' is faster for a stiff model")
    if scenario.actuators.array_drive_rate_deg_s and sim.method == "nonlinear" and sim.integrator == "exp-rk4":
        out.append("turning arrays (array_drive_rate_deg_s) run in solve_ivp with DOP853: the exp-rk4 stepper "
                   "has no drive terms (set integrator = 'DOP853' to say so)")
    wheels = scenario.actuators.wheels
    slew = scenario.maneuver
    if slew is None:
        return out
    inertia = model.attitude_matrices()[0][:3, :3]
    t = np.linspace(0.0, slew.duration, 2001)
    peak = np.abs(slew.required_torque(inertia, t)).max(axis=0)
    limit = scenario.controller.loop.torque_limit
    out += [f"peak reference torque {peak[i]:.3g} N m about {axis} exceeds the {limit[i]:.3g} N m limit: "
            f"the {slew.duration:g} s slew cannot be followed (lengthen it or raise torque_limit)"
            for i, axis in enumerate("xyz") if peak[i] > limit[i]]
    if wheels is not None:
        torque, momentum = wheels.authority()
        need = np.abs(slew.references(t)[1] @ inertia.T).max(axis=0)  # I omega_ref, N m s
        out += [f"peak reference torque {peak[i]:.3g} N m about {axis} exceeds the wheels' {torque[i]:.3g} N m "
                f"about that axis (max_torque {wheels.max_torque:g} N m per wheel)"
                for i, axis in enumerate("xyz") if peak[i] > torque[i]]
        out += [f"the slew's peak momentum {need[i]:.3g} N m s about {axis} exceeds the wheels' {momentum[i]:.3g} "
                f"N m s about that axis (max_speed_rpm {scenario.actuators.max_speed_rpm:g})"
                for i, axis in enumerate("xyz") if need[i] > momentum[i]]
    return out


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
    if extra.get("fallback_steps"):
        out.append(f"MPC fell back to saturated LQR at {extra['fallback_steps']} steps (QP not solved)")
    if extra.get("tip_bound_active_steps"):
        end = int(np.searchsorted(result.t, result.maneuver_end - 1e-9))
        lag = float(np.rad2deg(np.linalg.norm(result.attitude_error[min(end, result.t.size - 1)])))
        out.append(f"tip bound {1e3 * scenario.controller.params.tip_bound:g} mm active at "
                   f"{extra['tip_bound_active_steps']} steps; attitude lags the reference by {lag:.3g} deg at "
                   f"the maneuver end, residual tip {1e3 * (metrics.residual_tip_amplitude_m or 0):.3g} mm")
    return out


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
    """

    scenario: Scenario
    modes: GlobalModes
    model: ReducedModel
    controller: object
    result: SimulationResult
    metrics: Metrics
    warnings: tuple[str, ...] = ()

    def summary(self) -> dict:
        """``summary.json``: the resolved scenario, the model and the metrics."""
        return {
            "scenario": self.scenario.to_dict(),
            "model": {"modes": self.model.n_modes, "labels": list(self.model.mode_labels),
                      "frequencies_hz": (self.model.omega / (2 * np.pi)).tolist(),
                      "states": self.model.n_states},
            "design_model": _design_info(self.scenario),
            "controller_design": self.controller.design_summary(),
            "metrics": self.metrics.to_dict(),
            "warnings": list(self.warnings),
        }


@functools.lru_cache(maxsize=16)
def _built(spacecraft, spec) -> tuple[GlobalModes, ReducedModel]:
    """Memoised per process: a campaign builds each distinct model once per worker."""
    return spec.build(spacecraft)


def _design_info(scenario: Scenario) -> dict | None:
    if scenario.design is None:
        return None
    _, model = build_model(scenario, design=True)
    return {"overrides": dict(scenario.design.overrides), "modes": model.n_modes,
            "frequencies_hz": (model.omega / (2 * np.pi)).tolist()}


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
        Called with each warning as it is found (before the run for what the reference asks,
        after it for what the run did not meet); all are also in ``RunOutput.warnings``.
    """
    modes, model = build_model(scenario)
    design = build_model(scenario, design=True)[1] if scenario.design is not None else None
    early = preflight_warnings(scenario, model)
    if warn is not None:
        for text in early:
            warn(text)
    controller = scenario.controller.build()
    loop, sim = scenario.controller.loop, scenario.simulation
    result = simulate(model, controller, scenario.maneuver, scenario.t_final, loop.rate_hz, loop.torque_limit,
                      method=sim.method, initial=scenario.initial, integrator=sim.integrator, rtol=sim.rtol,
                      atol=sim.atol, disturbance_torque=sim.disturbance_torque, progress=progress,
                      design_model=design, compile=sim.compile, delay_steps=loop.delay_steps,
                      actuators=scenario.actuators, sensors=scenario.sensors, estimator=scenario.estimator,
                      disturbances=scenario.disturbances)
    window = scenario.output.window
    metrics = result.metrics(scenario.output.pointing_tolerance_deg, window)
    late = run_warnings(scenario, result, metrics)
    if warn is not None:
        for text in late:
            warn(text)
    return RunOutput(scenario, modes, model, controller, result, metrics, tuple(early + late))
