"""Requirements: the ``[[requirements]]`` array of a scenario, judged on each run (application layer).

A requirement bounds one metric from above (``max``) or below (``min``)::

    [[requirements]]
    name = "pointing"
    metric = "pointing_error_deg"   # a time series (TIME_SERIES) or a summary metric (summary.json)
    max = 0.005
    after_maneuver_s = 20.0         # time series only: from the maneuver's end + 20 s to the run's end

A time-series metric is reduced over its window to its maximum (for ``max``) or its minimum (for
``min``); without ``after_maneuver_s`` the window is the whole run. A summary metric is the value
``summary.json`` ``metrics`` reports. The margin is ``max - value`` or ``value - min`` (in the
metric's unit): a requirement passes when the margin is >= 0; a metric without a value (a run that
never settled) fails it with no margin.

>>> req = Requirement("pointing", "pointing_error_deg", max=0.005)
>>> req.bound, req.judge(0.004)["pass"], round(req.judge(0.004)["margin"], 6)
(0.005, True, 0.001)
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..common.params import ParameterError, unknown_key
from ..sim.result import Metrics, SimulationResult

__all__ = ["Requirement", "Requirements", "TIME_SERIES", "summary_metrics", "evaluate"]


def _torque(r: SimulationResult) -> np.ndarray:
    out = np.abs(r.torque).max(axis=1)
    if out.size > 1:
        out[-1] = out[-2]  # the last sample starts no interval
    return out


#: Time series a requirement may bound: name -> (unit, what, the series from a result, shape (n,)).
TIME_SERIES: dict[str, tuple[str, str, Callable[[SimulationResult], np.ndarray]]] = {
    "pointing_error_deg": ("deg", "angle to the final target", lambda r: r.pointing_error_deg()),
    "tracking_error_deg": ("deg", "angle to the reference", lambda r: np.rad2deg(
        np.linalg.norm(r.attitude_error, axis=1))),
    "body_rate_deg_s": ("deg/s", "|body rate|", lambda r: np.rad2deg(np.linalg.norm(r.body_rate, axis=1))),
    "tip_deflection_m": ("m", "largest |elastic deflection| at a tip point", lambda r: np.abs(r.tip_points).max(
        axis=1)),
    "torque_nm": ("N m", "largest |applied torque| on an axis", _torque),
    "estimation_error_deg": ("deg", "MEKF attitude error (needs [estimator] type = 'mekf')", lambda r: np.rad2deg(
        np.linalg.norm(r.estimation_error, axis=1))),
    "wheel_speed_fraction": ("-", "largest |wheel speed| / limit (needs reaction wheels)", lambda r: np.abs(
        r.wheel_speed).max(axis=1) / r.wheel_speed_limit),
}
#: What measures the pointing at the maneuver's target: no value on a run with no target (an open-loop
#: torque profile without [maneuver]), so a requirement on one of them could never pass.
TARGET_METRICS = ("pointing_error_deg", "final_pointing_error_deg", "max_tracking_error_deg", "settling_time_s",
                  "slew_settle_time_s", "rms_pointing_error_deg")
_NOT_METRICS = ("pointing_tolerance_deg", "window_s", "extra", "pointing")
BASE_METRICS = tuple(f.name for f in dataclasses.fields(Metrics) if f.name not in _NOT_METRICS)
MPC_METRICS = ("solve_time_median_s", "solve_time_max_s", "solve_overruns", "fallback_steps")
WHEEL_METRICS = ("peak_wheel_speed_fraction",)
MEKF_METRICS = ("estimation_error_max_deg", "estimation_error_rms_deg", "final_bias_error_deg_per_h", "ake_deg")


def summary_metrics(scenario) -> tuple[str, ...]:
    """The summary metrics a run of ``scenario`` reports (``summary.json`` ``metrics``, ``runs.csv``).

    Parameters
    ----------
    scenario : Scenario
    """
    extra: tuple[str, ...] = ()
    if scenario.controller.type == "mpc":
        extra = MPC_METRICS + (("tip_bound_active_steps",) if scenario.controller.params.tip_bound else ())
    if scenario.actuators.wheels is not None:
        extra += WHEEL_METRICS
    if scenario.estimator.type == "mekf":
        extra += MEKF_METRICS
    elif kalman_controller(scenario):
        extra += ("ake_deg",)
    return BASE_METRICS + extra


def kalman_controller(scenario) -> bool:
    """The scenario's controller estimates the attitude with a Kalman filter (an LQR or MPC with ``modal_feedback =
    "kalman"``): its run records ``controller_attitude_estimate`` and reports ``ake_deg``.

    Parameters
    ----------
    scenario : Scenario
    """
    return (scenario.controller.type in ("lqr", "mpc")
            and getattr(scenario.controller.params, "modal_feedback", None) == "kalman")


def time_series(scenario) -> tuple[str, ...]:
    """The time series a run of ``scenario`` has (:data:`TIME_SERIES` names).

    Parameters
    ----------
    scenario : Scenario
    """
    out = [n for n in TIME_SERIES if n not in ("estimation_error_deg", "wheel_speed_fraction")]
    if scenario.estimator.type == "mekf":
        out.append("estimation_error_deg")
    if scenario.actuators.wheels is not None:
        out.append("wheel_speed_fraction")
    return tuple(out)


def _number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ParameterError(key, value, "must be a finite number")
    return float(value)


@dataclass(frozen=True)
class Requirement:
    """One requirement: a bound on one metric.

    Parameters
    ----------
    name : str
        Unique label (``summary.json``, ``runs.csv`` column ``pass_<name>``).
    metric : str
        A :data:`TIME_SERIES` name or a summary metric.
    max, min : float, optional
        The bound, in the metric's unit: exactly one of them.
    after_maneuver_s : float, optional
        Time series only: the window starts at the maneuver's end + this, s (>= 0), and ends with
        the run; None: the whole run.
    """

    name: str
    metric: str
    max: float | None = None
    min: float | None = None
    after_maneuver_s: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name or not self.name.replace("_", "").replace(
                "-", "").isalnum():
            raise ParameterError("name", self.name, "must be a non-empty name of letters, digits, '_' or '-'")
        if (self.max is None) == (self.min is None):
            raise ParameterError(f"{self.name}.max", (self.max, self.min), "give exactly one of max or min")
        for key in ("max", "min", "after_maneuver_s"):
            if getattr(self, key) is not None:
                object.__setattr__(self, key, _number(f"{self.name}.{key}", getattr(self, key)))
        if self.after_maneuver_s is not None and self.after_maneuver_s < 0:
            raise ParameterError(f"{self.name}.after_maneuver_s", self.after_maneuver_s, "must be >= 0 s")

    @property
    def bound(self) -> float:
        """The bound (max or min), in the metric's unit."""
        return self.max if self.max is not None else self.min

    @property
    def kind(self) -> str:
        """"max" or "min"."""
        return "max" if self.max is not None else "min"

    def judge(self, value: float | None) -> dict[str, Any]:
        """``{name, metric, bound, kind, value, margin, pass}`` for one measured value.

        Parameters
        ----------
        value : float or None
            The metric's value (None: the run has none, e.g. it never settled).
        """
        margin = None if value is None else (self.bound - value if self.max is not None else value - self.bound)
        return {"name": self.name, "metric": self.metric, "kind": self.kind, "bound": self.bound,
                "value": value, "margin": margin, "pass": margin is not None and margin >= 0.0}

    def measure(self, result: SimulationResult, metrics: Mapping[str, Any]) -> float | None:
        """The requirement's value on a run (the window's max or min of a time series, or a metric).

        Parameters
        ----------
        result : SimulationResult
        metrics : mapping
            ``Metrics.to_dict()`` of the run.
        """
        if self.metric not in TIME_SERIES:
            value = metrics.get(self.metric)
            return None if value is None else float(value)
        series = TIME_SERIES[self.metric][2](result)
        inside = np.ones(result.t.size, dtype=bool)
        if self.after_maneuver_s is not None:
            inside = result.t >= result.maneuver_end + self.after_maneuver_s - 1e-9
        values = series[inside]
        if values.size == 0 or np.all(np.isnan(values)):
            return None
        return float(np.nanmax(values) if self.max is not None else np.nanmin(values))


