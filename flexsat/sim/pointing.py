"""What the pointing-error indices measure: the ``[pointing]`` section.

The indices themselves (absolute, relative, drift and knowledge errors after ECSS-E-ST-60-10C) are computed from
a run's time series by the functions of this module; this is where their windows and the line of sight are
stated.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..common.params import ParameterError, between, param, validate

__all__ = ["PointingSpec", "PointingIndices", "pointing_indices", "sight_angle", "across_sight", "window_of",
           "whole_windows", "span_missing", "check_window", "relative_error", "drift_error",
           "pointing_psd", "cumulative_rms", "rpe_by_window"]


def _nonzero(value: tuple[float, float, float]) -> str | None:
    return None if any(value) else "must be a non-zero 3-vector in body axes"


@dataclass(frozen=True)
class PointingSpec:
    """The line of sight and the windows of the pointing-error indices: the ``[pointing]`` section.

    Parameters
    ----------
    boresight : tuple of float
        The payload's line of sight, body frame (normalised where used), -.
    window_s : float
        The window Delta t of the relative pointing error RPE(Delta t) and of the drift error's windowed
        means, s.
    drift_interval_s : float
        The interval between the two windows whose means the performance drift error compares, s.
    start_after_s : float
        The indices are evaluated from this long after the maneuver's end, s.
    """

    boresight: tuple[float, float, float] = param((0.0, 0.0, 1.0), "-", "line of sight, body frame",
                                                  between(-1e3, 1e3, also=_nonzero))
    window_s: float = param(10.0, "s", "window of the relative pointing error", between(0, 1e6, open_lo=True))
    drift_interval_s: float = param(60.0, "s", "interval between the windows of the drift error",
                                    between(0, 1e7, open_lo=True))
    start_after_s: float = param(0.0, "s", "evaluation starts this long after the maneuver", between(0, 1e7))

    def __post_init__(self) -> None:
        validate(self)
        ratio = self.drift_interval_s / self.window_s
        if round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-9 * ratio:
            raise ParameterError("drift_interval_s", self.drift_interval_s,
                                 f"must be a whole multiple (>= 1) of window_s = {self.window_s:g} s: the drift "
                                 "error compares the means of windows drift_interval_s / window_s windows apart")

    def check_sampling(self, t: np.ndarray) -> None:
        """Refuse a window shorter than the run's sample interval (a ParameterError naming ``window_s``): its
        windows would hold one sample or none, so no relative error and no mean to compare.

        Parameters
        ----------
        t : ndarray, shape (n,)
            The run's (uniform) instants, s.
        """
        check_window(self.window_s, float(t[1] - t[0]) if len(t) > 1 else 0.0)

    @property
    def line_of_sight(self) -> np.ndarray:
        """The boresight as a unit vector, body frame, shape (3,) (scaled by its largest component first: |b|^2 of
        a tiny boresight, ~1e-300, underflows)."""
        b = np.asarray(self.boresight, dtype=float)
        b = b / np.max(np.abs(b))
        return b / np.linalg.norm(b)

    @property
    def drift_windows(self) -> int:
        """j = drift_interval_s / window_s: how many windows apart the drift error's two windows are."""
        return int(round(self.drift_interval_s / self.window_s))


def check_window(window_s: float, h: float) -> None:
    """Refuse an RPE window shorter than two sample intervals ``h`` (a ParameterError naming ``window_s``): the run's
    (:meth:`PointingSpec.check_sampling`) and ``flexsat noise``'s.

    Parameters
    ----------
    window_s, h : float
        s.
    """
    if window_s < 2 * h * (1 - 1e-9):
        raise ParameterError("window_s", window_s, f"must be at least two of the run's sample intervals, {2 * h:g} s "
                             f"(the control period {h:g} s): a window of one sample has no relative error")


#: The axes' names in the ``pointing`` block, in body-axis order.
AXES = ("x", "y", "z")


