"""External torques on the hub: the ``[disturbances]`` section.

* A constant torque T_c (body axes): solar pressure, a thruster leak.
* A sinusoidal torque A sin(2 pi f t) (body axes): a wheel imbalance.
* The gravity-gradient torque on a circular orbit of altitude h (Wertz, *Spacecraft Attitude
  Determination and Control*, Eq. 17-52):

      T_gg = 3 n^2 c x (I c),   n = sqrt(mu / r^3), r = R_E + h,

  with c the unit nadir vector in body axes and I the whole spacecraft's inertia about its centre
  of mass (the rigid block of the reduced model with the translation condensed out,
  :meth:`flexsat.model.reduced.ReducedModel.attitude_matrices`). The reference frame is the orbit
  (LVLH) frame at t = 0: x along the velocity, z to nadir, y to the negative orbit normal, so the
  nadir direction turns about y at -n: c_ref(t) = (-sin nt, 0, cos nt).

Each is an effector of the equations of motion (:mod:`flexsat.dynamics.effector`; :meth:`Disturbances.effectors`),
evaluated inside the integrator, continuous in time and attitude: the gravity gradient at every stage
of every substep, at its time t and attitude R = R_k exp([phi]x); the sinusoid through its phase
states (an exact oscillator, :class:`SinusoidalTorque`). The recorded ``disturbance_torque`` is its value at the
control instants. Near the LVLH attitude a rigid
spacecraft librates in pitch at n sqrt(3 (I_x - I_z) / I_y), i.e. sqrt(3) n when I_x - I_z = I_y.

>>> import numpy as np
>>> d = Disturbances(orbit_altitude_km=500.0)
>>> round(d.orbit_rate * 5676.98 / (2 * np.pi), 3)  # one orbit in ~94.6 min
1.0
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..common.params import between, magnitude, param, validate
from ..common.rotations import cross
from ..dynamics.effector import Effector, Terms

__all__ = ["Disturbances", "gravity_gradient", "EARTH_MU", "EARTH_RADIUS", "ConstantTorque", "SinusoidalTorque",
           "GravityGradient"]

EARTH_MU = 3.986004418e14  # m^3/s^2
EARTH_RADIUS = 6378137.0  # m


@dataclass(frozen=True)
class Disturbances:
    """External torques unseen by the controller.

    Parameters
    ----------
    torque : tuple of float
        Constant torque, body axes, N m.
    orbit_altitude_km : float, optional
        Circular orbit altitude for the gravity-gradient torque, km (None: no gravity gradient).
    sinusoid_amplitude : tuple of float
        Amplitude of the sinusoidal torque per body axis, N m.
    sinusoid_frequency_hz : float
        Its frequency, Hz.
    """

    torque: tuple[float, float, float] = param((0.0, 0.0, 0.0), "N m", "constant external torque, body axes",
                                                  magnitude(10))
    orbit_altitude_km: float | None = param(None, "km", "circular orbit altitude (gravity gradient)",
                                                 between(100, 1e6))
    sinusoid_amplitude: tuple[float, float, float] = param((0.0, 0.0, 0.0), "N m",
                                                           "sinusoidal torque amplitude, body axes",
                                                           magnitude(10))
    sinusoid_frequency_hz: float = param(0.0, "Hz", "sinusoidal torque frequency", between(0, 500))

    def __post_init__(self) -> None:
        validate(self)

    @property
    def orbit_rate(self) -> float:
        """n, rad/s (0 without an orbit)."""
        if self.orbit_altitude_km is None:
            return 0.0
        return math.sqrt(EARTH_MU / (EARTH_RADIUS + 1e3 * self.orbit_altitude_km) ** 3)

    def effectors(self, inertia: np.ndarray) -> list[Effector]:
        """The section's own disturbances as effectors of the equations of motion (none for the parts that are
        zero), each from its :meth:`~flexsat.dynamics.effector.Effector.from_settings`; a run's whole list,
        with the wheels and any other registered effector, is :attr:`flexsat.hardware.suite.Hardware.effectors`.

        Parameters
        ----------
        inertia : ndarray, shape (3, 3)
            Whole-spacecraft inertia about its centre of mass (gravity gradient), kg m^2.
        """
        sections = {"disturbances": self}
        built = [cls.from_settings(self, sections, inertia) for cls in (ConstantTorque, SinusoidalTorque,
                                                                         GravityGradient)]
        return [e for e in built if e is not None]


class ConstantTorque(Effector):
    """A constant body torque T_c on the hub (in the stepper's exact linear part: the constant term c).

    Parameters
    ----------
    torque : tuple of float
        N m, body axes.
    """

    name = block = "constant_torque"
    section, keys, drivers = "disturbances", ("torque",), ("torque",)

    @classmethod
    def from_settings(cls, settings: Disturbances, sections, inertia) -> ConstantTorque | None:
        """T_c = ``[disturbances] torque``, when any component is non-zero.

        Parameters
        ----------
        settings : Disturbances
        sections : mapping
        inertia : ndarray
            Unused.
        """
        return cls(settings.torque) if any(settings.torque) else None

    @classmethod
    def example(cls) -> ConstantTorque:
        """0.01, -0.02, 0.03 N m."""
        return cls((0.01, -0.02, 0.03))

    def __init__(self, torque) -> None:
        self.torque = np.array(torque, dtype=float)

    def data(self) -> list[np.ndarray]:
        """Its numbers, the compiled code's data."""
        return [self.torque[:, None]]

    def force(self, s: Terms):
        """(None, T_c): the torque on the hub.

        Parameters
        ----------
        s : Terms
        """
        return None, s.p[0]


class SinusoidalTorque(Effector):
    """A body torque A sin(Omega t) (N m; A per axis, Omega = 2 pi f) on the hub, continuous in time.

    The phase is carried as two states s = sin(Omega t), c = cos(Omega t) with s' = Omega c, c' = -Omega s
    (a harmonic oscillator, starting at (0, 1)) and the torque is A s: all linear, so the exp-rk4 stepper's
    exact linear flow integrates the sinusoid exactly at any frequency and ``solve_ivp`` to its tolerance.

    Parameters
    ----------
    amplitude : tuple of float
        A, N m per body axis.
    frequency_hz : float
        f, Hz.
    """

    name = block = "sinusoidal_torque"
    section, keys, drivers = "disturbances", ("sinusoid_amplitude", "sinusoid_frequency_hz"), ("sinusoid_amplitude",)
    inactive = (
        (("sinusoid_amplitude",),
         lambda s: "sinusoid_frequency_hz = 0: A sin(0) is no torque; give the frequency (a constant torque is "
         "[disturbances] torque)" if s["disturbances"].sinusoid_frequency_hz == 0 else None),
        (("sinusoid_frequency_hz",),
         lambda s: None if any(s["disturbances"].sinusoid_amplitude) else
         "sinusoid_amplitude is zero: there is no sinusoid; give its amplitude"),
    )

    @classmethod
    def from_settings(cls, settings: Disturbances, sections, inertia) -> SinusoidalTorque | None:
        """A sin(2 pi f t) from ``sinusoid_amplitude`` and ``sinusoid_frequency_hz``, when both are non-zero.

        Parameters
        ----------
        settings : Disturbances
        sections : mapping
        inertia : ndarray
            Unused.
        """
        if any(settings.sinusoid_amplitude) and settings.sinusoid_frequency_hz > 0:
            return cls(settings.sinusoid_amplitude, settings.sinusoid_frequency_hz)
        return None

    @classmethod
    def example(cls) -> SinusoidalTorque:
        """(0.1, 0.2, 0) N m at 1.5 Hz."""
        return cls((0.1, 0.2, 0.0), 1.5)

    def __init__(self, amplitude, frequency_hz: float) -> None:
        self.amplitude = np.array(amplitude, dtype=float)
        self.frequency_hz = float(frequency_hz)

    def state_names(self) -> tuple[str, ...]:
        """(sin, cos) of the phase Omega t."""
        return ("sinusoid_sin", "sinusoid_cos")

    def initial_state(self) -> np.ndarray:
        """(0, 1): sin and cos of 0."""
        return np.array([0.0, 1.0])

    def state_at(self, t: float) -> np.ndarray:
        """(sin Omega t, cos Omega t): the phase states at t (s), for the plants that hold the torque.

        Parameters
        ----------
        t : float
            s.
        """
        phase = 2.0 * math.pi * self.frequency_hz * t
        return np.array([math.sin(phase), math.cos(phase)])

    def data(self) -> list[np.ndarray]:
        """Its numbers, the compiled code's data."""
        return [self.amplitude[:, None], np.array([[2.0 * math.pi * self.frequency_hz]])]

    def force(self, s: Terms):
        """(None, A s): the torque on the hub, s = sin(Omega t) its phase state.

        Parameters
        ----------
        s : Terms
        """
        return None, s.p[0] * s.x[0]

    def rates(self, s: Terms, acceleration):
        """(Omega c, -Omega s).

        Parameters
        ----------
        s : Terms
        acceleration : SX
            nu' (unused).
        """
        omega = s.p[1]
        return s.ca.vertcat(omega * s.x[1], -omega * s.x[0])


class GravityGradient(Effector):
    """T_gg = 3 n^2 c x (I c) (module docstring) at the integrator's t and attitude R = R_k exp([phi]x), I the
    inertia of the current mass properties (with turning arrays the given one plus the change since t = 0,
    ``Terms.inertia_change``).

    Parameters
    ----------
    orbit_rate : float
        n, rad/s.
    inertia : ndarray, shape (3, 3)
        Whole-spacecraft inertia about its centre of mass, kg m^2.
    """

    name = block = "gravity_gradient"
    time_varying = True
    section, keys = "disturbances", ("orbit_altitude_km",)

    @classmethod
    def from_settings(cls, settings: Disturbances, sections, inertia) -> GravityGradient | None:
        """T_gg on the circular orbit at ``orbit_altitude_km``, when it is given.

        Parameters
        ----------
        settings : Disturbances
        sections : mapping
        inertia : ndarray, shape (3, 3)
            Whole-spacecraft inertia about its centre of mass, kg m^2.
        """
        return None if settings.orbit_altitude_km is None else cls(settings.orbit_rate, inertia)

    @classmethod
    def example(cls) -> GravityGradient:
        """At 500 km, a 700/800/1400 kg m^2 spacecraft with a product of inertia."""
        return cls(Disturbances(orbit_altitude_km=500.0).orbit_rate,
                   np.array([[700.0, 5.0, 0.0], [5.0, 800.0, -3.0], [0.0, -3.0, 1400.0]]))

    def __init__(self, orbit_rate: float, inertia: np.ndarray) -> None:
        self.orbit_rate = float(orbit_rate)
        self.inertia = np.array(inertia, dtype=float)

    def data(self) -> list[np.ndarray]:
        """Its numbers, the compiled code's data."""
        return [np.array([[self.orbit_rate]]), self.inertia]

    def force(self, s: Terms):
        """(None, T_gg) at the stage's time and attitude.

        Parameters
        ----------
        s : Terms
        """
        n, inertia = s.p
        if s.inertia_change is not None:  # turning arrays: the inertia of the current drive angles
            inertia = inertia + s.inertia_change
        nadir = (-s.ca.sin(n * s.t), 0.0, s.ca.cos(n * s.t))
        return None, s.ca.vertcat(*gravity_gradient_components(n, s.to_body(nadir), inertia))


def gravity_gradient_components(n, c, inertia) -> tuple:
    """3 n^2 c x (I c) (a 3-tuple), generic over floats and casadi: c the unit nadir vector in body axes
    (a 3-sequence), ``inertia`` indexable as inertia[i, j], kg m^2 (Wertz Eq. 17-52)."""
    ic = [inertia[i, 0] * c[0] + inertia[i, 1] * c[1] + inertia[i, 2] * c[2] for i in range(3)]
    k = 3.0 * n * n
    return tuple(k * a for a in cross(c, ic))


def gravity_gradient(n: float, t: float, quaternion: np.ndarray, inertia: np.ndarray) -> np.ndarray:
    """T_gg = 3 n^2 c x (I c) with c the nadir direction in body axes (module docstring), N m: the
    :class:`GravityGradient` effector's symbolic force evaluated (:class:`flexsat.dynamics.equations.Forces`).

    Parameters
    ----------
    n : float
        Orbit rate, rad/s.
    t : float
        s.
    quaternion : ndarray, shape (4,)
    inertia : ndarray, shape (3, 3)
        kg m^2.
    """
    from ..dynamics.equations import Forces

    return Forces([GravityGradient(n, inertia)])(t, np.asarray(quaternion, dtype=float))[1]
