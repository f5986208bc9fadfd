"""Scenario files (TOML): one typed section each, validated where the values are used.

Every section is a frozen dataclass whose fields are exactly what the core takes, and whose
``__post_init__`` holds its range checks (:mod:`flexsat.params`):

==============  ============================================  =====================================
section         dataclass                                     feeds
==============  ============================================  =====================================
[spacecraft]    :class:`flexsat.spacecraft.Spacecraft`        the global modes
[model]         :class:`flexsat.reduced.ModelSpec`            ``solve_global_modes``, ``reduced_model``
[maneuver]      :class:`flexsat.maneuver.Slew`                the reference
[controller]    :class:`ControllerSpec` (type, loop, params)  ``CONTROLLERS[type](params)``
[simulation]    :class:`flexsat.simulator.SimulationOptions`  ``simulate``
[initial]       :class:`flexsat.plants.InitialState`          the state at t = 0
[actuators]     :class:`flexsat.actuators.Actuators`          ideal torque or reaction wheels
[sensors]       :class:`flexsat.sensors.Sensors`              star tracker and gyro errors
[estimator]     :class:`flexsat.estimator.Estimator`          truth or the MEKF
[disturbances]  :class:`flexsat.disturbances.Disturbances`    external torques
[output]        :class:`OutputSpec`                           ``SimulationResult.metrics``
==============  ============================================  =====================================

An unknown key, a wrong type or an out-of-range value raises :class:`ScenarioError` (a
``ValueError``) naming the file, the section and key, the value and what is allowed; a misspelt
key suggests the closest valid one. Omitted keys take their declared defaults (the spacecraft's
are Table 2's). A variant is ``dataclasses.replace``:

>>> import dataclasses
>>> sc = default_scenario()
>>> short = dataclasses.replace(sc, simulation=dataclasses.replace(sc.simulation, t_final=5.0))
>>> short.t_final, sc.t_final
(5.0, 135.0)
"""

from __future__ import annotations

import dataclasses
import os
import stat
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .actuators import Actuators
from .controller_types import CONTROLLERS
from .dispersions import Dispersions
from .disturbances import Disturbances
from .estimator import Estimator
from .maneuver import Slew
from .params import ParameterError, as_dict, field_names, from_table, param, positive, unknown_key, validate
from .plants import InitialState
from .reduced import ModelSpec
from .sensors import Sensors
from .simulator import ControlLoop, SimulationOptions
from .spacecraft import PARAMETERS, Spacecraft

__all__ = ["Scenario", "ScenarioError", "ControllerSpec", "OutputSpec", "DesignSpec", "load_scenario",
           "default_scenario"]


class ScenarioError(ValueError):
    """A scenario that cannot be used, with the file, section, key and reason in the message."""


def _window(value: tuple[float, float]) -> str | None:
    return None if value[0] < value[1] else "must be [t_start, t_end] with t_start < t_end (s)"


@dataclass(frozen=True)
class OutputSpec:
    """What the metrics measure: the ``[output]`` section.

    Parameters
    ----------
    pointing_tolerance_deg : float
        Settling tolerance on the pointing error, deg.
    window : tuple of float, optional
        [t_start, t_end] of the RMS pointing-error window, s (default: after the maneuver).
    """

    pointing_tolerance_deg: float = param(0.01, "deg", "settling tolerance", positive)
    window: tuple[float, float] | None = param(None, "s", "[t_start, t_end] of the RMS window "
                                               "(default: after the maneuver)", _window)

    def __post_init__(self) -> None:
        validate(self)


