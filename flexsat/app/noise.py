"""``flexsat noise``: the jitter of a scenario's loop at rest, predicted (no simulation).

The loop is the one that flies, linearised about rest (:func:`flexsat.controllers.margins.flown_closed_loop`: the
truth with its wheels, gyro, star tracker and MEKF in front of the controller's linear law, the delays queued), driven
by the noise the run adds (:attr:`flexsat.controllers.flown.FlownPlant.noise`):

* the star tracker's noise and the gyro's angle and rate random walks (``[sensors]``, with ``[estimator] type =
  "mekf"``), the tip accelerometers' and strain gauges' noise;
* the controller's own measurement noise (the LQR's ``attitude_noise``, ``rate_noise``, ... on its measurement
  vector, added only when ``noise_seed`` is set: what the run adds);
* the sinusoidal disturbance (``[disturbances] sinusoid_*``): a line, its steady-state variance |Y|^2 / 2 from the
  closed loop's response Y at its frequency.

The pointing error e is the truth's attitude error (rad, per body axis). The covariance, each source's share
(independent sources: the variances add), the PSD and the relative pointing error over ``[pointing] window_s``
are :mod:`flexsat.controllers.jitter`'s.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from .scenario import Scenario

__all__ = ["NoisePrediction", "predict_noise", "AXES"]

AXES = "xyz"
#: The windows of the RPE curve (:attr:`NoisePrediction.rpe_curve`), s.
CURVE_WINDOWS_S = tuple(float(w) for w in np.geomspace(0.1, 1000.0, 41))


@dataclass(frozen=True)
class NoisePrediction:
    """The predicted jitter of one scenario (:func:`predict_noise`).

    Attributes
    ----------
    sigma_rad, rpe_rad : ndarray, shape (3,)
        1 sigma of the steady-state attitude error and of its RPE over ``window_s``, per body axis, rad.
    window_s, dt : float
        The RPE's window and the loop's control interval, s.
    sources : dict
        name -> {"kind": "white" or "line", "variance_rad2": (3,), "rpe_variance_rad2": (3,), ...}.
    frequency_hz : ndarray
        The PSD's grid, Hz.
    psd : ndarray, shape (n_f, 3)
        The white sources' summed one-sided PSD of the attitude error, rad^2/Hz.
    lines : list of (float, ndarray)
        The sinusoids' (frequency Hz, variance per axis rad^2).
    rpe_curve : (ndarray, ndarray)
        The windows (s; those of :data:`CURVE_WINDOWS_S` of two control intervals or more) and the RPE's 1 sigma per
        axis (rad, shape (n, 3)) at each.
    modes_hz : list of (str, float)
        The truth's modes, for the plot.
    info : dict
        ``states`` (closed-loop size), ``spectral_radius``, ``psd_integral_rad2`` (the grid's check against the
        Lyapunov variance), ``seconds`` (wall time of the Lyapunov solves), ``includes``, ``notes``, ``warnings``
        (the scenario's jitter sources left out of the prediction: ``flexsat noise`` prints each as a
        ``warning:`` line).
    """

    sigma_rad: np.ndarray
    rpe_rad: np.ndarray
    window_s: float
    dt: float
    sources: dict
    frequency_hz: np.ndarray
    psd: np.ndarray
    lines: list = field(default_factory=list)
    rpe_curve: tuple = ()
    modes_hz: list = field(default_factory=list)
    info: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """The ``--json`` layout: ``axes.{x,y,z}.sigma_rad`` and ``rpe_rad``, ``sources`` (each one's variance
        share and 1 sigma per axis), ``window_s``, ``dt_s`` and the loop's ``info``."""
        total = self.sigma_rad**2
        sources = {}
        for name, src in self.sources.items():
            var, rvar = src["variance_rad2"], src["rpe_variance_rad2"]
            sources[name] = {"kind": src["kind"], **{k: v for k, v in src.items() if k.endswith("_hz")},
                             "axes": {a: {"sigma_rad": float(math.sqrt(var[i])), "rpe_rad": float(math.sqrt(rvar[i])),
                                          "share": float(var[i] / total[i]) if total[i] > 0 else 0.0}
                                      for i, a in enumerate(AXES)}}
        return {"axes": {a: {"sigma_rad": float(self.sigma_rad[i]), "rpe_rad": float(self.rpe_rad[i])}
                         for i, a in enumerate(AXES)},
                "window_s": self.window_s, "dt_s": self.dt, "sources": sources, **self.info}


