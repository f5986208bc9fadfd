"""The registry of effectors (:mod:`flexsat.dynamics.effector`) by name.

Adding an effector is one module (its class: states, inputs, data, mass, momentum, energy, forces and
rates) plus one line here.
"""

from __future__ import annotations

from .disturbances import ConstantTorque, GravityGradient, SinusoidalTorque
from .reaction_wheels import ReactionWheelEffector

__all__ = ["EFFECTORS"]

#: Effector name -> class.
EFFECTORS: dict[str, type] = {cls.name: cls for cls in (ReactionWheelEffector, ConstantTorque, SinusoidalTorque,
                                                          GravityGradient)}