@dataclass(frozen=True)
class Requirements:
    """The scenario's ``[[requirements]]``, in file order.

    Parameters
    ----------
    items : tuple of Requirement
    """

    items: tuple[Requirement, ...] = ()

    @property
    def names(self) -> tuple[str, ...]:
        """The requirement names, in order."""
        return tuple(r.name for r in self.items)

    def __len__(self) -> int:
        return len(self.items)

    @classmethod
    def from_list(cls, tables: Sequence[Mapping[str, Any]], scenario) -> Requirements:
        """Validate ``[[requirements]]`` tables against the scenario whose run they judge.

        Parameters
        ----------
        tables : sequence of mapping
        scenario : Scenario
            Says which metrics exist (wheels, MEKF, MPC) and how long the run and the maneuver are.
        """
        fields = ("name", "metric", "max", "min", "after_maneuver_s")
        series, summary = time_series(scenario), summary_metrics(scenario)
        items: list[Requirement] = []
        for i, table in enumerate(tables):
            if not isinstance(table, Mapping):
                raise ParameterError(f"requirements[{i}]", table, "must be a table ([[requirements]])")
            for key in table:
                if key not in fields:
                    raise ParameterError(f"requirements[{i}].{key}", table[key], unknown_key(key, fields))
            for key in ("name", "metric"):
                if key not in table:
                    raise ParameterError(f"requirements[{i}].{key}", None, f"give the requirement's {key}")
            req = Requirement(**dict(table))
            if req.name in (r.name for r in items):
                raise ParameterError(f"requirements[{i}].name", req.name, "is used twice: names must be unique")
            if req.metric not in series and req.metric not in summary:
                hint = ""
                if req.metric in TIME_SERIES:
                    hint = f" ({TIME_SERIES[req.metric][1]})"
                elif req.metric in MEKF_METRICS + WHEEL_METRICS + MPC_METRICS + ("tip_bound_active_steps",):
                    hint = " (this scenario's hardware or controller does not report it)"
                raise ParameterError(f"{req.name}.metric", req.metric, "unknown metric" + hint + "; time series: "
                                     f"{', '.join(series)}; summary metrics: {', '.join(summary)}")
            if req.after_maneuver_s is not None and req.metric not in series:
                raise ParameterError(f"{req.name}.after_maneuver_s", req.after_maneuver_s,
                                     f"a window applies to a time series, not the summary metric {req.metric!r}")
            _check(req, scenario)
            items.append(req)
        return cls(tuple(items))

    def check(self, scenario) -> None:
        """Refuse a requirement the run of ``scenario`` could not judge (a ``ParameterError`` naming it):
        a window that starts after the run ends, a pointing metric on a run with no target, a pointing index
        (``ape_deg``, ``rpe_deg``, ``pde_deg``) whose ``[pointing]`` span the run cannot hold. Checked
        when the file is read; the scenario that flies (``--t-final``, a campaign's dispersed duration or
        run length) is checked by :meth:`window_warnings`.

        Parameters
        ----------
        scenario : Scenario
        """
        for req in self.items:
            _check(req, scenario)

    def window_warnings(self, scenario) -> list[str]:
        """One ``warning:`` text per requirement whose window starts after the run of ``scenario`` ends
        (``--t-final`` or a campaign's draws moved it there): :func:`evaluate` fails it with the reason
        :data:`WINDOW_AFTER_END`.

        Parameters
        ----------
        scenario : Scenario
        """
        out = []
        for req in self.items:
            problem = _window_problem(req, scenario)
            if problem is not None:
                out.append(f"[[requirements]] {req.name}.after_maneuver_s = {req.after_maneuver_s:g}: {problem}; "
                           "it fails this run")
        return out

    def settling_tolerance(self) -> float | None:
        """The tightest ``max`` on ``pointing_error_deg`` (the settling tolerance it implies), deg."""
        bounds = [r.max for r in self.items if r.metric == "pointing_error_deg" and r.max is not None]
        return min(bounds) if bounds else None

    def to_list(self) -> list[dict[str, Any]]:
        """The requirements as JSON-ready data."""
        return [{k: v for k, v in dataclasses.asdict(r).items() if v is not None} for r in self.items]


