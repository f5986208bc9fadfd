"""The hardware as stages of the compiled closed loop (:class:`flexsat.dynamics.loop.Stage`'s contract).

Each stage evaluates, on casadi symbols, the same formulas the Python loop's numpy objects call
(:mod:`flexsat.hardware.arrays`: one definition, two backends), and draws its random numbers before the
run (``sequence``) in exactly the order the Python loop draws them, so one seed gives the same run on
both loops to rounding:

* :class:`MekfStage`: the gyro (:func:`~flexsat.hardware.sensors.gyro_output`, the bias walk), the star
  tracker (:func:`~flexsat.hardware.sensors.tracker_attitude`, its rate and delay) and the MEKF
  (:func:`~flexsat.hardware.estimator.mekf_propagate`, :func:`~flexsat.hardware.estimator.mekf_update`):
  :meth:`flexsat.hardware.suite.Hardware.observe`. Writes ``seen_quaternion``, ``seen_rate``; records
  ``attitude_estimate``, ``gyro_bias``, ``gyro_bias_estimate``, ``estimate_sigma``.
* :class:`ModalSensorStage`: the tip accelerometers and strain gauges (writes ``acceleration``, ``strain``).
* :class:`WheelTachometer`: the wheels' momentum J A Omega the controller reads (``wheel_momentum``,
  :meth:`flexsat.sim.plants.NonlinearPlant.measure`).
* :class:`WheelActuator`: the held command clipped to the torque limit and distributed to the wheels
  (:func:`~flexsat.hardware.actuators.minimum_norm_torque`, the null-space biasing
  :func:`~flexsat.hardware.actuators.bias_torque`), or the controller's own motor torques clipped; writes
  ``plant_input`` (the motor torques) and ``delivered`` (-A tau); records ``wheel_torque``.

:func:`hardware_stages` gives the stages of a :class:`~flexsat.hardware.suite.Hardware` around a
controller's stage; the ideal torque actuator and the computation delay are the framework's
(:class:`flexsat.dynamics.loop.IdealTorque`, :class:`~flexsat.dynamics.loop.Delay`), and the disturbances
are effectors of the plant's step.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..dynamics.layout import MemoryLayout
from ..dynamics.loop import Stage
from .actuators import bias_torque, minimum_norm, minimum_norm_torque, wheel_momentum
from .arrays import casadi_arrays
from .estimator import mekf_propagate, mekf_residual, mekf_start, mekf_update
from .sensors import bias_walk, gyro_output, star_tracker_samples, tracker_attitude
from .suite import modal_acceleration, modal_strain

__all__ = ["MekfStage", "ModalSensorStage", "WheelTachometer", "WheelActuator", "HardwareStages", "hardware_stages"]

_IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])


class MekfStage(Stage):
    """The gyro, the star tracker and the MEKF of :meth:`flexsat.hardware.suite.Hardware.observe`, as a stage.

    Memory: q_hat (4), beta_hat (3), P (36, column-major), the last gyro sample (3), the true gyro bias
    (3), the filter's attitudes of the last d instants (4 d, oldest first) and the true attitudes of the
    last d instants (4 d), d the star tracker's delay in control intervals. Sequence, per instant k:
    n_v (3), n_u (3), the first fix's n_st (3, at k = 0), n_st (3, when the tracker samples), then the
    flags "k = 0" and "a fix is folded in" (the tracker samples and k > 0).

    Parameters
    ----------
    hw : Hardware
        With an MEKF (``hw.mekf``, ``hw.suite``), before its run.
    dt : float
        Control interval, s.
    """

    reads = ("quaternion", "body_rate")
    writes = {"seen_quaternion": 4, "seen_rate": 3, "attitude_estimate": 4, "gyro_bias": 3,
              "gyro_bias_estimate": 3, "estimate_sigma": 6}
    records = {"attitude_estimate": 4, "gyro_bias": 3, "gyro_bias_estimate": 3, "estimate_sigma": 6}
    n_sequence = 14

    def __init__(self, hw, dt: float) -> None:
        suite, mekf = hw.suite, hw.mekf
        self.suite, self.delay, self.period, self.dt = suite, suite.delay, suite.period, float(dt)
        self.memory_layout = MemoryLayout([("quaternion", 4), ("bias", 3), ("covariance", 36), ("last_gyro", 3),
                                           ("true_bias", 3), ("estimates", 4 * self.delay), ("truths", 4 * self.delay)])
        self.n_memory = self.memory_layout.size
        self.key = f"mekf_d{self.delay}"
        spec = suite.spec
        self.bias0 = np.array(spec.gyro_bias_deg_per_h) * (math.radians(1.0) / 3600.0)
        coef = [spec.arw / math.sqrt(self.dt), spec.rrw * math.sqrt(self.dt), spec.star_tracker_sigma,
                mekf.sigma_v, mekf.sigma_u, mekf.sigma_bias0, self.dt]
        self.data = [suite.gyro_frame, suite.scale, suite.tracker_offset, np.array(coef)]

    def memory0(self) -> np.ndarray:
        """Identity attitudes, zero rates, P = I (all replaced at k = 0), the initial true bias."""
        lines = np.tile(_IDENTITY, 2 * self.delay)
        return np.concatenate([_IDENTITY, np.zeros(3), np.eye(6).ravel(order="F"), np.zeros(3), self.bias0, lines])

    def sequence(self, t: np.ndarray) -> np.ndarray:
        """The standard normals of :class:`flexsat.hardware.sensors.SensorSuite`, drawn in its order from a
        generator seeded as its own, and the two flags (class docstring)."""
        rng = np.random.default_rng(self.suite.spec.seed)
        n = np.asarray(t).size
        out = np.zeros((n, self.n_sequence))
        k = np.arange(n)
        samples = star_tracker_samples(k, self.period, self.delay)
        # per instant, in order: the gyro's 3 + 3, the tracker's start 3 (k = 0), the tracker's fix 3 (when
        # it samples); one draw of them all is the same stream (a Generator's normals one after another)
        counts = 6 + 3 * (k == 0) + 3 * samples
        draws = rng.standard_normal(int(counts.sum()))
        start = np.cumsum(counts) - counts
        out[:, 0:6] = draws[start[:, None] + np.arange(6)]
        if n:
            out[0, 6:9] = draws[6:9]
        fixes = np.flatnonzero(samples)
        out[fixes, 9:12] = draws[(start[fixes] + counts[fixes] - 3)[:, None] + np.arange(3)]
        out[:, 12], out[:, 13] = k == 0, samples & (k > 0)
        return out

    def symbolic(self, ca, signals, memory, seq, data):
        """The gyro sample, the filter's start (k = 0) or propagation, the fix (when one arrives), the delay
        lines shifted: :meth:`flexsat.hardware.suite.Hardware.observe` on casadi symbols."""
        ops, d = casadi_arrays(ca), self.delay
        frame, scale, offset, coef = data
        k_v, k_u, s_st, s_v, s_u, s_b0, dt = (coef[i] for i in range(7))
        lay = self.memory_layout
        q, bias, p = memory[lay["quaternion"]], memory[lay["bias"]], ca.reshape(memory[lay["covariance"]], 6, 6)
        last_gyro, true_bias = memory[lay["last_gyro"]], memory[lay["true_bias"]]
        estimates, truths = memory[lay["estimates"]], memory[lay["truths"]]
        first, fix = seq[12], seq[13]
        quaternion = signals["quaternion"]
        gyro = gyro_output(ops, signals["body_rate"], frame, scale, true_bias, k_v * seq[0:3])
        q0, b0, p0 = mekf_start(ops, tracker_attitude(ops, quaternion, offset, s_st * seq[6:9]), s_st, s_b0)
        qp, pp = mekf_propagate(ops, q, bias, p, 0.5 * (last_gyro + gyro), dt, s_v, s_u)
        q, bias, p = ca.if_else(first, q0, qp), ca.if_else(first, b0, bias), ca.if_else(first, p0, pp)
        measured = tracker_attitude(ops, truths[0:4] if d else quaternion, offset, s_st * seq[9:12])
        z = mekf_residual(ops, q, measured, estimates[0:4] if d else None)
        qu, bu, pu = mekf_update(ops, q, bias, p, z, s_st)
        q, bias, p = ca.if_else(fix, qu, q), ca.if_else(fix, bu, bias), ca.if_else(fix, pu, p)
        lines = [estimates[4:], q, truths[4:], quaternion] if d else []
        memory_next = ca.vertcat(q, bias, ca.reshape(p, 36, 1), gyro, bias_walk(true_bias, k_u * seq[3:6]), *lines)
        out = {"seen_quaternion": q, "seen_rate": gyro - bias, "attitude_estimate": q, "gyro_bias": true_bias,
               "gyro_bias_estimate": bias, "estimate_sigma": ca.sqrt(ca.diag(p))}
        return out, memory_next


class ModalSensorStage(Stage):
    """The tip accelerometers and strain gauges of :meth:`flexsat.hardware.suite.Hardware.observe`, as a stage.

    Memory: eta' of the previous instant (N). Sequence: the accelerometers' and the gauges' standard
    normals (drawn in the Python loop's order from its generator), then the flag "k = 0".

    Parameters
    ----------
    hw : Hardware
    dt : float
        Control interval, s.
    """

    reads = ("modal", "modal_rate")

    def __init__(self, hw, dt: float) -> None:
        self.hw, self.dt = hw, float(dt)
        self.n_acc = 0 if hw.accelerometers is None else hw.accelerometers.shape[0]
        self.n_strain = 0 if hw.strain_gauges is None else hw.strain_gauges.shape[0]
        n = (hw.accelerometers if self.n_acc else hw.strain_gauges).shape[1]
        self.n_memory = n if self.n_acc else 0
        self.n_sequence = self.n_acc + self.n_strain + 1
        self.writes = {**({"acceleration": self.n_acc} if self.n_acc else {}),
                       **({"strain": self.n_strain} if self.n_strain else {})}
        self.key = f"modal_a{self.n_acc}_s{self.n_strain}"
        self.data = [hw.accelerometers if self.n_acc else np.zeros((1, 1)),
                     hw.strain_gauges if self.n_strain else np.zeros((1, 1)),
                     np.array([hw.accelerometer_noise, hw.strain_noise, self.dt])]

    def memory0(self) -> np.ndarray:
        """Zero (replaced at k = 0: the first sample differences eta' with itself)."""
        return np.zeros(self.n_memory)

    def sequence(self, t: np.ndarray) -> np.ndarray:
        """The noise of ``hw.accel_rng`` (a generator seeded as the Hardware's own), in its order."""
        seed = self.hw.accel_rng.bit_generator.seed_seq  # the Hardware's generator, not yet drawn from
        rng = np.random.default_rng(seed)
        n, width = np.asarray(t).size, self.n_acc + self.n_strain
        out = np.zeros((n, self.n_sequence))
        # per instant the accelerometers' then the gauges' normals: one draw of them all, row by row
        out[:, :width] = rng.standard_normal((n, width))
        out[:, -1] = np.arange(n) == 0
        return out

    def symbolic(self, ca, signals, memory, seq, data):
        """:func:`flexsat.hardware.suite.modal_acceleration` and :func:`~flexsat.hardware.suite.modal_strain`
        on casadi symbols."""
        ops = casadi_arrays(ca)
        acc_rows, strain_rows, coef = data
        out = {}
        rate = signals["modal_rate"]
        if self.n_acc:
            prev = ca.if_else(seq[-1], rate, memory)
            out["acceleration"] = modal_acceleration(ops, acc_rows, rate, prev, coef[2], coef[0] * seq[: self.n_acc])
        if self.n_strain:
            noise = coef[1] * seq[self.n_acc: self.n_acc + self.n_strain]
            out["strain"] = modal_strain(ops, strain_rows, signals["modal"], noise)
        return out, (rate if self.n_acc else memory)


class WheelTachometer(Stage):
    """The wheels' momentum h_w = J A Omega from the plant's wheel speeds
    (:func:`~flexsat.hardware.actuators.wheel_momentum`), written as ``wheel_momentum`` for the controller's
    feed-forward (as the Python loop's measurement).

    Parameters
    ----------
    wheels : ReactionWheels
    """

    reads = ("wheel_speed",)
    writes = {"wheel_momentum": 3}

    def __init__(self, wheels) -> None:
        self.key = f"tachometer{wheels.count}"
        self.data = [np.asarray(wheels.axes, dtype=float), np.array([wheels.inertia])]

    def symbolic(self, ca, signals, memory, seq, data):
        """:func:`~flexsat.hardware.actuators.wheel_momentum` on casadi symbols."""
        axes, inertia = data
        return {"wheel_momentum": wheel_momentum(casadi_arrays(ca), axes, inertia, signals["wheel_speed"])}, memory


class WheelActuator(Stage):
    """The reaction wheels' command distribution of :meth:`flexsat.sim.plants.NonlinearPlant.delivers`, as a
    stage: the held hub-torque command clipped to the loop's limit (as the Python loop's queue), then
    distributed within the wheels' torque and speed limits plus the null-space biasing; or, with
    ``motor_commands``, the controller's ``wheel_command`` clipped to ``max_torque`` plus the biasing.

    Parameters
    ----------
    wheels : ReactionWheels
        With the default distribution (:func:`~flexsat.hardware.actuators.minimum_norm`).
    limit : ndarray, shape (3,)
        The loop's per-axis torque limit, N m.
    motor_commands : bool
        The controller writes ``wheel_command`` (motor torques, N m) instead of a distributed hub torque.
    """

    def __init__(self, wheels, limit, motor_commands: bool = False) -> None:
        if wheels.distribution is not minimum_norm:
            raise ValueError(f"distribution {wheels.distribution!r}: the compiled wheel stage has the minimum-norm "
                             "distribution only (run a custom one on the Python loop)")
        self.wheels, self.motor_commands, n = wheels, bool(motor_commands), wheels.count
        self.biased = wheels.bias_speed is not None
        self.reads = ("held_command", "wheel_speed", *(("wheel_command",) if motor_commands else ()))
        self.writes = {"plant_input": 6 + n, "delivered": 3, "wheel_torque": n}
        self.records = {"wheel_torque": n}
        self.key = f"wheels{n}_{'motor' if motor_commands else 'hub'}_{'bias' if self.biased else 'nobias'}"
        self.data = [np.asarray(limit, dtype=float), np.asarray(wheels.axes, dtype=float),
                     np.vstack(wheels.pinv_table.all()), np.array([wheels.max_speed, wheels.max_torque])]
        if self.biased:
            self.data += [wheels.null, wheels.bias_target, np.array([wheels.inertia / wheels.bias_time_constant])]

    def symbolic(self, ca, signals, memory, seq, data):
        """:func:`~flexsat.hardware.actuators.minimum_norm_torque` and
        :func:`~flexsat.hardware.actuators.bias_torque` on casadi symbols."""
        ops, n = casadi_arrays(ca), self.wheels.count
        limit, axes, table, coef = data[:4]
        speed = signals["wheel_speed"]
        if self.motor_commands:
            tau = ops.clip(signals["wheel_command"], -coef[1], coef[1])
        else:
            command = ops.clip(signals["held_command"], -limit, limit)
            entries = [table[m * n: (m + 1) * n, :] for m in range(2**n)]
            tau = minimum_norm_torque(ops, entries, command, speed, coef[0], coef[1], n)
        if self.biased:
            null, target, gain = data[4:]
            tau = bias_torque(ops, tau, speed, null, target, gain, coef[1])
        plant_input = ca.vertcat(ca.SX.zeros(6), tau)
        return {"plant_input": plant_input, "delivered": -ca.mtimes(axes, tau), "wheel_torque": tau}, memory


class HardwareStages(NamedTuple):
    """The compiled stages of a run's hardware, in the loop's order around the controller's stage (a pair:
    ``observe, actuate = hardware_stages(...)``).

    Parameters
    ----------
    observe : list
        What the controller is shown: the sensors and the estimator (the framework's truth sensor when no MEKF).
    actuate : list
        After the controller: the computation delay (with the transport delay's whole intervals), then the
        actuator (writing ``plant_input`` and ``delivered``), then the transport delay's fraction
        (:class:`~flexsat.dynamics.loop.TransportLag`).
    """

    observe: list
    actuate: list

    def around(self, controller) -> list:
        """The whole chain: observe, the controller's stage, actuate.

        Parameters
        ----------
        controller : Stage
        """
        return [*self.observe, controller, *self.actuate]


def no_stage_reason(hw, motor_commands: bool = False) -> str | None:
    """Why a part of ``hw`` has no compiled stage (the run takes the Python loop), or None.

    Parameters
    ----------
    hw : Hardware
    motor_commands : bool
        The controller's stage writes ``wheel_command``.
    """
    if motor_commands and hw.wheels is None:
        return "the controller's motor commands need reaction wheels"
    if motor_commands and hw.delay:
        return "motor commands under a computation or transport delay have no compiled stage"
    if hw.wheels is not None and hw.wheels.distribution is not minimum_norm:
        return "a custom wheel distribution has no compiled stage"
    return None


def hardware_stages(hw, dt: float, limit, motor_commands: bool = False) -> HardwareStages | None:
    """The stages of ``hw`` (a fresh :class:`~flexsat.hardware.suite.Hardware`, before its run), or None when a
    part has none (a custom wheel distribution, motor commands under a delay): then the
    run takes the Python loop.

    Parameters
    ----------
    hw : Hardware
    dt : float
        Control interval, s.
    limit : ndarray, shape (3,)
        The loop's per-axis torque limit, N m.
    motor_commands : bool
        The controller's stage writes ``wheel_command``.
    """
    from ..dynamics.loop import Delay, IdealTorque, TransportLag, TruthSensor

    if no_stage_reason(hw, motor_commands):
        return None
    observe = [] if hw.wheels is None else [WheelTachometer(hw.wheels)]
    if hw.accelerometers is not None or hw.strain_gauges is not None:
        observe.append(ModalSensorStage(hw, dt))
    observe.append(MekfStage(hw, dt) if hw.mekf is not None else TruthSensor())
    actuate = [Delay(hw.delay)] if hw.delay else []
    actuate.append(IdealTorque(limit) if hw.wheels is None else WheelActuator(hw.wheels, limit, motor_commands))
    if hw.fraction:  # a transport delay's part of an interval: the plant's previous input, held over f dt
        actuate.append(TransportLag(6 + (0 if hw.wheels is None else hw.wheels.count)))
    return HardwareStages(observe, actuate)
