"""Structural filters on the controller's torque command: ``[controller] filters``.

A cascade of discrete filters, the same on each of the three axes, applied to the whole torque
command T_k = T_ff,k + v_k the controller issues (feed-forward and feedback together: one place, for
every controller type, open loop included). The command the filter puts out is what the actuators
get, what the Kalman filter's prior and the Smith predictor are fed (the torque really commanded,
so the estimator's prediction stays that of the plant) and what the margins see in series with the
law (:meth:`flexsat.controllers.design.Observer.feedback`, :func:`series`).

Each filter is defined in continuous time, at f = ``frequency_hz`` (omega = 2 pi f, rad/s):

notch (``width_hz``, ``depth_db``)
    H(s) = (s^2 + 2 zeta_z omega s + omega^2) / (s^2 + 2 zeta_p omega s + omega^2),
    zeta_p = width_hz / (2 frequency_hz), zeta_z = zeta_p 10^(-depth_db / 20):
    |H(j omega)| = zeta_z / zeta_p, an attenuation of ``depth_db`` dB (> 0) at f, H(0) = H(inf) = 1;
    ``width_hz`` is the distance between the two frequencies where |H| = 1 / sqrt 2 for an infinitely
    deep notch (zeta_z = 0: omega_2 - omega_1 = 2 zeta_p omega exactly); a finite depth narrows that.
lowpass, ``order`` 1
    H(s) = omega / (s + omega): -3.0103 dB (|H| = 1 / sqrt 2) at f.
lowpass, ``order`` 2 (``damping`` zeta, default 1 / sqrt 2: Butterworth)
    H(s) = omega^2 / (s^2 + 2 zeta omega s + omega^2): |H(j omega)| = 1 / (2 zeta) at f.

Each is discretised by the bilinear (Tustin) transform prewarped at f,
s = (omega / tan(omega dt / 2)) (z - 1) / (z + 1), so that H_d(exp(j omega dt)) = H(j omega) exactly:
the notch's depth and the lowpass's gain at f hold in the sampled loop (other frequencies are warped,
omega_a = (2 / dt) tan(omega_d dt / 2) scaled to meet at f). Frequencies at or above the Nyquist rate
1 / (2 dt) are refused.

The cascade is one discrete state space per axis (:class:`CommandFilter`):

    x_f,k+1 = A_f x_f,k + B_f T_k,   T_f,k = C_f x_f,k + D_f T_k,

its state (m per axis, 3 m in all, axis-major: [x's m, y's m, z's m]) part of the controller's memory,
zero at the run's start. The step is written once (:func:`filter_step`) on an array namespace
(:mod:`flexsat.hardware.arrays`): the Python loop's controllers call it on numpy, the compiled stages
(:mod:`flexsat.controllers.stages`) on casadi symbols.

>>> f = CommandFilter.build((FilterSpec("notch", 2.0, width_hz=0.5, depth_db=20.0),), 0.1)
>>> round(float(20 * np.log10(abs(f.response(np.array([2 * np.pi * 2.0]))[0]))), 9)
-20.0
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flexsat.common.params import ParameterError, between, int_range, param, unknown_key, validate

__all__ = ["FilterSpec", "CommandFilter", "parse_filters", "filter_step", "series", "FILTER_TYPES"]

#: The filter types and the keys each takes (besides ``type`` and ``frequency_hz``).
FILTER_TYPES = {"notch": ("width_hz", "depth_db"), "lowpass": ("order", "damping")}
#: The most filters in one cascade.
MAX_FILTERS = 16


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


def _siso(b: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, ...]:
    """(A, B, C, D) of one biquad (or first-order section: b2 = a2 = 0) in controllable canonical form."""
    order = 2 if (a[2] != 0.0 or b[2] != 0.0) else 1  # a first-order section has b2 = a2 = 0 exactly
    d = np.array([[b[0]]])
    if order == 1:
        return np.array([[-a[1]]]), np.array([[1.0]]), np.array([[b[1] - a[1] * b[0]]]), d
    return (np.array([[-a[1], -a[2]], [1.0, 0.0]]), np.array([[1.0], [0.0]]),
            np.array([[b[1] - a[1] * b[0], b[2] - a[2] * b[0]]]), d)


def _cascade(first: tuple[np.ndarray, ...], second: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
    """The series connection: ``first``'s output into ``second``'s input."""
    a1, b1, c1, d1 = first
    a2, b2, c2, d2 = second
    n1, n2 = a1.shape[0], a2.shape[0]
    a = np.zeros((n1 + n2, n1 + n2))
    a[:n1, :n1], a[n1:, :n1], a[n1:, n1:] = a1, b2 @ c1, a2
    return a, np.vstack([b1, b2 @ d1]), np.hstack([d2 @ c1, c2]), d2 @ d1


def filter_step(ops, a, b, c, d, x, u):
    """One step of the filter cascade on the array namespace ``ops`` (:mod:`flexsat.hardware.arrays`):
    (T_f,k = C_f x_f,k + D_f T_k, x_f,k+1 = A_f x_f,k + B_f T_k), the one definition both loops use.

    Parameters
    ----------
    ops : SimpleNamespace
        :data:`flexsat.hardware.arrays.NUMPY` or :func:`flexsat.hardware.arrays.casadi_arrays`.
    a, b, c, d : matrix
        The cascade's (A_f, B_f, C_f, D_f) on three axes.
    x : vector
        Its state x_f,k.
    u : vector, shape (3,)
        The command T_k, N m.
    """
    return ops.mtimes(c, x) + ops.mtimes(d, u), ops.mtimes(a, x) + ops.mtimes(b, u)


@dataclass
class CommandFilter:
    """The cascade on three axes (the module docstring): its matrices, its specs and its state.

    Attributes
    ----------
    a, b, c, d : ndarray
        A_f (3 m, 3 m), B_f (3 m, 3), C_f (3, 3 m), D_f (3, 3): kron(I_3, the single-axis cascade).
    dt : float
        The control interval it was discretised for, s.
    specs : tuple of FilterSpec
    state : ndarray, shape (3 m,)
        x_f,k, axis-major.
    """

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    dt: float
    specs: tuple = ()
    state: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @classmethod
    def build(cls, specs, dt: float) -> CommandFilter | None:
        """The cascade of ``specs`` (in order) at the interval ``dt``; None for no filter.

        Parameters
        ----------
        specs : sequence of FilterSpec
        dt : float
            s.
        """
        specs = tuple(specs or ())
        if not specs:
            return None
        siso = None
        for spec in specs:
            part = _siso(*spec.discrete(dt))
            siso = part if siso is None else _cascade(siso, part)
        eye = np.eye(3)
        a, b, c, d = (np.kron(eye, m) for m in siso)
        return cls(a, b, c, d, float(dt), specs, np.zeros(a.shape[0]))

    @property
    def order(self) -> int:
        """m, the states per axis."""
        return self.a.shape[0] // 3

    def reset(self) -> None:
        """Zero state (a run's start)."""
        self.state = np.zeros(self.a.shape[0])

    def step(self, torque: np.ndarray) -> np.ndarray:
        """The filtered command T_f,k of the command ``torque`` (N m), the state advanced to k + 1."""
        from flexsat.hardware.arrays import NUMPY

        out, self.state = filter_step(NUMPY, self.a, self.b, self.c, self.d, self.state, np.asarray(torque, float))
        return out

    def response(self, omega: np.ndarray) -> np.ndarray:
        """The single-axis H_d(exp(j omega dt)) at each omega (rad/s), complex, shape (n,)."""
        z = np.exp(1j * np.asarray(omega, dtype=float) * self.dt)
        m = self.order
        a, b, c, d = self.a[:m, :m], self.b[:m, :1], self.c[:1, :m], self.d[0, 0]
        return np.array([(c @ np.linalg.solve(zk * np.eye(m) - a, b))[0, 0] + d for zk in z])

    def to_statespace(self):
        """The cascade as a discrete python-control ``StateSpace`` (dt), inputs ``T_cmd_x, T_cmd_y, T_cmd_z``
        (the controller's command, N m), outputs ``T_x, T_y, T_z`` (the plant's inputs, as
        ``ReducedModel.to_statespace`` names them), states ``filter_<axis>_<j>``: for
        ``control.interconnect`` with the plant by name."""
        import control

        states = [f"filter_{ax}_{j}" for ax in "xyz" for j in range(self.order)]
        return control.ss(self.a, self.b, self.c, self.d, self.dt, inputs=[f"T_cmd_{ax}" for ax in "xyz"],
                          outputs=[f"T_{ax}" for ax in "xyz"], states=states, name="structural_filter")

    def summary(self) -> dict:
        """What ``summary.json`` records: the specs, states per axis and the discrete matrices' size."""
        return {"filters": [s.to_dict() for s in self.specs], "states_per_axis": self.order,
                "applied_to": "torque command (feed-forward + feedback)"}


def series(fb, filt: CommandFilter | None):
    """A :class:`flexsat.controllers.design.Feedback` with the filter in series at its output (v_f = F v):
    for a law without an estimator (the PD); the observer's law puts the filter inside
    (:meth:`flexsat.controllers.design.Observer.feedback`), as it feeds its estimator the filtered command.

    Parameters
    ----------
    fb : Feedback
    filt : CommandFilter or None
    """
    import dataclasses

    if filt is None:
        return fb
    nc, nf = fb.a.shape[0], filt.a.shape[0]
    a = np.zeros((nc + nf, nc + nf))
    a[:nc, :nc] = fb.a
    a[nc:, :nc] = filt.b @ fb.c
    a[nc:, nc:] = filt.a
    b = np.vstack([fb.b, filt.b @ fb.d])
    c = np.hstack([filt.d @ fb.c, filt.c])
    return dataclasses.replace(fb, a=a, b=b, c=c, d=filt.d @ fb.d)
