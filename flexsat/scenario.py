"""Scenario files (TOML): spacecraft, model, maneuver, controller, simulation and output settings.

Every key is validated on loading: an unknown key, a wrong type or an out-of-range value raises
:class:`ScenarioError` (a ``ValueError``) naming the file, the section and key, and what is
expected; a misspelt key suggests the closest valid one. Omitted keys take the documented default
(the spacecraft's are Table 2's).

Sections
--------
[spacecraft]   any flat parameter of :data:`flexsat.spacecraft.PARAMETERS`
[model]        mt, nt, modes | inertia_fraction, damping
[maneuver]     axis, angle_deg, duration
[controller]   type, rate_hz, torque_limit, and the type's own keys (``controllers.registry``)
[simulation]   t_final, method, integrator, rtol, atol, disturbance_torque
[output]       pointing_tolerance_deg, window
"""

from __future__ import annotations

import difflib
import math
import os
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .maneuver import Slew
from .spacecraft import PARAMETERS, Spacecraft

__all__ = ["Scenario", "ScenarioError", "Field", "load_scenario", "scenario_from_dict", "check_fields",
           "default_scenario", "positive", "non_negative", "int_range"]


class ScenarioError(ValueError):
    """A scenario file that cannot be used, with the file, key and reason in the message."""


@dataclass(frozen=True)
class Field:
    """One scenario key: its kind, default, unit and an optional range check.

    kind is one of "int", "float", "str", "bool", "vec3" (three numbers), "float_or_vec3",
    "float_or_list", "rows" (list of equal-length lists of numbers), "pair" (two numbers).
    ``check`` returns an error text or None.
    """

    kind: str
    default: Any
    doc: str
    check: Callable[[Any], str | None] | None = None
    choices: tuple[str, ...] = ()


def positive(value) -> str | None:
    return None if value > 0 else "must be > 0"


def non_negative(value) -> str | None:
    return None if value >= 0 else "must be >= 0"


def _all_positive(value) -> str | None:
    vals = value if isinstance(value, (list, tuple)) else [value]
    return None if all(v > 0 for v in vals) else "must be > 0"


def _fraction(value) -> str | None:
    return None if 0 < value < 1 else "must be in (0, 1)"


def _damping(value) -> str | None:
    vals = value if isinstance(value, (list, tuple)) else [value]
    return None if all(0 <= v < 1 for v in vals) else "damping ratios must be in [0, 1)"


def int_range(lo: int, hi: int) -> Callable[[Any], str | None]:
    return lambda v: None if lo <= v <= hi else f"must be in {lo}..{hi}"


MODEL_FIELDS = {
    "mt": Field("int", 11, "length polynomials m_t", int_range(1, 40)),
    "nt": Field("int", 7, "width polynomials n_t", int_range(1, 40)),
    "modes": Field("int", 12, "global modes kept (ignored if inertia_fraction is given)", int_range(0, 3200)),
    "inertia_fraction": Field("float", None, "keep modes until this share of the panels' x/y inertia", _fraction),
    "damping": Field("float_or_list", 0.005, "modal damping ratio zeta (one, or one per mode)", _damping),
}
MANEUVER_FIELDS = {
    "axis": Field("vec3", [0.0, 1.0, 0.0], "slew axis, body frame"),
    "angle_deg": Field("float", 30.0, "slew angle, deg",
                       lambda v: None if -180 <= v <= 180 else "must be in [-180, 180] deg"),
    "duration": Field("float", 75.0, "slew (reference) duration, s", positive),
}
CONTROLLER_FIELDS = {
    "type": Field("str", "lqr", "controller type: lqr, mpc, pd, shaped or open-loop"),
    "rate_hz": Field("float", 10.0, "controller rate, Hz", positive),
    "torque_limit": Field("float_or_vec3", 1.0, "per-axis torque limit, N m", _all_positive),
}
SIMULATION_FIELDS = {
    "t_final": Field("float", None, "run length, s (default: maneuver duration + 60 s)", positive),
    "method": Field("str", "nonlinear", "plant model", choices=("nonlinear", "linear")),
    "integrator": Field("str", "DOP853", "solve_ivp method", choices=("DOP853", "RK45", "Radau", "LSODA")),
    "rtol": Field("float", 1e-9, "solve_ivp relative tolerance", positive),
    "atol": Field("float", 1e-12, "solve_ivp absolute tolerance", positive),
    "disturbance_torque": Field("vec3", [0.0, 0.0, 0.0], "constant external torque on the hub, body axes, N m"),
}
OUTPUT_FIELDS = {
    "pointing_tolerance_deg": Field("float", 0.01, "settling tolerance, deg", positive),
    "window": Field("pair", None, "[t_start, t_end] of the RMS window, s (default: after the maneuver)"),
}
TOP_LEVEL = ("name", "description", "spacecraft", "model", "maneuver", "controller", "simulation", "output")


