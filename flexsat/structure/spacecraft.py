"""The spacecraft: a cubic rigid hub carrying honeycomb-sandwich solar panels (Sect. 2, Table 2).

All quantities are SI: metres, kilograms, seconds, pascals. The body frame o-xyz has its origin at
the hub's centre; the right panel is clamped to the hub face x = +r0 and spans r0 <= x <= r0 + L,
the left panel is clamped to x = -r0 and spans -(r0 + L_l) <= x <= -r0 (Figs. 1–2, Table 1); each
spans -b <= y <= b of its own width. The paper's spacecraft has two identical panels (the left one
the right one's mirror image); ``panel_length_left`` and ``panel_width_left`` give the left panel
its own size, and ``panels = "right"`` flies a single wing. Both panels are the same honeycomb.
With unequal panels or a single wing the centre of mass leaves the hub centre
(:attr:`Spacecraft.center_of_mass`).

Solar-array drive angle beta (issue #25): each panel is turned about its own long axis (the body x
axis, through its root line y = z = 0) by beta, so a panel point at panel coordinates (x, y, z)
sits at (+-(r0 + x), y cos beta - z sin beta, y sin beta + z cos beta) and its deflection lies along
the rotated normal n = (0, -sin beta, cos beta): the rotation R_x(beta) of :func:`drive_rotation`.
``drive_angle_deg`` turns both panels, ``drive_angle_left_deg`` the left one alone (default: the
same angle). beta = 0 is the paper's spacecraft.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..common.params import (
    LIMITS,
    ParameterError,
    between,
    check_field,
    field_key,
    magnitude,
    open_interval,
    param,
    require,
    unit_range,
    validate,
)

__all__ = ["Hub", "Honeycomb", "Panel", "EquivalentPlate", "Spacecraft", "drive_rotation"]

#: The drive angles accepted, deg: one turn either way (a sun-tracking array's angle modulo 360).
DRIVE_ANGLE_RANGE = (-360.0, 360.0)
#: The largest product of inertia accepted, kg m^2 (the moments' own bound).
MAX_PRODUCT = LIMITS["unit_ranges"]["kg m^2"][1]


def drive_rotation(beta: float) -> np.ndarray:
    """R_x(beta), the rotation of a panel turned by the drive angle beta (rad) about the body x axis.

    Columns: the panel's x, y and normal axes in body axes; the normal is n = (0, -sin beta, cos beta).
    beta = 0 gives the identity exactly.

    Parameters
    ----------
    beta : float
        Drive angle, rad.
    """
    c, s = math.cos(beta), math.sin(beta)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


@dataclass(frozen=True)
class Hub:
    """The rigid central body.

    Parameters
    ----------
    half_side : float
        r0, half the side of the cubic hub, m; the panels are clamped at x = +-r0.
    mass : float
        m_R, kg.
    inertia : tuple of float
        (J_xx, J_yy, J_zz), the hub's central moments of inertia about the body axes, kg m^2.
    products : tuple of float
        (J_xy, J_xz, J_yz), the off-diagonal elements of the hub's central inertia tensor in body
        axes (J_xy = -int x y dm), kg m^2; zero (the default) when the body axes are principal.
    """

    half_side: float = param(1.0, "m", "hub half side r0", unit_range("m"), key="hub_half_side")
    mass: float = param(150.0, "kg", "hub mass m_R", unit_range("kg"), key="hub_mass")
    inertia: float | tuple[float, float, float] = param((100.0, 100.0, 100.0), "kg m^2", "hub principal moments "
                                                        "[Jx, Jy, Jz] (one number: all three)", unit_range("kg m^2"),
                                                        key="hub_inertia")
    products: tuple[float, float, float] = param((0.0, 0.0, 0.0), "kg m^2", "hub products of inertia [Jxy, Jxz, Jyz] "
                                                 "(tensor elements)", magnitude(MAX_PRODUCT),
                                                 key="hub_products_of_inertia")

    def __post_init__(self) -> None:
        validate(self)
        if isinstance(self.inertia, float):
            object.__setattr__(self, "inertia", (self.inertia,) * 3)
        jx, jy, jz = self.inertia
        if jx > jy + jz or jy > jx + jz or jz > jx + jy:
            raise ValueError(
                f"hub_inertia={self.inertia!r}: principal moments must satisfy the triangle "
                "inequality (each <= sum of the other two) for a physical body"
            )
        products = self.products
        if any(products):
            moments = np.linalg.eigvalsh(self.tensor)
            if moments[0] <= 0 or moments[2] > moments[0] + moments[1] * (1 + 1e-12):
                raise ValueError(
                    f"hub_products_of_inertia={products!r} with hub_inertia={self.inertia!r}: the tensor's "
                    f"principal moments {np.round(moments, 6).tolist()} must be positive and satisfy the "
                    "triangle inequality for a physical body")

    @property
    def tensor(self) -> np.ndarray:
        """The hub's central inertia tensor in body axes, kg m^2, shape (3, 3)."""
        (jx, jy, jz), (xy, xz, yz) = self.inertia, self.products
        return np.array([[jx, xy, xz], [xy, jy, yz], [xz, yz, jz]])


