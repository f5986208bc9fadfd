"""The registry of effectors (:mod:`flexsat.dynamics.effector`) by name, and what is built by walking it.

Adding an effector is one module (its class: states, inputs, data, mass, momentum, energy, forces and
rates, and its settings: section, keys or ``Settings``, :meth:`~flexsat.dynamics.effector.Effector.from_settings`,
``inactive`` rules, ``drivers``) plus one line here, or, from another distribution, one entry point of the
group ``flexsat.effectors`` (``name = "package.module:Class"``, the name the class's ``name``). The scenario's
keys and refusals (:mod:`flexsat.app.scenario`), the run's effectors (:func:`build_effectors`), the recorded
external torque and the failed-integration hint are all built from :func:`registered`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

from ..dynamics.effector import Effector
from .disturbances import ConstantTorque, GravityGradient, SinusoidalTorque
from .reaction_wheels import ReactionWheelEffector

__all__ = ["EFFECTORS", "ENTRY_POINT_GROUP", "registered", "build_effectors", "own_settings", "section_keys"]

#: Effector name -> class (the built-in ones; :func:`registered` adds the entry points').
EFFECTORS: dict[str, type] = {cls.name: cls for cls in (ReactionWheelEffector, ConstantTorque, SinusoidalTorque,
                                                          GravityGradient)}
#: The entry point group third-party effectors register in.
ENTRY_POINT_GROUP = "flexsat.effectors"
#: The entry points' effectors, read once per process (or the error a broken one gave).
_ENTRY_POINTS: dict | ValueError | None = None


def _check(name: str, cls, where: str) -> None:
    """A registered effector's declarations, or a ValueError naming it."""
    if not (isinstance(cls, type) and issubclass(cls, Effector)):
        raise ValueError(f"{where}: {cls!r} is not a subclass of flexsat.dynamics.effector.Effector")
    if cls.name != name:
        raise ValueError(f"{where}: the class's name is {cls.name!r}, registered as {name!r}")
    if cls.Settings is not None and not dataclasses.is_dataclass(cls.Settings):
        raise ValueError(f"{where}: Settings {cls.Settings!r} is not a dataclass of param fields")
    if (cls.Settings is not None or cls.keys) and not cls.section:
        raise ValueError(f"{where}: declares keys but no section")


def _entry_points() -> dict:
    """The group's effectors by name (read once; a broken entry point: a ValueError naming it, every call)."""
    global _ENTRY_POINTS
    if _ENTRY_POINTS is None:
        from importlib.metadata import entry_points

        found: dict = {}
        try:
            for ep in entry_points(group=ENTRY_POINT_GROUP):
                where = f"entry point {ep.name} = {ep.value!r} (group {ENTRY_POINT_GROUP})"
                try:
                    cls = ep.load()
                except Exception as exc:  # noqa: BLE001 - whatever a third party's import raises is named
                    raise ValueError(f"{where}: cannot be loaded ({type(exc).__name__}: {exc})") from None
                _check(ep.name, cls, where)
                if ep.name in EFFECTORS or ep.name in found:
                    raise ValueError(f"{where}: the name {ep.name!r} is registered already")
                found[ep.name] = cls
        except ValueError as exc:
            _ENTRY_POINTS = exc
        else:
            _ENTRY_POINTS = found
    if isinstance(_ENTRY_POINTS, ValueError):
        raise ValueError(str(_ENTRY_POINTS))
    return _ENTRY_POINTS


def registered() -> dict[str, type]:
    """Every effector by name: :data:`EFFECTORS` (in order), then the entry point group's (read once).

    Raises
    ------
    ValueError
        Naming a broken entry point or a class that does not declare itself as the contract says.
    """
    for name, cls in EFFECTORS.items():
        _check(name, cls, f"EFFECTORS[{name!r}]")
    return {**EFFECTORS, **_entry_points()}


def section_keys(section: str) -> dict[str, tuple[str, ...]]:
    """The registered effectors whose keys are in ``section``: effector name -> its keys.

    Parameters
    ----------
    section : str
    """
    return {name: cls.settings_keys() for name, cls in registered().items() if cls.section == section}


def own_settings(section: str, table: Mapping) -> tuple[dict, dict]:
    """``section``'s table split: (the keys of the section's own dataclass, {effector name: its ``Settings``}),
    every registered effector with ``Settings`` in ``section`` built from its keys (its defaults when none
    is given).

    Parameters
    ----------
    section : str
    table : mapping
        The section's keys as given.

    Raises
    ------
    ParameterError
        A key an effector's ``Settings`` refuses.
    """
    from ..common.params import from_table

    rest, out = dict(table), {}
    for name, cls in registered().items():
        if cls.section == section and cls.Settings is not None:
            keys = cls.settings_keys()
            out[name] = from_table(cls.Settings, {k: rest.pop(k) for k in list(rest) if k in keys})
    return rest, out


def build_effectors(sections: Mapping, inertia, settings: Mapping | None = None) -> list:
    """The effectors a run's settings ask for, in registry order (:meth:`Effector.from_settings`).

    Parameters
    ----------
    sections : mapping
        The run's sections by name (e.g. "actuators", "disturbances"); a section not given builds none of its
        effectors (those with own ``Settings`` take them from ``settings``).
    inertia : ndarray, shape (3, 3)
        Whole-spacecraft inertia about its centre of mass, kg m^2.
    settings : mapping, optional
        Effector name -> its ``Settings`` (default: each one's defaults).
    """
    settings = settings or {}
    out = []
    for name, cls in registered().items():
        if cls.section is None:
            continue
        if cls.Settings is not None:
            own = settings.get(name)
            own = cls.Settings() if own is None else own
        else:
            own = sections.get(cls.section)
            if own is None:
                continue
        effector = cls.from_settings(own, sections, inertia)
        if effector is not None:
            out.append(effector)
    return out