def sight_angle(rotvec: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The angle between b and R(phi) b, rad, shape (n,): exact, for any rotation phi (rad, shape (n, 3)).

    With phi the rotation vector of R_ref^-1 R it is the angle between the actual line of sight R b and the
    target's R_ref b (a rotation keeps angles); with phi the estimation error, between the true and the estimated
    line of sight.

    Parameters
    ----------
    rotvec : ndarray, shape (n, 3)
        rad.
    b : ndarray, shape (3,)
        Unit line of sight, body frame.
    """
    phi = np.asarray(rotvec, dtype=float)
    theta = np.linalg.norm(phi, axis=-1)
    # Rodrigues: R b = b cos(theta) + (phi x b) S + phi (phi . b) C, S = sin(theta)/theta, C = (1 - cos(theta))/theta^2
    # (as sinc: no branch at theta = 0). With p = phi . b and phi_perp = phi - p b: b . R b = cos(theta) + C p^2 and
    # b x R b = S phi_perp + C p (b x phi_perp), two orthogonal terms of norms S |phi_perp| and C |p| |phi_perp|.
    along = phi @ b
    across = np.linalg.norm(phi - along[:, None] * b, axis=-1)
    sin_q, cos_q = np.sinc(theta / np.pi), 0.5 * np.sinc(theta / (2 * np.pi)) ** 2
    return np.arctan2(across * np.hypot(sin_q, cos_q * along), np.cos(theta) + cos_q * along**2)


def across_sight(rotvec: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The error rotation's component perpendicular to the line of sight b, in an orthonormal basis (u, v) of the
    plane perpendicular to b (u along the body axis least aligned with b, made perpendicular), rad, shape (n, 2).
    Its norm is the boresight's small-angle error; a rotation about b moves no line of sight.

    Parameters
    ----------
    rotvec : ndarray, shape (n, 3)
        rad.
    b : ndarray, shape (3,)
        Unit line of sight.
    """
    axis = np.eye(3)[int(np.argmin(np.abs(b)))]
    u = axis - (axis @ b) * b
    u /= np.linalg.norm(u)
    v = np.cross(b, u)
    return np.asarray(rotvec, dtype=float) @ np.stack([u, v], axis=1)


def window_of(t: np.ndarray, start: float, window_s: float) -> tuple[np.ndarray, int]:
    """Each sample's window k (consecutive, non-overlapping windows of length ``window_s`` from ``start``: window
    k holds start + k window_s <= t < start + (k + 1) window_s), -1 for samples before ``start`` or in the last,
    partial window; and the number K of whole windows (those the samples cover: the last sample, held one sample
    interval, reaches the window's end).

    Parameters
    ----------
    t : ndarray, shape (n,)
        The run's instants (uniform), s.
    start : float
        The evaluation start, s.
    window_s : float
        s.
    """
    h = float(t[1] - t[0]) if t.size > 1 else 0.0
    whole = whole_windows(start, float(t[-1]), h, window_s)
    k = np.floor((t - start) / window_s + 1e-9).astype(int)
    k[(t < start - 1e-9) | (k >= whole)] = -1
    return k, whole


def whole_windows(start: float, t_end: float, h: float, window_s: float) -> int:
    """K, the whole windows of ``window_s`` from ``start`` in a run sampled every ``h`` to ``t_end`` (its last
    sample held one interval: :func:`window_of`).

    Parameters
    ----------
    start, t_end, h, window_s : float
        s.
    """
    if t_end < start - 1e-9:
        return 0
    return max(int(np.floor((t_end + h - start) / window_s + 1e-9)), 0)


def window_means(x: np.ndarray, k: np.ndarray, count: int) -> np.ndarray:
    """The mean of ``x`` over each window 0..count-1 (:func:`window_of`), shape (count, d).

    Parameters
    ----------
    x : ndarray, shape (n, d)
    k : ndarray of int, shape (n,)
    count : int
    """
    inside = k >= 0
    kk, xs = k[inside], x[inside]
    sums = np.stack([np.bincount(kk, weights=xs[:, i], minlength=count) for i in range(x.shape[1])], axis=1)
    return sums / np.bincount(kk, minlength=count)[:, None]


def relative_error(x: np.ndarray, k: np.ndarray, count: int) -> np.ndarray:
    """RPE: x minus the mean of x over the window that holds the sample, for the samples of whole windows,
    shape (m, d).

    Parameters
    ----------
    x : ndarray, shape (n, d)
    k : ndarray of int, shape (n,)
        :func:`window_of`.
    count : int
    """
    inside = k >= 0
    return x[inside] - window_means(x, k, count)[k[inside]]


def drift_error(x: np.ndarray, k: np.ndarray, count: int, j: int) -> np.ndarray:
    """PDE: m_(i+j) - m_i, the change of the windowed mean between windows j apart, shape (count - j, d).

    Parameters
    ----------
    x : ndarray, shape (n, d)
    k : ndarray of int, shape (n,)
        :func:`window_of`.
    count : int
    j : int
        Windows apart (``drift_interval_s / window_s``).
    """
    m = window_means(x, k, count)
    return m[j:] - m[:-j]


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x**2)))


def _peak_sigma(values: np.ndarray | None) -> dict[str, float | None]:
    """{max, sigma} of |values| (rad; values shape (m,)), None for none."""
    if values is None or values.size == 0:
        return {"max": None, "sigma": None}
    return {"max": float(np.max(np.abs(values))), "sigma": _rms(values)}