@dataclass(frozen=True)
class Panel:
    """Geometry of each (identical) panel.

    Parameters
    ----------
    length : float
        L, m, from the hub face to the tip.
    width : float
        2b, m.
    """

    length: float = param(8.0, "m", "panel length L", unit_range("m"), key="panel_length")
    width: float = param(2.0, "m", "panel width 2b", unit_range("m"), key="panel_width")

    def __post_init__(self) -> None:
        validate(self)

    @property
    def half_width(self) -> float:
        """b, m."""
        return 0.5 * self.width


@dataclass(frozen=True)
class EquivalentPlate:
    """The isotropic plate equivalent to the sandwich, Eqs. (3)–(4) and (17).

    Parameters
    ----------
    thickness : float
        t_eq = 2H, m.
    youngs_modulus : float
        E, Pa.
    shear_modulus : float
        G, Pa.
    density : float
        rho, kg/m^3.
    poisson_ratio : float
        mu.
    """

    thickness: float
    youngs_modulus: float
    shear_modulus: float
    density: float
    poisson_ratio: float

    @property
    def half_thickness(self) -> float:
        """H = t_eq / 2, m."""
        return 0.5 * self.thickness

    @property
    def q11(self) -> float:
        """Q11 = Q22 = E / (1 - mu^2), Pa, Eq. (17)."""
        return self.youngs_modulus / (1.0 - self.poisson_ratio**2)

    @property
    def q12(self) -> float:
        """Q12 = mu E / (1 - mu^2), Pa, Eq. (17)."""
        return self.poisson_ratio * self.q11

    @property
    def q66(self) -> float:
        """Q66 = G, Pa, Eq. (17)."""
        return self.shear_modulus

    @property
    def areal_density(self) -> float:
        """rho t_eq, kg/m^2."""
        return self.density * self.thickness

    @property
    def bending_stiffness(self) -> float:
        """D = E t_eq^3 / (12 (1 - mu^2)), N m."""
        return self.q11 * self.thickness**3 / 12.0