@dataclass(frozen=True)
class Scenario:
    """A validated scenario (all values resolved, SI units)."""

    name: str
    description: str
    spacecraft: Spacecraft
    model: dict[str, Any]
    maneuver: Slew
    maneuver_spec: dict[str, Any]
    controller_type: str
    rate_hz: float
    torque_limit: tuple[float, float, float]
    controller_params: dict[str, Any]
    simulation: dict[str, Any]
    output: dict[str, Any]
    source: str = "<built-in>"
    raw: dict[str, Any] = field(default_factory=dict, repr=False)

    @property
    def t_final(self) -> float:
        return float(self.simulation["t_final"])

    def to_dict(self) -> dict[str, Any]:
        """The resolved scenario, every default filled in (JSON-ready)."""
        return {
            "name": self.name,
            "description": self.description,
            "source": self.source,
            "spacecraft": self.spacecraft.parameters(),
            "model": dict(self.model),
            "maneuver": dict(self.maneuver_spec),
            "controller": {"type": self.controller_type, "rate_hz": self.rate_hz,
                           "torque_limit": list(self.torque_limit), **self.controller_params},
            "simulation": dict(self.simulation),
            "output": dict(self.output),
        }

    def replace_simulation(self, **changes: Any) -> Scenario:
        """A copy with [simulation] values replaced (validated), e.g. a shorter ``t_final``."""
        raw = {k: (dict(v) if isinstance(v, dict) else v) for k, v in self.raw.items()}
        raw.setdefault("simulation", {}).update(changes)
        return scenario_from_dict(raw, self.source)


def _where(source: str, section: str, key: str) -> str:
    return f"{source}: [{section}] {key}" if section else f"{source}: {key}"


