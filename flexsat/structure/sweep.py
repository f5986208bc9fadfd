"""Parameter studies of Sect. 3.3 (Figs. 11–13): frequencies against hub inertia or panel length.

Modes are tracked from point to point by shape correlation, the modal assurance criterion on the
panels' coefficient vectors (the polynomials are orthonormal and scale with L, so the coefficients
describe the same shape in scaled coordinates at every point):

    MAC(a, b) = (a . b)^2 / ((a . a) (b . b)),

with a one-to-one assignment (``scipy.optimize.linear_sum_assignment``) between the curves and the
candidate modes. Each curve therefore keeps its S/AS(m, n) identity. Where two curves of the same
symmetry block (same symmetry and y-parity, so the same coupled rigid motion) change order, the
eigenvalues cannot cross: that is a veering with mode shift (the paper's "frequency veering"). Two
curves of different blocks that change order truly cross.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .modes import GlobalModes, solve_global_modes
from .spacecraft import Spacecraft

__all__ = ["sweep", "SweepResult", "Event", "cube_hub_mass"]

#: Sweepable parameters: name -> (unit, description).
SWEEP_PARAMETERS = {
    "hub-inertia": ("kg m^2", "J_R = J_x = J_y = J_z of the hub"),
    "length": ("m", "panel length L"),
    "length-left": ("m", "left panel length L_l (the right one fixed)"),
    "drive-angle": ("deg", "solar-array drive angle beta of both panels"),
    "drive-angle-left": ("deg", "the left panel's drive angle (the right one fixed)"),
}
#: Sweeps whose values may be zero or negative (angles); the others need values > 0.
SIGNED = ("drive-angle", "drive-angle-left")


def cube_hub_mass(inertia: float, half_side: float) -> float:
    """Mass (kg) of a solid cube of side 2 r0 with moment of inertia J: J = m (2 r0)^2 / 6.

    Table 2's hub (r0 = 1 m, J = 100 kg m^2) gives 150 kg, its m_R.

    Parameters
    ----------
    inertia : float
        J, kg m^2.
    half_side : float
        r0, m.
    """
    return 6.0 * inertia / (2.0 * half_side) ** 2


@dataclass(frozen=True)
class Event:
    """A veering or crossing between two tracked curves between sweep points k and k+1.

    Parameters
    ----------
    kind : str
        "veering" or "crossing".
    curves : tuple of str
        Labels of the two curves.
    value : float
        Parameter at the event (interpolated), in the sweep's unit.
    frequency_hz : float
        Frequency at the event, Hz.
    gap_hz : float
        Smaller |f_i - f_j| of the two curves at the sweep points either side, Hz.
    """

    kind: str  # "veering" or "crossing"
    curves: tuple[str, str]  # labels of the two curves
    value: float  # parameter at the event (interpolated), in the sweep's unit
    frequency_hz: float
    gap_hz: float  # smaller |f_i - f_j| of the two curves at the sweep points either side


@dataclass(frozen=True)
class SweepResult:
    """Tracked frequencies over a sweep.

    Attributes
    ----------
    parameter : str
        A key of :data:`SWEEP_PARAMETERS`.
    values : ndarray, shape (n_points,)
    labels : tuple of str
        Curve identities S/AS(m, n) at the first point.
    blocks : tuple of str
        Symmetry block of each curve, e.g. "S/even-y".
    frequency_hz : ndarray, shape (n_points, n_curves)
        Tracked frequency of each curve (time-like axis 0: the sweep).
    sorted_hz : ndarray, shape (n_points, n_curves)
        The 1st..n-th frequencies in ascending order, as plotted in the paper.
    events : tuple of Event
    scale_hub_mass : bool
        Whether the hub mass followed the inertia (a solid cube).
    """

    parameter: str
    values: np.ndarray
    labels: tuple[str, ...]
    blocks: tuple[str, ...]
    frequency_hz: np.ndarray
    sorted_hz: np.ndarray
    events: tuple[Event, ...]
    scale_hub_mass: bool

    def to_dict(self) -> dict[str, object]:
        """The result as JSON-ready data (``sweep.json``).

        Returns
        -------
        dict
        """
        return {
            "parameter": self.parameter,
            "unit": SWEEP_PARAMETERS[self.parameter][0],
            "scale_hub_mass": self.scale_hub_mass,
            "values": self.values.tolist(),
            "curves": [
                {"label": lab, "block": blk, "frequency_hz": self.frequency_hz[:, i].tolist()}
                for i, (lab, blk) in enumerate(zip(self.labels, self.blocks, strict=True))
            ],
            "sorted_hz": self.sorted_hz.tolist(),
            "events": [
                {"kind": e.kind, "curves": list(e.curves), "value": e.value,
                 "frequency_hz": e.frequency_hz, "gap_hz": e.gap_hz}
                for e in self.events
            ],
        }


def _block(modes: GlobalModes, i: int) -> str:
    """The symmetry block of mode i: modes of one block veer, of different blocks cross. Unequal
    panels keep only the width parity (each panel is symmetric in y)."""
    lab = modes.labels[i]
    parity = f"{'even' if lab.n % 2 else 'odd'}-y"
    return f"{lab.symmetry}/{parity}" if modes.spacecraft.symmetric else parity


def _shapes(modes: GlobalModes, count: int) -> np.ndarray:
    v = modes.vectors[6:, :count].T
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def sweep(
    spacecraft: Spacecraft,
    parameter: str,
    values: np.ndarray,
    count: int = 8,
    mt: int = 11,
    nt: int = 7,
    scale_hub_mass: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> SweepResult:
    """Solve the global modes at each value and track ``count`` curves by MAC.

    Parameters
    ----------
    spacecraft : Spacecraft
        The base spacecraft; the swept parameter replaces its value.
    parameter : {"hub-inertia", "length", "length-left", "drive-angle", "drive-angle-left"}
    values : array_like, shape (n_points,)
        kg m^2, m or deg (> 0 but for the angles), strictly monotonic.
    count : int
        Curves to track: the first ``count`` flexible modes at the first point (at most the
        spacecraft's m_t n_t modes per panel: 2 m_t n_t for two wings, m_t n_t for a single wing).
    mt, nt : int
        Truncation.
    scale_hub_mass : bool
        With "hub-inertia": also set m_R to a solid cube's mass (:func:`cube_hub_mass`).
    progress : callable, optional
        Called as ``progress(done, total)`` after each point.
    """
    if parameter not in SWEEP_PARAMETERS:
        raise ValueError(f"parameter={parameter!r}: must be one of {', '.join(SWEEP_PARAMETERS)}")
    values = np.asarray(values, dtype=float)
    if values.ndim != 1 or values.size < 2:
        raise ValueError(f"values: need at least 2 points, got {values.size}")
    if not np.all(np.isfinite(values)) or (parameter not in SIGNED and not np.all(values > 0)):
        raise ValueError(f"values: every {parameter} must be a finite number" + ("" if parameter in SIGNED else " > 0"))
    steps = np.diff(values)
    if not (np.all(steps > 0) or np.all(steps < 0)):
        raise ValueError("values: must be strictly increasing or decreasing")
    if not isinstance(count, int) or count < 1:
        raise ValueError(f"count={count!r}: must be an integer >= 1")
    if scale_hub_mass and parameter != "hub-inertia":
        raise ValueError("scale_hub_mass: only applies to the hub-inertia sweep")
    total = len(spacecraft.wings) * mt * nt  # one m_t n_t block of Eq. (21) per panel present
    if count > total:
        wings = "one panel" if len(spacecraft.wings) == 1 else f"{len(spacecraft.wings)} panels"
        raise ValueError(f"count={count!r}: the truncation ({mt}, {nt}) with {wings} has only {total} modes")
    n_track = min(count + count // 2 + 2, total)  # extra curves catch modes that enter the first count
    candidates = min(2 * n_track + 4, total)

    tracked = np.zeros((values.size, n_track))
    ordered = np.zeros((values.size, count))
    prev_shapes = None
    labels: tuple[str, ...] = ()
    blocks: list[str] = []
    for k, value in enumerate(values):
        sc = _variant(spacecraft, parameter, float(value), scale_hub_mass)
        modes = solve_global_modes(sc, mt, nt)
        freq = modes.frequency_hz
        ordered[k] = freq[:count]
        shapes = _shapes(modes, candidates)
        if prev_shapes is None:
            pick = np.arange(n_track)
            labels = tuple(lab.name for lab in modes.labels[:n_track])
            blocks = [_block(modes, i) for i in range(n_track)]
        else:
            mac = (prev_shapes @ shapes.T) ** 2
            from scipy.optimize import linear_sum_assignment

            _, pick = linear_sum_assignment(-mac)
        tracked[k] = freq[pick]
        prev_shapes = shapes[pick]
        if progress is not None:
            progress(k + 1, values.size)
    # keep the curves that are among the first ``count`` frequencies somewhere in the sweep
    keep = np.flatnonzero(np.any(tracked <= ordered[:, -1:] * (1 + 1e-9), axis=0))
    tracked = tracked[:, keep]
    labels = tuple(labels[i] for i in keep)
    blocks = [blocks[i] for i in keep]
    events = _events(values, tracked, tuple(blocks), labels)
    return SweepResult(parameter, values, labels, tuple(blocks), tracked, ordered, events, scale_hub_mass)


def _variant(spacecraft: Spacecraft, parameter: str, value: float, scale_hub_mass: bool) -> Spacecraft:
    if parameter == "drive-angle":
        return spacecraft.replace(drive_angle_deg=value, drive_angle_left_deg=None)
    if parameter == "drive-angle-left":
        if spacecraft.panels == "right":
            raise ValueError("parameter='drive-angle-left': a single-wing spacecraft has no left panel")
        return spacecraft.replace(drive_angle_left_deg=value)
    if parameter == "length":
        return spacecraft.replace(panel_length=value)
    if parameter == "length-left":
        if spacecraft.panels == "right":
            raise ValueError("parameter='length-left': a single-wing spacecraft has no left panel")
        return spacecraft.replace(panel_length_left=value)
    params: dict[str, object] = {"hub_inertia": value}
    if scale_hub_mass:
        params["hub_mass"] = cube_hub_mass(value, spacecraft.hub.half_side)
    return spacecraft.replace(**params)


def _events(values, tracked, blocks, labels) -> tuple[Event, ...]:
    out = []
    n = tracked.shape[1]
    for i in range(n):
        for j in range(i + 1, n):
            diff = tracked[:, i] - tracked[:, j]
            flips = np.flatnonzero(np.sign(diff[:-1]) * np.sign(diff[1:]) < 0)
            for k in flips:
                t = diff[k] / (diff[k] - diff[k + 1])
                value = float(values[k] + t * (values[k + 1] - values[k]))
                freq = float(tracked[k, i] + t * (tracked[k + 1, i] - tracked[k, i]))
                gap = float(min(abs(diff[k]), abs(diff[k + 1])))
                kind = "veering" if blocks[i] == blocks[j] else "crossing"
                out.append(Event(kind, (labels[i], labels[j]), value, freq, gap))
    out.sort(key=lambda e: e.value)
    return tuple(out)