@dataclass(frozen=True)
class Honeycomb:
    """Aluminium honeycomb sandwich of the solar panels (Fig. 3, Table 2).

    Parameters
    ----------
    core_height : float
        2 h_c, m.
    face_thickness : float
        h_f, each face sheet, m.
    cell_size : float
        l_c, m.
    wall_thickness : float
        delta_c, cell wall, m.
    youngs_modulus : float
        E0 (= E_f), Pa.
    density : float
        rho0 (= rho_f), kg/m^3.
    poisson_ratio : float
        mu, in (-1, 0.5).
    shear_modulus : float or None
        G0 (= G_f), Pa; None means the isotropic value E0 / (2 (1 + mu)).
    """

    core_height: float = param(0.0197, "m", "honeycomb core height 2h_c", unit_range("m"))
    face_thickness: float = param(0.15e-3, "m", "face sheet thickness h_f", unit_range("m"))
    cell_size: float = param(6.35e-3, "m", "honeycomb cell size l_c", unit_range("m"))
    wall_thickness: float = param(0.0254e-3, "m", "cell wall thickness delta_c (< 3/8 of cell_size)", unit_range("m"))
    youngs_modulus: float = param(6.89e10, "Pa", "face sheet Young's modulus E0", unit_range("Pa"))
    density: float = param(2.8e3, "kg/m^3", "face sheet density rho0", unit_range("kg/m^3"))
    poisson_ratio: float = param(0.33, "-", "Poisson ratio mu", open_interval(-1.0, 0.5))
    shear_modulus: float | None = param(None, "Pa", "face sheet shear modulus G0 (default: E0 / (2 (1 + mu)))",
                                        unit_range("Pa"))

    def __post_init__(self) -> None:
        validate(self)
        if self.wall_thickness >= 3.0 * self.cell_size / 8.0:
            raise ValueError(
                f"wall_thickness={self.wall_thickness!r}: must be < 3/8 of cell_size "
                f"({3 * self.cell_size / 8:g} m), or the core would be denser than solid (Eq. 3)"
            )

    @classmethod
    def from_total_height(cls, total_height: float, core_height: float, **material: float) -> Honeycomb:
        """A sandwich given its total height 2h and core height 2h_c (m): h_f = h - h_c.

        Parameters
        ----------
        total_height : float
            2h, m.
        core_height : float
            2h_c, m.
        **material
            Other Honeycomb fields (E0, rho0, ...).
        """
        total_height = check_field(cls, "core_height", total_height, key="panel_height")
        core_height = check_field(cls, "core_height", core_height)
        if core_height >= total_height:
            raise ValueError(
                f"core_height={core_height!r}: must be < panel_height={total_height!r} m "
                "(the face sheets need a positive thickness)"
            )
        return cls(core_height=core_height, face_thickness=0.5 * (total_height - core_height), **material)

    @property
    def total_height(self) -> float:
        """2h = 2 h_c + 2 h_f, m."""
        return self.core_height + 2.0 * self.face_thickness

    @property
    def face_shear_modulus(self) -> float:
        """G0, Pa."""
        if self.shear_modulus is None:
            return self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))
        return self.shear_modulus

    @property
    def core_density(self) -> float:
        """rho_c = 8 delta_c / (3 l_c) rho0, kg/m^3, Eq. (3)."""
        return 8.0 * self.wall_thickness / (3.0 * self.cell_size) * self.density

    def equivalent_plate(self) -> EquivalentPlate:
        """The equivalent isotropic plate, Eq. (4)."""
        hc = 0.5 * self.core_height
        hf = self.face_thickness
        t_eq = math.sqrt(12.0 * hc**2 + 12.0 * hc * hf + 4.0 * hf**2)
        return EquivalentPlate(
            thickness=t_eq,
            youngs_modulus=2.0 * hf * self.youngs_modulus / t_eq,
            shear_modulus=2.0 * hf * self.face_shear_modulus / t_eq,
            density=(2.0 * hf * self.density + 2.0 * hc * self.core_density) / t_eq,
            poisson_ratio=self.poisson_ratio,
        )


#: ``panels`` values: both wings, or the right one alone.
LAYOUTS = ("both", "right")