def _refuse(scenario: Scenario, text: str) -> ValueError:
    from .scenario import ScenarioError

    return ScenarioError(f"{scenario.source}: {text}")


def _unpredicted(scenario: Scenario) -> list[str]:
    """The jitter sources ``scenario`` flies that the prediction leaves out (each a ``warning:`` text): the reaction
    wheels' imbalance (a force and a torque at each wheel's speed, not at rest)."""
    wheels = scenario.actuators.wheels
    if wheels is None or not wheels.imbalanced:
        return []
    return ["the wheels' imbalance ([actuators] static_imbalance_kg_m, dynamic_imbalance_kg_m2: a force and a torque "
            "at each wheel's speed) is not predicted; simulate it (flexsat simulate, "
            "examples/wheel_imbalance_sweep.py)"]


def predict_noise(scenario: Scenario, window_s: float | None = None) -> NoisePrediction:
    """The steady-state jitter of ``scenario``'s loop at rest (the module docstring).

    Parameters
    ----------
    scenario : Scenario
    window_s : float, optional
        The RPE's window, s (default ``[pointing] window_s``).

    Raises
    ------
    ValueError
        A loop it cannot predict: no linear feedback law (open loop), an unstable loop, no noise source.
    """
    from ..controllers.jitter import line_response, output_spectrum, rpe_variance, steady_covariance
    from ..controllers.margins import closed_loop_input, flown_closed_loop, frequency_grid
    from ..sim.pointing import check_window
    from .run import designed_controller

    window = float(scenario.pointing.window_s if window_s is None else window_s)
    controller, design, model = designed_controller(scenario)
    kind = scenario.controller.type
    if not hasattr(controller, "feedback"):
        raise _refuse(scenario, f"[controller] type = {kind!r}: no linear feedback law (an open loop): flexsat "
                                "noise predicts a closed loop's jitter; give a feedback controller")
    kf = getattr(controller, "kf", None)
    measured = kf.noise if kf is not None and getattr(controller, "rng", None) is not None else None
    loop = scenario.controller.loop
    dm, fb, flown, slots, a = flown_closed_loop(controller, design, model, loop.dt, loop.delay_steps,
                                         scenario.actuators.transport_delay_s, hardware=scenario,
                                         measurement_noise=measured)
    dt = dm.dt
    try:  # the run's refusal: a window of under two samples has no relative error
        check_window(window, dt)
    except ValueError as exc:
        from .run import _located
        from .scenario import ScenarioError

        raise ScenarioError(_located(scenario, exc)) from None
    values = np.linalg.eigvals(a)
    radius = float(np.max(np.abs(values)))
    if not radius < 1.0 - 1e-9:
        raise _refuse(scenario, f"[controller] type = {kind!r}: the sampled loop as flown on the truth is not stable "
                                f"(max |z| = {radius:.6f}): it has no steady state to predict")
    plant = (flown.phi, flown.gamma, flown.h)
    inputs = {name: closed_loop_input(plant, fb, slots, g, e) for name, (g, e) in flown.noise.items()}
    dist = scenario.disturbances
    sinusoid = any(dist.sinusoid_amplitude) and dist.sinusoid_frequency_hz > 0
    unpredicted = _unpredicted(scenario)
    if not inputs and not sinusoid:
        seeded = "[controller] noise_seed (its attitude_noise, rate_noise on its measurements), " if kf is not None \
            and hasattr(scenario.controller.params, "noise_seed") else ""
        raise _refuse(scenario, f"no noise source to predict from: set {seeded}[estimator] type = 'mekf' (the "
                                "[sensors] noise), [sensors] tip_accelerometers or [disturbances] sinusoid_amplitude"
                      + "".join(f"; {text}" for text in unpredicted))
    c = np.zeros((3, a.shape[0]))
    c[:, :3] = np.eye(3)  # the truth's attitude error, the state's first three entries
    start = time.perf_counter()
    sources = {}
    for name, b in inputs.items():
        var = np.diag(c @ steady_covariance(a, b) @ c.T).copy()
        sources[name] = {"kind": "white", "variance_rad2": var}
    seconds = time.perf_counter() - start
    from ..controllers.jitter import modal_form

    modal = modal_form(a)
    omega = np.r_[0.0, frequency_grid(dt, values)]
    each = {name: output_spectrum(a, [b], c, dt, omega, modal) for name, b in inputs.items()}
    lines = []
    if sinusoid:
        w0 = 2 * np.pi * dist.sinusoid_frequency_hz
        g = flown.torque_input(w0, dt) * np.asarray(dist.sinusoid_amplitude, dtype=float)[None, :]
        # A sin(w t) = Re(-j A e^(j w t))
        y = line_response(a, closed_loop_input(plant, fb, slots, -1j * g, np.zeros((flown.h.shape[0], 3))), c,
                          w0, dt)
        var = 0.5 * np.abs(y) ** 2
        sources["sinusoid"] = {"kind": "line", "frequency_hz": float(dist.sinusoid_frequency_hz),
                               "variance_rad2": var}
        lines.append((float(dist.sinusoid_frequency_hz), var))

    def rpe(window_len: float) -> dict[str, np.ndarray]:
        out = {name: rpe_variance(sources[name]["variance_rad2"], spec, window_len, dt) for name, spec in each.items()}
        for name, src in sources.items():
            if src["kind"] == "line":
                from ..controllers.jitter import window_sinc2

                out[name] = src["variance_rad2"] * (1.0 - window_sinc2(src["frequency_hz"], window_len, dt))
        return out

    for name, value in rpe(window).items():
        sources[name]["rpe_variance_rad2"] = value
    total = sum(s["variance_rad2"] for s in sources.values())
    total_rpe = sum(s["rpe_variance_rad2"] for s in sources.values())
    psd = sum(spec.psd for spec in each.values()) if each else np.zeros((omega.size, 3))
    windows = [w for w in CURVE_WINDOWS_S if w >= 2 * dt * (1 - 1e-9)]  # as window_s: two samples or more
    curve = np.array([np.sqrt(sum(rpe(w).values())) for w in windows])
    white = sum((s["variance_rad2"] for s in sources.values() if s["kind"] == "white"), np.zeros(3))
    notes = ["the loop linearised about rest (the run's maneuver over); e is the truth's attitude error at the "
             "control instants", *flown.includes.get("approximations", ())]
    if kf is not None and measured is None:
        notes.append("[controller] noise_seed not set: the run adds no measurement noise, none predicted")
    notes.append("no random disturbance torque in [disturbances]: none predicted")
    if dist.orbit_altitude_km is not None or any(dist.torque):
        notes.append("the constant torque and the gravity gradient (deterministic, slow: an offset, not jitter) are "
                     "left out")
    info = {"states": int(a.shape[0]), "spectral_radius": radius, "lyapunov_seconds": seconds,
            "psd_integral_rad2": {ax: float(v) for ax, v in zip(AXES, sum((s.integral() for s in each.values()),
                                                                          np.zeros(3)), strict=True)},
            "white_variance_rad2": {ax: float(v) for ax, v in zip(AXES, white, strict=True)},
            "includes": flown.includes, "notes": notes, "warnings": unpredicted}
    modes = [(label, float(f)) for label, f in zip(model.mode_labels, model.omega / (2 * np.pi), strict=True)]
    return NoisePrediction(np.sqrt(total), np.sqrt(total_rpe), window, dt, sources, omega / (2 * np.pi), psd, lines,
                           (np.array(windows), curve), modes, info)