@dataclass(frozen=True)
class ControllerSpec:
    """Which controller and how it is sampled: the ``[controller]`` section.

    Parameters
    ----------
    type : str
        A name of :data:`flexsat.controller_types.CONTROLLERS`.
    loop : ControlLoop
        ``rate_hz`` and ``torque_limit``.
    params : object, optional
        The type's ``Params`` (default: its defaults).
    """

    type: str = "lqr"
    loop: ControlLoop = field(default_factory=ControlLoop)
    params: Any = None

    def __post_init__(self) -> None:
        if self.type not in CONTROLLERS:
            raise ParameterError("type", self.type, f"must be one of {', '.join(CONTROLLERS)}")
        cls = CONTROLLERS[self.type].Params
        if self.params is None:
            object.__setattr__(self, "params", cls())
        elif not isinstance(self.params, cls):
            raise ParameterError("params", self.params, f"must be a {cls.__name__} for type {self.type!r}")

    @classmethod
    def from_table(cls, table: Mapping[str, Any]) -> ControllerSpec:
        """The section from its TOML table: ``type``, the loop's keys, then the type's own keys.

        Parameters
        ----------
        table : mapping
        """
        table = dict(table)
        ctype = table.pop("type", "lqr")
        if ctype not in CONTROLLERS:
            raise ParameterError("type", ctype, f"must be one of {', '.join(CONTROLLERS)}")
        params_cls = CONTROLLERS[ctype].Params
        loop_keys, own_keys = field_names(ControlLoop), field_names(params_cls)
        for key in table:
            if key not in loop_keys and key not in own_keys:
                allowed = ("type", *loop_keys, *own_keys)
                raise ParameterError(key, table[key], unknown_key(key, allowed) + f" for type {ctype!r}")
        loop = ControlLoop(**{k: v for k, v in table.items() if k in loop_keys})
        return cls(ctype, loop, params_cls(**{k: v for k, v in table.items() if k in own_keys}))

    def build(self):
        """A fresh controller of this type and parameters."""
        return CONTROLLERS[self.type](self.params)

    def to_dict(self) -> dict[str, Any]:
        """The section as a flat TOML-like table (every default filled in)."""
        return {"type": self.type, **as_dict(self.loop), **as_dict(self.params)}


@dataclass(frozen=True)
class DesignSpec:
    """What the controller designs on, when it is not the truth: the ``[design]`` section.

    The section takes any ``[spacecraft]`` or ``[model]`` key; keys it does not name come from the
    truth (in a campaign: from the nominal, undispersed scenario). With no ``[design]`` the
    controller designs on the truth model itself.

    Parameters
    ----------
    spacecraft : Spacecraft
    model : ModelSpec
    overrides : tuple of (str, object)
        The keys the section named, as given.
    """

    spacecraft: Spacecraft
    model: ModelSpec
    overrides: tuple[tuple[str, Any], ...] = ()

    @classmethod
    def from_table(cls, table: Mapping[str, Any], spacecraft: Spacecraft, model: ModelSpec) -> DesignSpec:
        """The section from its table and the truth's spacecraft and model.

        Parameters
        ----------
        table : mapping
        spacecraft : Spacecraft
        model : ModelSpec
        """
        model_keys = field_names(ModelSpec)
        for key in table:
            if key not in PARAMETERS and key not in model_keys:
                raise ParameterError(key, table[key], unknown_key(key, (*PARAMETERS, *model_keys)))
        sc = spacecraft.replace(**{k: v for k, v in table.items() if k in PARAMETERS})
        over = {k: v for k, v in table.items() if k in model_keys}
        if "inertia_fraction" in over and "modes" not in over:
            over["modes"] = None
        if "modes" in over and "inertia_fraction" not in over:
            over["inertia_fraction"] = None
        return cls(sc, dataclasses.replace(model, **over),
                   tuple((k, list(v) if isinstance(v, tuple) else v) for k, v in table.items()))


@dataclass(frozen=True)
class Scenario:
    """A validated scenario (all values resolved, SI units except where a name says otherwise).

    Parameters
    ----------
    name, description : str
    spacecraft : Spacecraft
    model : ModelSpec
    maneuver : Slew or None
        None only for an open-loop torque profile given without a ``[maneuver]`` section: the run
        has no target and reports no pointing metrics.
    controller : ControllerSpec
    simulation : SimulationOptions
    initial : InitialState
    actuators : Actuators
    sensors : Sensors
    estimator : Estimator
    disturbances : Disturbances
    output : OutputSpec
    design : DesignSpec, optional
        What the controller designs on (None: the truth model).
    dispersions : Dispersions
        The keys a campaign disperses (empty: none).
    source : str
        The file it came from (for messages).
    """

    name: str = "default"
    description: str = ""
    spacecraft: Spacecraft = field(default_factory=Spacecraft.table2)
    model: ModelSpec = field(default_factory=ModelSpec)
    maneuver: Slew | None = field(default_factory=Slew)
    controller: ControllerSpec = field(default_factory=ControllerSpec)
    simulation: SimulationOptions = field(default_factory=SimulationOptions)
    initial: InitialState = field(default_factory=InitialState)
    actuators: Actuators = field(default_factory=Actuators)
    sensors: Sensors = field(default_factory=Sensors)
    estimator: Estimator = field(default_factory=Estimator)
    disturbances: Disturbances = field(default_factory=Disturbances)
    output: OutputSpec = field(default_factory=OutputSpec)
    design: DesignSpec | None = None
    dispersions: Dispersions = field(default_factory=Dispersions)
    source: str = "<built-in>"

    @property
    def t_final(self) -> float:
        """The run length, s: ``[simulation] t_final``, or the maneuver's duration + 60 s."""
        t = self.simulation.t_final
        return float(t) if t is not None else self.maneuver.duration + 60.0  # set when maneuver is None

    def to_dict(self) -> dict[str, Any]:
        """The resolved scenario, every default filled in (JSON-ready)."""
        return {
            "name": self.name, "description": self.description, "source": self.source,
            "spacecraft": self.spacecraft.parameters(), "model": as_dict(self.model),
            "maneuver": as_dict(self.maneuver) if self.maneuver is not None else None,
            "controller": self.controller.to_dict(),
            "simulation": {**as_dict(self.simulation), "t_final": self.t_final},
            **{name: as_dict(getattr(self, name)) for name in HARDWARE_SECTIONS}, "output": as_dict(self.output),
            "design": dict(self.design.overrides) if self.design is not None else None,
            "dispersions": self.dispersions.to_dict(),
        }