@dataclass(frozen=True)
class Spacecraft:
    """Hub plus one or two panels (Figs. 1–2): by default two identical, mirror-image ones.

    Use :meth:`table2` for the paper's spacecraft and :meth:`replace` for variants.

    Parameters
    ----------
    hub : Hub
    panel : Panel
        The right panel's geometry (and the left one's, unless ``panel_left`` is given).
    honeycomb : Honeycomb
        The panels' sandwich.
    panel_left : Panel, optional
        The left panel's geometry when it differs from the right one's.
    panels : str
        "both" or "right" (a single wing on the +x face).
    drive_angle_deg : float
        beta, deg: the right panel's (and, by default, the left panel's) drive angle about x.
    drive_angle_left_deg : float, optional
        The left panel's beta, deg, when it differs (None: ``drive_angle_deg``).
    """

    hub: Hub = dataclasses.field(default_factory=Hub)
    panel: Panel = dataclasses.field(default_factory=Panel)
    honeycomb: Honeycomb = dataclasses.field(default_factory=Honeycomb)
    panel_left: Panel | None = None
    panels: str = param("both", "", "the panels present: both, or right (a single wing)", choices=LAYOUTS)
    drive_angle_deg: float = param(0.0, "deg", "solar-array drive angle beta of both panels",
                                   between(*DRIVE_ANGLE_RANGE))
    drive_angle_left_deg: float | None = param(None, "deg", "the left panel's drive angle beta (default: "
                                               "drive_angle_deg)", between(*DRIVE_ANGLE_RANGE))

    def __post_init__(self) -> None:
        for name, kind in (("hub", Hub), ("panel", Panel), ("honeycomb", Honeycomb)):
            require(name, getattr(self, name), kind)
        require("panel_left", self.panel_left, Panel, optional=True)
        validate(self)
        if self.panels == "right" and self.panel_left is not None:
            raise ParameterError("panel_length_left", self.panel_left.length,
                                 "there is no left panel with panels = 'right'")
        if self.drive_angle_left_deg is not None:
            if self.panels == "right":
                raise ParameterError("drive_angle_left_deg", self.drive_angle_left_deg,
                                     "there is no left panel with panels = 'right'")
            if self.drive_angle_left_deg == self.drive_angle_deg:
                object.__setattr__(self, "drive_angle_left_deg", None)

    @classmethod
    def table2(cls) -> Spacecraft:
        """The spacecraft of Table 2: L = 8 m, 2b = 2 m, r0 = 1 m, m_R = 150 kg, J = 100 kg m^2."""
        return cls(Hub(), Panel(), Honeycomb())

    @classmethod
    def from_parameters(cls, params: Mapping[str, object]) -> Spacecraft:
        """Table 2 with the given flat parameters (names in :data:`PARAMETERS`) replaced.

        ``hub_inertia`` may be one number (all three axes) or three. Unknown names raise
        ``ValueError`` with the closest valid name.

        Parameters
        ----------
        params : mapping
            Flat parameter names to values; anything else raises :class:`ParameterError` (a ``ValueError``)
            naming ``params``, the value and what is allowed, as the constructors' argument checks do.
        """
        if not isinstance(params, Mapping):
            raise ParameterError("params", params, "must be a mapping of spacecraft parameter names to values, "
                                 f"e.g. {{'panel_length': 4.0}} (names: {', '.join(PARAMETERS)}), "
                                 f"not {type(params).__name__}")
        return cls.table2().replace(**dict(params))

    def replace(self, **params: object) -> Spacecraft:
        """A copy with flat parameters replaced, e.g. ``sc.replace(panel_length=4.0)``.

        A left panel given only one of ``panel_length_left``/``panel_width_left`` takes the other
        from the right panel; a left panel equal to the right one is stored as "the same".

        Parameters
        ----------
        **params
            Flat parameters, e.g. ``panel_length=4.0`` (m).
        """
        parts: dict[str, dict[str, object]] = {"hub": {}, "panel": {}, "honeycomb": {}, "panel_left": {},
                                               "spacecraft": {}}
        for name, value in params.items():
            if name not in PARAMETERS:
                close = difflib.get_close_matches(name, PARAMETERS, n=1)
                hint = f"; did you mean {close[0]!r}?" if close else ""
                raise ValueError(
                    f"unknown spacecraft parameter {name!r}{hint} (allowed: {', '.join(PARAMETERS)})"
                )
            component, attr, _ = PARAMETERS[name]
            if value is None and component == "panel_left":
                continue  # "same as the right panel"
            parts[component][attr] = value  # drive_angle_left_deg = None: "the same angle as the right panel"
        panel = dataclasses.replace(self.panel, **parts["panel"])
        left = self.panel_left
        if parts["panel_left"]:
            try:
                left = dataclasses.replace(left if left is not None else panel, **parts["panel_left"])
            except ParameterError as exc:  # the left panel's own keys
                raise ParameterError(f"{exc.key}_left", exc.value, exc.reason, exc.doc) from None
        layout = parts["spacecraft"].get("panels", self.panels)
        if layout == "right" and not parts["panel_left"]:
            left = None  # a single wing has no left panel (sizing one as well is refused below)
        if left == panel:
            left = None  # equal panels: the paper's symmetric spacecraft
        beta = parts["spacecraft"].get("drive_angle_deg", self.drive_angle_deg)
        beta_left = parts["spacecraft"].get("drive_angle_left_deg", self.drive_angle_left_deg)
        if layout == "right" and "drive_angle_left_deg" not in parts["spacecraft"]:
            beta_left = None
        return Spacecraft(
            hub=dataclasses.replace(self.hub, **parts["hub"]),
            panel=panel,
            honeycomb=dataclasses.replace(self.honeycomb, **parts["honeycomb"]),
            panel_left=left,
            panels=layout,
            drive_angle_deg=beta,
            drive_angle_left_deg=beta_left,
        )

    def parameters(self) -> dict[str, object]:
        """The flat parameters (inverse of :meth:`from_parameters`; the left panel's size is None when
        it is the right one's)."""
        out: dict[str, object] = {}
        for name, (component, attr, _) in PARAMETERS.items():
            if component == "spacecraft":
                out[name] = getattr(self, attr)
                continue
            if component == "panel_left":
                out[name] = None if self.panel_left is None else getattr(self.panel_left, attr)
                continue
            value = getattr(getattr(self, component), attr)
            out[name] = list(value) if isinstance(value, tuple) else value
        return out

    @property
    def left_panel(self) -> Panel | None:
        """The left panel's geometry (None for a single wing)."""
        if self.panels == "right":
            return None
        return self.panel_left if self.panel_left is not None else self.panel

    @property
    def symmetric(self) -> bool:
        """True for two identical mirror-image panels at the same drive angle: the paper's case (at any
        common beta), solved by symmetry blocks and labelled S/AS."""
        return self.panels == "both" and (self.panel_left is None or self.panel_left == self.panel) \
            and self.drive_angle_left_deg is None and not any(self.hub.products)

    @property
    def drive_angles(self) -> tuple[float, ...]:
        """Drive angle beta of each panel present (right, then left), rad."""
        right = math.radians(self.drive_angle_deg)
        if self.left_panel is None:
            return (right,)
        left = self.drive_angle_deg if self.drive_angle_left_deg is None else self.drive_angle_left_deg
        return (right, math.radians(left))

    @property
    def wings(self) -> tuple[tuple[str, float, Panel], ...]:
        """The panels present as (name, side, geometry): ("right", +1, ...) and ("left", -1, ...)."""
        out = [("right", 1.0, self.panel)]
        if self.left_panel is not None:
            out.append(("left", -1.0, self.left_panel))
        return tuple(out)

    @property
    def plate(self) -> EquivalentPlate:
        """The equivalent isotropic plate of the panels, Eq. (4)."""
        return self.honeycomb.equivalent_plate()

    def mass_of(self, panel: Panel) -> float:
        """Mass of a panel of this honeycomb, rho t_eq L 2b, kg.

        Parameters
        ----------
        panel : Panel
        """
        return self.plate.areal_density * panel.length * panel.width

    @property
    def panel_mass(self) -> float:
        """Mass of the right panel, rho t_eq L 2b, kg."""
        return self.mass_of(self.panel)

    @property
    def total_mass(self) -> float:
        """m_R + the panels' masses, kg."""
        return self.hub.mass + sum(self.mass_of(p) for _, _, p in self.wings)

    @property
    def total_inertia(self) -> tuple[float, float, float]:
        """Whole-spacecraft (undeformed) moments of inertia about the body axes at the hub centre, kg m^2:
        the diagonal of :attr:`inertia_tensor` (which also holds the products of inertia that panels
        at a drive angle beta other than 0 or 90 deg bring).
        """
        return tuple(float(v) for v in np.diag(self.inertia_tensor))  # type: ignore[return-value]

    @property
    def inertia_tensor(self) -> np.ndarray:
        """Whole-spacecraft (undeformed) inertia tensor about the hub centre o, body axes, kg m^2.

        Hand formulas for each plate of mass m, length L, width 2b, thickness 2H at distance r0, in the
        panel's own axes: I_x = m (b^2 + H^2) / 3, I_y = m ((r0 + L/2)^2 + L^2/12 + H^2/3),
        I_z = m ((r0 + L/2)^2 + L^2/12 + b^2/3), no products (the plate is symmetric in y and z);
        turned by its drive angle beta about x it adds R_x(beta) diag(I_x, I_y, I_z) R_x(beta)', i.e.
        I_yy = c^2 I_y + s^2 I_z, I_zz = s^2 I_y + c^2 I_z, I_yz = c s (I_y - I_z) (c = cos beta,
        s = sin beta), to the hub's own tensor (diag(J_x, J_y, J_z) plus ``hub_products_of_inertia``).
        """
        r0, h = self.hub.half_side, self.plate.half_thickness
        out = np.array(self.hub.tensor, dtype=float)
        for (_, _, p), beta in zip(self.wings, self.drive_angles, strict=True):
            m, length, b = self.mass_of(p), p.length, p.half_width
            arm = (r0 + 0.5 * length) ** 2 + length**2 / 12.0
            own = np.diag([m * (b**2 + h**2) / 3.0, m * (arm + h**2 / 3.0), m * (arm + b**2 / 3.0)])
            rot = drive_rotation(beta)
            out = out + rot @ own @ rot.T
        return out

    @property
    def center_of_mass(self) -> np.ndarray:
        """The undeformed spacecraft's centre of mass in body axes, m: (sum_i m_i side_i (r0 + L_i/2), 0, 0) / M."""
        r0 = self.hub.half_side
        first = sum(side * self.mass_of(p) * (r0 + 0.5 * p.length) for _, side, p in self.wings)
        return np.array([first / self.total_mass, 0.0, 0.0])

    @property
    def inertia_about_center_of_mass(self) -> np.ndarray:
        """The undeformed spacecraft's inertia tensor about its centre of mass c, body axes, kg m^2:
        inertia_tensor - M (|c|^2 I - c c') (the parallel-axis theorem)."""
        c = self.center_of_mass
        return self.inertia_tensor - self.total_mass * (float(c @ c) * np.eye(3) - np.outer(c, c))


def _flat_parameters() -> dict[str, tuple[str, str, str]]:
    """Flat key -> (component, field, unit), from the components' declarations (:func:`param` ``key``)."""
    out: dict[str, tuple[str, str, str]] = {}
    for component, cls in (("panel", Panel), ("hub", Hub), ("honeycomb", Honeycomb), ("panel_left", Panel),
                           ("spacecraft", Spacecraft)):
        for f in dataclasses.fields(cls):
            if "unit" in f.metadata:
                key = field_key(f) + ("_left" if component == "panel_left" else "")
                out[key] = (component, f.name, f.metadata["unit"])
    return out


#: Flat parameter names (as used by the CLI and scenario files) -> (component, field, unit), derived from
#: the declarations of :class:`Panel` (and the left panel's, ``_left``), :class:`Hub`, :class:`Honeycomb`
#: and :class:`Spacecraft`'s own ``panels`` and drive angles.
PARAMETERS: dict[str, tuple[str, str, str]] = _flat_parameters()