def _check(req: Requirement, scenario) -> None:
    """:meth:`Requirements.check` for one requirement."""
    if scenario.maneuver is None and req.metric in TARGET_METRICS:
        raise ParameterError(f"{req.name}.metric", req.metric, "the run has no target ([controller] torque_profile "
                             "with no [maneuver]): nothing points, so the requirement could never pass; bound "
                             "tracking_error_deg, body_rate_deg_s or tip_deflection_m, or give a [maneuver]")
    problem = _window_problem(req, scenario)
    if problem is not None:
        raise ParameterError(f"{req.name}.after_maneuver_s", req.after_maneuver_s, problem)
    problem = _index_problem(req, scenario)
    if problem is not None:
        raise ParameterError(f"{req.name}.metric", req.metric, f"{problem}: the requirement could never pass; "
                             "lengthen [simulation] t_final or shorten [pointing] window_s, drift_interval_s or "
                             "start_after_s")


#: The pointing indices whose value needs a span of the run ([pointing]: :func:`flexsat.sim.pointing.span_missing`).
INDEX_METRICS = ("ape_deg", "rpe_deg", "pde_deg")


def _index_problem(req: Requirement, scenario) -> str | None:
    """Why the pointing index ``req`` bounds has no value on the run of ``scenario`` as its file states it (its
    ``[pointing]`` span too short for the index), or None."""
    if req.metric not in INDEX_METRICS:
        return None
    from ..sim.pointing import span_missing

    end = scenario.maneuver.duration if scenario.maneuver is not None else 0.0
    spec = scenario.pointing
    return span_missing(spec, end + spec.start_after_s, scenario.t_final, scenario.controller.loop.dt).get(req.metric)