def _spacecraft(table: Mapping[str, Any]) -> Spacecraft:
    for key in table:
        if key not in PARAMETERS:
            raise ParameterError(key, table[key], unknown_key(key, PARAMETERS))
    return Spacecraft.from_parameters(table)


#: Section name -> how its table becomes the section's dataclass (a new section is one entry).
SECTIONS: dict[str, Callable[[Mapping[str, Any]], Any]] = {
    "spacecraft": _spacecraft,
    "model": lambda t: from_table(ModelSpec, t),
    "maneuver": lambda t: from_table(Slew, t),
    "controller": ControllerSpec.from_table,
    "simulation": lambda t: from_table(SimulationOptions, t),
    "initial": lambda t: from_table(InitialState, t),
    "actuators": lambda t: from_table(Actuators, t),
    "sensors": lambda t: from_table(Sensors, t),
    "estimator": lambda t: from_table(Estimator, t),
    "disturbances": lambda t: from_table(Disturbances, t),
    "output": lambda t: from_table(OutputSpec, t),
}
#: The sections of the attitude-control hardware (each optional, defaults unchanged).
HARDWARE_SECTIONS = ("initial", "actuators", "sensors", "estimator", "disturbances")
TOP_LEVEL = ("name", "description", *SECTIONS, "design", "dispersions")


def _cross_check(sections: dict[str, Any]) -> str | None:
    """What two sections say against each other (known before any model is built), or None."""
    initial, actuators = sections["initial"], sections["actuators"]
    wheels = len(actuators.axes) if actuators.type == "reaction_wheels" else 0
    if initial.wheel_speed_rpm is not None and len(initial.wheel_speed_rpm) != wheels:
        return (f"[initial] wheel_speed_rpm = {list(initial.wheel_speed_rpm)}: need {wheels} values, one per "
                "[actuators] wheel" + ("" if wheels else " (there are none: type = 'torque')"))
    rate = sections["controller"].loop.rate_hz
    if sections["estimator"].type == "mekf" and sections["sensors"].star_tracker_rate_hz > rate:
        return (f"[sensors] star_tracker_rate_hz = {sections['sensors'].star_tracker_rate_hz:g}: must be <= the "
                f"[controller] rate_hz ({rate:g} Hz)")
    modes = sections["model"].modes
    for key in ("modal", "modal_rate"):
        values = getattr(initial, key)
        if values is not None and modes is not None and len(values) != modes:
            return f"[initial] {key}: {len(values)} values for the {modes} kept modes ([model] modes)"
    return None


