"""Controller types a scenario's ``[controller] type`` may name, with their own keys."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from flexsat.interface import Controller
from flexsat.scenario import Field

from .open_loop import OpenLoop

__all__ = ["CONTROLLER_TYPES", "controller_fields", "build_controller"]


@dataclass(frozen=True)
class ControllerType:
    doc: str
    fields: dict[str, Field]
    build: Callable[[dict[str, Any]], Controller]


def _rows5(value) -> str | None:
    return None if all(len(r) == 5 for r in value) else "each row must be [t_start, t_end, Tx, Ty, Tz]"


CONTROLLER_TYPES: dict[str, ControllerType] = {
    "open-loop": ControllerType(
        doc="piecewise-constant torque profile",
        fields={"torque_profile": Field("rows", None, "[[t_start, t_end, Tx, Ty, Tz], ...] in s and N m "
                                        "(default: rigid-body bang-bang at the torque limit)", _rows5)},
        build=lambda p: OpenLoop(p["torque_profile"]),
    ),
}


def controller_fields(name: str) -> dict[str, Field]:
    if name not in CONTROLLER_TYPES:
        raise KeyError(f"unknown controller type; must be one of {', '.join(CONTROLLER_TYPES)}")
    return CONTROLLER_TYPES[name].fields


def build_controller(name: str, params: dict[str, Any]) -> Controller:
    """A fresh controller of type ``name`` from validated ``params``."""
    return CONTROLLER_TYPES[name].build(params)
