"""A run planned once: what every part of a run reads and nothing re-derives (:class:`RunPlan`).

The models and their mode matching, the sample times, the reference sampled on them and on the whole-slew check
grid, the explicit integrator's cost, the rate bound of the exp-rk4 substeps and the loop the options allow (with
the reason when it is the Python loop). ``run_scenario``'s pre-flight checks, :func:`flexsat.sim.simulator.simulate`
and the summary read the same plan (:func:`flexsat.sim.simulator.plan_run`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from ..model.maneuver import Slew
from ..model.reduced import ModeMatch, ReducedModel

__all__ = ["RunPlan"]


@dataclass(frozen=True, eq=False)
class RunPlan:
    """One run's derived inputs, computed once (:func:`flexsat.sim.simulator.plan_run`).

    Parameters
    ----------
    model : ReducedModel
        The truth (the plant).
    design : ReducedModel
        The model the controller designs on (``model`` itself without a ``[design]``).
    maneuver : Slew or None
        The scenario's maneuver (None: an open-loop profile holding the initial attitude).
    reference : Slew
        What the controller follows: ``maneuver``, or a zero-angle hold over the run.
    options : RunOptions
        The run's sections, the run length resolved (``t_final``).
    t : ndarray, shape (steps + 1,)
        The control instants k dt, s (:func:`flexsat.sim.simulator.sample_times`).
    refs : tuple of ndarray
        ``reference.references(t)``: quaternions (n, 4), rates (n, 3) rad/s, accelerations (n, 3) rad/s^2.
    check_t : ndarray
        The whole-slew check grid (:meth:`flexsat.model.maneuver.Slew.check_times`), s.
    check_refs : tuple of ndarray
        ``reference.references(check_t)``.
    explicit_cost : float or None
        The estimated wall time of an explicit ``solve_ivp`` integrator, s
        (:func:`flexsat.sim.simulator.explicit_seconds`); None for another integrator.
    rate : float
        The body rate the run can reach, rad/s (the exp-rk4 substeps).
    python_reason : str or None
        Why the options alone keep the run off the compiled closed loop (None: they allow it; the controller and
        the hardware decide the rest, said in ``SimulationResult.loop_reason``).
    frequency : float or None
        The frequency the exp-rk4 step's remainder carries, rad/s (:func:`flexsat.dynamics.stepper.remainder_frequency`
        of the initial modal state; None: omega_max).
    """

    model: ReducedModel
    design: ReducedModel
    maneuver: Slew | None
    reference: Slew
    options: object
    t: np.ndarray
    refs: tuple
    check_t: np.ndarray
    check_refs: tuple
    explicit_cost: float | None
    rate: float
    python_reason: str | None
    frequency: float | None = None

    @property
    def steps(self) -> int:
        """Control intervals."""
        return self.t.size - 1

    @functools.cached_property
    def match(self) -> ModeMatch | None:
        """The design's modes matched in the truth by shape (:func:`flexsat.model.reduced.match_modes`), on first
        use (only full-state feedback on the truth reads it) and then kept; None when the controller designs on the
        truth."""
        from ..model.reduced import match_modes

        return None if self.design is self.model else match_modes(self.design, self.model)


def python_reason(opts) -> str | None:
    """Why ``[simulation]`` alone keeps the run on the Python loop, or None."""
    if opts.compile == "never":
        return "compile = 'never'"
    if opts.method == "nonlinear" and opts.integrator != "exp-rk4":
        return f"integrator = {opts.integrator!r} runs in solve_ivp"
    if opts.method not in ("nonlinear", "linear"):
        return f"method = {opts.method!r} has no compiled plant"
    return None
