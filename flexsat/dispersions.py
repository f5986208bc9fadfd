"""Dispersed scenario keys for Monte Carlo campaigns: the ``[dispersions]`` section (application layer).

Each entry names a scalar scenario key as ``"section.key"`` and a distribution::

    [dispersions]
    "spacecraft.youngs_modulus" = { dist = "normal", mean = 1.0, std = 0.05, relative = true }
    "maneuver.angle_deg" = { dist = "uniform", low = 25.0, high = 35.0 }

With ``relative = true`` the mean (default 1), low and high are factors of the nominal value and the
drawn value is nominal x factor; otherwise they are values in the key's own unit (the mean defaults
to the nominal value). A draw that makes the scenario invalid (a negative length) fails that run,
not the campaign.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .params import ParameterError, field_names, unknown_key
from .spacecraft import PARAMETERS

__all__ = ["Dispersion", "Dispersions"]

DISTRIBUTIONS = ("normal", "uniform")
FIELDS = ("dist", "mean", "std", "low", "high", "relative")
SECTIONS = ("spacecraft", "model", "maneuver", "controller", "simulation", "initial", "actuators", "sensors",
            "estimator", "disturbances", "output")


@dataclass(frozen=True)
class Dispersion:
    """One dispersed key.

    Parameters
    ----------
    key : str
        ``"section.key"`` of a scalar numeric scenario key.
    dist : str
        "normal" or "uniform".
    mean, std : float, optional
        Normal: mean (default: the nominal value, or 1 if relative) and standard deviation (> 0).
    low, high : float, optional
        Uniform: the bounds, low < high.
    relative : bool
        mean/low/high are factors of the nominal value.
    """

    key: str
    dist: str
    mean: float | None = None
    std: float | None = None
    low: float | None = None
    high: float | None = None
    relative: bool = False

    def __post_init__(self) -> None:
        if self.dist not in DISTRIBUTIONS:
            raise ParameterError(f"{self.key}.dist", self.dist, f"must be one of {', '.join(DISTRIBUTIONS)}")
        numbers = {"mean": self.mean, "std": self.std, "low": self.low, "high": self.high}
        for name, value in numbers.items():
            if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))
                                      or not math.isfinite(value)):
                raise ParameterError(f"{self.key}.{name}", value, "must be a finite number")
        if self.dist == "normal":
            if self.std is None or not self.std > 0:
                raise ParameterError(f"{self.key}.std", self.std, "a normal dispersion needs std > 0")
            if self.low is not None or self.high is not None:
                raise ParameterError(f"{self.key}", "low/high", "low and high belong to dist = 'uniform'")
        else:
            if self.low is None or self.high is None or not self.low < self.high:
                raise ParameterError(f"{self.key}.low", (self.low, self.high),
                                     "a uniform dispersion needs low < high")
            if self.mean is not None or self.std is not None:
                raise ParameterError(f"{self.key}", "mean/std", "mean and std belong to dist = 'normal'")

    def draw(self, rng: np.random.Generator, nominal: float) -> float:
        """One value (the key's unit).

        Parameters
        ----------
        rng : numpy.random.Generator
        nominal : float
            The key's undispersed value.
        """
        if self.dist == "normal":
            mean = self.mean if self.mean is not None else (1.0 if self.relative else nominal)
            value = rng.normal(mean, self.std)
        else:
            value = rng.uniform(self.low, self.high)
        return float(value * nominal if self.relative else value)


@dataclass(frozen=True)
class Dispersions:
    """The ``[dispersions]`` section: the dispersed keys, in file order.

    Parameters
    ----------
    items : tuple of Dispersion
    """

    items: tuple[Dispersion, ...] = ()

    @property
    def keys(self) -> tuple[str, ...]:
        """The dispersed ``section.key`` names."""
        return tuple(d.key for d in self.items)

    @classmethod
    def from_table(cls, table: Mapping[str, Any], scenario) -> Dispersions:
        """Validate a ``[dispersions]`` table against the scenario whose keys it names.

        Parameters
        ----------
        table : mapping
            ``"section.key"`` -> inline table of the distribution.
        scenario : Scenario
            The nominal scenario (for the keys and their nominal values).
        """
        items = []
        for key, spec in table.items():
            nominal_value(scenario, key)  # the key must exist and be a scalar number
            if not isinstance(spec, Mapping):
                raise ParameterError(key, spec, "must be an inline table, e.g. { dist = 'normal', std = 0.1 }")
            for name in spec:
                if name not in FIELDS:
                    raise ParameterError(f"{key}.{name}", spec[name], unknown_key(name, FIELDS))
            if "dist" not in spec:
                raise ParameterError(f"{key}.dist", None, f"give dist = one of {', '.join(DISTRIBUTIONS)}")
            items.append(Dispersion(key=key, **dict(spec)))
        return cls(tuple(items))

    def draw(self, rng: np.random.Generator, scenario) -> dict[str, float]:
        """One value per dispersed key, drawn in file order from ``rng``.

        Parameters
        ----------
        rng : numpy.random.Generator
        scenario : Scenario
            The nominal scenario.
        """
        return {d.key: d.draw(rng, nominal_value(scenario, d.key)) for d in self.items}

    def to_dict(self) -> dict[str, dict]:
        """The section as JSON-ready data."""
        return {d.key: {k: v for k, v in dataclasses.asdict(d).items() if k != "key" and v is not None}
                for d in self.items}


def _split(key: str) -> tuple[str, str]:
    section, _, name = key.partition(".")
    if section not in SECTIONS or not name:
        raise ParameterError(key, None, f"name a scalar scenario key as 'section.key', section one of "
                             f"{', '.join(SECTIONS)}")
    return section, name


def nominal_value(scenario, key: str) -> float:
    """The undispersed value of ``"section.key"`` in ``scenario`` (a number, or an error)."""
    section, name = _split(key)
    if section == "spacecraft":
        params = scenario.spacecraft.parameters()
        if name not in params:
            raise ParameterError(key, None, unknown_key(name, PARAMETERS))
        value = params[name]
    elif section == "controller":
        loop, own = scenario.controller.loop, scenario.controller.params
        names = field_names(type(loop)) + field_names(type(own))
        if name not in names:
            raise ParameterError(key, None, unknown_key(name, names))
        value = getattr(loop if name in field_names(type(loop)) else own, name)
    else:
        target = getattr(scenario, section)
        names = field_names(type(target)) if target is not None else ()
        if name not in names:
            raise ParameterError(key, None, unknown_key(name, names))
        value = getattr(target, name)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(key, value, "is not a scalar number (only scalar keys can be dispersed)")
    return float(value)


def apply(scenario, values: Mapping[str, float]):
    """``scenario`` with the drawn values put in (each section re-validated).

    Parameters
    ----------
    scenario : Scenario
    values : mapping
        ``"section.key"`` -> value.
    """
    by_section: dict[str, dict[str, Any]] = {}
    for key, value in values.items():
        section, name = _split(key)
        nominal = getattr_nominal(scenario, section, name)
        by_section.setdefault(section, {})[name] = int(round(value)) if isinstance(nominal, int) else value
    changes = {}
    for section, kv in by_section.items():
        if section == "spacecraft":
            changes[section] = scenario.spacecraft.replace(**kv)
        elif section == "controller":
            spec = scenario.controller
            loop_keys = field_names(type(spec.loop))
            loop = dataclasses.replace(spec.loop, **{k: v for k, v in kv.items() if k in loop_keys})
            own = dataclasses.replace(spec.params, **{k: v for k, v in kv.items() if k not in loop_keys})
            changes[section] = dataclasses.replace(spec, loop=loop, params=own)
        else:
            changes[section] = dataclasses.replace(getattr(scenario, section), **kv)
    return dataclasses.replace(scenario, **changes)


def getattr_nominal(scenario, section: str, name: str):
    """The nominal value as stored (int or float) of one key."""
    if section == "spacecraft":
        return scenario.spacecraft.parameters()[name]
    if section == "controller":
        loop = scenario.controller.loop
        return getattr(loop if name in field_names(type(loop)) else scenario.controller.params, name)
    return getattr(getattr(scenario, section), name)