@dataclass(frozen=True)
class PointingIndices:
    """The pointing-error indices of one run over its evaluation span (ECSS-E-ST-60-10C), rad.

    Attributes
    ----------
    spec : PointingSpec
    start_s : float
        The evaluation start: the maneuver's end + ``start_after_s``, s.
    samples : int
        Samples in the evaluation span.
    windows : int
        Whole windows of ``window_s`` in it.
    boresight : dict
        ``{ape, rpe, pde, ake}`` each ``{max, sigma}`` (rad) of the line of sight's error.
    axes : dict
        Per body axis ``x``, ``y``, ``z``: ``{ape, rpe, pde, ake}`` each ``{max, sigma}`` (rad).
    missing : dict
        Index name (``ape_deg`` ...) -> why it has no value.
    """

    spec: PointingSpec
    start_s: float
    samples: int
    windows: int
    boresight: dict
    axes: dict
    missing: dict

    def metric(self, name: str) -> float | None:
        """The boresight's max of ``name`` (``ape``, ``rpe``, ``pde``, ``ake``), deg (None: no value).

        Parameters
        ----------
        name : str
        """
        value = self.boresight[name]["max"]
        return None if value is None else float(np.rad2deg(value))

    def to_dict(self) -> dict:
        """``summary.json`` ``pointing``: the spec, the span, and per axis and for the boresight each index's
        max and 1 sigma (RMS over its samples), deg; ``missing`` says why an index has none."""
        def deg(block):
            return {f"{name}_{stat}_deg": None if v is None else float(np.rad2deg(v))
                    for name, stats in block.items() for stat, v in stats.items()}

        return {"boresight_unit": self.spec.line_of_sight.tolist(), "window_s": self.spec.window_s,
                "drift_interval_s": self.spec.drift_interval_s, "start_s": self.start_s, "samples": self.samples,
                "windows": self.windows, "boresight": deg(self.boresight),
                "axes": {a: deg(v) for a, v in self.axes.items()}, "missing": dict(self.missing)}


#: Why a run has no knowledge error: what flies no estimator whose estimate the result records.
NO_ESTIMATE = ("no estimator's attitude estimate is recorded: neither [estimator] type = 'mekf' nor a controller "
               "with a Kalman filter (the LQR's or the MPC's estimator = 'kalman') flies")


def pointing_indices(t: np.ndarray, error: np.ndarray, spec: PointingSpec, start: float,
                     knowledge: np.ndarray | None = None) -> PointingIndices:
    """APE, RPE(window_s), PDE(drift_interval_s) and AKE over t >= ``start``, per axis and for the boresight.

    Parameters
    ----------
    t : ndarray, shape (n,)
        The run's (uniform) instants, s.
    error : ndarray, shape (n, 3)
        The pointing error e(t): rotation vector of R_target^-1 R, body axes, rad.
    spec : PointingSpec
    start : float
        The evaluation start, s.
    knowledge : ndarray, shape (n, 3), optional
        The knowledge error, rad: the MEKF's estimation error (truth = estimate exp(e_k)), or the controller's
        Kalman filter's e - e_hat (the attitude error minus its estimate); None: no estimator flies.
    """
    t, error = np.asarray(t, dtype=float), np.asarray(error, dtype=float)
    b, inside = spec.line_of_sight, t >= start - 1e-9
    h = float(t[1] - t[0]) if t.size > 1 else 0.0
    k, count = window_of(t, start, spec.window_s)
    count = count if spec.window_s >= 2 * h * (1 - 1e-9) else 0  # a window of one sample: no relative error
    j = spec.drift_windows
    missing = span_missing(spec, start, float(t[-1]), h, knowledge is None)
    perp = across_sight(error, b)
    rel = relative_error(error, k, count) if count else None
    rel_b = relative_error(perp, k, count) if count else None
    drift = drift_error(error, k, count, j) if count > j else None
    drift_b = drift_error(perp, k, count, j) if count > j else None
    span = error[inside] if inside.any() else None
    known = knowledge[inside] if knowledge is not None and inside.any() else None

    def column(x, i):
        return None if x is None else x[:, i]

    axes = {a: {"ape": _peak_sigma(column(span, i)), "rpe": _peak_sigma(column(rel, i)),
                "pde": _peak_sigma(column(drift, i)), "ake": _peak_sigma(column(known, i))}
            for i, a in enumerate(AXES)}
    bore = {"ape": _peak_sigma(None if span is None else sight_angle(span, b)),
            "rpe": _peak_sigma(None if rel_b is None else np.linalg.norm(rel_b, axis=1)),
            "pde": _peak_sigma(None if drift_b is None else np.linalg.norm(drift_b, axis=1)),
            "ake": _peak_sigma(None if known is None else sight_angle(known, b))}
    return PointingIndices(spec, float(start), int(inside.sum()), count, bore, axes, missing)


