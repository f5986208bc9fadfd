"""Scenario files (TOML): one typed section each, validated where the values are used.

Every section is a frozen dataclass whose fields are exactly what the core takes, and whose
``__post_init__`` holds its range checks (:mod:`flexsat.common.params`):

==============  ============================================  =====================================
section         dataclass                                     feeds
==============  ============================================  =====================================
[spacecraft]    :class:`flexsat.structure.spacecraft.Spacecraft`        the global modes
[model]         :class:`flexsat.model.reduced.ModelSpec`            ``solve_global_modes``, ``reduced_model``
[maneuver]      :class:`flexsat.model.maneuver.Slew`                the reference
[controller]    :class:`ControllerSpec` (type, loop, params)  ``CONTROLLERS[type](params)``
[simulation]    :class:`flexsat.sim.simulator.SimulationOptions`  ``simulate``
[initial]       :class:`flexsat.sim.plants.InitialState`          the state at t = 0
[actuators]     :class:`flexsat.hardware.actuators.Actuators`          ideal torque or reaction wheels
[sensors]       :class:`flexsat.hardware.sensors.Sensors`              star tracker and gyro errors
[estimator]     :class:`flexsat.hardware.estimator.Estimator`          truth or the MEKF
[disturbances]  :class:`flexsat.hardware.disturbances.Disturbances`    external torques
[output]        :class:`OutputSpec`                           ``SimulationResult.metrics``
==============  ============================================  =====================================

``[[requirements]]`` (:class:`flexsat.app.requirements.Requirements`) states what each run must meet
(judged in ``summary.json``).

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
import functools
import os
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..common.params import ParameterError, as_dict, between, field_names, from_table, param, unknown_key, validate
from ..controllers.criteria import parse_criteria
from ..hardware.actuators import Actuators
from ..hardware.disturbances import Disturbances
from ..hardware.estimator import Estimator
from ..hardware.sensors import Sensors
from ..model.maneuver import Slew
from ..model.reduced import ModelSpec
from ..sim.plants import InitialState
from ..sim.pointing import PointingSpec
from ..sim.rules import check, inactive_rules
from ..sim.simulator import ControlLoop, RunOptions, SimulationOptions, run_length
from ..structure.spacecraft import PARAMETERS, Spacecraft
from .controller_types import CONTROLLERS
from .dispersions import Dispersions
from .modal_robustness import MAX_AUTO_STATES, ROBUSTNESS_SETTINGS
from .requirements import Requirements

__all__ = ["Scenario", "ScenarioError", "ControllerSpec", "OutputSpec", "DesignSpec", "load_scenario",
           "default_scenario", "shipped_scenarios", "scenario_path", "describe_section", "inactive_rules"]


class ScenarioError(ValueError):
    """A scenario that cannot be used, with the file, section, key and reason in the message."""


#: The longest scenario name (it names a folder of ``flexsat compare``'s output).
MAX_NAME = 100
_NAME = re.compile(rf"[A-Za-z0-9_+][A-Za-z0-9_.+-]{{0,{MAX_NAME - 1}}}")
_NAME_UNSAFE = re.compile(r"[^A-Za-z0-9_.+-]")


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _ordered(value: tuple[float, float]) -> str | None:
    return None if value[0] < value[1] else "must be [t_start, t_end] with t_start < t_end"


_window = between(0, 1e9, also=_ordered)


@dataclass(frozen=True)
class OutputSpec:
    """What the metrics measure: the ``[output]`` section.

    Parameters
    ----------
    pointing_tolerance_deg : float
        Settling tolerance on the pointing error, deg.
    window : tuple of float, optional
        [t_start, t_end] of the RMS pointing-error window, s (default: after the maneuver).
    modal_robustness : str
        ``summary.json`` ``controller_design.robustness`` (:func:`flexsat.app.modal_robustness.modal_robustness`):
        "full" the whole search, "auto" the same up to
        :data:`~flexsat.app.modal_robustness.MAX_AUTO_STATES` closed-loop states and above only the nominal
        spectral radius (the skip said in the summary and a ``note:``), "none" not computed.
    """

    pointing_tolerance_deg: float = param(0.01, "deg", "settling tolerance", between(0, 180, open_lo=True))
    window: tuple[float, float] | None = param(None, "s", "[t_start, t_end] of the RMS window "
                                               "(default: after the maneuver)", _window)
    modal_robustness: str = param("auto", "", "summary.json's modal robustness: full, auto (full up to "
                                  f"{MAX_AUTO_STATES} closed-loop states, else the nominal spectral radius only) "
                                  "or none",
                                  choices=ROBUSTNESS_SETTINGS)

    def __post_init__(self) -> None:
        validate(self)


@dataclass(frozen=True)
class ControllerSpec:
    """Which controller and how it is sampled: the ``[controller]`` section.

    Parameters
    ----------
    type : str
        A name of :data:`flexsat.app.controller_types.CONTROLLERS`.
    loop : ControlLoop
        ``rate_hz``, ``torque_limit``, ``delay_steps``, ``filters`` and ``filter_on`` ("feedback" refused, naming
        ``filter_on``, for a type without feedback: the open loop).
    params : object, optional
        The type's ``Params`` (default: its defaults).
    criteria : DesignCriteria, optional
        ``[controller] criteria``: the bounds its loop must meet on the design model and the truth
        (:mod:`flexsat.controllers.criteria`; a table of any of its keys in a scenario); default: GM 6 dB,
        PM 30 deg, delay margin 2 intervals, frequency scale [0.9, 1.1], damping scale [0.5, 2].
    criteria_given : tuple of str
        The keys of ``[controller] criteria`` the scenario named (a criterion the run cannot evaluate is a
        ``warning:`` only when asked for).
    """

    type: str = "lqr"
    loop: ControlLoop = field(default_factory=ControlLoop)
    params: Any = None
    criteria: Any = None
    criteria_given: tuple = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "criteria", parse_criteria(self.criteria))
        if self.type not in CONTROLLERS:
            raise ParameterError("type", self.type, f"must be one of {', '.join(CONTROLLERS)}")
        cls = CONTROLLERS[self.type].Params
        if self.params is None:
            object.__setattr__(self, "params", cls())
        elif not isinstance(self.params, cls):
            raise ParameterError("params", self.params, f"must be a {cls.__name__} for type {self.type!r}")
        check = getattr(CONTROLLERS[self.type], "check_filter_on", None)
        if check is not None:  # filter_on = "feedback" on a law without feedback (the open loop)
            check(self.loop.filter_on)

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
        given = table.get("criteria")
        criteria = parse_criteria(table.pop("criteria", None))
        given = tuple(str(k) for k in given) if hasattr(given, "keys") else ()
        loop_keys, own_keys = (*field_names(ControlLoop), "filters"), field_names(params_cls)
        for key in table:
            if key not in loop_keys and key not in own_keys:
                allowed = ("type", *loop_keys, *own_keys, "criteria")
                raise ParameterError(key, table[key], unknown_key(key, allowed) + f" for type {ctype!r}")
        loop = ControlLoop(**{k: v for k, v in table.items() if k in loop_keys})
        return cls(ctype, loop, params_cls(**{k: v for k, v in table.items() if k in own_keys}), criteria, given)

    def build(self):
        """A fresh controller of this type and parameters."""
        return CONTROLLERS[self.type](self.params)

    def to_dict(self) -> dict[str, Any]:
        """The section as a flat TOML-like table (every default filled in; ``filters`` and ``filter_on`` only
        with filters: a scenario without them reads as it did before they existed, its campaign fingerprint too)."""
        out = {"type": self.type, **as_dict(self.loop), **as_dict(self.params)}
        if self.loop.filters:
            out["filters"] = [f.to_dict() for f in self.loop.filters]
        else:  # no filters to place (the file may not give it: flexsat.sim.rules), as before the key existed
            del out["filter_on"]
        out["criteria"] = self.criteria.to_dict()
        return out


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
    pointing : PointingSpec
        The line of sight and the windows of the pointing-error indices.
    design : DesignSpec, optional
        What the controller designs on (None: the truth model).
    dispersions : Dispersions
        The keys a campaign disperses (empty: none).
    requirements : Requirements
        The ``[[requirements]]`` each run is judged on (empty: none).
    effector_settings : tuple of (str, object)
        The own ``Settings`` of each registered effector that declares them (effector name, settings; their
        keys are in the effector's section, :mod:`flexsat.hardware.effectors`).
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
    pointing: PointingSpec = field(default_factory=PointingSpec)
    design: DesignSpec | None = None
    dispersions: Dispersions = field(default_factory=Dispersions)
    requirements: Requirements = field(default_factory=Requirements)
    effector_settings: tuple = ()
    source: str = "<built-in>"

    @property
    def t_final(self) -> float:
        """The run length, s: ``[simulation] t_final``, or the maneuver's duration + 60 s
        (:func:`flexsat.sim.simulator.run_length`)."""
        return run_length(self.simulation, self.maneuver)

    @functools.cached_property
    def options(self) -> RunOptions:
        """The sections a run is built from, as ``simulate`` takes them (the run length resolved): built and checked
        (:meth:`flexsat.sim.simulator.RunOptions.check`) on first use, then the same object (the scenario is
        frozen)."""
        simulation = dataclasses.replace(self.simulation, t_final=self.t_final)
        return RunOptions(simulation=simulation, loop=self.controller.loop, initial=self.initial,
                          actuators=self.actuators, sensors=self.sensors, estimator=self.estimator,
                          disturbances=self.disturbances, effector_settings=self.effector_settings)

    def inactive_reason(self, section: str, key: str) -> str | None:
        """Why ``[section] key`` cannot take effect in this scenario, or None: the reason of the first
        :func:`flexsat.sim.rules.inactive_rules` rule of it that holds, or the maneuver profile deriving it
        (:data:`DERIVED`).

        Parameters
        ----------
        section, key : str
            E.g. "controller", "integral_weight".
        """
        if section == "maneuver" and self.maneuver is not None and key in DERIVED.get(self.maneuver.profile, ()):
            return f"profile = {self.maneuver.profile!r} sets it"
        sections = {name: getattr(self, name) for name in SECTIONS} | dict(self.effector_settings)
        for rule_section, keys, why in inactive_rules():
            reason = why(sections) if rule_section == section and key in keys else None
            if reason:
                return reason
        return None

    def _model_dict(self) -> dict[str, Any]:
        """``[model]`` resolved: mt, nt those of the basis it builds on (:meth:`ModelSpec.basis`, cached)."""
        out = as_dict(self.model)
        if not self.model.basis_given:
            try:
                choice = self.model.basis(self.spacecraft, cache=True)
                out.update(mt=choice.mt, nt=choice.nt)
            except ValueError:  # refused: the run says why
                pass
        return out

    def to_dict(self) -> dict[str, Any]:
        """The resolved scenario, every default filled in (JSON-ready; each effector's own keys in its section),
        but ``[output] modal_robustness`` only when not "auto": a scenario without it reads as it did before the key
        existed, its campaign fingerprint too."""
        output = as_dict(self.output)
        if output["modal_robustness"] == "auto":
            del output["modal_robustness"]
        out = {
            "name": self.name, "description": self.description, "source": self.source,
            "spacecraft": self.spacecraft.parameters(), "model": self._model_dict(),
            "maneuver": as_dict(self.maneuver) if self.maneuver is not None else None,
            "controller": self.controller.to_dict(),
            "simulation": {**as_dict(self.simulation), "t_final": self.t_final},
            **{name: as_dict(getattr(self, name)) for name in HARDWARE_SECTIONS}, "output": output,
            "pointing": as_dict(self.pointing),
            "design": dict(self.design.overrides) if self.design is not None else None,
            "dispersions": self.dispersions.to_dict(), "requirements": self.requirements.to_list(),
        }
        if self.effector_settings:
            from ..hardware.effectors import registered

            effectors = registered()
            for name, settings in self.effector_settings:
                section = effectors[name].section if name in effectors else name
                out.setdefault(section, {}).update(as_dict(settings))
        return out


#: The [maneuver] keys each profile derives itself (giving them would have no effect).
DERIVED = {"bang-coast-bang": ("duration",), "step": ("duration",), "table": ("duration", "axis", "angle_deg")}


def _maneuver_table(table: Mapping[str, Any], source: str) -> dict[str, Any]:
    """The [maneuver] table with a relative ``table`` path taken from the scenario's folder; keys the
    profile derives are refused."""
    table = dict(table)
    profile = table.get("profile", "quintic")
    for key in DERIVED.get(profile, ()) if isinstance(profile, str) else ():
        if key in table:
            why = {"bang-coast-bang": "the shortest slew within max_rate_deg_s and max_accel_deg_s2",
                   "step": "the step is at t = 0", "table": "the table's last time and quaternion"}[profile]
            raise ParameterError(key, table[key], f"has no effect with profile = {profile!r} ({why} sets it)")
    path = table.get("table")
    if isinstance(path, str) and not Path(path).is_absolute() and source != "<built-in>":
        table["table"] = str(Path(source).parent / path)
    return table


def _as_given(exc: ValueError, given: Mapping[str, Any], resolved: Mapping[str, Any]) -> ValueError:
    """A refusal of the [maneuver] ``table`` naming the path as the file wrote it (and the file read, when the
    scenario's folder was prefixed), not only the resolved path."""
    if not (isinstance(exc, ParameterError) and exc.key == "table" and "table" in given
            and given["table"] != resolved.get("table")):
        return exc
    return ParameterError("table", given["table"], f"{exc.reason} (the file {resolved['table']})")


_NAMED = re.compile(r"\[(\w+)\] (\w+) = (.*?): ")


def _defaulted(text: str, data: Mapping[str, Any]) -> str:
    """A refusal ``[section] key = value: reason`` whose key the file does not give, said to be the default
    (``key = value (the default, not in the file): reason``): the user looks for what they wrote."""
    named = _NAMED.match(text)
    if named is None:
        return text
    section, key = named.group(1), named.group(2)
    table = data.get(section, {})
    if not isinstance(table, Mapping) or key in table or (section == "simulation" and key == LEGACY_TORQUE):
        return text
    return text[: named.end() - 2] + " (the default, not in the file)" + text[named.end() - 2:]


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
    "simulation": lambda t: from_table(SimulationOptions, {k: v for k, v in t.items() if k != LEGACY_TORQUE}),
    "initial": lambda t: from_table(InitialState, t),
    "actuators": lambda t: from_table(Actuators, t),
    "sensors": lambda t: from_table(Sensors, t),
    "estimator": lambda t: from_table(Estimator, t),
    "disturbances": lambda t: from_table(Disturbances, t),
    "output": lambda t: from_table(OutputSpec, t),
    "pointing": lambda t: from_table(PointingSpec, t),
}
#: The sections that are one parameter set (their keys that class's fields, :func:`describe_section`).
SECTION_CLASSES: dict[str, type] = {"model": ModelSpec, "maneuver": Slew, "simulation": SimulationOptions,
                                    "initial": InitialState, "actuators": Actuators, "sensors": Sensors,
                                    "estimator": Estimator, "disturbances": Disturbances, "output": OutputSpec,
                                    "pointing": PointingSpec}


def describe_section(section: str) -> list[dict[str, Any]]:
    """The keys of ``section`` as :func:`flexsat.common.params.describe` lists them: its own class's, then each
    registered effector's own ``Settings`` in it (:func:`flexsat.hardware.effectors.registered`), each entry with
    the ``effector`` that declares it (None: the section's own).

    Parameters
    ----------
    section : str
        A section of :data:`SECTION_CLASSES`, or one a registered effector declares.
    """
    from ..common.params import describe
    from ..hardware.effectors import registered

    cls = SECTION_CLASSES.get(section)
    out = [{**d, "effector": None} for d in describe(cls)] if cls is not None else []
    for name, eff in registered().items():
        if eff.section == section and eff.Settings is not None:
            out += [{**d, "effector": name} for d in describe(eff.Settings)]
    return out


def _effector_keys(section: str, table: Mapping[str, Any], own: dict) -> Mapping[str, Any]:
    """``table`` without the keys of the registered effectors' own ``Settings`` in ``section`` (each built into
    ``own``, by effector name); a key neither the section's class nor an effector declares is refused with the
    closest of all of them."""
    from ..hardware.effectors import own_settings, registered

    if not any(cls.section == section and cls.Settings is not None for cls in registered().values()):
        return table
    mine = field_names(SECTION_CLASSES[section]) if section in SECTION_CLASSES else ()
    allowed = (*mine, *(d["name"] for d in describe_section(section) if d["effector"] is not None))
    for key in table:
        if key not in allowed:
            raise ParameterError(key, table[key], unknown_key(key, allowed))
    rest, built = own_settings(section, table)
    own.update(built)
    return rest


#: The older home of ``[disturbances] torque``: accepted in ``[simulation]`` and moved at load.
LEGACY_TORQUE = "disturbance_torque"
#: The sections of the attitude-control hardware (each optional, defaults unchanged).
HARDWARE_SECTIONS = ("initial", "actuators", "sensors", "estimator", "disturbances")
TOP_LEVEL = ("name", "description", *SECTIONS, "design", "requirements", "dispersions")


def _ineffective(data: Mapping[str, Any], sections: dict[str, Any]) -> str | None:
    """The first key the file gives that cannot take effect (:func:`flexsat.sim.rules.inactive_rules`), or None."""
    for rule in inactive_rules():
        table = data.get(rule.section, {})
        given = [k for k in rule.keys if k in table]
        if given:
            reason = rule.why(sections)
            if reason:
                return rule.message(given[0], _show(table[given[0]]), reason)
    return None


def _legacy_torque(simulation: Mapping[str, Any], disturbances: Disturbances, source: str) -> Disturbances:
    """``[disturbances]`` with the older ``[simulation] disturbance_torque`` moved into its ``torque``."""
    if LEGACY_TORQUE not in simulation:
        return disturbances
    try:
        old = Disturbances(torque=simulation[LEGACY_TORQUE]).torque  # its declaration checks it
    except ValueError as exc:
        raise ScenarioError(f"{source}: [simulation] {LEGACY_TORQUE}: {exc}") from None
    if any(old) and any(disturbances.torque):
        raise ScenarioError(f"{source}: [simulation] disturbance_torque and [disturbances] torque are both set: "
                            "give the constant torque once, in [disturbances] torque")
    return dataclasses.replace(disturbances, torque=old) if any(old) else disturbances


def scenario_from_dict(data: Mapping[str, Any], source: str = "<built-in>") -> Scenario:
    """Validate a scenario given as nested mappings (the parsed TOML).

    Parameters
    ----------
    data : mapping
        Top-level ``name``, ``description`` and one table per section.
    source : str
        Where it came from, for messages.
    """
    from ..hardware.effectors import registered

    effector_sections = sorted({cls.section for cls in registered().values()
                                if cls.section is not None and cls.section not in SECTIONS})
    top_level = (*TOP_LEVEL, *effector_sections)
    for key in data:
        if key not in top_level:
            raise ScenarioError(f"{source}: {key}: {unknown_key(key, top_level)}")
    name = data.get("name", _NAME_UNSAFE.sub("_", Path(source).stem)[:MAX_NAME] if source != "<built-in>"
                    else "default")
    description = data.get("description", "")
    for key, value in (("name", name), ("description", description)):
        if not isinstance(value, str):
            raise ScenarioError(f"{source}: {key} = {_show(value)}: must be a string")
    if not _NAME.fullmatch(name):
        raise ScenarioError(f"{source}: name = {_show(name)}: must be 1..{MAX_NAME} letters, digits and _ . + - "
                            "(not starting with . or -): `flexsat compare` makes a folder of it")
    if len(description) > 10_000:
        raise ScenarioError(f"{source}: description: {len(description)} characters; at most 10000")
    sections, own = {}, {}
    for section in (*SECTIONS, *effector_sections):
        table = data.get(section, {})
        if not isinstance(table, Mapping):
            raise ScenarioError(f"{source}: [{section}] must be a table of key = value")
        given = table
        try:
            if section == "maneuver":
                table = _maneuver_table(table, source)
            table = _effector_keys(section, table, own)
            if section in SECTIONS:
                sections[section] = SECTIONS[section](table)
        except ValueError as exc:  # ParameterError, or a spacecraft's cross-check
            if section == "maneuver":
                exc = _as_given(exc, given, table)
            raise ScenarioError(f"{source}: {_defaulted(f'[{section}] {exc}', data)}") from None
    ctrl = sections["controller"]
    if "maneuver" not in data and ctrl.type == "open-loop" and ctrl.params.torque_profile is not None:
        sections["maneuver"] = None  # a torque profile alone: nothing to point at
    sections["disturbances"] = _legacy_torque(data.get("simulation", {}), sections["disturbances"], source)
    try:
        check("scenario", sections)  # the maneuver against the controller and the run length (flexsat.sim.rules)
    except ValueError as exc:
        raise ScenarioError(f"{source}: {exc}") from None
    problem = _ineffective(data, sections | own)
    if problem:
        raise ScenarioError(f"{source}: {problem}")
    scenario = Scenario(name=name, description=description, source=source, effector_settings=tuple(own.items()),
                        **sections)
    try:
        _ = scenario.options  # what the sections say against each other (RunOptions.check)
    except ValueError as exc:
        raise ScenarioError(f"{source}: {_defaulted(str(exc), data)}") from None
    scenario = _with_requirements(scenario, data, source)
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


def shipped_scenarios() -> dict[str, Path]:
    """The scenarios shipped with flexsat (package data ``flexsat.scenarios``), by name."""
    import importlib.resources

    folder = importlib.resources.files("flexsat.scenarios")
    return {Path(p.name).stem: Path(str(p)) for p in sorted(folder.iterdir(), key=lambda p: p.name)
            if p.name.endswith(".toml")}


def scenario_path(path_or_name: str | os.PathLike) -> Path:
    """The file a scenario argument names: the path itself if it exists, else ``NAME.toml`` in the working
    folder (a file of that name comes first, as the README says), else the shipped scenario of that name
    (``slew_y_wheels`` or ``slew_y_wheels.toml``), else the path (refused when read).

    Parameters
    ----------
    path_or_name : str or path-like
    """
    path = Path(path_or_name)
    if path.exists() or len(path.parts) != 1:
        return path
    local = path.with_name(path.name + ".toml")
    if path.suffix != ".toml" and os.path.lexists(local):
        return local
    return shipped_scenarios().get(path.name.removesuffix(".toml"), path)


def _with_requirements(scenario: Scenario, data: Mapping[str, Any], source: str) -> Scenario:
    """The scenario with its ``[[requirements]]``; the settling tolerance is the tightest pointing
    requirement's bound unless ``[output] pointing_tolerance_deg`` is given."""
    tables = data.get("requirements")
    if tables is None:
        return scenario
    if not isinstance(tables, list):
        raise ScenarioError(f"{source}: requirements must be an array of tables ([[requirements]])")
    try:
        reqs = Requirements.from_list(tables, scenario)
    except ValueError as exc:
        raise ScenarioError(f"{source}: [[requirements]] {exc}") from None
    scenario = dataclasses.replace(scenario, requirements=reqs)
    tolerance = reqs.settling_tolerance()
    if tolerance is not None and "pointing_tolerance_deg" not in data.get("output", {}):
        scenario = dataclasses.replace(scenario, output=dataclasses.replace(scenario.output,
                                                                            pointing_tolerance_deg=tolerance))
    return scenario


def load_scenario(path: str | os.PathLike) -> Scenario:
    """Read and validate a scenario TOML file (UTF-8, a byte-order mark allowed), or a shipped
    scenario by name (:func:`shipped_scenarios`; a file of that name in the working folder wins).

    Parameters
    ----------
    path : str or path-like
    """
    if not isinstance(path, (str, os.PathLike)):
        raise ScenarioError(f"path = {_show(path)}: must be a str or path-like naming a scenario TOML file, "
                            f"not {type(path).__name__}")
    from ..common.inputs import MAX_SCENARIO_BYTES, InputFileError, read_input

    path = scenario_path(path)
    try:
        raw = read_input(path, MAX_SCENARIO_BYTES)
    except InputFileError as exc:
        raise ScenarioError(f"{path}: {exc}; a scenario is a TOML file") from None
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read the scenario ({exc.strerror})") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{path}: not UTF-8 text (byte {exc.start}); a scenario is a TOML file") from None
    import tomllib  # here: the built-in scenario reads no file (its regular expressions take ~4 ms to compile)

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
