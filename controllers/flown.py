"""The loop that flies, linearised about rest: the truth model with its reaction wheels, the star tracker, the gyro
and the MEKF in front of the controller's own linear law (:class:`~flexsat.controllers.design.Feedback`).

One function, :func:`flown_plant`, builds the sampled plant the controller sees, x_k+1 = Phi x_k + Gamma u_k,
y_k = H x_k (u_k the hub-torque command, y_k the controller's measurement vector), on the state

    [truth (the design state of the truth model [theta, eta, theta', eta']),
     u_k-1 (the command applied over the last interval), MEKF (a_k-1, b_k-1, g_k-1)],

each part named in :attr:`FlownPlant.parts`; :func:`flexsat.controllers.margins.loop_margins` takes it as its
``plant`` (the truth margins of ``flexsat margins``) and :meth:`FlownPlant.closed_loop` closes it with the law
(the spectral radius of the flown loop).

Linearised, small errors about rest (the reference still, the true gyro bias a constant that drops out):

* **Wheels** (``[actuators] type = "reaction_wheels"``): the hub's free-wheel inertia M_f = M - J A A' and the
  torque -A (tau - b Omega) on it, each rotor J (Omega' + a_i' omega') = tau_i - b Omega_i
  (:mod:`flexsat.hardware.reaction_wheels`), tau = -A^+ u - (J / T_b) N N' Omega (the minimum-norm distribution
  on the same axes, no wheel at a limit; the null-space biasing, with no hub reaction). About rest the angular
  momentum stays zero, so A Omega = -M_theta q' / J and the friction is the hub damping -(b / J) M_theta q'; the
  null-space speeds reach nothing the controller sees (:func:`_wheel_truth`). Coulomb friction is a constant
  torque away from zero speed: no small-signal part (as the stepper's linear part leaves it out).
* **Gyro**: g_k = (1 + s) R(phi_g)' omega_k, sampled at the control instants.
* **MEKF** (:mod:`flexsat.hardware.estimator`): a_k^- = a_k-1 + dt ((g_k-1 + g_k) / 2 - b_k-1),
  z = theta_k - a_k^-, a_k = a_k^- + K_a z, b_k = b_k-1 + K_b z; the controller sees a_k and g_k - b_k. [K_a; K_b]
  is the MEKF's gain **at its last star tracker update of a run of** ``t_final`` (its covariance recursion at rest
  is deterministic: it is the steady-state gain once the gyro's rate random walk has set it). With the star
  tracker every p > 1 control intervals the loop is p-periodic; the time-invariant loop here applies K / p at
  every interval (the same correction per unit time: exact as p K_a -> 0; the shipped 5 Hz trackers on 10 Hz loops
  have K_a ~ 0.04). A star tracker delay is not modelled (noted).

The noise that flies, as white unit inputs w_k of each source s (:attr:`FlownPlant.noise`): x_k+1 = ... + G_s w_k,
y_k = ... + E_s w_k (the same draw reaches the next state and the measurement of its instant):

* **Star tracker**: theta_k + sigma_st n_st in the MEKF's residual (with the tracker every p intervals, the
  time-invariant loop's K / p at every interval carries sqrt(p) sigma_st: the same injected variance per unit
  time).
* **Gyro angle random walk**: g_k + (sigma_v / sqrt(dt)) n_v (:class:`flexsat.hardware.sensors.SensorSuite`).
* **Gyro rate random walk**: the bias beta_k walks by Delta_k = sqrt(sigma_u^2 dt) n_u; on the state's bias-free
  parts (g_k - beta_k, b_k - beta_k: the true bias drops out) it enters as dt Delta_k / 2 in the prior and
  -Delta_k in the bias estimate.
* **Tip accelerometers, strain gauges** (``[sensors]``) and the controller's own measurement noise (``measurement_
  noise``: the LQR's seeded ``attitude_noise``, ``rate_noise``, ... on its measurement vector): E only.

:meth:`FlownPlant.torque_input` gives the sampled input of a sinusoidal hub torque (``[disturbances]
sinusoid_*``), exactly (not held).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

from flexsat.dynamics.layout import AttitudeLayout, MemoryLayout

from .design import DesignModel, Feedback, measurement_matrices

__all__ = ["FlownPlant", "flown_plant", "mekf_gain"]


@dataclass(frozen=True)
class FlownPlant:
    """The sampled plant the controller flies (:func:`flown_plant`).

    Attributes
    ----------
    phi, gamma, h : ndarray
        x_k+1 = phi x_k + gamma u_k, y_k = h x_k (u_k the command, N m; y_k the controller's measurement).
    parts : dict of str to slice
        The state's parts: "truth", "applied" (u_k-1), "mekf" (when flown).
    includes : dict
        What is in it: ``wheels`` (bool), ``estimator`` ("truth" or "mekf"), ``star_tracker_period`` (control
        intervals), ``mekf_gain`` ([[K_a], [K_b]] per update, 6 x 3), ``approximations`` (list of str).
    noise : dict of str to (ndarray, ndarray)
        Each noise source's (G, E) on unit white inputs: x_k+1 = ... + G w_k, y_k = ... + E w_k (the module
        docstring); only the sources with a non-zero level.
    continuous : (ndarray, ndarray) or None
        (A, B_T) of the truth part, continuous: x' = A x + B_T T for a hub torque T, N m (the disturbances').
    """

    phi: np.ndarray
    gamma: np.ndarray
    h: np.ndarray
    parts: dict = field(default_factory=dict)
    includes: dict = field(default_factory=dict)
    noise: dict = field(default_factory=dict)
    continuous: tuple | None = None

    def torque_input(self, omega: float, dt: float) -> np.ndarray:
        """The sampled plant's input of a hub torque Re(T e^(j omega t)): x_k+1 = phi x_k + ... + Re(G_T T
        e^(j omega k dt)), exactly over the interval (the torque not held), G_T = int_0^dt e^(A (dt - s))
        B_T e^(j omega s) ds (the top right block of exp([[A, B_T], [0, j omega I]] dt)), shape (n, 3), complex.

        Parameters
        ----------
        omega : float
            rad/s.
        dt : float
            The control interval, s.
        """
        from scipy.linalg import expm

        a, b = self.continuous
        nt = a.shape[0]
        big = np.zeros((nt + 3, nt + 3), dtype=complex)
        big[:nt, :nt], big[:nt, nt:] = a, b
        big[nt:, nt:] = 1j * float(omega) * np.eye(3)
        out = np.zeros((self.phi.shape[0], 3), dtype=complex)
        out[:nt] = expm(big * float(dt))[:nt, nt:]
        return out

    def closed_loop(self, fb: Feedback) -> np.ndarray:
        """The sampled closed loop with the law ``fb`` (u_k = c xc_k + d y_k, xc_k+1 = a xc_k + b y_k) on
        [plant state, controller state].

        Parameters
        ----------
        fb : Feedback
        """
        npl, nc = self.phi.shape[0], fb.a.shape[0]
        a = np.zeros((npl + nc, npl + nc))
        a[:npl, :npl] = self.phi + self.gamma @ fb.d @ self.h
        a[:npl, npl:] = self.gamma @ fb.c
        a[npl:, :npl] = fb.b @ self.h
        a[npl:, npl:] = fb.a
        return a


def mekf_gain(sensors, estimator, dt: float, t_final: float) -> np.ndarray:
    """[K_a; K_b] (6 x 3) of the MEKF's last star tracker update in a run of ``t_final`` s at rest: the covariance
    recursion of :func:`flexsat.hardware.estimator.mekf_propagate` (omega_hat = 0) and
    :func:`~flexsat.hardware.estimator.mekf_update` from P0 = diag(sigma_st^2 I, sigma_beta0^2 I), a fix every
    star tracker period.

    Parameters
    ----------
    sensors : Sensors
    estimator : Estimator
    dt : float
        Control interval, s.
    t_final : float
        s.
    """
    from flexsat.hardware.sensors import star_tracker_period

    period = star_tracker_period(sensors.star_tracker_rate_hz, 1.0 / dt)
    delay = int(round(sensors.star_tracker_delay_s / dt))
    k_a, k_b = _mekf_gain(period, delay, sensors.arw**2, sensors.rrw**2, sensors.star_tracker_sigma**2,
                          estimator.sigma_bias0**2, float(dt), max(1, int(round(t_final / dt))))
    return np.vstack([k_a * np.eye(3), k_b * np.eye(3)])


@functools.lru_cache(maxsize=64)
def _mekf_gain(period: int, delay: int, sv2: float, su2: float, r: float, sb2: float, dt: float, steps: int
               ) -> tuple[float, float]:
    """(K_a, K_b) of :func:`mekf_gain`: the MEKF's covariance is P = P2 (x) I3 (each axis alike: the noises are
    isotropic, Phi = [[1, -dt], [0, 1]] (x) I3), so the recursion runs on the 2 x 2 P2 in floats (~1 ms for
    a 135 s run, against ~25 ms on the 6 x 6; memoised per process: a campaign's runs share it), the update in
    Joseph's form, P <- (I - K H) P (I - K H)' + r K K'."""
    from flexsat.hardware.sensors import star_tracker_samples

    qa, qb, qc = sv2 * dt + su2 * dt**3 / 3.0, -(su2 * dt**2 / 2.0), su2 * dt
    p11, p12, p22 = r, 0.0, sb2
    k_a = k_b = 0.0
    for k in range(1, steps + 1):
        p11, p12, p22 = p11 - 2.0 * dt * p12 + dt * dt * p22 + qa, p12 - dt * p22 + qb, p22 + qc
        if star_tracker_samples(k, period, delay):
            k_a, k_b = p11 / (p11 + r), p12 / (p11 + r)
            c = 1.0 - k_a
            p11, p12, p22 = (c * c * p11 + r * k_a * k_a, c * (p12 - k_b * p11) + r * k_a * k_b,
                             p22 - 2.0 * k_b * p12 + k_b * k_b * p11 + r * k_b * k_b)
    return k_a, k_b


def _wheel_truth(model, wheels) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of the truth's design state flown on ``wheels``, continuous (the module docstring): on the
    motion about rest the whole angular momentum stays zero, M_theta q' + J A Omega = 0 (M_theta the theta rows of
    the locked mass matrix), so A Omega = -M_theta q' / J; the hub, M_f q'' + C q' + K q = B (u + b A Omega), sees
    the viscous friction as -(b / J) M_theta q'. The null-space speeds N' Omega reach neither the hub (A N = 0) nor
    its friction: they drop out. Third: the input matrix of a torque on the hub itself (a disturbance)."""
    from flexsat.model.reduced import first_order

    mc, cc, kc, bc = model.attitude_matrices()
    axes, j, visc = np.asarray(wheels.axes, dtype=float), float(wheels.inertia), float(wheels.viscous)
    m_f = mc.copy()
    m_f[:3, :3] -= j * axes @ axes.T
    damping = cc + (visc / j) * bc @ mc[:3, :]
    a, b = first_order(m_f, damping, kc, np.hstack([bc @ axes @ np.linalg.pinv(axes), bc]))
    return a, b[:, :3], b[:, 3:]


def flown_plant(dm: DesignModel, fb: Feedback, model=None, modal_map: np.ndarray | None = None, actuators=None,
                sensors=None, estimator=None, t_final: float = 0.0, fraction: float = 0.0,
                measurement_noise: np.ndarray | None = None) -> FlownPlant:
    """The plant the controller ``fb`` flies on the truth ``dm`` (the module docstring): one definition for the
    truth margins and the truth loop's spectral radius.

    Parameters
    ----------
    dm : DesignModel
        The truth's design model at the control interval.
    fb : Feedback
        The controller's law (only its measurement layout is read here).
    model : ReducedModel, optional
        The truth model (needed with wheels).
    modal_map : ndarray, optional
        Full-state feedback on a truth other than the design: :func:`measurement_matrices`.
    actuators, sensors, estimator : optional
        The scenario's ``[actuators]``, ``[sensors]``, ``[estimator]`` (None: ideal torque, the true states).
    t_final : float
        The run's length, s (the MEKF's gain at its end).
    fraction : float
        f, 0 <= f < 1: the command reaches the truth f dt into the interval (the fraction of a transport delay,
        ``[actuators] transport_delay_s``; its whole intervals are queued in front, :func:`closed_loop_matrix`),
        x_k+1 = Phi x_k + Gamma_early u_k-1 + Gamma_late u_k (:func:`flexsat.model.reduced.split_zoh`; u_k-1 is
        the ``applied`` state). A tip accelerometer's feed-through keeps the whole interval's hold (noted).
    measurement_noise : ndarray, optional
        1 sigma of the white noise the controller adds to each entry of its measurement vector (the LQR's
        seeded ``attitude_noise``, ``rate_noise``, ...), per sample: the source "controller measurement".
    """
    from flexsat.model.reduced import split_zoh

    h_x, feed = measurement_matrices(fb, dm, modal_map)
    n, dt = dm.n_states, dm.dt
    wheels = None if actuators is None else actuators.wheels
    if wheels is not None and model is None:
        raise ValueError("flown_plant: the wheels need the truth model (model=...)")
    a_t, b_t, b_hub = (dm.a, dm.b, dm.b) if wheels is None else _wheel_truth(model, wheels)
    if wheels is None and not fraction:
        phi_t, early, gam_t = dm.phi, None, dm.gamma
    else:
        phi_t, early, gam_t = split_zoh(a_t, b_t, dt, float(fraction))
    nt = phi_t.shape[0]
    mekf = estimator is not None and estimator.type == "mekf"
    nm = nw = 9 if mekf else 0  # the MEKF's states; its noise inputs n_st, n_v, Delta
    x = MemoryLayout([("truth", nt), ("applied", 3), *[(name, nm // 3) for name in ("a", "b", "g")]])  # MEKF's a, b, g
    size = x.size
    truth, applied, est = x["truth"], x["applied"], x.span("a", "g")
    phi, gamma = np.zeros((size, size)), np.zeros((size, 3))
    phi[truth, truth] = phi_t
    gamma[truth] = gam_t
    if fraction:
        phi[truth, applied] = early  # the last command, over the first f dt of the interval
    gamma[applied] = np.eye(3)
    h = np.zeros((h_x.shape[0], size))
    h[:, :n] = h_x
    h[:, applied] = feed
    parts = {"truth": slice(0, n), "applied": applied}
    noise = _measurement_sources(fb, h.shape[0], size, sensors, measurement_noise)
    includes = {"wheels": wheels is not None, "estimator": "mekf" if mekf else "truth", "approximations": [],
                "transport_fraction": float(fraction)}
    if fraction and np.any(feed):
        includes["approximations"].append("a fractional transport delay: the accelerometers' feed-through of the "
                                          "interval's input taken with the whole interval's hold")
    if wheels is not None:
        includes["approximations"].append("wheels linearised about rest: no torque or speed limit reached, the "
                                          "angular momentum zero, Coulomb friction a constant torque")
    if mekf:
        from flexsat.hardware.sensors import Sensors, star_tracker_period

        sensors = sensors or Sensors()
        gain = mekf_gain(sensors, estimator, dt, t_final)
        period = star_tracker_period(sensors.star_tracker_rate_hz, 1.0 / dt)
        k_a, k_b = gain[:3] / period, gain[3:] / period
        from flexsat.common.rotations import quat_from_rotvec, quat_to_matrix

        frame = quat_to_matrix(quat_from_rotvec(np.deg2rad(sensors.gyro_misalignment_deg)))
        g = (1.0 + 1e-6 * np.asarray(sensors.gyro_scale_factor_ppm, dtype=float))[:, None] * frame.T
        lay = AttitudeLayout(dm.n_modes)
        # rows over the whole state: theta_k, g_k, and the MEKF's stored a, b, g
        # rows over [the whole state, the noise inputs (n_st, n_v, n_u: unit normal, 3 each)]
        eye = np.eye(size + nw)
        n_st, n_v, n_u = (eye[size + 3 * i: size + 3 * i + 3] for i in range(3))
        walk = sensors.rrw * math.sqrt(dt) * n_u  # Delta_k = beta_k - beta_k-1
        theta = eye[lay.attitude] + math.sqrt(period) * sensors.star_tracker_sigma * n_st
        gyro = g @ eye[lay.body_rate] + sensors.arw / math.sqrt(dt) * n_v
        a_prev, b_prev, g_prev = eye[x["a"]], eye[x["b"]], eye[x["g"]]  # g, b: their bias-free parts
        prior = a_prev + dt * (0.5 * g_prev + 0.5 * gyro - b_prev) + 0.5 * dt * walk
        resid = theta - prior
        a_now, b_now = prior + k_a @ resid, b_prev + k_b @ resid - walk
        rows = np.vstack([a_now, b_now, gyro])  # stored at k + 1: a_k, b_k, g_k, from the state at k
        phi[est] = rows[:, :size]
        e_est = np.zeros((h.shape[0], nw))
        # the controller's attitude and rate rows read the estimate instead of the truth
        for r in range(h_x.shape[0]):
            row = h_x[r]
            hit = np.flatnonzero(row)
            if hit.size == 1 and row[hit[0]] == 1.0 and hit[0] < 3:
                h[r], e_est[r] = a_now[hit[0], :size], a_now[hit[0], size:]
            elif hit.size == 1 and row[hit[0]] == 1.0 and lay.body_rate.start <= hit[0] < lay.body_rate.stop:
                i = hit[0] - lay.body_rate.start
                seen = gyro[i] - b_now[i]
                h[r], e_est[r] = seen[:size], seen[size:]
        for i, name in enumerate(("star tracker", "gyro angle random walk", "gyro rate random walk")):
            g_s = np.zeros((size, 3))
            g_s[est] = rows[:, size + 3 * i: size + 3 * i + 3]
            e_s = e_est[:, 3 * i: 3 * i + 3]
            if np.any(g_s) or np.any(e_s):  # a level of zero: no source
                noise[name] = (g_s, e_s)
        parts["mekf"] = est
        includes.update({"star_tracker_period": period, "mekf_gain": gain.tolist()})
        if period > 1:
            includes["approximations"].append(f"the star tracker every {period} control intervals: the MEKF's "
                                              f"correction K / {period} applied at every interval (time-invariant)")
        if sensors.star_tracker_delay_s > 0:
            includes["approximations"].append("the star tracker's delay is not modelled")
    if not math.isfinite(float(np.abs(phi).max())):
        raise ValueError("flown_plant: the linearised loop is not finite")
    b_torque = np.zeros((phi_t.shape[0], 3))
    b_torque[:] = b_hub
    return FlownPlant(phi, gamma, h, parts, includes, noise, (np.asarray(a_t, dtype=float), b_torque))


def _measurement_sources(fb: Feedback, ny: int, size: int, sensors, measurement_noise) -> dict:
    """The noise sources that reach only the controller's measurement vector (E; G = 0), on unit inputs: the
    tip accelerometers' and strain gauges' of ``[sensors]`` (on their rows) and the controller's own."""
    out = {}
    start = 6 + (6 if fb.tip else 0)
    spans = (("tip accelerometers", len(fb.accelerometers), getattr(sensors, "accelerometer_noise", 0.0),
              bool(getattr(sensors, "tip_accelerometers", False))),
             ("strain gauges", len(fb.strain_gauges), getattr(sensors, "strain_noise", 0.0),
              bool(getattr(sensors, "strain_gauges", False))))
    for name, count, sigma, flown in spans:
        if count and flown and sigma > 0:
            e = np.zeros((ny, count))
            e[start: start + count] = sigma * np.eye(count)
            out[name] = (np.zeros((size, count)), e)
        start += count
    if measurement_noise is not None:
        sigma = np.asarray(measurement_noise, dtype=float)
        if sigma.shape != (ny,):
            raise ValueError(f"flown_plant: measurement_noise has {sigma.size} entries, the measurement vector {ny}")
        keep = np.flatnonzero(sigma)
        if keep.size:
            out["controller measurement"] = (np.zeros((size, keep.size)), np.diag(sigma)[:, keep])
    return out