def span_missing(spec: PointingSpec, start: float, t_end: float, h: float,
                 no_estimate: bool = False) -> dict[str, str]:
    """Why each index that has no value on a run sampled every ``h`` to ``t_end`` has none (the span it would need),
    index name (``ape_deg`` ...) -> reason: what :attr:`PointingIndices.missing` holds, and what a requirement on
    an index checks before the run.

    Parameters
    ----------
    spec : PointingSpec
    start : float
        The evaluation start, s.
    t_end, h : float
        The run's last instant and its sample interval, s.
    no_estimate : bool
        No estimator's estimate is recorded (no knowledge error).
    """
    count = whole_windows(start, t_end, h, spec.window_s)
    held = max(0.0, t_end + h - start)
    span = (f"the evaluation span from t = {start:g} s (the maneuver's end + [pointing] start_after_s = "
            f"{spec.start_after_s:g} s) to the run's end, {t_end:g} s, covers {held:g} s")
    out = {}
    samples = t_end >= start - 1e-9
    if not samples:
        out["ape_deg"] = f"{span}: it holds no sample; it needs the run to reach t = {start:g} s"
    if spec.window_s < 2 * h * (1 - 1e-9):
        short = (f"[pointing] window_s = {spec.window_s:g} s is under two of the run's sample intervals "
                 f"({2 * h:g} s): a window of one sample has no relative error")
        out["rpe_deg"] = out["pde_deg"] = short
    elif count == 0:
        out["rpe_deg"] = (f"{span}: it holds no whole [pointing] window_s = {spec.window_s:g} s window; it needs "
                          f"{spec.window_s:g} s")
    if count <= spec.drift_windows and "pde_deg" not in out:
        need = (spec.drift_windows + 1) * spec.window_s
        out["pde_deg"] = (f"{span}: it holds {count} whole window(s) of [pointing] window_s = {spec.window_s:g} s, "
                          f"and two windows [pointing] drift_interval_s = {spec.drift_interval_s:g} s apart need "
                          f"{need:g} s")
    if no_estimate:
        out["ake_deg"] = NO_ESTIMATE
    elif not samples:
        out["ake_deg"] = out["ape_deg"]
    return out


def pointing_psd(t: np.ndarray, x: np.ndarray, segment_s: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The one-sided power spectral density of a pointing error by Welch's method (``scipy.signal.welch``: Hann
    segments overlapping by half, no detrending, so the mean's power is in the lowest bins), per column. For a
    stationary error its integral is the mean square (the APE's 1 sigma squared; tested to a few per cent on white
    noise and a sinusoid); a transient that decays at the span's start is weighed down by the first segment's
    taper (start the span after it: ``[pointing] start_after_s``). One definition for ``simulate --plots`` and the
    noise prediction's comparison.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Uniform instants, s.
    x : ndarray, shape (n,) or (n, d)
        The error, rad.
    segment_s : float, optional
        Welch's segment length, s (default: max(256 samples, the span / 8), at most the span).

    Returns
    -------
    f : ndarray, shape (m,)
        Hz.
    psd : ndarray, shape (m,) or (m, d)
        rad^2/Hz.
    """
    from scipy.signal import welch

    t, x = np.asarray(t, dtype=float), np.asarray(x, dtype=float)
    if t.size < 2:
        raise ParameterError("t", t.size, "a spectrum needs at least 2 samples")
    h = float(t[1] - t[0])
    per = max(256, t.size // 8) if segment_s is None else int(round(segment_s / h))
    f, psd = welch(x, fs=1.0 / h, window="hann", nperseg=min(max(per, 2), t.size), detrend=False, axis=0)
    return f, psd


def cumulative_rms(f: np.ndarray, psd: np.ndarray) -> np.ndarray:
    """sqrt of the PSD's integral from 0 to each frequency (rectangles of the bin width: Welch's sum), rad; its
    last value is the error's RMS.

    Parameters
    ----------
    f : ndarray, shape (m,)
        Uniform frequencies, Hz.
    psd : ndarray, shape (m,) or (m, d)
        rad^2/Hz.
    """
    df = float(f[1] - f[0]) if f.size > 1 else 0.0
    return np.sqrt(np.cumsum(psd, axis=0) * df)


def rpe_by_window(t: np.ndarray, x: np.ndarray, start: float, windows_s: np.ndarray) -> np.ndarray:
    """The RPE's 1 sigma (RMS over the samples of whole windows, :func:`relative_error`) for each window length,
    per column (NaN where no whole window fits), rad, shape (len(windows_s), d).

    Parameters
    ----------
    t : ndarray, shape (n,)
        s.
    x : ndarray, shape (n, d)
        rad.
    start : float
        The evaluation start, s.
    windows_s : ndarray
        Window lengths, s.
    """
    out = np.full((len(windows_s), x.shape[1]), np.nan)
    for i, w in enumerate(windows_s):
        k, count = window_of(t, start, float(w))
        if count:
            out[i] = np.sqrt(np.mean(relative_error(x, k, count) ** 2, axis=0))
    return out
