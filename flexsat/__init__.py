"""flexsat: reduced-order flexible-spacecraft simulator with attitude control.

The global modes follow Liu, Cao & Tan, "Studies on global analytical mode for a three-axis
attitude stabilized spacecraft by using the Rayleigh–Ritz method". The package is layered, each
layer importing only those below it:

1. the numerical core (spacecraft, polynomials, assembly, modes, reduced model, dynamics, plants,
   simulator, results): numpy and scipy, and casadi for the compiled stepper (imported when it is
   first built);
2. ``controllers/``: LQR (python-control, imported when an LQR is designed), MPC (casadi, imported
   when an MPC is built), rigid PD, shaped PD, open loop;
3. the application layer (:mod:`flexsat.app.scenario`, :mod:`flexsat.app.controller_types`, :mod:`flexsat.app.run`);
4. adapters: the command line, plots (matplotlib), telemetry (rerun), file output.

>>> from flexsat import Spacecraft, solve_global_modes
>>> modes = solve_global_modes(Spacecraft.table2(), mt=11, nt=7)
>>> [round(float(f), 3) for f in modes.frequency_hz[:4]]
[0.363, 0.912, 2.16, 2.652]
"""

#: Every public name and the module that defines it, imported on first use (PEP 562), so that
#: ``import flexsat`` (and the command line, which lives in the package) loads only what a command
#: uses; the application layer imports ``controllers``, which import the core.
_LAZY = {"ParameterError": "common.params", "Slew": "model.maneuver",
         "ModelSpec": "model.reduced", "ReducedModel": "model.reduced", "reduced_model": "model.reduced",
         "PLANTS": "sim.plants", "InitialState": "sim.plants",
         "Metrics": "sim.result", "SimulationResult": "sim.result",
         "ControlLoop": "sim.simulator", "RunOptions": "sim.simulator", "SimulationOptions": "sim.simulator",
         "simulate": "sim.simulator",
         "CantileverModes": "structure.cantilever", "solve_cantilever_modes": "structure.cantilever",
         "GlobalModes": "structure.modes", "solve_global_modes": "structure.modes",
         "Honeycomb": "structure.spacecraft", "Hub": "structure.spacecraft", "Panel": "structure.spacecraft",
         "Spacecraft": "structure.spacecraft",
         "Scenario": "app.scenario", "ScenarioError": "app.scenario", "load_scenario": "app.scenario",
         "default_scenario": "app.scenario", "run_scenario": "app.run", "RunOutput": "app.run"}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module 'flexsat' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


__all__ = [
    "Spacecraft", "Hub", "Panel", "Honeycomb",
    "GlobalModes", "solve_global_modes", "CantileverModes", "solve_cantilever_modes",
    "ModelSpec", "ReducedModel", "reduced_model",
    "Slew", "InitialState", "SimulationOptions", "ControlLoop", "RunOptions", "PLANTS", "simulate",
    "SimulationResult", "Metrics",
    "Scenario", "ScenarioError", "load_scenario", "default_scenario", "run_scenario", "RunOutput",
    "ParameterError",
]
__version__ = "0.3.0"
