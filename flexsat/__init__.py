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

from .common.params import ParameterError
from .model.maneuver import Slew
from .model.reduced import ModelSpec, ReducedModel, reduced_model
from .sim.plants import PLANTS, InitialState
from .sim.result import Metrics, SimulationResult
from .sim.simulator import ControlLoop, RunOptions, SimulationOptions, simulate
from .structure.cantilever import CantileverModes, solve_cantilever_modes
from .structure.modes import GlobalModes, solve_global_modes
from .structure.spacecraft import Honeycomb, Hub, Panel, Spacecraft

#: The application layer's names, imported on first use (PEP 562): it imports ``controllers``,
#: which import the core, so the facade must not import it while the core is being imported.
_APPLICATION = {"Scenario": "app.scenario", "ScenarioError": "app.scenario", "load_scenario": "app.scenario",
                "default_scenario": "app.scenario", "run_scenario": "app.run", "RunOutput": "app.run"}


def __getattr__(name: str):
    if name in _APPLICATION:
        import importlib

        return getattr(importlib.import_module(f".{_APPLICATION[name]}", __name__), name)
    raise AttributeError(f"module 'flexsat' has no attribute {name!r}")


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
