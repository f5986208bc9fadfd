"""Run a scenario end to end: modes, reduced model, controller, simulation, metrics (application layer)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .modes import GlobalModes
from .params import ParameterError
from .reduced import ReducedModel
from .result import Metrics, SimulationResult
from .scenario import Scenario, ScenarioError
from .simulator import simulate

__all__ = ["RunOutput", "run_scenario"]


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
    """

    scenario: Scenario
    modes: GlobalModes
    model: ReducedModel
    controller: object
    result: SimulationResult
    metrics: Metrics

    def summary(self) -> dict:
        """``summary.json``: the resolved scenario, the model and the metrics."""
        return {
            "scenario": self.scenario.to_dict(),
            "model": {"modes": self.model.n_modes, "labels": list(self.model.mode_labels),
                      "frequencies_hz": (self.model.omega / (2 * np.pi)).tolist(),
                      "states": self.model.n_states},
            "metrics": self.metrics.to_dict(),
        }


def build_model(scenario: Scenario) -> tuple[GlobalModes, ReducedModel]:
    """The global modes and reduced model a scenario's ``[spacecraft]`` and ``[model]`` ask for.

    Parameters
    ----------
    scenario : Scenario
    """
    try:
        return scenario.model.build(scenario.spacecraft)
    except ParameterError as exc:
        raise ScenarioError(f"{scenario.source}: [model] {exc}") from None


def run_scenario(scenario: Scenario, progress: Callable[[int, int], None] | None = None) -> RunOutput:
    """Build everything the scenario names and simulate it.

    Parameters
    ----------
    scenario : Scenario
    progress : callable, optional
        ``progress(done, total)`` after each control interval.
    """
    modes, model = build_model(scenario)
    controller = scenario.controller.build()
    loop, sim = scenario.controller.loop, scenario.simulation
    result = simulate(model, controller, scenario.maneuver, scenario.t_final, loop.rate_hz, loop.torque_limit,
                      method=sim.method, integrator=sim.integrator, rtol=sim.rtol, atol=sim.atol,
                      disturbance_torque=sim.disturbance_torque, progress=progress)
    window = scenario.output.window
    metrics = result.metrics(scenario.output.pointing_tolerance_deg, window)
    return RunOutput(scenario, modes, model, controller, result, metrics)
