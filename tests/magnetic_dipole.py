"""A residual magnetic dipole in the Earth's field, as a newcomer's effector: one module (this one) plus one
registry line (``EFFECTORS["magnetic_dipole"] = MagneticDipole``, or the entry point
``magnetic_dipole = "tests.magnetic_dipole:MagneticDipole"`` of the group ``flexsat.effectors``). The tests
(tests/test_one_definition_eff.py) register it themselves.

The torque of a dipole m (A m^2, body axes) in a field B (T) is T = m x B (Wertz, *Spacecraft Attitude
Determination and Control*, Eq. 17-57). The field is the Earth's as a dipole aligned with its spin axis, on a
circular equatorial (prograde) orbit of altitude h: B = B_0 (R_E / r)^3 along the orbit normal (north), with
B_0 = 3.12e-5 T the equatorial surface field (Wertz, Sect. 5.1) and r = R_E + h. In the scenario's reference
frame (the orbit frame at t = 0, y the negative orbit normal, :mod:`flexsat.hardware.disturbances`) it is the
constant B_ref = (0, -B_0 (R_E / r)^3, 0): the orbit frame turns about y, which leaves it unchanged; in body
axes it is R^T B_ref, so the torque depends on the attitude.

Settings: ``[disturbances] residual_dipole`` (A m^2, body axes), on the orbit of ``[disturbances]
orbit_altitude_km`` (without an orbit there is no field, and the key is refused).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexsat.common.params import magnitude, param, validate
from flexsat.common.rotations import cross
from flexsat.dynamics.effector import Effector, Terms
from flexsat.hardware.disturbances import EARTH_RADIUS

#: The Earth's equatorial surface field, T (Wertz, Sect. 5.1).
SURFACE_FIELD = 3.12e-5


def field_strength(altitude_km: float) -> float:
    """B_0 (R_E / r)^3 at altitude h (km), T."""
    return SURFACE_FIELD * (EARTH_RADIUS / (EARTH_RADIUS + 1e3 * altitude_km)) ** 3


@dataclass(frozen=True)
class DipoleSettings:
    """The dipole's own keys of ``[disturbances]``.

    Parameters
    ----------
    residual_dipole : tuple of float
        m, A m^2, body axes.
    """

    residual_dipole: tuple[float, float, float] = param((0.0, 0.0, 0.0), "A m^2",
                                                        "residual magnetic dipole, body axes", magnitude(1e3))

    def __post_init__(self) -> None:
        validate(self)


class MagneticDipole(Effector):
    """T = m x R^T B_ref (the module docstring) on the hub, at the integrator's attitude.

    Parameters
    ----------
    dipole : tuple of float
        m, A m^2, body axes.
    field : float
        |B|, T.
    """

    name = block = "magnetic_dipole"
    time_varying = True
    section, Settings, drivers = "disturbances", DipoleSettings, ("residual_dipole",)
    inactive = ((("residual_dipole",), lambda s: None if s["disturbances"].orbit_altitude_km is not None else
                 "no orbit_altitude_km: there is no magnetic field; give the orbit"),)

    @classmethod
    def from_settings(cls, settings: DipoleSettings, sections, inertia) -> MagneticDipole | None:
        """The dipole of ``residual_dipole`` on the orbit of ``[disturbances] orbit_altitude_km``, else None.

        Parameters
        ----------
        settings : DipoleSettings
        sections : mapping
        inertia : ndarray
            Unused.
        """
        orbit = sections["disturbances"].orbit_altitude_km if "disturbances" in sections else None
        if not any(settings.residual_dipole) or orbit is None:
            return None
        return cls(settings.residual_dipole, field_strength(orbit))

    @classmethod
    def example(cls) -> MagneticDipole:
        """(1, 2, 50) A m^2 at 500 km."""
        return cls((1.0, 2.0, 50.0), field_strength(500.0))

    def __init__(self, dipole, field: float) -> None:
        self.dipole, self.field = np.array(dipole, dtype=float), float(field)

    def data(self) -> list[np.ndarray]:
        """m (3 x 1) and |B| (1 x 1)."""
        return [self.dipole[:, None], np.array([[self.field]])]

    def force(self, s: Terms):
        """(None, m x R^T B_ref).

        Parameters
        ----------
        s : Terms
        """
        m, b = s.p
        return None, s.ca.vertcat(*cross([m[i] for i in range(3)], s.to_body((0.0, -b, 0.0))))
