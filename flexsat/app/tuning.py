"""Baselines tuned under the design criteria (issue #35; application layer): ``flexsat compare --tune``.

A comparison is honest only when each baseline flies its best tuning that meets the same ``[controller]
criteria`` (:mod:`flexsat.controllers.criteria`) the LQR and MPC are held to. :func:`tune_bandwidth` finds, for a
controller with a ``bandwidth`` parameter (the rigid PD and the shaped PD), the largest bandwidth in [lo, hi] at
which the scenario's loop meets every criterion on the design model and on the truth
(:func:`flexsat.app.run.loop_criteria`, as ``flexsat margins`` and ``summary.json`` judge it):

1. a geometric grid over [lo, hi] (neighbours at most :data:`SCAN_RATIO` apart), walked down from hi to the first
   point that passes (the criteria need not be monotone in the bandwidth: a higher point may fail where a lower
   one passes, and a failing point below a passing one does not matter);
2. bisection (geometric mid-points) between that point and the failing grid point above it, until they are
   within a factor 1 + rtol; the tuned value is the bracket's passing end.

Each evaluation designs the controller as a run does (:func:`flexsat.app.run.designed_controller`; a design refused
because its sampled loop is unstable fails), computes its margins, and only when every margins-based criterion
(gain, phase, delay margin, stability) passes, its modal robustness (the costly part).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from ..common.params import ParameterError, field_names
from .scenario import Scenario

__all__ = ["Tuning", "tune_bandwidth", "tunable", "SCAN_RATIO", "TUNED_PARAMETER"]

#: The parameter tuned: a controller type is tunable when its ``Params`` have it (``pd``, ``shaped``).
TUNED_PARAMETER = "bandwidth"
#: The largest ratio between neighbouring points of the coarse scan, -.
SCAN_RATIO = 1.25


def tunable(scenario: Scenario) -> bool:
    """True when the scenario's controller type has a :data:`TUNED_PARAMETER` (``bandwidth``) to tune."""
    return TUNED_PARAMETER in field_names(type(scenario.controller.params))


@dataclass(frozen=True)
class Tuning:
    """What :func:`tune_bandwidth` found.

    Parameters
    ----------
    parameter : str
        ``"bandwidth"``, of ``[controller]``.
    unit : str
        Its unit (``"rad/s"``).
    given : float
        The scenario's value.
    tuned : float or None
        The largest value found in [lo, hi] meeting every criterion on design and truth; None when no value
        evaluated meets them.
    failed_above : float or None
        The failing value the search stopped below (within a factor 1 + rtol of ``tuned`` after bisection, or
        the grid point above ``tuned``); None when ``tuned`` is ``hi`` or None.
    lo, hi : float
        The range searched.
    evaluations : int
        The values evaluated (designs, margins and, where the margins passed, robustness).
    verdicts : dict or None
        :func:`flexsat.app.run.loop_criteria` at the tuned value (None when ``tuned`` is None).
    """

    parameter: str
    unit: str
    given: float
    tuned: float | None
    failed_above: float | None
    lo: float
    hi: float
    evaluations: int
    verdicts: dict | None = field(default=None, repr=False, compare=False)

    def scenario(self, scenario: Scenario) -> Scenario:
        """``scenario`` with the tuned value put in (unchanged when none was found)."""
        return scenario if self.tuned is None else _with_value(scenario, self.parameter, self.tuned)

    def to_dict(self) -> dict[str, Any]:
        """``comparison.json``'s ``tuning`` of a run: every field but the verdicts."""
        return {"parameter": self.parameter, "unit": self.unit, "given": self.given, "tuned": self.tuned,
                "failed_above": self.failed_above, "lo": self.lo, "hi": self.hi, "evaluations": self.evaluations}


def _with_value(scenario: Scenario, name: str, value: float) -> Scenario:
    from .dispersions import apply

    return apply(scenario, {f"controller.{name}": value})


