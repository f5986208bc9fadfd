"""Dispersed scenario keys for Monte Carlo campaigns: the ``[dispersions]`` section (application layer).

Each entry names a scenario key as ``"section.key"`` and a distribution::

    [dispersions]
    "spacecraft.youngs_modulus" = { dist = "normal", mean = 1.0, std = 0.05, relative = true }
    "maneuver.angle_deg" = { dist = "uniform", low = 25.0, high = 35.0 }
    "spacecraft.hub_inertia" = { dist = "normal", std = [0.05, 0.05, 0.1], relative = true }  # per axis
    "spacecraft.hub_inertia" = { dist = "inertia_tensor", std = 0.05, misalignment_deg = 2.0 }
    "actuators.axes" = { dist = "misalignment", angle_deg = 0.5 }             # each wheel's spin axis
    "sensors.star_tracker_misalignment_deg" = { dist = "misalignment", angle_deg = 0.01 }

``normal`` and ``uniform`` disperse a number, or a three-vector per axis (``mean``, ``std``,
``low``, ``high`` one number for every axis or three; a uniform axis with ``low = high`` is held at that
value, as in ``"initial.wheel_speed_rpm" = { dist = "uniform", low = [40, 0, 0], high = [70, 0, 0] }``:
one wheel's speed dispersed, the other two at rest). With ``relative = true`` the mean (default
1), low and high are factors of the nominal value and the drawn value is nominal x factor;
otherwise they are values in the key's own unit (the mean defaults to the nominal value). An
integer key is rounded to the nearest integer before the run, and recorded as flown.

``inertia_tensor`` (``spacecraft.hub_inertia`` only) draws a physical hub inertia tensor: with the
nominal tensor J0 = V diag(j0) V^T, the principal moments j_i = j0_i (1 + std n_i) (a draw that
breaks positivity or the triangle inequality j_max <= j_a + j_b is drawn again, which truncates
the normal distribution where it is not physical) and the principal axes rotated by R = exp([phi]x),
phi ~ N(0, (misalignment_deg^2 / 3) I) (so the rms rotation angle is misalignment_deg):
J = R V diag(j) V^T R^T. Every draw is positive definite with principal moments obeying the
triangle inequality, and flies as the hub's moments and products of inertia.

``misalignment`` rotates a direction or frame by a random small rotation of rms angle
``angle_deg``: each wheel spin axis a is tilted by exp([t]x) a with t perpendicular to a,
t ~ N(0, (angle_deg^2 / 2) I_2) in that plane (random direction, rms tilt angle_deg); a sensor's
misalignment rotation vector phi0 becomes the composition exp(phi0) exp(d), d ~ N(0,
(angle_deg^2 / 3) I).

A draw that makes the scenario invalid (a negative length) fails that run, not the campaign. A
dispersion that cannot take effect, or would not fly as recorded, is refused, naming the key: a
key of hardware the scenario does not fly (``[sensors]`` under ``[estimator] type = 'truth'``,
``[actuators]`` under ideal torque), any key the scenario file itself may not give there (the
``inactive`` rules of :data:`flexsat.sim.rules.RULES`: e.g. ``integral_weight`` with ``integral = false``), a relative
dispersion of a zero nominal (nominal x factor is 0), ``hub_products_of_inertia`` beside an
``inertia_tensor`` (which draws the products itself), and an ``inertia_tensor`` std of which more
than ``MAX_REDRAWN`` of the draws would be drawn again (the distribution flown would no longer be
the one declared: ``std = 5`` flew moments of 5x nominal on average).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..common.params import ParameterError, field_names, unknown_key
from ..common.rotations import quat_from_rotvec, quat_multiply, quat_to_matrix, quat_to_rotvec
from ..structure.spacecraft import PARAMETERS

__all__ = ["Dispersion", "Dispersions", "draw_inertia_tensor", "redrawn_share", "tilt_axis", "dispersible"]

DISTRIBUTIONS = ("normal", "uniform", "inertia_tensor", "misalignment")
FIELDS = ("dist", "mean", "std", "low", "high", "relative", "misalignment_deg", "angle_deg")
SECTIONS = ("spacecraft", "model", "maneuver", "controller", "simulation", "initial", "actuators", "sensors",
            "estimator", "disturbances", "output")
#: Keys a campaign sets itself (each run its own noise): dispersing them would have no effect.
SEEDED = ("sensors.seed", "controller.noise_seed")
#: [sensors] keys of the modal sensors, read by the controller's Kalman filter with or without an MEKF.
MODAL_SENSORS = ("tip_accelerometers", "accelerometer_noise", "strain_gauges", "strain_noise")
TENSOR_COLUMNS = ("xx", "yy", "zz", "xy", "xz", "yz")
AXES = ("x", "y", "z")
#: Tries before an inertia-tensor draw that keeps failing the triangle inequality is refused.
MAX_TRIES = 1000
#: The largest share of inertia-tensor draws that may be drawn again (not positive, or breaking the
#: triangle inequality): beyond it the truncation visibly moves the distribution (at 1 % the mean
#: moment moves by ~0.1 %).
MAX_REDRAWN = 0.01
#: Standard normal triples the redrawn share is estimated on (fixed: the same verdict every load;
#: its standard error at 1 % is 0.07 %).
REDRAW_SAMPLES = 20_000
#: [spacecraft] keys an ``inertia_tensor`` dispersion of hub_inertia draws as well.
TENSOR_ALSO = ("spacecraft.hub_products_of_inertia",)


def _is_number(value: Any) -> bool:
    return (not isinstance(value, bool) and isinstance(value, (int, float, np.integer, np.floating))
            and math.isfinite(value))


def _is_vector(value: Any) -> bool:
    return isinstance(value, (tuple, list)) and len(value) == 3 and all(_is_number(v) for v in value)


def _kind(key: str, nominal: Any) -> str:
    """"scalar", "vector" (three numbers) or "axes" (a list of unit vectors)."""
    if _is_number(nominal):
        return "scalar"
    if _is_vector(nominal):
        return "vector"
    if key == "actuators.axes":
        return "axes"
    raise ParameterError(key, nominal, "is not a number or a three-vector (only these, and actuators.axes, can be "
                         "dispersed)")


def draw_inertia_tensor(rng: np.random.Generator, nominal: np.ndarray, std: float,
                        misalignment_deg: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One physical inertia tensor about the nominal one (module docstring): (J, j, phi).

    Parameters
    ----------
    rng : numpy.random.Generator
    nominal : ndarray, shape (3, 3)
        J0, kg m^2.
    std : float
        Relative 1 sigma of the principal moments.
    misalignment_deg : float
        Rms rotation angle of the principal axes, deg.

    Returns
    -------
    J : ndarray, shape (3, 3)
        kg m^2, symmetric positive definite.
    j : ndarray, shape (3,)
        Its principal moments, kg m^2 (in the order of the nominal's ``eigh``).
    phi : ndarray, shape (3,)
        The rotation vector of its principal axes from the nominal ones, rad.
    """
    j0, v0 = np.linalg.eigh(0.5 * (nominal + nominal.T))
    for _ in range(MAX_TRIES):
        j = j0 * (1.0 + std * rng.standard_normal(3))
        if j.min() > 0 and 2.0 * j.max() <= j.sum():
            break
    else:
        raise ParameterError("std", std, f"{MAX_TRIES} draws in a row broke the triangle inequality: too large")
    phi = math.radians(misalignment_deg) / math.sqrt(3.0) * rng.standard_normal(3)
    axes = quat_to_matrix(quat_from_rotvec(phi)) @ v0
    tensor = axes @ np.diag(j) @ axes.T
    return 0.5 * (tensor + tensor.T), j, phi


