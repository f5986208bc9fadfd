"""Slew references: the ``[maneuver]`` section's profiles.

``profile`` is one of

``quintic`` (default)
    A rest-to-rest slew of ``angle`` about a fixed body axis n over ``duration`` T:
    s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5, tau = t / T, zero rate and acceleration at both ends;
    theta(t) = angle s(tau), omega = n theta', alpha = n theta''.
``bang-coast-bang``
    The shortest rest-to-rest eigenaxis slew within ``max_rate_deg_s`` w and ``max_accel_deg_s2`` a:
    accelerate at a to the peak rate w_p = min(w, sqrt(|angle| a)), coast, decelerate at a; it
    lasts T = |angle| / w_p + w_p / a (triangular, 2 sqrt(|angle| / a), when w is not reached).
``step``
    The target from t = 0 (rate and acceleration zero; T = 0: the maneuver ends at once).
``table``
    A user time series (``table`` = a CSV with header ``t,qx,qy,qz,qw`` and optionally
    ``wx,wy,wz``, or an NPZ with ``t`` (n,), ``quaternion`` (n, 4) and optionally ``rate`` (n, 3)):
    scalar-last quaternions relative to the initial attitude, slerped between samples; the body
    rate, rad/s, interpolated linearly (when absent, from the quaternion increments,
    omega_k+1/2 = log(q_k^-1 q_k+1) / (t_k+1 - t_k), averaged at the samples); the acceleration is
    the rate's gradient. Before the first sample the reference holds it, after the last it holds
    the last at rest; T is the last time, the target the last quaternion.

The reference attitude is R_ref(t) relative to the initial attitude.

>>> slew = Slew(axis=(0, 1, 0), angle_deg=30.0, duration=75.0)
>>> round(float(slew.angle_profile(75.0)[0]), 6)  # theta at the end, rad
0.523599
>>> bcb = Slew(angle_deg=30.0, profile="bang-coast-bang", max_rate_deg_s=1.0, max_accel_deg_s2=0.1)
>>> bcb.duration  # 30 / 1 + 1 / 0.1
40.0
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..common.params import ParameterError, between, param, validate
from ..common.rotations import quat_conjugate, quat_from_rotvec, quat_multiply, quat_to_rotvec
from .feedforward import reference_torque

PROFILES = ("quintic", "bang-coast-bang", "step", "table")
#: The profiles whose duration follows from their other keys.
DERIVED_DURATION = ("bang-coast-bang", "step", "table")

__all__ = ["Slew", "ReferenceSample"]


@dataclass(frozen=True, slots=True)
class ReferenceSample:
    """The reference at one time.

    Parameters
    ----------
    quaternion : ndarray, shape (4,)
        Reference attitude relative to the initial one (scalar-last unit quaternion).
    rate : ndarray, shape (3,)
        Body rate, rad/s.
    acceleration : ndarray, shape (3,)
        Body angular acceleration, rad/s^2.
    """

    quaternion: np.ndarray
    rate: np.ndarray
    acceleration: np.ndarray


_angle_range = between(-180.0, 180.0, note="deg")


def _nonzero(value: tuple[float, float, float]) -> str | None:
    return None if any(value) else "must be a non-zero 3-vector in body axes"


#: A slew axis: any non-zero direction (normalised where used), each component of at most 1e3.
_nonzero_axis = between(-1e3, 1e3, also=_nonzero)


#: How many time grids' references a :class:`Slew` remembers (:meth:`Slew.references`).
REFERENCE_MEMO = 4
#: The instants over a slew its whole-slew checks sample (:meth:`Slew.check_times`).
CHECK_POINTS = 2001


@dataclass(frozen=True)
class Slew:
    """A slew reference: the ``[maneuver]`` section of a scenario (module docstring).

    Parameters
    ----------
    axis : tuple of float
        Body-frame rotation axis (normalised on construction; a table's: from its last quaternion).
    angle_deg : float
        Slew angle, deg, in [-180, 180] (a table's: from its last quaternion).
    duration : float, optional
        T, s: given for ``quintic`` (default 75 s); ``bang-coast-bang``: the shortest within the
        limits; ``step``: 0; ``table``: its last time.
    profile : str
        "quintic", "bang-coast-bang", "step" or "table".
    max_rate_deg_s, max_accel_deg_s2 : float, optional
        ``bang-coast-bang``'s rate (deg/s) and acceleration (deg/s^2) limits.
    table : str, optional
        ``table``'s CSV or NPZ file.
    """

    axis: tuple[float, float, float] = param((0.0, 1.0, 0.0), "-", "slew axis, body frame", _nonzero_axis)
    angle_deg: float = param(30.0, "deg", "slew angle", _angle_range)
    duration: float | None = param(None, "s", "slew (reference) duration (quintic; default 75 s)",
                                   between(0.01, 1e6))
    profile: str = param("quintic", "", "reference profile", choices=PROFILES)
    max_rate_deg_s: float | None = param(None, "deg/s", "bang-coast-bang rate limit", between(1e-6, 1e4))
    max_accel_deg_s2: float | None = param(None, "deg/s^2", "bang-coast-bang acceleration limit",
                                           between(1e-8, 1e4))
    table: str | None = param(None, "", "table profile: CSV or NPZ of t, quaternion (and rate)")
    _samples: Any = field(default=None, init=False, compare=False, repr=False)
    #: :meth:`references` of the last ``REFERENCE_MEMO`` time grids (read-only arrays; not pickled)
    _memo: dict = field(default_factory=dict, init=False, compare=False, repr=False)

    def __post_init__(self) -> None:
        if self.profile in DERIVED_DURATION:  # derived below (a copy by dataclasses.replace carries the old one)
            object.__setattr__(self, "duration", None)
        validate(self)
        axis = np.asarray(self.axis)
        scaled = axis / np.max(np.abs(axis))  # no overflow for huge components
        object.__setattr__(self, "axis", tuple(float(v) for v in scaled / np.linalg.norm(scaled)))
        p = self.profile
        limits = (self.max_rate_deg_s, self.max_accel_deg_s2)
        names = ("max_rate_deg_s", "max_accel_deg_s2")
        if p != "bang-coast-bang" and any(v is not None for v in limits):
            given = next(i for i, v in enumerate(limits) if v is not None)  # the key given, not its pair
            raise ParameterError(names[given], limits[given], f"the rate and acceleration limits belong to profile = "
                                 f"'bang-coast-bang', not {p!r}")
        if p != "table" and self.table is not None:
            raise ParameterError("table", self.table, f"a table belongs to profile = 'table', not {p!r}")
        if p == "quintic":
            duration = 75.0 if self.duration is None else self.duration
            if not duration > 0:
                raise ParameterError("duration", self.duration, "must be > 0 s for a quintic slew")
        elif p == "bang-coast-bang":
            if any(v is None for v in limits):
                missing = next(i for i, v in enumerate(limits) if v is None)
                raise ParameterError(names[missing], None, "profile = 'bang-coast-bang' needs max_rate_deg_s and "
                                     "max_accel_deg_s2 (give it)")
            duration = _bcb_times(self.angle, math.radians(limits[0]), math.radians(limits[1]))[2]
        elif p == "step":
            duration = 0.0
        else:
            if self.table is None:
                raise ParameterError("table", None, "profile = 'table' needs table = a CSV or NPZ file")
            samples = self._samples if self._samples is not None else _read_table(self.table)
            object.__setattr__(self, "_samples", samples)
            duration = float(samples[0][-1])
            final = quat_to_rotvec(samples[1][-1])
            angle = float(np.linalg.norm(final))
            if angle > 0:
                object.__setattr__(self, "axis", tuple(float(v) for v in final / angle))
            object.__setattr__(self, "angle_deg", math.degrees(angle))
        object.__setattr__(self, "duration", float(duration))

    @classmethod
    def from_degrees(cls, axis, angle_deg: float, duration: float) -> Slew:
        """A slew of ``angle_deg`` degrees about ``axis`` over ``duration`` seconds.

        Parameters
        ----------
        axis : sequence of float
            Body-frame axis.
        angle_deg : float
            deg.
        duration : float
            s.
        """
        return cls(tuple(axis), angle_deg, duration)

    @classmethod
    def from_radians(cls, axis, angle: float, duration: float) -> Slew:
        """A slew of ``angle`` radians about ``axis`` over ``duration`` seconds.

        Parameters
        ----------
        axis : sequence of float
            Body-frame axis.
        angle : float
            rad, in [-pi, pi].
        duration : float
            s.
        """
        if not np.isfinite(angle) or abs(angle) > np.pi:
            raise ParameterError("angle", angle, "must be in [-pi, pi] rad")
        return cls(tuple(axis), float(np.rad2deg(angle)), duration)

    @property
    def angle(self) -> float:
        """The slew angle, rad."""
        return float(np.deg2rad(self.angle_deg))

    @property
    def eigenaxis(self) -> bool:
        """True when the reference turns about the fixed ``axis`` (every profile but ``table``)."""
        return self.profile != "table"

    def angle_profile(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """theta (rad), theta' (rad/s), theta'' (rad/s^2) about ``axis`` at times ``t`` (s), each shaped
        like t (eigenaxis profiles only).

        Parameters
        ----------
        t : float or ndarray
            s.
        """
        t = np.asarray(t, dtype=float)
        if self.profile == "quintic":
            tau = np.clip(t / self.duration, 0.0, 1.0)
            inside = (t > 0) & (t < self.duration)
            s = tau**3 * (10 - 15 * tau + 6 * tau**2)
            ds = 30 * tau**2 * (1 - tau) ** 2 / self.duration
            dds = 60 * tau * (1 - tau) * (1 - 2 * tau) / self.duration**2
            return self.angle * s, self.angle * ds * inside, self.angle * dds * inside
        if self.profile == "step":
            return np.where(t >= 0, self.angle, 0.0), np.zeros_like(t), np.zeros_like(t)
        if self.profile == "bang-coast-bang":
            return self._bcb(t)
        raise ValueError("profile = 'table' has no single-axis angle profile: use references(t)")

    def _bcb(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        a = math.radians(self.max_accel_deg_s2)
        peak, t1, total = _bcb_times(self.angle, math.radians(self.max_rate_deg_s), a)
        sign, big = math.copysign(1.0, self.angle), abs(self.angle)
        tc = np.clip(t, 0.0, total)
        up, down = tc < t1, tc > total - t1
        theta = np.where(up, 0.5 * a * tc**2, np.where(down, big - 0.5 * a * (total - tc) ** 2,
                                                        0.5 * a * t1**2 + peak * (tc - t1)))
        rate = np.where(up, a * tc, np.where(down, a * (total - tc), peak))
        acc = np.where(up, a, np.where(down, -a, 0.0))
        inside = (t > 0) & (t < total)
        return sign * theta, sign * rate * inside, sign * acc * inside

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_memo"] = {}  # a pickled slew (a campaign's scenario sent to the workers) carries no memo
        return state

    def check_times(self) -> np.ndarray:
        """The instants the whole-slew checks sample, s: ``CHECK_POINTS`` over [0, duration] (a table's own
        samples added): the peak reference torque and wheel momentum before a run, the peak rate of the
        stepper's rate bound."""
        grid = np.linspace(0.0, self.duration, CHECK_POINTS)
        return np.union1d(grid, self._samples[0]) if self.profile == "table" else grid

    def references(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The reference at many times at once: quaternions (n, 4), rates (n, 3), accelerations (n, 3),
        read-only (the last ``REFERENCE_MEMO`` grids are remembered: a run asks for its instants' reference
        for the loop, the rate bound, the preflight checks and the controller's sequence).

        Parameters
        ----------
        t : ndarray, shape (n,)
            s.
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        key = t.tobytes()
        out = self._memo.get(key)
        if out is None:
            out = self._references(t)
            for a in out:
                a.flags.writeable = False
            if len(self._memo) >= REFERENCE_MEMO:
                self._memo.pop(next(iter(self._memo)))
            self._memo[key] = out
        return out

    def _references(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`references`, computed."""
        if self.profile == "table":
            return _table_references(self._samples, t)
        # an eigenaxis profile is at rest before t = 0 and from t = duration on: evaluated where it moves
        # and at one instant of each rest, which fills the rest (the same numbers, elementwise: a long
        # run's hour after the slew costs a copy, not the profile and a quaternion per instant)
        if t.size < 2 or not (t[0] < 0.0 or t[-1] >= self.duration) or not np.all(t[1:] >= t[:-1]):
            return self._eigenaxis(t)  # all moving, or not in time order (or a NaN)
        start, stop = np.searchsorted(t, [0.0, self.duration])  # t[:start] < 0 <= t[start:stop] < duration
        sampled = self._eigenaxis(np.concatenate([t[start:stop], [-1.0, self.duration]]))
        out = []
        for a in sampled:
            full = np.tile(a[-1], (t.size, 1))  # (a row broadcast into a slice is ~5x slower than tile)
            full[:start], full[start:stop] = a[-2], a[:-2]
            out.append(full)
        return tuple(out)

    def _eigenaxis(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`references` of an eigenaxis profile at every time of ``t`` (s)."""
        theta, rate, acc = self.angle_profile(t)
        n = np.asarray(self.axis)
        return quat_from_rotvec(theta[:, None] * n), rate[:, None] * n, acc[:, None] * n

    def at(self, t: float) -> ReferenceSample:
        """The reference at time ``t``.

        Parameters
        ----------
        t : float
            s.
        """
        q, rate, acc = self.references(np.array([t]))
        return ReferenceSample(q[0], rate[0], acc[0])

    def required_torque(self, inertia: np.ndarray, t: np.ndarray, wheel_momentum: np.ndarray | None = None
                        ) -> np.ndarray:
        """Torque a rigid body of inertia I carrying wheel momentum h_w needs to follow the reference:
        Euler's equation with internal momentum T = I alpha_ref + omega_ref x (I omega_ref + h_w)
        (:func:`flexsat.model.feedforward.reference_torque` at the reference's rate), shape (n, 3), N m.

        Parameters
        ----------
        inertia : ndarray, shape (3, 3)
            kg m^2, body axes, about the centre of mass.
        t : ndarray, shape (n,)
            s.
        wheel_momentum : ndarray, shape (n, 3), optional
            h_w at those times, N m s, body axes (None: zero, ideal torque).
        """
        _, rate, acc = self.references(t)
        return reference_torque(inertia, acc, rate, wheel_momentum)

    @property
    def final_quaternion(self) -> np.ndarray:
        """The target attitude (scalar-last quaternion), shape (4,)."""
        if self.profile == "table":
            return np.array(self._samples[1][-1])
        return quat_from_rotvec(np.asarray(self.axis) * self.angle)

    @property
    def final_rotvec(self) -> np.ndarray:
        """The target attitude as a rotation vector, rad, shape (3,)."""
        if self.profile == "table":
            return quat_to_rotvec(self._samples[1][-1])
        return np.asarray(self.axis) * self.angle

    def peak_acceleration(self) -> float:
        """max |theta''|, rad/s^2: 10 sqrt(3) / 3 |angle| / T^2 (quintic), a (bang-coast-bang), the
        table's largest |alpha|; a step's is unbounded (inf)."""
        if self.profile == "quintic":
            return 10.0 * np.sqrt(3.0) / 3.0 * abs(self.angle) / self.duration**2
        if self.profile == "bang-coast-bang":
            return math.radians(self.max_accel_deg_s2) if self.angle else 0.0
        if self.profile == "step":
            return math.inf if self.angle else 0.0
        return float(np.linalg.norm(self._samples[3], axis=1).max())


def _bcb_times(angle: float, rate: float, accel: float) -> tuple[float, float, float]:
    """Peak rate (rad/s), acceleration time t1 (s) and total time T (s) of the shortest rest-to-rest
    slew of ``angle`` (rad) within ``rate`` (rad/s) and ``accel`` (rad/s^2)."""
    big = abs(angle)
    peak = min(rate, math.sqrt(big * accel))
    if peak == 0.0:
        return 0.0, 0.0, 0.0
    t1 = peak / accel
    return peak, t1, big / peak + t1


#: The arrays a table profile's NPZ holds (``rate`` optional) and the columns of its CSV's header.
NPZ_ARRAYS = ("t", "quaternion", "rate")
CSV_HEADERS = (("t", "qx", "qy", "qz", "qw"), ("t", "qx", "qy", "qz", "qw", "wx", "wy", "wz"))


def _read_table(path: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t, quaternion, rate, acceleration) of a table profile file (module docstring), read only when it is a
    regular file of at most :data:`~flexsat.common.inputs.MAX_TABLE_BYTES` (its NPZ arrays too, uncompressed)."""
    import io
    import zipfile

    from ..common.inputs import MAX_TABLE_BYTES, InputFileError, read_input

    file = Path(path)
    if file.suffix not in (".npz", ".csv"):
        raise ParameterError("table", path, "must be a .csv or .npz file")
    try:
        raw = read_input(file, MAX_TABLE_BYTES)
    except InputFileError as exc:
        raise ParameterError("table", path, f"{exc}; a table profile is a .csv or .npz file") from None
    except OSError as exc:
        raise ParameterError("table", path, f"cannot read it ({exc.strerror or exc})") from None
    try:
        if file.suffix == ".npz":
            t, q, rate = _npz_table(io.BytesIO(raw), path, MAX_TABLE_BYTES)
        else:
            t, q, rate = _csv_table(raw, path)
    except ParameterError:
        raise
    except (ValueError, EOFError, OSError, KeyError, zipfile.BadZipFile) as exc:  # an empty or truncated file
        what = "an NPZ of arrays t, quaternion (and rate)" if file.suffix == ".npz" else "a table of numbers"
        raise ParameterError("table", path, f"not {what} ({exc or type(exc).__name__})") from None
    if q.ndim != 2 or q.shape[1] != 4 or t.shape != (q.shape[0],) or q.shape[0] < 2:
        raise ParameterError("table", path, f"need t (n,) and quaternion (n, 4) with n >= 2, got t {t.shape} and "
                             f"quaternion {q.shape}")
    if rate is not None and rate.shape != (t.size, 3):
        raise ParameterError("table", path, f"rate must be (n, 3) = ({t.size}, 3), got {rate.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(q)) and (rate is None or np.all(np.isfinite(rate)))):
        raise ParameterError("table", path, "has a value that is not a finite number")
    if t[0] < 0 or np.any(np.diff(t) <= 0):
        raise ParameterError("table", path, "the times must start at >= 0 s and increase strictly")
    norm = np.linalg.norm(q, axis=1)
    if np.any(np.abs(norm - 1.0) > 1e-3):
        raise ParameterError("table", path, f"the quaternions must be unit (|q| = {norm.min():.6g}..{norm.max():.6g})")
    q = q / norm[:, None]
    q = _continuous(q)
    if rate is None:
        inc = quat_to_rotvec(quat_multiply(quat_conjugate(q[:-1]), q[1:])) / np.diff(t)[:, None]
        rate = np.vstack([inc[:1], 0.5 * (inc[1:] + inc[:-1]), inc[-1:]])
    acc = np.gradient(rate, t, axis=0)
    return t, q, rate, acc


def _npz_table(data, path: str, limit: int):
    """t, quaternion and rate (or None) of an NPZ table: exactly the arrays of :data:`NPZ_ARRAYS`."""
    import zipfile

    z = np.load(data, allow_pickle=False)
    if not isinstance(z, np.lib.npyio.NpzFile):
        raise ParameterError("table", path, "not an NPZ archive (np.savez) of arrays t, quaternion (and rate)")
    with z:
        size = sum(info.file_size for info in z.zip.infolist())
        if size > limit:
            raise ParameterError("table", path, f"its arrays take {size} bytes uncompressed: larger than the "
                                 f"{limit} bytes read")
        found = list(z.files)
        missing = [k for k in NPZ_ARRAYS[:2] if k not in found]
        unknown = [k for k in found if k not in NPZ_ARRAYS]
        if missing or unknown:
            raise ParameterError("table", path, f"the NPZ holds arrays {', '.join(found) or 'none'}; it needs t and "
                                 "quaternion, and optionally rate" + (f" (missing {', '.join(missing)})" if missing
                                                                     else f" (not {', '.join(unknown)})"))
        try:
            t, q = np.asarray(z["t"], dtype=float), np.asarray(z["quaternion"], dtype=float)
            rate = np.asarray(z["rate"], dtype=float) if "rate" in found else None
        except zipfile.BadZipFile as exc:
            raise ValueError(str(exc)) from None
    return t, q, rate


def _csv_table(raw: bytes, path: str):
    """t, quaternion and rate (or None) of a CSV table: a header of :data:`CSV_HEADERS`, rows of as many
    numbers."""
    import io
    import warnings

    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ParameterError("table", path, f"not UTF-8 text (byte {exc.start}); a CSV table is text") from None
    first, _, rest = text.partition("\n")
    header = tuple(h.strip() for h in first.split(","))
    if header not in CSV_HEADERS:
        raise ParameterError("table", path, f"the CSV header must be t,qx,qy,qz,qw[,wx,wy,wz], not "
                             f"{','.join(header)}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "input contained no data": refused below
        values = np.loadtxt(io.StringIO(rest), delimiter=",", ndmin=2)
    if values.size == 0:
        raise ParameterError("table", path, "has a header and no rows of numbers")
    if values.shape[1] != len(header):
        fits = [",".join(h) for h in CSV_HEADERS if len(h) == values.shape[1]]
        raise ParameterError("table", path, f"the header names {len(header)} columns ({','.join(header)}) but the "
                             f"rows have {values.shape[1]}: give {len(header)} numbers a row"
                             + (f", or the header {fits[0]}" if fits else ""))
    t, q = values[:, 0], values[:, 1:5]
    return t, q, (values[:, 5:8] if len(header) == 8 else None)


def _continuous(q: np.ndarray) -> np.ndarray:
    """Quaternion signs flipped so that neighbours are on the same hemisphere (q and -q agree)."""
    out = q.copy()
    for k in range(1, out.shape[0]):
        if out[k] @ out[k - 1] < 0:
            out[k] = -out[k]
    return out


def _table_references(samples, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Slerped quaternions and linearly interpolated rates and accelerations of a table at ``t``."""
    times, q, rate, acc = samples
    tc = np.clip(t, times[0], times[-1])
    k = np.clip(np.searchsorted(times, tc, side="right") - 1, 0, times.size - 2)
    frac = ((tc - times[k]) / (times[k + 1] - times[k]))[:, None]
    step = quat_to_rotvec(quat_multiply(quat_conjugate(q[k]), q[k + 1]))
    quats = quat_multiply(q[k], quat_from_rotvec(frac * step))
    inside = ((t >= times[0]) & (t <= times[-1]))[:, None]
    rates = (rate[k] + frac * (rate[k + 1] - rate[k])) * inside
    accs = (acc[k] + frac * (acc[k + 1] - acc[k])) * inside
    return quats, rates, accs