def _meets(scenario: Scenario) -> tuple[bool, dict | None]:
    """Whether ``scenario``'s loop meets every ``[controller] criteria`` on design and truth, and the verdicts
    (:func:`flexsat.app.run.loop_criteria`; None when the design is refused or a margins-based criterion already
    fails, robustness then not computed)."""
    from ..controllers.criteria import ROBUSTNESS_CRITERIA, criteria_verdicts
    from ..controllers.margins import design_and_truth_margins
    from .run import designed_controller, loop_criteria

    try:
        controller, design, model = designed_controller(scenario)
    except ValueError:  # the sampled loop unstable (a ScenarioError): fails every criterion
        return False, None
    loop = scenario.controller.loop
    margins = design_and_truth_margins(controller, design, model, loop.dt, loop.delay_steps, scenario)
    early = criteria_verdicts(margins, None, None, loop.dt, scenario.controller.criteria)
    if "design" not in early:
        return False, None
    for which in ("design", "truth"):
        if not all(v["passed"] for v in early[which]["criteria"] if v["criterion"] not in ROBUSTNESS_CRITERIA):
            return False, None
    verdicts = loop_criteria(scenario, controller, design, model, margins)
    return bool(verdicts["passed"]), verdicts


def _range(name: str, value: Any, lower: float) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ParameterError(name, value, "must be a number") from None
    if not math.isfinite(x) or x <= lower:
        raise ParameterError(name, value, f"must be a finite number > {lower:g}")
    return x


def tune_bandwidth(scenario: Scenario, *, lo: float | None = None, hi: float | None = None, rtol: float = 0.01,
                   progress: Callable[[int, int], None] | None = None) -> Tuning:
    """The largest ``[controller] bandwidth`` in [lo, hi] at which ``scenario``'s loop meets every criterion of
    its ``[controller] criteria`` on the design model and on the truth (module docstring: a coarse scan down
    from ``hi``, then bisection to ``rtol``).

    Parameters
    ----------
    scenario : Scenario
        With a controller type that has a ``bandwidth`` (``pd``, ``shaped``).
    lo, hi : float, optional
        The range searched, rad/s (default: a tenth of the given bandwidth and twice it, the given value where
        that is past the parameter's own range); 0 < lo <= hi, within that range.
    rtol : float
        The bisection's end: passing and failing values within a factor 1 + rtol, in (0, 1].
    progress : callable, optional
        ``progress(done, total)`` after each evaluation, ``total`` the most the search can take.

    Returns
    -------
    Tuning

    Raises
    ------
    ValueError
        A controller type without a bandwidth (naming it), or a bad ``lo``, ``hi`` or ``rtol``.
    """
    spec = scenario.controller
    if not tunable(scenario):
        raise ParameterError("[controller] type", spec.type, f"has no {TUNED_PARAMETER} to tune; only the "
                             "types with one can be (pd, shaped)")
    given = float(getattr(spec.params, TUNED_PARAMETER))
    rtol = _range("rtol", rtol, 0.0)
    if rtol > 1.0:
        raise ParameterError("rtol", rtol, "must be in (0, 1]")
    ends = {}
    for name, value, default in (("lo", lo, given / 10.0), ("hi", hi, 2.0 * given)):
        x = default if value is None else _range(name, value, 0.0)
        try:  # refused as the parameter itself would refuse it; a default past its range: the given value
            _with_value(scenario, TUNED_PARAMETER, x)
        except ParameterError as exc:
            if value is not None:
                raise ParameterError(name, value, f"[controller] {exc}") from None
            x = given
        ends[name] = x
    lo, hi = ends["lo"], ends["hi"]
    if hi < lo:
        raise ParameterError("hi", hi, f"must be >= lo = {lo:g}")

    n = max(1, math.ceil(math.log(hi / lo) / math.log(SCAN_RATIO) - 1e-12)) if hi > lo else 0
    grid = [hi] + [hi * (lo / hi) ** (i / n) for i in range(1, n + 1)] if n else [hi]
    steps = math.ceil(math.log2(max(math.log(SCAN_RATIO) / math.log1p(rtol), 1.0))) + 1
    total = len(grid) + steps
    done = 0

    def evaluate(value: float) -> tuple[bool, dict | None]:
        nonlocal done
        result = _meets(_with_value(scenario, TUNED_PARAMETER, value))
        done += 1
        if progress is not None:
            progress(done, total)
        return result

    above, passing, verdicts = None, None, None
    for value in grid:
        ok, found = evaluate(value)
        if ok:
            passing, verdicts = value, found
            break
        above = value
    if passing is not None and above is not None:
        while above / passing > 1.0 + rtol:
            mid = math.sqrt(passing * above)
            ok, found = evaluate(mid)
            if ok:
                passing, verdicts = mid, found
            else:
                above = mid
    if progress is not None and done < total:
        progress(total, total)
    return Tuning(TUNED_PARAMETER, "rad/s", given, passing, above if passing is not None else None, lo, hi, done,
                  verdicts)