def redrawn_share(nominal: np.ndarray, std: float) -> tuple[float, np.ndarray]:
    """The share of :func:`draw_inertia_tensor`'s first draws that it would draw again (a principal
    moment <= 0, or j_max > j_a + j_b), on ``REDRAW_SAMPLES`` fixed standard normal triples, and the
    mean principal moments of the kept ones over the nominal's (the distortion; NaN if none is kept).

    Parameters
    ----------
    nominal : ndarray, shape (3, 3)
        J0, kg m^2.
    std : float
        Relative 1 sigma of the principal moments.
    """
    j0 = np.linalg.eigvalsh(0.5 * (nominal + nominal.T))
    j = j0 * (1.0 + std * np.random.default_rng(0).standard_normal((REDRAW_SAMPLES, 3)))
    kept = (j.min(axis=1) > 0) & (2.0 * j.max(axis=1) <= j.sum(axis=1))
    ratio = j[kept].mean(axis=0) / j0 if kept.any() else np.full(3, np.nan)
    return 1.0 - float(kept.mean()), ratio


def tilt_axis(rng: np.random.Generator, axis: np.ndarray, angle_deg: float) -> np.ndarray:
    """Each unit ``axis`` tilted by a rotation t perpendicular to it (rms angle ``angle_deg``, random
    direction): a' = a cos|t| + (t/|t| x a) sin|t| (Rodrigues, t . a = 0).

    Parameters
    ----------
    rng : numpy.random.Generator
    axis : ndarray, shape (3,) or (n, 3)
        Unit vectors.
    angle_deg : float
        Rms tilt, deg.
    """
    a = np.atleast_2d(np.asarray(axis, dtype=float))
    a = a / np.linalg.norm(a, axis=1, keepdims=True)
    helper = np.eye(3)[np.argmin(np.abs(a), axis=1)]
    e1 = np.cross(a, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(a, e1)
    t = math.radians(angle_deg) / math.sqrt(2.0) * rng.standard_normal((a.shape[0], 2))
    tilt = t[:, :1] * e1 + t[:, 1:] * e2
    angle = np.linalg.norm(tilt, axis=1, keepdims=True)
    unit = tilt / np.where(angle > 0, angle, 1.0)
    out = a * np.cos(angle) + np.cross(unit, a) * np.sin(angle)
    return out[0] if np.ndim(axis) == 1 else out


@dataclass(frozen=True)
class Dispersion:
    """One dispersed key.

    Parameters
    ----------
    key : str
        ``"section.key"`` of a numeric scenario key (a number, a three-vector, or actuators.axes).
    dist : str
        "normal", "uniform", "inertia_tensor" or "misalignment".
    mean, std : float or tuple of float, optional
        Normal: mean (default: the nominal value, or 1 if relative) and standard deviation (> 0);
        inertia_tensor: ``std`` is the relative sigma of the principal moments.
    low, high : float or tuple of float, optional
        Uniform: the bounds, low < high (per axis of a three-vector low <= high, low < high on at least one: an
        axis with low = high flies that value in every run, e.g. one wheel's speed dispersed, the others held).
    relative : bool
        mean/low/high are factors of the nominal value.
    misalignment_deg : float, optional
        inertia_tensor: rms rotation of the principal axes, deg (default 0).
    angle_deg : float, optional
        misalignment: rms angle, deg (> 0).
    """

    key: str
    dist: str
    mean: Any = None
    std: Any = None
    low: Any = None
    high: Any = None
    relative: bool = False
    misalignment_deg: float | None = None
    angle_deg: float | None = None

    def __post_init__(self) -> None:
        if self.dist not in DISTRIBUTIONS:
            raise ParameterError(f"{self.key}.dist", self.dist, f"must be one of {', '.join(DISTRIBUTIONS)}")
        for name in ("mean", "std", "low", "high"):
            value = getattr(self, name)
            if isinstance(value, list):
                value = tuple(value)
                object.__setattr__(self, name, value)
            if value is not None and not (_is_number(value) or _is_vector(value)):
                raise ParameterError(f"{self.key}.{name}", value, "must be a finite number or three of them")
        for name in ("misalignment_deg", "angle_deg"):
            value = getattr(self, name)
            if value is not None and not (_is_number(value) and value >= 0):
                raise ParameterError(f"{self.key}.{name}", value, "must be a finite angle >= 0 deg")
        if not isinstance(self.relative, bool):
            raise ParameterError(f"{self.key}.relative", self.relative, "must be true or false")
        given = {n for n in FIELDS[1:] if getattr(self, n) is not None and not (n == "relative" and not self.relative)}
        allowed = {"normal": {"mean", "std", "relative"}, "uniform": {"low", "high", "relative"},
                   "inertia_tensor": {"std", "misalignment_deg"}, "misalignment": {"angle_deg"}}[self.dist]
        if given - allowed:
            raise ParameterError(f"{self.key}", sorted(given - allowed), f"dist = {self.dist!r} takes only "
                                 f"{', '.join(sorted(allowed))}")
        if self.dist == "normal" and (self.std is None or not np.all(np.asarray(self.std) > 0)):
            raise ParameterError(f"{self.key}.std", self.std, "a normal dispersion needs std > 0")
        if self.dist == "uniform" and (self.low is None or self.high is None
                                       or not np.all(np.asarray(self.low) <= np.asarray(self.high))
                                       or not np.any(np.asarray(self.low) < np.asarray(self.high))):
            raise ParameterError(f"{self.key}.low", (self.low, self.high), "a uniform dispersion needs low < high "
                                 "(per axis low <= high, an axis with low = high held there, and low < high on one)")
        if self.dist == "inertia_tensor":
            if self.key != "spacecraft.hub_inertia":
                raise ParameterError(f"{self.key}.dist", self.dist, "inertia_tensor applies to spacecraft.hub_inertia")
            if not (_is_number(self.std) and self.std >= 0):
                raise ParameterError(f"{self.key}.std", self.std, "give the principal moments' relative sigma >= 0")
            if self.std == 0 and not self.misalignment_deg:
                raise ParameterError(f"{self.key}.std", self.std, "with no misalignment_deg nothing is dispersed: "
                                     "give std > 0 or misalignment_deg > 0")
        if self.dist == "misalignment" and not (self.angle_deg and self.angle_deg > 0):
            raise ParameterError(f"{self.key}.angle_deg", self.angle_deg, "a misalignment needs angle_deg > 0")

    def draw(self, rng: np.random.Generator, nominal: Any) -> Any:
        """One value as flown (the key's unit): a number (an integer key rounded), a three-tuple, a
        (3, 3) tensor as nested tuples, or the tilted wheel axes.

        Parameters
        ----------
        rng : numpy.random.Generator
        nominal : object
            The key's undispersed value (for ``inertia_tensor``: the hub's nominal tensor).
        """
        if self.dist == "inertia_tensor":
            tensor = draw_inertia_tensor(rng, np.asarray(nominal), self.std, self.misalignment_deg or 0.0)[0]
            return tuple(tuple(float(v) for v in row) for row in tensor)
        if self.dist == "misalignment":
            if self.key == "actuators.axes":
                return tuple(tuple(float(v) for v in a) for a in tilt_axis(rng, np.asarray(nominal), self.angle_deg))
            d = math.radians(self.angle_deg) / math.sqrt(3.0) * rng.standard_normal(3)
            q = quat_multiply(quat_from_rotvec(np.deg2rad(nominal)), quat_from_rotvec(d))
            return tuple(float(v) for v in np.rad2deg(quat_to_rotvec(q)))
        shape = () if _is_number(nominal) else (3,)
        base = np.asarray(nominal, dtype=float)
        if self.dist == "normal":
            mean = (np.asarray(self.mean, dtype=float) if self.mean is not None
                    else (np.ones(shape) if self.relative else base))
            value = rng.normal(mean, np.asarray(self.std, dtype=float), size=shape)
        else:
            value = rng.uniform(np.asarray(self.low, dtype=float), np.asarray(self.high, dtype=float), size=shape)
        value = value * base if self.relative else value
        if shape:
            return tuple(float(v) for v in value)
        if isinstance(nominal, (int, np.integer)):
            return int(round(float(value)))  # flown (and recorded) rounded
        return float(value)


@dataclass(frozen=True)
class Dispersions:
    """The ``[dispersions]`` section: the dispersed keys, in file order.

    Parameters
    ----------
    items : tuple of Dispersion
    columns : tuple of str
        The ``runs.csv`` columns of the flown values (a number: its key; a vector: ``key.x`` ...;
        a tensor: ``key.xx``, ``key.yy``, ``key.zz``, ``key.xy``, ``key.xz``, ``key.yz``; wheel
        axes: ``actuators.axes.1.x`` ...).
    """

    items: tuple[Dispersion, ...] = ()
    columns: tuple[str, ...] = ()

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
            The nominal scenario (for the keys, their nominal values and the hardware flown).
        """
        items, columns = [], []
        for key, spec in table.items():
            try:
                nominal = nominal_value(scenario, key)
                _refuse_inactive(scenario, key)
                kind = _kind(key, nominal)
            except ParameterError as exc:  # shown as the entry given, not as "key = None"
                if exc.key != key:
                    raise
                raise ParameterError(key, dict(spec) if isinstance(spec, Mapping) else spec, exc.reason) from None
            if not isinstance(spec, Mapping):
                raise ParameterError(key, spec, "must be an inline table, e.g. { dist = 'normal', std = 0.1 }")
            for name in spec:
                if name not in FIELDS:
                    raise ParameterError(f"{key}.{name}", spec[name], unknown_key(name, FIELDS))
            if "dist" not in spec:
                raise ParameterError(f"{key}.dist", None, f"give dist = one of {', '.join(DISTRIBUTIONS)}")
            item = Dispersion(key=key, **dict(spec))
            if item.dist == "misalignment" and not (key == "actuators.axes" or key.endswith("misalignment_deg")):
                raise ParameterError(f"{key}.dist", item.dist, "misalignment applies to actuators.axes and the "
                                     "sensors' *_misalignment_deg")
            if kind == "axes" and item.dist != "misalignment":
                raise ParameterError(f"{key}.dist", item.dist, "the wheel axes take dist = 'misalignment'")
            if kind == "scalar" and any(_is_vector(getattr(item, n)) for n in ("mean", "std", "low", "high")):
                raise ParameterError(key, dict(spec), "is a number: give one mean/std/low/high, not three")
            _refuse_distorted(item, nominal, scenario, spec)
            items.append(item)
            if item.dist == "inertia_tensor":
                columns += [f"{key}.{c}" for c in TENSOR_COLUMNS]
            elif kind == "axes":
                columns += [f"{key}.{i + 1}.{c}" for i in range(len(nominal)) for c in AXES]
            elif kind == "vector":
                columns += [f"{key}.{c}" for c in AXES]
            else:
                columns.append(key)
        tensor = [d.key for d in items if d.dist == "inertia_tensor"]
        also = [d.key for d in items if d.key in TENSOR_ALSO]
        if tensor and also:
            raise ParameterError(also[0], dict(table[also[0]]), f"{tensor[0]} has dist = 'inertia_tensor', which draws "
                                 "the whole hub tensor, its products of inertia too (the later one would fly, both "
                                 "be recorded): drop this dispersion (the tensor's misalignment_deg disperses the "
                                 f"products), or disperse {tensor[0]} with dist = 'normal' per axis")
        return cls(tuple(items), tuple(columns))

    def draw(self, rng: np.random.Generator, scenario) -> dict[str, Any]:
        """One value per dispersed key as it will fly, drawn in file order from ``rng``.

        Parameters
        ----------
        rng : numpy.random.Generator
        scenario : Scenario
            The nominal scenario.
        """
        out = {}
        for d in self.items:
            nominal = scenario.spacecraft.hub.tensor if d.dist == "inertia_tensor" else nominal_value(scenario, d.key)
            out[d.key] = d.draw(rng, nominal)
        return out

    def flat(self, values: Mapping[str, Any]) -> dict[str, float]:
        """The drawn values by ``runs.csv`` column (see ``columns``).

        Parameters
        ----------
        values : mapping
            :meth:`draw`'s output.
        """
        out: dict[str, float] = {}
        for d in self.items:
            value = values[d.key]
            if d.dist == "inertia_tensor":
                t = np.asarray(value)
                out.update(zip([f"{d.key}.{c}" for c in TENSOR_COLUMNS],
                               [float(t[i, j]) for i, j in ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))],
                               strict=True))
            elif d.key == "actuators.axes":
                out.update({f"{d.key}.{i + 1}.{c}": float(v) for i, a in enumerate(value)
                            for c, v in zip(AXES, a, strict=True)})
            elif isinstance(value, tuple):
                out.update({f"{d.key}.{c}": float(v) for c, v in zip(AXES, value, strict=True)})
            else:
                out[d.key] = value
        return out

    def to_dict(self) -> dict[str, dict]:
        """The section as JSON-ready data."""
        return {d.key: {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(d).items()
                        if k != "key" and v is not None and not (k == "relative" and v is False)}
                for d in self.items}


def _refuse_distorted(item: Dispersion, nominal: Any, scenario, spec: Mapping[str, Any]) -> None:
    """A dispersion that would not fly as declared is refused: a relative one of a zero nominal (an
    axis of it), an inertia tensor of which more than MAX_REDRAWN of the draws would be drawn again."""
    key = item.key
    if item.relative and item.dist in ("normal", "uniform"):
        values = np.atleast_1d(np.asarray(nominal, dtype=float))
        zero = [AXES[i] if values.size == 3 else "" for i in np.flatnonzero(values == 0.0)]
        if zero:
            where = ("it is 0" if values.size != 3 else f"its {zero[0]} axis is 0" if len(zero) == 1
                     else f"its {', '.join(zero)} axes are 0")
            raise ParameterError(key, dict(spec), f"relative = true draws nominal x factor, and {where} here "
                                 f"(nominal {_show_nominal(nominal)}): every run would fly 0; give the values in the "
                                 "key's own unit (relative = false)")
    if item.dist == "inertia_tensor":
        share, ratio = redrawn_share(scenario.spacecraft.hub.tensor, item.std)
        if share > MAX_REDRAWN:
            mean = "none kept" if np.isnan(ratio).all() else f"mean moments {np.round(ratio, 2).tolist()} x nominal"
            raise ParameterError(f"{key}.std", item.std, f"{100 * share:.0f} % of the draws would break positivity or "
                                 "the triangle inequality (j_max <= j_a + j_b) and be drawn again, so the moments "
                                 f"flown would not have the declared distribution ({mean}); at most "
                                 f"{100 * MAX_REDRAWN:g} % may be: give a smaller std (principal moments "
                                 f"{np.round(np.linalg.eigvalsh(scenario.spacecraft.hub.tensor), 6).tolist()} kg m^2)")


def _show_nominal(nominal: Any) -> str:
    return str(list(nominal)) if isinstance(nominal, tuple) else f"{nominal:g}"


def _refuse_inactive(scenario, key: str) -> None:
    """A key that cannot take effect in this scenario is refused, naming the section: the keys a
    campaign seeds, hardware the scenario does not fly, then what the scenario file may not give
    there either (:meth:`flexsat.app.scenario.Scenario.inactive_reason`: the inactive rules and the
    maneuver profile's derived keys)."""
    section, name = _split(key)
    if key in SEEDED:
        raise ParameterError(key, None, "a campaign gives each run its own noise seed; this key cannot be dispersed")
    if section == "sensors" and name not in MODAL_SENSORS and scenario.estimator.type == "truth":
        raise ParameterError(key, None, "[sensors] has no effect with [estimator] type = 'truth' (the controller "
                             "sees the true state): set [estimator] type = 'mekf' or drop the dispersion")
    if section == "estimator" and scenario.estimator.type == "truth":
        raise ParameterError(key, None, "[estimator] MEKF settings have no effect with [estimator] type = 'truth'")
    if section == "actuators" and name != "array_drive_rate_deg_s" and scenario.actuators.type != "reaction_wheels":
        raise ParameterError(key, None, "[actuators] wheel settings have no effect with [actuators] type = "
                             f"{scenario.actuators.type!r} (ideal torque): set type = 'reaction_wheels'")
    slew = scenario.maneuver
    if section == "maneuver" and slew is not None and name in ("max_rate_deg_s", "max_accel_deg_s2") \
            and slew.profile != "bang-coast-bang":
        raise ParameterError(key, None, f"[maneuver] {name} has no effect with profile = {slew.profile!r}")
    reason = scenario.inactive_reason(section, name)
    if reason:
        raise ParameterError(key, None, f"[{section}] {name} has no effect: {reason} (or drop the dispersion)")


def _split(key: str) -> tuple[str, str]:
    section, _, name = key.partition(".")
    if section not in SECTIONS or not name:
        raise ParameterError(key, None, f"name a scenario key as 'section.key', section one of "
                             f"{', '.join(SECTIONS)}")
    return section, name


def nominal_value(scenario, key: str) -> Any:
    """The undispersed value of ``"section.key"`` in ``scenario`` (a number, a three-vector, the
    wheel axes, or an error)."""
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
    if isinstance(value, list):
        value = tuple(value)
    try:
        _kind(key, value)
    except ParameterError:
        what = "not set in this scenario (None): give it a value to disperse it" if value is None else \
            f"{_short(value)} here"
        raise ParameterError(key, value, f"is not a number or a three-vector ({what}); only those, and "
                             f"actuators.axes, can be dispersed; [{section}] keys that can be dispersed here: "
                             f"{', '.join(dispersible(scenario, section)) or 'none'}") from None
    return value


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def dispersible(scenario, section: str) -> tuple[str, ...]:
    """The keys of one section whose value in ``scenario`` can be dispersed (a number, three, or the
    wheel axes), in declaration order.

    Parameters
    ----------
    scenario : Scenario
    section : str
        A name of :data:`SECTIONS`.
    """
    if section == "spacecraft":
        values = scenario.spacecraft.parameters()
    elif section == "controller":
        loop, own = scenario.controller.loop, scenario.controller.params
        values = {n: getattr(loop, n) for n in field_names(type(loop))} | {n: getattr(own, n)
                                                                          for n in field_names(type(own))}
    else:
        target = getattr(scenario, section)
        values = {n: getattr(target, n) for n in field_names(type(target))} if target is not None else {}
    out = []
    for name, value in values.items():
        value = tuple(value) if isinstance(value, list) else value
        key = f"{section}.{name}"
        if key not in SEEDED and (_is_number(value) or _is_vector(value) or key == "actuators.axes"):
            out.append(name)
    return tuple(out)


def apply(scenario, values: Mapping[str, Any]):
    """``scenario`` with the drawn values put in (each section re-validated).

    Parameters
    ----------
    scenario : Scenario
    values : mapping
        ``"section.key"`` -> value as flown (:meth:`Dispersions.draw`).
    """
    by_section: dict[str, dict[str, Any]] = {}
    for key, value in values.items():
        section, name = _split(key)
        if key == "spacecraft.hub_inertia" and isinstance(value, tuple) and isinstance(value[0], tuple):
            t = np.asarray(value)
            by_section.setdefault(section, {}).update(
                hub_inertia=tuple(float(v) for v in np.diag(t)),
                hub_products_of_inertia=(float(t[0, 1]), float(t[0, 2]), float(t[1, 2])))
            continue
        by_section.setdefault(section, {})[name] = value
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