def scenario_from_dict(data: Mapping[str, Any], source: str = "<built-in>") -> Scenario:
    """Validate a scenario given as nested mappings (the parsed TOML).

    Parameters
    ----------
    data : mapping
        Top-level ``name``, ``description`` and one table per section.
    source : str
        Where it came from, for messages.
    """
    for key in data:
        if key not in TOP_LEVEL:
            raise ScenarioError(f"{source}: {key}: {unknown_key(key, TOP_LEVEL)}")
    name = data.get("name", Path(source).stem if source != "<built-in>" else "default")
    description = data.get("description", "")
    for key, value in (("name", name), ("description", description)):
        if not isinstance(value, str):
            raise ScenarioError(f"{source}: {key} = {value!r}: must be a string")
    sections = {}
    for section, build in SECTIONS.items():
        table = data.get(section, {})
        if not isinstance(table, Mapping):
            raise ScenarioError(f"{source}: [{section}] must be a table of key = value")
        try:
            sections[section] = build(table)
        except ValueError as exc:  # ParameterError, or a spacecraft's cross-check
            raise ScenarioError(f"{source}: [{section}] {exc}") from None
    ctrl = sections["controller"]
    if (ctrl.type == "open-loop" and ctrl.params.torque_profile is None and "maneuver" in data
            and sections["maneuver"].angle_deg == 0.0):
        raise ScenarioError(f"{source}: [maneuver] angle_deg = 0 with an open-loop controller and no "
                            "[controller] torque_profile: there is no slew to make a bang-bang for; give a "
                            "torque_profile or a non-zero angle")
    if "maneuver" not in data and ctrl.type == "open-loop" and ctrl.params.torque_profile is not None:
        sections["maneuver"] = None  # a torque profile alone: nothing to point at
        if sections["simulation"].t_final is None:
            raise ScenarioError(f"{source}: [simulation] t_final: give the run length (s); with a torque "
                                "profile and no [maneuver] there is no slew duration to default it from")
    old = sections["simulation"].disturbance_torque
    if any(old):  # the older home of the constant torque: moved to [disturbances]
        if any(sections["disturbances"].torque):
            raise ScenarioError(f"{source}: [simulation] disturbance_torque and [disturbances] torque are both set: "
                                "give the constant torque once, in [disturbances] torque")
        sections["disturbances"] = dataclasses.replace(sections["disturbances"], torque=old)
        sections["simulation"] = dataclasses.replace(sections["simulation"], disturbance_torque=(0.0, 0.0, 0.0))
    if sections["actuators"].wheels is not None and sections["simulation"].method != "nonlinear":
        raise ScenarioError(f"{source}: [actuators] type = 'reaction_wheels' needs [simulation] method = "
                            "'nonlinear' (the linear model has no wheel states)")
    problem = _cross_check(sections)
    if problem:
        raise ScenarioError(f"{source}: {problem}")
    modal_sensors = sections["sensors"].tip_accelerometers or sections["sensors"].strain_gauges
    only_accelerometers = modal_sensors and not set(data.get("sensors", {})) - {
        "tip_accelerometers", "accelerometer_noise", "strain_gauges", "strain_noise", "seed"}
    if sections["estimator"].type == "truth" and "sensors" in data and not only_accelerometers:
        raise ScenarioError(f"{source}: [sensors] is given but [estimator] type = 'truth' would ignore it: "
                            "set [estimator] type = 'mekf' (or remove [sensors])")
    scenario = Scenario(name=name, description=description, source=source, **sections)
    for section in ("design", "dispersions"):
        table = data.get(section)
        if table is None:
            continue
        if not isinstance(table, Mapping):
            raise ScenarioError(f"{source}: [{section}] must be a table of key = value")
        try:
            if section == "design":
                scenario = dataclasses.replace(
                    scenario, design=DesignSpec.from_table(table, scenario.spacecraft, scenario.model))
            else:
                scenario = dataclasses.replace(scenario, dispersions=Dispersions.from_table(table, scenario))
        except ValueError as exc:
            raise ScenarioError(f"{source}: [{section}] {exc}") from None
    return scenario


def load_scenario(path: str | os.PathLike) -> Scenario:
    """Read and validate a scenario TOML file (UTF-8, a byte-order mark allowed).

    Parameters
    ----------
    path : str or path-like
    """
    path = Path(path)
    try:
        if not stat.S_ISREG(path.stat().st_mode):
            raise ScenarioError(f"{path}: not a regular file (a scenario is a TOML file)")
        raw = path.read_bytes()
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read the scenario ({exc.strerror})") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{path}: not UTF-8 text (byte {exc.start}); a scenario is a TOML file") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML ({exc})") from None
    except RecursionError:
        raise ScenarioError(f"{path}: not valid TOML (nested too deeply)") from None
    return scenario_from_dict(data, str(path))


def default_scenario() -> Scenario:
    """The built-in scenario: the Table 2 spacecraft, a 30 deg rest-to-rest slew about y, every
    other key at its default."""
    return Scenario(name="default", description="Table 2 spacecraft, 30 deg slew about y")


def replace_section(scenario: Scenario, section: str, **changes: Any) -> Scenario:
    """A copy of ``scenario`` with keys of one section replaced (validated by the section).

    Parameters
    ----------
    scenario : Scenario
    section : str
        "model", "maneuver", "simulation" or "output".
    **changes
        New values by key.
    """
    return dataclasses.replace(scenario, **{section: dataclasses.replace(getattr(scenario, section), **changes)})
