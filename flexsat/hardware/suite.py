"""The attitude-control hardware of one run: actuators, sensors, estimator, disturbances, delay.

:class:`Hardware` gathers what ``[actuators]``, ``[sensors]``, ``[estimator]``,
``[disturbances]`` and ``[controller] delay_steps`` ask for, checks the combination once, and
gives the simulator's loop its four hooks: what the controller is shown (:meth:`Hardware.observe`:
the truth, or the MEKF's attitude and gyro rate), the external torque (:meth:`Hardware.torque_at`,
generated from the effectors' symbolic forces), and, after the run, the whole system's inertial angular momentum
and energy (:meth:`Hardware.system`, :meth:`flexsat.dynamics.equations.Equations.momentum_energy`).
With every section at its default the hardware is ``plain`` and the run is today's ideal loop.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from ..dynamics.equations import Equations
from ..model.interface import Measurement
from ..model.reduced import ReducedModel
from .actuators import Actuators, ReactionWheels, transport_split
from .arrays import NUMPY
from .disturbances import Disturbances
from .estimator import MEKF, Estimator
from .reaction_wheels import ReactionWheelEffector
from .sensors import Sensors, SensorSuite

__all__ = ["Hardware", "modal_acceleration", "modal_strain"]


def modal_acceleration(ops, rows, rate, previous, dt, noise):
    """The tip accelerometers' output T_tip (eta'_k - eta'_k-1) / dt + noise, m/s^2
    (:class:`flexsat.hardware.sensors.Sensors`), on an array namespace (:mod:`flexsat.hardware.arrays`).

    Parameters
    ----------
    ops : namespace
    rows : matrix (n_a, N)
        The accelerometers' rows of the tip matrix, m per unit eta.
    rate, previous : vector (N,)
        eta' now and at the previous control instant.
    dt : scalar
        s.
    noise : vector (n_a,)
        m/s^2.
    """
    return ops.mtimes(rows, rate - previous) / dt + noise


def modal_strain(ops, rows, modal, noise):
    """The strain gauges' output S eta + noise (strain), on an array namespace.

    Parameters
    ----------
    ops : namespace
    rows : matrix (n_s, N)
        Strain per unit eta.
    modal : vector (N,)
    noise : vector (n_s,)
    """
    return ops.mtimes(rows, modal) + noise


def _casadi_available() -> bool:
    """Whether casadi (a declared dependency) can be imported, without importing it."""
    from importlib.util import find_spec

    try:
        return find_spec("casadi") is not None
    except ValueError:  # blocked: sys.modules["casadi"] is None
        return False


@dataclass
class Hardware:
    """The run's hardware (built by :meth:`build`).

    Parameters
    ----------
    wheels : ReactionWheels or None
    disturbances : Disturbances
    inertia : ndarray, shape (3, 3)
        Whole-spacecraft inertia about its centre of mass (gravity gradient), kg m^2.
    delay : int
        The actuators' queue, control intervals: the computation delay (``[controller] delay_steps``) plus the
        whole intervals of the transport delay (``[actuators] transport_delay_s``,
        :func:`~flexsat.hardware.actuators.transport_split`).
    fraction : float
        The transport delay's fraction of an interval f (0 <= f < 1): the plant holds the previous interval's
        input over [t_k, t_k + f dt) (its ``fraction``).
    suite : SensorSuite or None
    mekf : MEKF or None
    last_gyro : ndarray, shape (3,), or None
        The gyro sample at the previous control instant, rad/s.
    true_bias : ndarray, shape (3,), or None
        The gyro's true bias at the current control instant, rad/s.
    estimates : deque of ndarray
        The filter's attitudes of the star tracker's last ``delay`` control instants, oldest first.
    accelerometers : ndarray, shape (n_a, N), or None
        The tip accelerometers' rows of the tip matrix (m per unit eta).
    accelerometer_noise : float
        Their noise, m/s^2.
    accel_rng : numpy.random.Generator or None
        Their noise stream (apart from the star tracker's and gyro's).
    last_modal_rate : ndarray or None
        eta' at the previous control instant.
    strain_gauges : ndarray, shape (n_s, N), or None
        The strain gauges' strain per unit eta.
    strain_noise : float
        Their noise (strain).
    drive_rate : float
        The arrays' drive rate beta', rad/s (``[actuators] array_drive_rate_deg_s``; 0: still).
    drive : TurningArrays or None
        The turning arrays' effector of the run (:class:`flexsat.dynamics.drive.TurningArrays`, set by the
        simulator's plant).
    sections : dict
        The sections the effectors are built from (``"actuators"``, ``"disturbances"``; default: the
        disturbances alone).
    effector_settings : dict
        Effector name -> its own ``Settings`` (:func:`flexsat.hardware.effectors.build_effectors`).
    n_modes : int
        N, the modal coordinates the external forces may read.
    rigid_mass : ndarray, shape (6, 6), or None
        The reduced model's rigid mass matrix M_rr, the one the turning arrays' mass change is added to (the
        external forces' inertia with :attr:`drive`; set with it by the simulator's plant).
    """

    wheels: ReactionWheels | None
    disturbances: Disturbances
    inertia: np.ndarray
    delay: int = 0
    fraction: float = 0.0
    suite: SensorSuite | None = None
    mekf: MEKF | None = None
    last_gyro: np.ndarray | None = None
    true_bias: np.ndarray | None = None
    estimates: deque = dataclasses.field(default_factory=deque)
    accelerometers: np.ndarray | None = None
    accelerometer_noise: float = 0.0
    accel_rng: np.random.Generator | None = None
    last_modal_rate: np.ndarray | None = None
    strain_gauges: np.ndarray | None = None
    strain_noise: float = 0.0
    drive_rate: float = 0.0
    drive: object = None
    sections: dict = dataclasses.field(default_factory=dict)
    effector_settings: dict = dataclasses.field(default_factory=dict)
    n_modes: int = 0
    rigid_mass: np.ndarray | None = None
    _forces: object = dataclasses.field(default=None, init=False, repr=False)
    _effectors: list | None = dataclasses.field(default=None, init=False, repr=False)

    @classmethod
    def build(cls, model: ReducedModel, opts, loop, actuators: Actuators | None, sensors: Sensors | None,
              estimator: Estimator | None, disturbances: Disturbances | None,
              effector_settings=None) -> Hardware:
        """Build the run's hardware (the sections' combination is checked by
        :class:`flexsat.sim.simulator.RunOptions`).

        Parameters
        ----------
        model : ReducedModel
        opts : SimulationOptions
        loop : ControlLoop
        actuators, sensors, estimator, disturbances : optional
            The sections (None: the default).
        effector_settings : mapping, optional
            Effector name -> its own ``Settings`` (``RunOptions.effector_settings``).
        """
        actuators = actuators or Actuators()
        estimator = estimator or Estimator()
        disturbances = disturbances or Disturbances()
        wheels = actuators.wheels
        rate = math.radians(actuators.array_drive_rate_deg_s)
        inertia = model.attitude_matrices()[0][:3, :3]
        whole, fraction = transport_split(actuators.transport_delay_s, loop.dt)
        out = cls(wheels, disturbances, inertia, loop.delay_steps + whole, fraction, drive_rate=rate,
                  sections={"actuators": actuators, "disturbances": disturbances},
                  effector_settings=dict(effector_settings or {}), n_modes=model.n_modes)
        if sensors is not None and sensors.tip_accelerometers:
            out.accelerometers = model.tip_matrix[list(sensors.accelerometer_points)]
            out.accelerometer_noise = sensors.accelerometer_noise
            out.accel_rng = np.random.default_rng([sensors.seed, 2])  # apart from the MEKF's stream
        if sensors is not None and sensors.strain_gauges:
            from ..model.reduced import strain_matrix

            out.strain_gauges = strain_matrix(model, sensors.strain_points)
            out.strain_noise = sensors.strain_noise
            out.accel_rng = out.accel_rng or np.random.default_rng([sensors.seed, 2])
        if estimator.type == "mekf":
            sensors = sensors or Sensors()
            out.suite = SensorSuite(sensors, loop.dt)
            out.mekf = MEKF(sensors.arw, sensors.rrw, sensors.star_tracker_sigma, estimator.sigma_bias0)
            out.estimates = deque(maxlen=out.suite.delay)
        return out

    @property
    def plain(self) -> bool:
        """True for the ideal loop: hub torque, true states, constant disturbance, no delay."""
        return (self.wheels is None and self.mekf is None and self.constant and self.delay == 0
                and self.fraction == 0.0
                and self.accelerometers is None and self.strain_gauges is None and self.drive_rate == 0.0)

    @property
    def effectors(self) -> list:
        """The effectors of the run's equations of motion (:mod:`flexsat.dynamics.effector`), built by walking the
        registry (:func:`flexsat.hardware.effectors.build_effectors`): the reaction wheels, then the disturbances
        (evaluated inside the integrator), then any other registered effector the settings switch on."""
        if self._effectors is None:
            from .effectors import build_effectors

            sections = self.sections or {"disturbances": self.disturbances}
            built = build_effectors(sections, self.inertia, self.effector_settings)
            if "actuators" not in sections and self.wheels is not None:  # built by hand, without the sections
                built.insert(0, ReactionWheelEffector(self.wheels))
            self._effectors = built
        return list(self._effectors)

    @property
    def forces(self):
        """The external effectors' summed force and torque (:class:`flexsat.dynamics.equations.Forces`), built
        once (again once the turning arrays' :attr:`drive` is set: the inertia of their current angles)."""
        if self._forces is None or (self.drive is not None and self.drive not in self._forces.carriers):
            from ..dynamics.equations import Forces

            drive = [] if self.drive is None else [self.drive]
            self._forces = Forces([*self.effectors, *drive], self.n_modes, mass=self.rigid_mass)
        return self._forces

    @property
    def disturbed(self) -> bool:
        """True when some external effector (one without inputs: a disturbance) is on."""
        return any(not e.input_names() for e in self.effectors)

    @property
    def constant(self) -> bool:
        """True when the external torque cannot change over the run: every external effector's force depends on
        nothing but its data (derived from the symbolic forces, :attr:`Forces.constant`) and none is a body
        force (the ideal loop applies a hub torque)."""
        if not self.disturbed:
            return True
        return self.forces.all_constant and not any(self.forces.has_force)

    @property
    def constant_torque(self) -> np.ndarray:
        """The constant external torque, N m (with :attr:`constant`: all of it; else its constant effectors')."""
        if not self.disturbed:
            return np.zeros(3)
        forces = self.forces
        parts = [e for e, c in zip(forces.effectors, forces.constant, strict=True) if c]
        if len(parts) == len(forces.effectors):
            return forces(0.0, np.array([0.0, 0.0, 0.0, 1.0]))[1]
        from ..dynamics.equations import Forces

        return Forces(parts, self.n_modes)(0.0, np.array([0.0, 0.0, 0.0, 1.0]))[1]

    def torque_at(self, t: float, quaternion: np.ndarray, motion=None, states=None) -> np.ndarray:
        """The external torque at time t and the attitude ``quaternion``, N m, body axes (recorded at the
        control instants; the plants evaluate their effectors themselves): the external effectors' symbolic
        forces evaluated (:class:`flexsat.dynamics.equations.Forces`), with the turning arrays' (:attr:`drive`)
        inertia at their angles in ``states``.

        Parameters
        ----------
        t : float
            s.
        quaternion : ndarray, shape (4,)
        motion : Measurement, optional
            The velocity, body rate and modal state an effector's force may read (default: at rest).
        states : mapping, optional
            Effector -> its states now (the plant's; default :meth:`~flexsat.dynamics.effector.Effector.state_at`).
        """
        if not self.disturbed:
            return np.zeros(3)
        return self.forces(t, quaternion, motion, states)[1]

    def observe(self, k: int, meas: Measurement, dt: float) -> Measurement:
        """What the controller sees at control instant k: the truth, or the MEKF's attitude and the
        bias-corrected gyro rate. The gyro is sampled at the control instants; the filter
        propagates over the last interval with the mean of its last two samples (second-order
        accurate while the spacecraft accelerates) and folds in a star tracker attitude when one
        arrives.

        Parameters
        ----------
        k : int
        meas : Measurement
            The true state.
        dt : float
            Control interval, s.
        """
        if self.accelerometers is not None:
            rate = meas.modal_rate
            prev = rate if self.last_modal_rate is None else self.last_modal_rate
            self.last_modal_rate = rate.copy()
            noise = self.accelerometer_noise * self.accel_rng.standard_normal(self.accelerometers.shape[0])
            acc = modal_acceleration(NUMPY, self.accelerometers, rate, prev, dt, noise)
            meas = dataclasses.replace(meas, acceleration=acc)
        if self.strain_gauges is not None:
            noise = self.strain_noise * self.accel_rng.standard_normal(self.strain_gauges.shape[0])
            strain = modal_strain(NUMPY, self.strain_gauges, meas.modal, noise)
            meas = dataclasses.replace(meas, strain=strain)
        if self.mekf is None:
            return meas
        self.true_bias = self.suite.bias.copy()
        gyro = self.suite.gyro(meas.body_rate)
        if k == 0:
            self.mekf.start(self.suite.acquire(meas.quaternion))
        else:
            self.mekf.propagate(0.5 * (self.last_gyro + gyro), dt)
        fix = self.suite.star_tracker(k, meas.quaternion)
        delay = self.suite.delay
        if fix is not None and k > 0:  # a delayed fix meets the estimate of its own time
            self.mekf.update(fix, self.estimates[0] if delay else None)
        self.estimates.append(self.mekf.quaternion.copy())
        self.last_gyro = gyro
        return dataclasses.replace(meas, quaternion=self.mekf.quaternion.copy(), body_rate=self.mekf.rate(gyro))

    def system(self, model: ReducedModel, rec) -> None:
        """Fill the recorder's whole-system inertial angular momentum and energy (from the symbolic
        definition, :meth:`flexsat.dynamics.equations.Equations.momentum_energy`; left None where casadi
        cannot be imported).

        Parameters
        ----------
        model : ReducedModel
        rec : the simulator's recorder
        """
        if not _casadi_available():  # a stripped environment (the architecture test): no H and E series
            return
        # the balanced wheels: the imbalance's momentum is not in the bookkeeping (flexsat.hardware.reaction_wheels)
        effectors = [] if self.wheels is None else [ReactionWheelEffector(self.wheels.balanced)]
        parts = [rec.pos, np.zeros_like(rec.pos), rec.modal, rec.vel, rec.body_rate, rec.modal_rate]
        if self.wheels is not None:
            parts.append(rec.extra["wheel_speed"])
        if self.drive is not None:  # the turning arrays' effector (its states: the angles turned since t = 0)
            effectors.append(self.drive)
            parts.append(rec.extra["drive_angle"] - self.drive.start)
        eq = Equations(model, effectors)
        rec.momentum, rec.energy = eq.momentum_energy(np.column_stack(parts), rec.quat)