def _unknown(source: str, section: str, key: str, allowed) -> ScenarioError:
    close = difflib.get_close_matches(key, list(allowed), n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return ScenarioError(f"{_where(source, section, key)}: unknown key{hint} (allowed: {', '.join(allowed)})")


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _coerce(source: str, section: str, key: str, spec: Field, value: Any) -> Any:
    where = _where(source, section, key)
    kind = spec.kind

    def bad(expected: str) -> ScenarioError:
        return ScenarioError(f"{where} = {value!r}: expected {expected} ({spec.doc})")

    if kind == "int":
        if not isinstance(value, int) or isinstance(value, bool):
            raise bad("an integer")
    elif kind == "float":
        if not _is_number(value):
            raise bad("a number")
        value = float(value)
    elif kind == "str":
        if not isinstance(value, str):
            raise bad("a string")
        if spec.choices and value not in spec.choices:
            raise ScenarioError(f"{where} = {value!r}: must be one of {', '.join(spec.choices)}")
    elif kind == "bool":
        if not isinstance(value, bool):
            raise bad("true or false")
    elif kind == "vec3":
        if not (isinstance(value, list) and len(value) == 3 and all(_is_number(v) for v in value)):
            raise bad("a list of three numbers")
        value = [float(v) for v in value]
    elif kind == "pair":
        if not (isinstance(value, list) and len(value) == 2 and all(_is_number(v) for v in value)
                and value[0] < value[1]):
            raise bad("[start, end] with start < end")
        value = [float(v) for v in value]
    elif kind == "float_or_vec3":
        if _is_number(value):
            value = [float(value)] * 3
        elif isinstance(value, list) and len(value) == 3 and all(_is_number(v) for v in value):
            value = [float(v) for v in value]
        else:
            raise bad("a number or a list of three numbers")
    elif kind == "float_or_list":
        if _is_number(value):
            value = float(value)
        elif isinstance(value, list) and value and all(_is_number(v) for v in value):
            value = [float(v) for v in value]
        else:
            raise bad("a number or a list of numbers")
    elif kind == "rows":
        if not (isinstance(value, list) and value and all(
                isinstance(r, list) and r and all(_is_number(v) for v in r) for r in value)):
            raise bad("a list of lists of numbers")
        value = [[float(v) for v in r] for r in value]
    else:  # pragma: no cover - a programming error in a schema
        raise AssertionError(kind)
    if spec.check is not None:
        problem = spec.check(value)
        if problem:
            raise ScenarioError(f"{where} = {value!r}: {problem} ({spec.doc})")
    return value


def check_fields(source: str, section: str, table: Mapping[str, Any], fields: Mapping[str, Field],
                 ignore: tuple[str, ...] = ()) -> dict[str, Any]:
    """Validate one section against its fields; returns every field's value (defaults filled)."""
    if not isinstance(table, Mapping):
        raise ScenarioError(f"{source}: [{section}] must be a table")
    for key in table:
        if key not in fields and key not in ignore:
            raise _unknown(source, section, key, list(fields) + list(ignore))
    out = {}
    for key, spec in fields.items():
        if key in table:
            out[key] = _coerce(source, section, key, spec, table[key])
        else:  # defaults go through the same conversion (e.g. a scalar limit -> three axes)
            out[key] = None if spec.default is None else _coerce(source, section, key, spec, spec.default)
    return out


def scenario_from_dict(data: Mapping[str, Any], source: str = "<built-in>") -> Scenario:
    """Validate a scenario given as nested mappings (the parsed TOML)."""
    from controllers.registry import build_controller, controller_fields

    for key in data:
        if key not in TOP_LEVEL:
            raise _unknown(source, "", key, TOP_LEVEL)
    name = data.get("name", Path(source).stem if source != "<built-in>" else "default")
    description = data.get("description", "")
    if not isinstance(name, str) or not isinstance(description, str):
        raise ScenarioError(f"{source}: name and description must be strings")

    sc_table = data.get("spacecraft", {})
    if not isinstance(sc_table, Mapping):
        raise ScenarioError(f"{source}: [spacecraft] must be a table")
    for key in sc_table:
        if key not in PARAMETERS:
            raise _unknown(source, "spacecraft", key, PARAMETERS)
    try:
        spacecraft = Spacecraft.from_parameters(sc_table)
    except ValueError as exc:
        raise ScenarioError(f"{source}: [spacecraft] {exc}") from None

    model = check_fields(source, "model", data.get("model", {}), MODEL_FIELDS)
    man = check_fields(source, "maneuver", data.get("maneuver", {}), MANEUVER_FIELDS)
    try:
        slew = Slew.from_degrees(man["axis"], man["angle_deg"], man["duration"])
    except ValueError as exc:
        raise ScenarioError(f"{source}: [maneuver] {exc}") from None

    ctrl_table = data.get("controller", {})
    common = check_fields(source, "controller", ctrl_table, CONTROLLER_FIELDS,
                          ignore=tuple(k for k in ctrl_table if k not in CONTROLLER_FIELDS))
    ctype = common["type"]
    try:
        specific_fields = controller_fields(ctype)
    except KeyError as exc:
        raise ScenarioError(f"{_where(source, 'controller', 'type')} = {ctype!r}: {exc.args[0]}") from None
    specific = check_fields(source, "controller", {k: v for k, v in ctrl_table.items() if k not in CONTROLLER_FIELDS},
                            specific_fields, ignore=tuple(CONTROLLER_FIELDS))
    try:  # the controller's own checks (e.g. overlapping torque_profile rows), reported with the file
        build_controller(ctype, specific)
    except ValueError as exc:
        raise ScenarioError(f"{source}: [controller] {exc}") from None

    sim = check_fields(source, "simulation", data.get("simulation", {}), SIMULATION_FIELDS)
    if sim["t_final"] is None:
        sim["t_final"] = slew.duration + 60.0
    out = check_fields(source, "output", data.get("output", {}), OUTPUT_FIELDS)
    return Scenario(
        name=name, description=description, spacecraft=spacecraft, model=model, maneuver=slew,
        maneuver_spec=man, controller_type=ctype, rate_hz=common["rate_hz"],
        torque_limit=tuple(common["torque_limit"]), controller_params=specific, simulation=sim,
        output=out, source=source, raw={k: (dict(v) if isinstance(v, Mapping) else v) for k, v in data.items()},
    )


def load_scenario(path: str | os.PathLike) -> Scenario:
    """Read and validate a scenario TOML file."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read the scenario ({exc.strerror})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML ({exc})") from None
    return scenario_from_dict(data, str(path))


def default_scenario() -> Scenario:
    """The built-in scenario: the Table 2 spacecraft, a 30 deg rest-to-rest slew about y, every
    other key at its default."""
    return scenario_from_dict({"name": "default", "description": "Table 2 spacecraft, 30 deg slew about y"})
