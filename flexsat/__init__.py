"""flexsat: reduced-order flexible-spacecraft simulator with attitude control.

The numerical core (this package's modules other than ``cli``, ``plots`` and ``telemetry``) depends
only on numpy and scipy. The global modes follow Liu, Cao & Tan, "Studies on global analytical mode
for a three-axis attitude stabilized spacecraft by using the Rayleigh–Ritz method".
"""

from .cantilever import CantileverModes, solve_cantilever_modes
from .modes import GlobalModes, solve_global_modes
from .spacecraft import EquivalentPlate, Honeycomb, Hub, Panel, Spacecraft

__all__ = [
    "Spacecraft", "Hub", "Panel", "Honeycomb", "EquivalentPlate",
    "GlobalModes", "solve_global_modes", "CantileverModes", "solve_cantilever_modes",
]
__version__ = "0.1.0"
