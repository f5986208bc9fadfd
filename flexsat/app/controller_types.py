"""The controller types a scenario's ``[controller] type`` may name (application layer).

A name -> class table, as scipy's ``METHODS`` in ``solve_ivp``: each class declares its own
parameters (``cls.Params``, see :mod:`flexsat.controllers.base`), from which the scenario schema, the
README's key list and the validation all come. Adding a controller is one line here.
"""

from __future__ import annotations

from flexsat.controllers.lqr import LQR
from flexsat.controllers.mpc import MPC
from flexsat.controllers.open_loop import OpenLoop
from flexsat.controllers.pd import RigidPD
from flexsat.controllers.shaping import ShapedPD

__all__ = ["CONTROLLERS"]

#: ``[controller] type`` -> controller class.
CONTROLLERS: dict[str, type] = {
    "lqr": LQR,
    "mpc": MPC,
    "pd": RigidPD,
    "shaped": ShapedPD,
    "open-loop": OpenLoop,
}
