"""Monte Carlo campaigns: dispersed runs of one scenario, reproducible run by run (application layer).

Run k of a campaign of N runs with seed S draws its dispersed values (in ``[dispersions]`` order)
and its sensor-noise seeds (the LQR Kalman variant's ``noise_seed``; with the MEKF or modal sensors,
``[sensors] seed``)
from ``numpy.random.SeedSequence(S).spawn(N)[k]``, so its result depends
on neither the number of workers, nor the order runs finish in, nor the scheduler. The controller
designs on the nominal (undispersed) model unless ``[design]`` says otherwise; the plant is the
dispersed truth. A run whose draw is invalid or whose integration fails is a row with status
``failed`` and its error; the campaign goes on.

>>> from flexsat.app.campaign import Campaign
>>> from flexsat import default_scenario
>>> campaign = Campaign(default_scenario(), runs=4, seed=1)
>>> campaign.draw(2) == campaign.draw(2)
True
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..common.blas import one_blas_thread
from ..common.cache import unsaved
from ..common.params import require
from .dispersions import apply
from .requirements import summary_metrics
from .scenario import DesignSpec, Scenario

__all__ = ["Campaign", "metric_columns", "statistics", "clopper_pearson_lower", "success_runs", "verification",
           "unstable", "unstable_truths", "TRUTH_RADIUS", "imbalanced_speed_columns", "mode_frequencies",
           "JITTER_METRICS"]

#: The metrics a campaign summarises and plots first.
MAIN_METRICS = ("settling_time_s", "max_tracking_error_deg", "final_pointing_error_deg", "residual_tip_amplitude_m",
                "max_torque_nm")


def metric_columns(scenario: Scenario) -> tuple[str, ...]:
    """The metric columns of ``runs.csv`` for this scenario's controller and hardware.

    Parameters
    ----------
    scenario : Scenario
    """
    return summary_metrics(scenario)


#: The pointing-jitter metrics a campaign plots against an imbalanced wheel's dispersed speed (``wheel_speed.png``).
JITTER_METRICS = ("ape_deg", "rpe_deg", "rms_pointing_error_deg")


def imbalanced_speed_columns(scenario: Scenario) -> tuple[str, ...]:
    """The ``runs.csv`` columns of the dispersed initial speeds of the wheels that carry an imbalance
    (``initial.wheel_speed_rpm.x`` for wheel 1, ``.y`` and ``.z`` for wheels 2 and 3): empty when no wheel is
    imbalanced or ``initial.wheel_speed_rpm`` is not dispersed.

    Parameters
    ----------
    scenario : Scenario
    """
    act = scenario.actuators
    if act.type != "reaction_wheels" or "initial.wheel_speed_rpm" not in scenario.dispersions.keys:
        return ()
    static = act.static_imbalance_kg_m or ()
    dynamic = act.dynamic_imbalance_kg_m2 or ()
    count = max(len(static), len(dynamic))
    carry = [i for i in range(count) if (i < len(static) and static[i]) or (i < len(dynamic) and dynamic[i])]
    return tuple(f"initial.wheel_speed_rpm.{'xyz'[i]}" for i in carry if i < 3)


def mode_frequencies(scenario: Scenario) -> tuple[np.ndarray, tuple[str, ...]]:
    """The nominal truth model's flexible-mode frequencies, Hz, shape (n,), and their labels (``AS(1,1)`` ...).

    Parameters
    ----------
    scenario : Scenario
    """
    from .run import build_model

    model = build_model(scenario)[1]
    return model.omega / (2.0 * np.pi), tuple(model.mode_labels)


#: ``runs.csv``'s column of the truth loop's spectral radius: a run at or above 1 fails every requirement.
TRUTH_RADIUS = "truth_spectral_radius"


def unstable(row: dict[str, Any]) -> bool:
    """Whether a ``runs.csv`` row's truth loop is unstable (``truth_spectral_radius`` >= 1).

    Parameters
    ----------
    row : dict
    """
    radius = row.get(TRUTH_RADIUS)
    return row["status"] == "ok" and radius is not None and radius != "" and float(radius) >= 1.0


def unstable_truths(rows: list[dict[str, Any]], requirements) -> dict[str, Any]:
    """``campaign.json`` ``unstable_truth``: the runs whose truth loop is unstable (each fails every requirement,
    reason ``unstable``): ``runs`` (how many), ``passing_series`` (how many of them the time series alone would
    pass on every requirement: value within its bound), ``max_spectral_radius`` and ``list`` (run,
    ``truth_spectral_radius``, ``passing_series``), the largest radius first.

    Parameters
    ----------
    rows : list of dict
        ``runs.csv`` rows.
    requirements : Requirements
    """
    def series_pass(row) -> bool:
        for r in requirements.items:
            value = row.get(f"req_{r.name}")
            if value is None or value == "" or not (value <= r.bound if r.kind == "max" else value >= r.bound):
                return False
        return True

    bad = sorted((r for r in rows if unstable(r)), key=lambda r: (-float(r[TRUTH_RADIUS]), r["run"]))
    listed = [{"run": r["run"], TRUTH_RADIUS: float(r[TRUTH_RADIUS]), "passing_series": series_pass(r)} for r in bad]
    return {"runs": len(listed), "passing_series": sum(x["passing_series"] for x in listed),
            "max_spectral_radius": listed[0][TRUTH_RADIUS] if listed else None, "list": listed}


#: The artefact-cache kinds a campaign run computes for its own dispersed truth (:func:`flexsat.common.cache.unsaved`):
#: its modes and their Ritz basis, ZOH matrices, plant data and design-to-truth mode assignment.
TRUTH_KINDS = ("modes", "basis", "zoh", "plant_parameters", "assignment")


@dataclass(frozen=True)
class Campaign:
    """N dispersed runs of a nominal scenario.

    Parameters
    ----------
    scenario : Scenario
        The nominal scenario, with its ``[dispersions]``.
    runs : int
        N, >= 1.
    seed : int
        S, >= 0.
    """

    scenario: Scenario
    runs: int
    seed: int

    def __post_init__(self) -> None:
        require("scenario", self.scenario, Scenario)
        if isinstance(self.runs, bool) or not isinstance(self.runs, int) or self.runs < 1:
            raise ValueError(f"runs = {self.runs!r}: must be an integer >= 1")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed = {self.seed!r}: must be an integer >= 0")

    @property
    def columns(self) -> tuple[str, ...]:
        """``runs.csv``'s header: run, status, error, the dispersed columns, the metrics, the truth loop's spectral
        radius ``truth_spectral_radius`` (:func:`flexsat.controllers.margins.truth_loop`; empty for an open
        loop), then per requirement its value ``req_<name>`` and ``pass_<name>`` (1 or 0; 0 on an unstable
        truth)."""
        reqs = self.scenario.requirements.names
        return ("run", "status", "error", *self.scenario.dispersions.columns, *metric_columns(self.scenario),
                TRUTH_RADIUS, *(f"req_{n}" for n in reqs), *(f"pass_{n}" for n in reqs))

    @property
    def noise_seeds(self) -> tuple[str, ...]:
        """The seeds each run draws its own of: the LQR Kalman variant's ``controller.noise_seed`` (when
        given), and ``sensors.seed`` when something reads noisy sensors (an MEKF, or tip accelerometers
        or strain gauges)."""
        sc = self.scenario
        out = ("controller.noise_seed",) if getattr(sc.controller.params, "noise_seed", None) is not None else ()
        if sc.estimator.type == "mekf" or sc.sensors.tip_accelerometers or sc.sensors.strain_gauges:
            out += ("sensors.seed",)
        return out

    @property
    def varies(self) -> bool:
        """Whether the runs differ at all (dispersed keys or their own noise); False: N identical runs."""
        return bool(self.scenario.dispersions.items or self.noise_seeds)

    def fingerprint(self) -> dict[str, Any]:
        """What identifies the campaign (a folder made from another is not resumed)."""
        return {"scenario": {k: v for k, v in self.scenario.to_dict().items() if k != "source"},
                "runs": self.runs, "seed": self.seed}

    def _child(self, k: int) -> np.random.SeedSequence:
        if not 0 <= k < self.runs:
            raise ValueError(f"run = {k!r}: must be in 0..{self.runs - 1}")
        # = SeedSequence(seed).spawn(runs)[k], without spawning the other runs' children
        return np.random.SeedSequence(self.seed, spawn_key=(k,))

    def draw(self, k: int) -> dict[str, float]:
        """Run k's dispersed values, ``"section.key"`` -> value.

        Parameters
        ----------
        k : int
            0-based run number.
        """
        rng = np.random.default_rng(self._child(k))
        return self.scenario.dispersions.draw(rng, self.scenario)

    def scenario_for(self, k: int) -> Scenario:
        """Run k's scenario: the nominal one with its draws put in, designing on the nominal model.

        Parameters
        ----------
        k : int
            0-based run number.
        """
        return self._scenario_with(k, self.draw(k))

    def _scenario_with(self, k: int, draws: dict[str, float]) -> Scenario:
        """:meth:`scenario_for` from run k's draws (:meth:`draw`)."""
        nominal = self.scenario
        truth = apply(nominal, draws)
        design = nominal.design or DesignSpec(nominal.spacecraft, nominal.model)
        params, seeds = truth.controller.params, self.noise_seeds
        if "controller.noise_seed" in seeds:  # each run its own sensor noise
            seed = int(self._child(k).generate_state(1)[0])
            truth = dataclasses.replace(truth, controller=dataclasses.replace(
                truth.controller, params=dataclasses.replace(params, noise_seed=seed)))
        if "sensors.seed" in seeds:  # each run its own star tracker, gyro and modal-sensor noise
            seed = int(self._child(k).generate_state(2)[1])
            truth = dataclasses.replace(truth, sensors=dataclasses.replace(truth.sensors, seed=seed))
        if truth.simulation.compile == "auto":  # one compiled stepper serves every dispersed truth
            truth = dataclasses.replace(truth, simulation=dataclasses.replace(truth.simulation, compile="always"))
        return dataclasses.replace(truth, design=design, name=f"{nominal.name}_run{k}")

    def row(self, k: int) -> dict[str, Any]:
        """Run k as one ``runs.csv`` row (status ``failed`` with the error if it cannot run).

        Parameters
        ----------
        k : int
            0-based run number.
        """
        from .run import run_scenario

        row: dict[str, Any] = {"run": k, "status": "ok", "error": ""}
        try:
            draws = self.draw(k)
            row.update(self.scenario.dispersions.flat(draws))
            # one BLAS thread per run (a worker beside others); the entries of the run's own dispersed truth are not
            # written to the artefact cache (no other run reads them), the nominal design's are
            with one_blas_thread(), unsaved(TRUTH_KINDS):
                run = run_scenario(self._scenario_with(k, draws))
            metrics = run.metrics.to_dict()
            values = {name: metrics.get(name) for name in metric_columns(self.scenario)}
            bad = [n for n, v in values.items() if isinstance(v, float) and not np.isfinite(v)]
            if bad:
                raise ArithmeticError(f"metric {bad[0]} = {values[bad[0]]}: not a finite number")
            row.update(values)
            row[TRUTH_RADIUS] = run.truth_spectral_radius
            for judged in run.requirements:
                row[f"req_{judged['name']}"] = judged["value"]
                row[f"pass_{judged['name']}"] = int(judged["pass"])
        except (ValueError, RuntimeError, ArithmeticError, np.linalg.LinAlgError) as exc:
            row.update(status="failed", error=" ".join(str(exc).split())[:300])
        return row


