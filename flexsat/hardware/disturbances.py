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

The torque is evaluated at each control instant from the true attitude and held over the
interval (the orbit periods are thousands of control intervals). Near the LVLH attitude a rigid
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
from ..common.rotations import quat_to_matrix

__all__ = ["Disturbances", "gravity_gradient", "EARTH_MU", "EARTH_RADIUS"]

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
    def constant(self) -> bool:
        """True when the torque does not change over the run (only the constant part is set)."""
        return self.orbit_altitude_km is None and not any(self.sinusoid_amplitude)

    @property
    def orbit_rate(self) -> float:
        """n, rad/s (0 without an orbit)."""
        if self.orbit_altitude_km is None:
            return 0.0
        return math.sqrt(EARTH_MU / (EARTH_RADIUS + 1e3 * self.orbit_altitude_km) ** 3)

    def torque_at(self, t: float, quaternion: np.ndarray, inertia: np.ndarray) -> np.ndarray:
        """The external torque at time t (s) and attitude ``quaternion``, N m, body axes.

        Parameters
        ----------
        t : float
            s.
        quaternion : ndarray, shape (4,)
            Attitude relative to the reference (LVLH at t = 0) frame.
        inertia : ndarray, shape (3, 3)
            Whole-spacecraft inertia about its centre of mass, kg m^2.
        """
        out = np.array(self.torque, dtype=float)
        if any(self.sinusoid_amplitude):
            out += np.array(self.sinusoid_amplitude) * math.sin(2.0 * math.pi * self.sinusoid_frequency_hz * t)
        if self.orbit_altitude_km is not None:
            out += gravity_gradient(self.orbit_rate, t, quaternion, inertia)
        return out


def gravity_gradient(n: float, t: float, quaternion: np.ndarray, inertia: np.ndarray) -> np.ndarray:
    """T_gg = 3 n^2 c x (I c) with c the nadir direction in body axes (module docstring), N m.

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
    nadir = np.array([-math.sin(n * t), 0.0, math.cos(n * t)])
    c = quat_to_matrix(quaternion).T @ nadir
    return 3.0 * n * n * np.cross(c, inertia @ c)
