"""Run a scenario end to end: modes, reduced model, controller, simulation, metrics."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .modes import GlobalModes, solve_global_modes
from .reduced import ReducedModel, reduced_model
from .result import Metrics, SimulationResult
from .scenario import Scenario, ScenarioError
from .simulator import simulate

__all__ = ["RunOutput", "build_model", "run_scenario"]


@dataclass(frozen=True)
class RunOutput:
    scenario: Scenario
    modes: GlobalModes
    model: ReducedModel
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
    """The global modes and reduced model a scenario asks for."""
    cfg = scenario.model
    modes = solve_global_modes(scenario.spacecraft, cfg["mt"], cfg["nt"])
    if cfg["inertia_fraction"] is not None:
        model = reduced_model(modes, damping=cfg["damping"], inertia_fraction=cfg["inertia_fraction"])
    else:
        if cfg["modes"] > modes.omega.size:
            raise ScenarioError(f"{scenario.source}: [model] modes = {cfg['modes']}: the truncation "
                                f"({cfg['mt']}, {cfg['nt']}) has only {modes.omega.size} global modes")
        model = reduced_model(modes, cfg["modes"], damping=cfg["damping"])
    return modes, model


def run_scenario(scenario: Scenario, progress: Callable[[int, int], None] | None = None) -> RunOutput:
    """Build everything the scenario names and simulate it."""
    from controllers.registry import build_controller

    modes, model = build_model(scenario)
    controller = build_controller(scenario.controller_type, scenario.controller_params)
    sim = scenario.simulation
    result = simulate(model, controller, scenario.maneuver, sim["t_final"], scenario.rate_hz,
                      scenario.torque_limit, method=sim["method"], integrator=sim["integrator"],
                      rtol=sim["rtol"], atol=sim["atol"], disturbance_torque=tuple(sim["disturbance_torque"]),
                      progress=progress)
    window = tuple(scenario.output["window"]) if scenario.output["window"] else None
    metrics = result.metrics(scenario.output["pointing_tolerance_deg"], window)
    return RunOutput(scenario, modes, model, result, metrics)