def statistics(rows: list[dict[str, Any]], columns: tuple[str, ...]) -> dict[str, dict[str, float | None]]:
    """Per metric over the ``ok`` rows: count, mean, p5, p50, p95, p99, max (None-valued runs left out).

    Parameters
    ----------
    rows : list of dict
    columns : tuple of str
        The metric columns.
    """
    out = {}
    for name in columns:
        values = np.array([r[name] for r in rows if r["status"] == "ok" and r.get(name) is not None], dtype=float)
        if values.size == 0:
            out[name] = {"count": 0}
            continue
        p5, p50, p95, p99 = np.percentile(values, [5, 50, 95, 99])
        out[name] = {"count": int(values.size), "mean": float(values.mean()), "p5": float(p5), "p50": float(p50),
                     "p95": float(p95), "p99": float(p99), "max": float(values.max())}
    return out


def clopper_pearson_lower(passed: int, runs: int, confidence: float) -> float:
    """One-sided Clopper–Pearson lower confidence bound on a success probability p from ``passed``
    successes in ``runs`` Bernoulli trials: the p_L with P(X >= passed | p_L) = 1 - C, i.e. the
    1 - C quantile of Beta(passed, runs - passed + 1) (0 when passed = 0; (1 - C)^(1/n) when every
    run passed).

    Parameters
    ----------
    passed : int
        Successes, 0 <= passed <= runs.
    runs : int
        Trials, >= 1.
    confidence : float
        C, in (0, 1).

    >>> round(clopper_pearson_lower(200, 200, 0.95), 5)
    0.98513
    """
    from scipy.stats import beta

    if not 0 <= passed <= runs or runs < 1:
        raise ValueError(f"passed = {passed!r}, runs = {runs!r}: need 0 <= passed <= runs, runs >= 1")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence = {confidence!r}: must be in (0, 1)")
    if passed == 0:
        return 0.0
    if passed == runs:
        return float((1.0 - confidence) ** (1.0 / runs))
    return float(beta.ppf(1.0 - confidence, passed, runs - passed + 1))


