"""The structural filters' specification: ``[controller] filters`` (keys, checks, the continuous-time
definitions and their Tustin discretisation). The filters' state space, their step on numpy and casadi and
their place in the loop are :mod:`flexsat.controllers.filters` (whose docstring states the formulas); the
spec lives here, beside :class:`flexsat.sim.simulator.ControlLoop` that holds it, below the controllers.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..common.params import ParameterError, between, int_range, param, unknown_key, validate

__all__ = ["FilterSpec", "parse_filters", "FILTER_TYPES", "FILTER_ON", "MAX_FILTERS"]

#: The filter types and the keys each takes (besides ``type`` and ``frequency_hz``).
FILTER_TYPES = {"notch": ("width_hz", "depth_db"), "lowpass": ("order", "damping")}
#: The most filters in one cascade.
MAX_FILTERS = 16
#: Where the cascade F acts (``[controller] filter_on``), and what that is: on the whole command T_k = T_ff,k + v_k
#: ("command", the default), or on the feedback v_k only, the feed-forward bypassing it ("feedback": a
#: two-degree-of-freedom structure). The loop margins are the same for both: the feed-forward is exogenous.
#: T = F(T_ff + v) and T = T_ff + F(v) respectively.
FILTER_ON = {"command": "torque command (feed-forward + feedback)",
             "feedback": "feedback only (the feed-forward bypasses it)"}


@dataclass(frozen=True)
class FilterSpec:
    """One filter of ``[controller] filters`` (see the module docstring for the formulas).

    Parameters
    ----------
    type : str
        "notch" or "lowpass".
    frequency_hz : float
        The notch's centre or the lowpass's corner f, Hz (below the control rate's Nyquist rate).
    width_hz : float, optional
        The notch's width, Hz (zeta_p = width_hz / (2 frequency_hz)); notch only, required.
    depth_db : float, optional
        The notch's attenuation at f, dB, > 0 (|H| = 10^(-depth_db / 20)); notch only, required.
    order : int, optional
        The lowpass's order, 1 or 2 (default 2); lowpass only.
    damping : float, optional
        The second-order lowpass's damping ratio zeta (default 1 / sqrt 2); order 2 only.
    """

    type: str = param("notch", "", "filter type", choices=tuple(FILTER_TYPES))
    frequency_hz: float = param(1.0, "Hz", "notch centre or lowpass corner frequency", between(0, 1e4, open_lo=True))
    width_hz: float | None = param(None, "Hz", "notch width (zeta_p = width_hz / (2 frequency_hz))",
                                   between(0, 1e4, open_lo=True))
    depth_db: float | None = param(None, "dB", "notch attenuation at its frequency (> 0)",
                                   between(0, 300, open_lo=True))
    order: int | None = param(None, "-", "lowpass order", int_range(1, 2))
    damping: float | None = param(None, "-", "second-order lowpass damping ratio", between(0, 10, open_lo=True))

    def __post_init__(self) -> None:
        validate(self)
        own = FILTER_TYPES[self.type]
        for key in ("width_hz", "depth_db", "order", "damping"):
            value = getattr(self, key)
            if value is not None and key not in own:
                raise ParameterError(key, value, f"not a key of a {self.type} filter (its keys: type, frequency_hz, "
                                     f"{', '.join(own)})")
        if self.type == "notch":
            for key in own:
                if getattr(self, key) is None:
                    raise ParameterError(key, None, "required for a notch (type, frequency_hz, width_hz, depth_db)")
        else:
            if self.order is None:
                object.__setattr__(self, "order", 2)
            if self.order == 1 and self.damping is not None:
                raise ParameterError("damping", self.damping, "a first-order lowpass has no damping (order = 2 has)")
            if self.order == 2 and self.damping is None:
                object.__setattr__(self, "damping", 1.0 / math.sqrt(2.0))

    def to_dict(self) -> dict[str, Any]:
        """The filter as its TOML table (only the keys of its type)."""
        return {"type": self.type, "frequency_hz": self.frequency_hz,
                **{k: getattr(self, k) for k in FILTER_TYPES[self.type] if getattr(self, k) is not None}}

    def continuous(self) -> tuple[np.ndarray, np.ndarray]:
        """(numerator, denominator) of H(s), coefficients of s^2, s, 1 (the module docstring's formulas)."""
        w = 2 * math.pi * self.frequency_hz
        if self.type == "notch":
            zp = self.width_hz / (2 * self.frequency_hz)
            zz = zp * 10 ** (-self.depth_db / 20)
            return np.array([1.0, 2 * zz * w, w * w]), np.array([1.0, 2 * zp * w, w * w])
        if self.order == 1:
            return np.array([0.0, 0.0, w]), np.array([0.0, 1.0, w])
        return np.array([0.0, 0.0, w * w]), np.array([1.0, 2 * self.damping * w, w * w])

    def discrete(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """(b, a) of H_d(z) = (b0 + b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2) (a[0] = 1; b2 = a2 = 0 for the
        first-order lowpass), by Tustin's transform prewarped at f: s = k (z - 1) / (z + 1),
        k = omega / tan(omega dt / 2).

        Parameters
        ----------
        dt : float
            The control interval, s.
        """
        w = 2 * math.pi * self.frequency_hz
        k = w / math.tan(w * dt / 2)
        first = self.type == "lowpass" and self.order == 1
        out = []
        for c2, c1, c0 in self.continuous():
            if first:  # times (z + 1): coefficients of z, 1 (b2 = a2 = 0)
                out.append(np.array([c1 * k + c0, c0 - c1 * k, 0.0]))
            else:  # times (z + 1)^2: coefficients of z^2, z, 1
                out.append(np.array([c2 * k * k + c1 * k + c0, 2 * (c0 - c2 * k * k), c2 * k * k - c1 * k + c0]))
        b, a = out
        return b / a[0], a / a[0]


def parse_filters(value: Any, rate_hz: float, key: str = "filters") -> tuple[FilterSpec, ...]:
    """``[controller] filters`` as FilterSpecs: an array of tables (or FilterSpecs), each refused naming
    ``filters[i].key``: an unknown type or key, a missing or out-of-range value, a frequency at or above
    the Nyquist rate rate_hz / 2.

    Parameters
    ----------
    value : sequence of mapping or FilterSpec
    rate_hz : float
        The control rate, Hz.
    key : str
        The name refusals use.
    """
    if value is None:
        return ()
    if isinstance(value, (str, bytes, Mapping)) or not hasattr(value, "__len__"):
        raise ParameterError(key, value, "must be an array of tables, e.g. [{ type = \"notch\", frequency_hz = 3.7, "
                             "width_hz = 1.0, depth_db = 20 }]")
    if len(value) > MAX_FILTERS:
        raise ParameterError(key, f"{len(value)} filters", f"at most {MAX_FILTERS}")
    out = []
    names = ("type", "frequency_hz", "width_hz", "depth_db", "order", "damping")
    for i, entry in enumerate(value):
        where = f"{key}[{i}]"
        if not isinstance(entry, FilterSpec):
            if not isinstance(entry, Mapping):
                raise ParameterError(where, entry, "must be a table { type = ..., frequency_hz = ..., ... }")
            for k in entry:
                if k not in names:
                    raise ParameterError(f"{where}.{k}", entry[k], unknown_key(str(k), names))
            if "type" not in entry:
                raise ParameterError(f"{where}.type", None, f"required: one of {', '.join(FILTER_TYPES)}")
            if "frequency_hz" not in entry:
                raise ParameterError(f"{where}.frequency_hz", None, "required (Hz)")
            try:
                entry = FilterSpec(**entry)
            except ParameterError as exc:
                raise ParameterError(f"{where}.{exc.key}", exc.value, exc.reason) from None
        nyquist = rate_hz / 2
        if not entry.frequency_hz < nyquist:
            raise ParameterError(f"{where}.frequency_hz", entry.frequency_hz,
                                 f"must be below the Nyquist rate {nyquist:g} Hz (rate_hz = {rate_hz:g})")
        out.append(entry)
    return tuple(out)