def _window_problem(req: Requirement, scenario) -> str | None:
    """Why ``req``'s window holds no sample of the run of ``scenario`` (it starts after the run ends), or None."""
    if req.after_maneuver_s is None:
        return None
    end = scenario.maneuver.duration if scenario.maneuver is not None else 0.0
    if end + req.after_maneuver_s <= scenario.t_final:
        return None
    return (f"the window starts at {end + req.after_maneuver_s:g} s (the maneuver's end, {end:g} s, + "
            f"{req.after_maneuver_s:g} s), after the run ends ({scenario.t_final:g} s): it would hold no sample")


#: The reason a requirement fails whatever its value: the run's truth loop is unstable (its spectral radius >= 1,
#: :func:`flexsat.controllers.margins.truth_loop`), so what its time series show is a transient that grows past the
#: run's end.
UNSTABLE = "unstable"
#: The reason a requirement fails with no value: its window starts after the run ends (``--t-final`` or a
#: campaign's draws shortened the run: :meth:`Requirements.window_warnings`).
WINDOW_AFTER_END = "window after the run's end"


def evaluate(requirements: Requirements, result: SimulationResult, metrics: Metrics,
             unstable: bool = False) -> list[dict[str, Any]]:
    """Each requirement judged on one run: ``{name, metric, kind, bound, value, margin, pass}``; on a run whose
    truth loop is ``unstable`` every one fails, with ``reason = "unstable"`` (value and margin kept: what the
    run's time series alone would say); a window that starts after the run's end fails with no value and
    ``reason`` :data:`WINDOW_AFTER_END`.

    Parameters
    ----------
    requirements : Requirements
    result : SimulationResult
    metrics : Metrics
    unstable : bool
        The run's truth loop is unstable.
    """
    values = metrics.to_dict()
    judged = [r.judge(r.measure(result, values)) for r in requirements.items]
    for r, j in zip(requirements.items, judged, strict=True):
        if r.after_maneuver_s is not None and result.maneuver_end + r.after_maneuver_s > result.t[-1] + 1e-9:
            j["reason"] = WINDOW_AFTER_END  # no sample: failed, and said why
    if unstable:
        for j in judged:
            j.update({"pass": False, "reason": UNSTABLE})
    return judged