def success_runs(reliability: float, confidence: float) -> int:
    """Zero-failure runs that demonstrate ``reliability`` R at ``confidence`` C (the success-run
    theorem): the least n with R^n <= 1 - C, n = ceil(ln(1 - C) / ln R), at least 1.

    Parameters
    ----------
    reliability, confidence : float
        R and C, each in (0, 1).

    >>> success_runs(0.99, 0.95)
    299
    """
    for name, value in (("reliability", reliability), ("confidence", confidence)):
        if not 0.0 < value < 1.0:
            raise ValueError(f"{name} = {value!r}: must be in (0, 1)")
    # ln(1 - C) by log1p: 1 - 1e-300 is 1.0 in floats, which said 0 runs; at least one run for any C > 0
    # (R^0 = 1 > 1 - C); a quotient a hair above a whole number (rounding) is that number
    n = math.log1p(-confidence) / math.log(reliability)
    return max(1, int(math.ceil(n * (1.0 - 1e-12))))


def verification(rows: list[dict[str, Any]], names: tuple[str, ...], confidence: float,
                 reliability: float) -> dict[str, dict[str, Any]]:
    """Per requirement over every run (a failed run counts as not passing, a run whose truth loop is unstable
    too): ``passed``, ``runs``, ``unstable`` (the runs it failed for an unstable truth loop, :func:`unstable`),
    ``fraction``, ``lower_bound`` (one-sided Clopper–Pearson at ``confidence``), ``confidence``,
    ``reliability``, ``runs_needed`` (zero-failure runs for ``reliability`` at ``confidence``),
    ``demonstrated`` (lower_bound >= reliability).

    Parameters
    ----------
    rows : list of dict
        ``runs.csv`` rows.
    names : tuple of str
        The requirement names.
    confidence, reliability : float
    """
    out = {}
    needed = success_runs(reliability, confidence)
    for name in names:
        passed = sum(1 for r in rows if r["status"] == "ok" and r.get(f"pass_{name}") == 1 and not unstable(r))
        runs = len(rows)
        lower = clopper_pearson_lower(passed, runs, confidence) if runs else 0.0
        out[name] = {"passed": passed, "runs": runs, "unstable": sum(1 for r in rows if unstable(r)),
                     "fraction": passed / runs if runs else None,
                     "lower_bound": lower, "confidence": confidence, "reliability": reliability,
                     "runs_needed": needed, "demonstrated": lower >= reliability}
    return out


def run_rows(campaign: Campaign, ks: list[int]) -> list[dict[str, Any]]:
    """``[campaign.row(k) for k in ks]``: the task a Dask worker runs (a batch of runs, so the scheduler's
    cost, ~10 ms a task on 2 cores, is paid once a batch).

    Parameters
    ----------
    campaign : Campaign
    ks : list of int
    """
    with one_blas_thread(), unsaved(TRUTH_KINDS):  # set once a batch (each row's own blocks nest in these)
        return [campaign.row(k) for k in ks]
