"""Low-DOF model from the global modes: rigid 6-DOF plus N truncated global modes.

Coordinates q = [x_o, y_o, z_o, theta_x, theta_y, theta_z, eta_1 .. eta_N]: the hub's six rigid
coordinates (m, rad) and one modal coordinate per kept global mode. The panels' coefficients are
A = Phi_A eta, the superposition of the kept modes' elastic parts (Eq. 21), so

    M_red = [[M_rr, M_rA Phi_A], [Phi_A' M_Ar, Phi_A' M_AA Phi_A]],   K_red = diag(0, omega_k^2),

with M_rr, M_rA, M_AA, K_AA of Eqs. (29)–(37). The subspace contains the kept global modes
exactly, so the linearised model has exactly the six rigid modes and the N kept frequencies.
Modal damping zeta_k gives C_red = diag(0, 2 zeta_k omega_k) (each kept global mode's modal
coordinate is its eta_k, so the modal damping matrix maps to these coordinates unchanged).

Inputs u = [T_x, T_y, T_z, F_x, F_y, F_z]: torques (N m) and forces (N) on the hub, body axes.

The reference point is the hub centre o, for every spacecraft: with unequal panels or a single wing
the centre of mass lies off it (:attr:`flexsat.structure.spacecraft.Spacecraft.center_of_mass`) and M_rr
carries the offset as the cross terms M[y, theta_z] and M[z, theta_y], so hub translation couples
with rotation; ``to_statespace`` keeps these coordinates (its ``x_o``... are the hub centre's).
A single wing's left tip points are absent and their deflection rows are zero.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..common.cache import memoized
from ..common.layout import AttitudeLayout, MemoryLayout, StateLayout
from ..common.params import ParameterError, between, int_range, open_unit_interval, param, require, validate
from ..structure.assembly import RIGID_NAMES
from ..structure.modal_identities import select_by_inertia_fraction
from ..structure.modes import MAX_TERMS, SOLUTION_FILES, GlobalModes, solve_global_modes

if TYPE_CHECKING:
    from ..structure.convergence import BasisChoice

__all__ = ["ReducedModel", "reduced_model", "first_order", "ModelSpec", "TIP_POINTS", "ModeMatch", "match_modes",
           "shape_samples", "STRAIN_POINTS", "strain_matrix", "split_zoh"]

#: The longest sample time :meth:`ReducedModel.export` discretises, s (11.6 days: a hold of every mode for
#: thousands of periods is no attitude model, and the rigid Gamma ~ dt^2 / 2 I^-1 overflows past ~1e150 s).
EXPORT_MAX_DT_S = 1e6

INPUT_NAMES = ("T_x", "T_y", "T_z", "F_x", "F_y", "F_z")
#: The tip points whose elastic deflection is an output: (name, panel, x / L, y / b).
TIP_POINTS = (
    ("tip_right", "right", 1.0, 0.0),
    ("tip_right_corner_pos", "right", 1.0, 1.0),
    ("tip_right_corner_neg", "right", 1.0, -1.0),
    ("tip_left", "left", -1.0, 0.0),
    ("tip_left_corner_pos", "left", -1.0, 1.0),
    ("tip_left_corner_neg", "left", -1.0, -1.0),
)
#: The points where a strain gauge may sit: (name, panel, x / L, y / b); x / L = 0 is the clamped root.
STRAIN_POINTS = (
    ("root_right", "right", 0.0, 0.0),
    ("mid_right", "right", 0.5, 0.0),
    ("root_left", "left", 0.0, 0.0),
    ("mid_left", "left", -0.5, 0.0),
)
#: Input index of each rigid coordinate's generalised force (torque for angles, force for x, y, z).
_RIGID_INPUT = (3, 4, 5, 0, 1, 2)


@dataclass(frozen=True)
class ReducedModel:
    """M q'' + C q' + K q = B u with named signals.

    Attributes
    ----------
    modes : GlobalModes
        The global modes it was built from.
    kept : tuple of int
        0-based indices of the kept global modes.
    omega : ndarray, shape (N,)
        Kept frequencies, rad/s.
    zeta : ndarray, shape (N,)
        Modal damping ratios.
    mass, damping_matrix, stiffness : ndarray, shape (6 + N, 6 + N)
        kg and kg m^2 blocks (modal coordinates are M-normalised, kg^1/2 units).
    input_matrix : ndarray, shape (6 + N, 6)
    tip_matrix : ndarray, shape (6, N)
        Elastic deflection (m) at each of :data:`TIP_POINTS` per unit eta.
    panel_coefficients : ndarray, shape (2, mt, nt, N)
        A^(1), A^(2) of each kept mode, for evaluating the deflected panels anywhere.
    """

    modes: GlobalModes
    kept: tuple[int, ...]
    omega: np.ndarray
    zeta: np.ndarray
    mass: np.ndarray
    damping_matrix: np.ndarray
    stiffness: np.ndarray
    input_matrix: np.ndarray
    tip_matrix: np.ndarray
    panel_coefficients: np.ndarray

    @property
    def n_modes(self) -> int:
        return len(self.kept)

    @property
    def n_dof(self) -> int:
        return 6 + self.n_modes

    @property
    def n_states(self) -> int:
        return 2 * self.n_dof

    @property
    def coupling(self) -> np.ndarray:
        """delta = M_ra Phi_A, shape (6, N): modal momentum (row z) and angular-momentum
        coefficients (rows theta_x, theta_y) of the kept modes' elastic parts (Hablani)."""
        return self.mass[:6, 6:]

    @property
    def inertia_com(self) -> np.ndarray:
        """The whole undeformed spacecraft's inertia about its centre of mass, kg m^2, body axes, shape
        (3, 3): the theta block of M_c (:meth:`attitude_matrices`, the translation condensed out),
        I_o - m c~^T c~ for the inertia I_o about the hub centre and the centre of mass c. The one
        inertia of the feed-forward (:func:`flexsat.model.feedforward.reference_torque`), every
        controller and every pre-run warning."""
        return self.attitude_matrices()[0][:3, :3].copy()

    @property
    def dof_names(self) -> tuple[str, ...]:
        return RIGID_NAMES + tuple(f"eta_{k + 1}" for k in range(self.n_modes))

    @property
    def state_names(self) -> tuple[str, ...]:
        return self.dof_names + tuple(f"{n}_dot" for n in self.dof_names)

    @property
    def input_names(self) -> tuple[str, ...]:
        return INPUT_NAMES

    @property
    def output_names(self) -> tuple[str, ...]:
        return (("theta_x", "theta_y", "theta_z", "omega_x", "omega_y", "omega_z",
                 "x", "y", "z", "v_x", "v_y", "v_z")
                + tuple(name for name, *_ in TIP_POINTS)
                + tuple(f"eta_{k + 1}" for k in range(self.n_modes)))

    @property
    def mode_labels(self) -> tuple[str, ...]:
        labels = self.modes.labels_upto(int(max(self.kept)) + 1 if len(self.kept) else 0)
        return tuple(labels[k].name for k in self.kept)

    def state_space_matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(A, B, C, D) of x' = A x + B u, y = C x + D u with x = [q, q'].

        Returns
        -------
        A : ndarray, shape (2 (6 + N), 2 (6 + N))
        B : ndarray, shape (2 (6 + N), 6)
        C : ndarray, shape (12 + 6 + N, 2 (6 + N))
        D : ndarray, shape (12 + 6 + N, 6)
        """
        a, b = first_order(self.mass, self.damping_matrix, self.stiffness, self.input_matrix)
        return a, b, self.output_matrix(), np.zeros((len(self.output_names), 6))

    def output_matrix(self) -> np.ndarray:
        """C of the named outputs (see :attr:`output_names`), shape (18 + N, 2 (6 + N))."""
        nm, x = self.n_modes, StateLayout(self.n_modes)
        y = _outputs(nm, translation=True)
        c = np.zeros((y.size, x.reduced.stop))
        c[y["attitude"], x.attitude] = np.eye(3)  # attitude angles
        c[y["body_rate"], x.body_rate] = np.eye(3)  # body rates (linear: theta')
        c[y["position"], x.position] = np.eye(3)  # hub position
        c[y["velocity"], x.velocity] = np.eye(3)  # hub velocity
        c[y["tip"], x.modal] = self.tip_matrix
        c[y["modal"], x.modal] = np.eye(nm)
        return c

    def attitude_matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """M_c, C_c, K_c, B_c of the model with the hub translation condensed out.

        Torques cannot change the linear momentum; for a spacecraft starting at rest it stays zero,
        M_tt v + M_t,c q_c' = 0, and eliminating v leaves q_c = [theta (3), eta (N)] with
        M_c = M_cc - M_ct M_tt^-1 M_tc and the same C, K (they do not involve translation), driven by
        the torques alone (B_c, (3 + N, 3)). This is the model torque-only controllers design on.

        Returns
        -------
        M_c, C_c, K_c : ndarray, shape (3 + N, 3 + N)
        B_c : ndarray, shape (3 + N, 3)
        """
        q = StateLayout(self.n_modes)  # the coordinates [r_o, theta, eta]
        keep, trans = np.r_[q.attitude, q.modal], np.r_[q.position]
        m = self.mass
        mc = m[np.ix_(keep, keep)] - m[np.ix_(keep, trans)] @ np.linalg.solve(m[np.ix_(trans, trans)],
                                                                               m[np.ix_(trans, keep)])
        return (0.5 * (mc + mc.T), self.damping_matrix[np.ix_(keep, keep)], self.stiffness[np.ix_(keep, keep)],
                self.input_matrix[np.ix_(keep, np.r_[0:3])])

    def attitude_names(self) -> tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]]:
        """State, input and output names of :meth:`to_statespace` with ``translation=False``."""
        dofs = ("theta_x", "theta_y", "theta_z") + tuple(f"eta_{k + 1}" for k in range(self.n_modes))
        outputs = (("theta_x", "theta_y", "theta_z", "omega_x", "omega_y", "omega_z")
                   + tuple(name for name, *_ in TIP_POINTS) + tuple(f"eta_{k + 1}" for k in range(self.n_modes)))
        return dofs + tuple(f"{d}_dot" for d in dofs), INPUT_NAMES[:3], outputs

    def attitude_state_space(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(A, B, C, D) of the translation-free model (:meth:`attitude_matrices`), x = [q_c, q_c'].

        Returns
        -------
        A : ndarray, shape (2 (3 + N), 2 (3 + N))
        B : ndarray, shape (2 (3 + N), 3)
            Torque inputs T_x, T_y, T_z (N m).
        C : ndarray, shape (12 + N, 2 (3 + N))
            Attitude, rates, the six tip deflections (m) and the modal coordinates.
        D : ndarray, shape (12 + N, 3)
        """
        nm, x = self.n_modes, AttitudeLayout(self.n_modes)
        a, b = first_order(*self.attitude_matrices())
        y = _outputs(nm, translation=False)
        c = np.zeros((y.size, a.shape[0]))
        c[y["attitude"], x.attitude] = np.eye(3)
        c[y["body_rate"], x.body_rate] = np.eye(3)
        c[y["tip"], x.modal] = self.tip_matrix
        c[y["modal"], x.modal] = np.eye(nm)
        return a, b, c, np.zeros((y.size, 3))

    def to_statespace(self, name: str = "flexsat", translation: bool = True, inputs=None, outputs=None):
        """The model as a ``control.StateSpace`` with named states, inputs and outputs.

        Parameters
        ----------
        name : str
            The system's name.
        translation : bool
            True: the full model (6 rigid + N modal coordinates, torques and forces in). False: the
            translation condensed out (:meth:`attitude_matrices`; 2 (3 + N) states, torques in), on
            which ``control.lqr(A, B, Q, R)`` works directly.
        inputs, outputs : sequence of str, optional
            Keep only these signals (by name, in this order). Unlike python-control's
            ``sys[outputs, inputs]`` indexing, which renames the states ``x[0]``, the subsystem keeps
            every state's name.
        """
        import control

        if translation:
            a, b, c, d = self.state_space_matrices()
            states, in_names, out_names = self.state_names, self.input_names, self.output_names
        else:
            a, b, c, d = self.attitude_state_space()
            states, in_names, out_names = self.attitude_names()
        cols = _select(in_names, inputs, "inputs")
        rows = _select(out_names, outputs, "outputs")
        return control.ss(a, b[:, cols], c[rows], d[np.ix_(rows, cols)], name=name, states=list(states),
                          inputs=[in_names[i] for i in cols], outputs=[out_names[i] for i in rows])

    def export(self, translation: bool = True, outputs: str = "standard",
               dt: float | None = None) -> dict[str, np.ndarray]:
        """The arrays ``flexsat statespace`` writes (``.npz`` or ``.mat``).

        ``A, B, C, D`` (first order, x = [q, q']; with ``dt``, the zero-order-hold discrete model
        x_k+1 = A x_k + B u_k: [[A_d, B_d], [0, I]] = expm([[A, B], [0, 0]] dt)), ``Ts`` (the sample
        time, s; 0: continuous, MATLAB's convention), ``M, Cd, K, Bq`` (the continuous second-order
        model, M q'' + Cd q' + K q = Bq u), the signal names (``state_names`` ... and, as column cell
        arrays in a ``.mat``, ``StateName``, ``InputName``, ``OutputName`` with ``StateUnit``,
        ``InputUnit``, ``OutputUnit``, which ``ss(A, B, C, D, Ts, 'StateName', StateName, ...)``
        takes as they are), ``mode_labels``, ``frequencies_hz``, ``damping``, ``mt``, ``nt``,
        ``translation``, ``reference_point`` (the hub centre o, where the rigid coordinates are
        taken) and ``center_of_mass`` (m, body axes, from o), and two JSON texts: ``units`` (of every
        signal) and ``spacecraft`` (the flat parameters it came from).

        Parameters
        ----------
        translation : bool
            False: the translation-free model (:meth:`attitude_matrices`).
        outputs : {"standard", "full-state"}
            The model's outputs (attitude, rates, tips, modal coordinates), or every state (C = I,
            D = 0: the rigid and modal coordinates and their rates).
        dt : float, optional
            Sample time of a zero-order-hold discrete model, s, in (0, :data:`EXPORT_MAX_DT_S`]; a
            ``ParameterError`` when its discretisation is not finite.
        """
        if outputs not in ("standard", "full-state"):
            raise ParameterError("outputs", outputs, "must be 'standard' or 'full-state'")
        if dt is not None and not (np.isfinite(dt) and 0 < dt <= EXPORT_MAX_DT_S):
            raise ParameterError("dt", dt, f"must be a sample time in (0, {EXPORT_MAX_DT_S:g}] s")
        if translation:
            a, b, c, d = self.state_space_matrices()
            second = (self.mass, self.damping_matrix, self.stiffness, self.input_matrix)
            states, inputs, output_names = self.state_names, self.input_names, self.output_names
        else:
            a, b, c, d = self.attitude_state_space()
            second = self.attitude_matrices()
            states, inputs, output_names = self.attitude_names()
        if outputs == "full-state":
            c, d, output_names = np.eye(a.shape[0]), np.zeros((a.shape[0], b.shape[1])), states
        if not all(np.all(np.isfinite(m)) for m in (a, b, c, d)):
            raise ValueError("the reduced model's state-space matrices are not finite: check the spacecraft's "
                             "parameters")
        if dt is not None:
            a, b = zoh_matrices(a, b, dt)
            if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):  # never written as NaN or inf
                raise ParameterError("dt", dt, f"the zero-order-hold discretisation is not finite at this sample "
                                     f"time; give a shorter one, in (0, {EXPORT_MAX_DT_S:g}] s")
        units = {name: _signal_unit(name) for name in (*states, *inputs, *output_names)}
        return {
            "A": a, "B": b, "C": c, "D": d, "Ts": np.array(0.0 if dt is None else float(dt)),
            "M": second[0], "Cd": second[1], "K": second[2], "Bq": second[3],
            "state_names": np.array(states), "input_names": np.array(inputs), "output_names": np.array(output_names),
            "mode_labels": np.array(self.mode_labels), "frequencies_hz": self.omega / (2 * np.pi),
            "damping": self.zeta, "mt": np.array(self.modes.mt), "nt": np.array(self.modes.nt),
            "translation": np.array(translation), "units": np.array(json.dumps(units)),
            "spacecraft": np.array(json.dumps(self.modes.spacecraft.parameters())),
            "reference_point": np.array("hub centre o (body axes)"),
            "center_of_mass": self.modes.spacecraft.center_of_mass,
        }

    def with_modal(self, frequency_scale=1.0, damping_scale=1.0) -> ReducedModel:
        """This model with its kept modes' frequencies omega_k scaled to s_k omega_k and damping ratios
        zeta_k to r_k zeta_k, the mode shapes (mass matrix, input, tip and panel coefficients) unchanged:
        K_red = diag(0, (s_k omega_k)^2), C_red = diag(0, 2 r_k zeta_k s_k omega_k).

        Exact in the free-free modes: mode k's vector phi_k = [r_k; e_k] has M phi_k = [0; e_k] (the
        rigid rows' momentum is zero), so K' phi_k = (s_k omega_k)^2 M phi_k and C' phi_k =
        2 r_k zeta_k s_k omega_k M phi_k: mode k keeps its shape at the new frequency and damping, the
        others are untouched. The modal error every FE model has (``flexsat robustness``).

        Parameters
        ----------
        frequency_scale : float or array_like, shape (N,)
            s_k > 0, one for every kept mode or one per mode, -.
        damping_scale : float or array_like, shape (N,)
            r_k >= 0, likewise, -; the product r_k zeta_k may reach 1 or more (an overdamped mode).
        """
        n = self.n_modes
        scales = []
        for name, value, low in (("frequency_scale", frequency_scale, "> 0"), ("damping_scale", damping_scale,
                                                                              ">= 0")):
            arr = np.asarray(value, dtype=float)
            if arr.ndim == 0:
                arr = np.full(n, float(arr))
            if arr.shape != (n,):
                raise ParameterError(name, value, f"must be one value or one per kept mode ({n})")
            if not np.all(np.isfinite(arr)) or np.any(arr <= 0 if low == "> 0" else arr < 0):
                raise ParameterError(name, value, f"must be finite and {low}")
            scales.append(arr)
        omega, zeta = self.omega * scales[0], self.zeta * scales[1]
        stiffness, damping = self.stiffness.copy(), self.damping_matrix.copy()
        stiffness[6:, 6:] = np.diag(omega**2)
        damping[6:, 6:] = np.diag(2.0 * zeta * omega)
        return dataclasses.replace(self, omega=omega, zeta=zeta, stiffness=stiffness, damping_matrix=damping)

    def deflection(self, eta: np.ndarray, x: np.ndarray, y: np.ndarray, panel: str) -> np.ndarray:
        """Elastic panel deflection (m) at panel coordinates for modal coordinates ``eta``.

        Parameters
        ----------
        eta : ndarray, shape (N,) or (n_times, N)
        x, y : ndarray, shape (n_points,)
            Table 1 panel coordinates, m (right: 0..L, left: -L..0).
        panel : {"right", "left"}

        Returns
        -------
        ndarray, shape (n_points,) or (n_times, n_points)
        """
        return np.asarray(eta) @ deflection_matrix(self.modes, self.panel_coefficients, x, y, panel).T


def _outputs(n_modes: int, translation: bool) -> MemoryLayout:
    """The rows of the named outputs (:attr:`ReducedModel.output_names`; without ``translation`` those of
    :meth:`ReducedModel.attitude_state_space`): attitude, body rates, [hub position, velocity,] the six tip
    deflections, the modal coordinates."""
    hub = [("position", 3), ("velocity", 3)] if translation else []
    return MemoryLayout([("attitude", 3), ("body_rate", 3), *hub, ("tip", len(TIP_POINTS)), ("modal", n_modes)])


def zoh_matrices(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation: Phi = e^{A dt}, Gamma = int_0^dt e^{A s} ds B, from
    [[Phi, Gamma], [0, I]] = expm([[A, B], [0, 0]] dt); read from the artefact cache
    (:mod:`flexsat.common.cache`, keyed by A, B and dt) when computed before (scipy is imported on a
    miss only).

    Parameters
    ----------
    a : ndarray, shape (n, n)
    b : ndarray, shape (n, m)
    dt : float
        Hold interval, s.
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)

    def compute() -> dict:
        import scipy.linalg

        n, m = b.shape
        aug = np.zeros((n + m, n + m))
        aug[:n, :n] = a * dt
        aug[:n, n:] = b * dt
        e = scipy.linalg.expm(aug)
        return {"phi": e[:n, :n], "gamma": e[:n, n:]}

    out = memoized("zoh", (a, b, float(dt)), compute, (__file__,), ("scipy",))
    return out["phi"], out["gamma"]


def split_zoh(a: np.ndarray, b: np.ndarray, dt: float, fraction: float = 0.0
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The hold of an input that arrives ``fraction`` f of the interval late (a transport delay's part of an
    interval): over [0, f dt) the previous input u_-, then u, so x(dt) = Phi x + Gamma_early u_- + Gamma_late u
    with Phi = e^{A dt}, Gamma_early = e^{A (1 - f) dt} Gamma(f dt), Gamma_late = Gamma((1 - f) dt) and
    Gamma(h) = int_0^h e^{A s} ds B (:func:`zoh_matrices`; Gamma_early + Gamma_late = Gamma(dt)). f = 0:
    Gamma_early = 0, Gamma_late = Gamma(dt).

    Parameters
    ----------
    a : ndarray, shape (n, n)
    b : ndarray, shape (n, m)
    dt : float
        Hold interval, s.
    fraction : float
        f, 0 <= f < 1.

    Returns
    -------
    phi, gamma_early, gamma_late : ndarray
    """
    phi, gamma = zoh_matrices(a, b, dt)
    if not fraction:
        return phi, np.zeros_like(gamma), gamma
    phi_a, gamma_a = zoh_matrices(a, b, fraction * dt)
    phi_b, gamma_b = zoh_matrices(a, b, (1.0 - fraction) * dt)
    return phi, phi_b @ gamma_a, gamma_b


def _signal_unit(name: str) -> str:
    """SI unit of a named signal of the reduced model."""
    base = name.removesuffix("_dot")
    rate = "/s" if name.endswith("_dot") else ""
    if base.startswith("theta_"):
        return "rad" + rate
    if base.startswith("omega_"):
        return "rad/s"
    if base.startswith("eta_"):
        return "kg^1/2 m" + rate
    if base.startswith("tip_"):
        return "m"
    if base.startswith("v_"):
        return "m/s"
    if base.startswith("T_"):
        return "N m"
    if base.startswith("F_"):
        return "N"
    return "m" + rate  # x, y, z


def _select(names: tuple[str, ...], wanted, what: str) -> list[int]:
    if wanted is None:
        return list(range(len(names)))
    wanted = [wanted] if isinstance(wanted, str) else list(wanted)
    unknown = [w for w in wanted if w not in names]
    if unknown:
        raise ValueError(f"{what} = {unknown!r}: not signals of this model (it has {', '.join(names)})")
    return [names.index(w) for w in wanted]


def first_order(mass: np.ndarray, damping: np.ndarray, stiffness: np.ndarray,
                inputs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x' = A x + B u of M q'' + C q' + K q = B_q u with x = [q, q'].

    A = [[0, I], [-M^-1 K, -M^-1 C]], B = [[0], [M^-1 B_q]].

    Parameters
    ----------
    mass, damping, stiffness : ndarray, shape (n, n)
        M, C, K.
    inputs : ndarray, shape (n, m)
        B_q.

    Returns
    -------
    A : ndarray, shape (2 n, 2 n)
    B : ndarray, shape (2 n, m)
    """
    n, m = inputs.shape
    x = MemoryLayout([("q", n), ("rate", n)])  # the state [q, q']
    cols = MemoryLayout([("stiffness", n), ("damping", n), ("inputs", m)])  # M^-1 [K, C, B]
    minv = np.linalg.solve(mass, np.hstack([stiffness, damping, inputs]))
    a = np.zeros((x.size, x.size))
    a[x["q"], x["rate"]] = np.eye(n)
    a[x["rate"], x["q"]] = -minv[:, cols["stiffness"]]
    a[x["rate"], x["rate"]] = -minv[:, cols["damping"]]
    b = np.zeros((x.size, m))
    b[x["rate"]] = minv[:, cols["inputs"]]
    return a, b


def deflection_matrix(modes: GlobalModes, coefficients: np.ndarray, x: np.ndarray, y: np.ndarray,
                      panel: str) -> np.ndarray:
    """Elastic deflection (m) of each kept mode at panel points, shape (n_points, N), Eq. (21)."""
    if panel not in ("right", "left"):
        raise ValueError(f"panel={panel!r}: must be 'right' or 'left'")
    side = 0 if panel == "right" else 1
    basis = modes.basis if panel == "right" else modes.matrices.left_basis
    if basis is None:
        return np.zeros((np.size(x), coefficients.shape[-1]))  # a single wing: no left panel to deflect
    xi = np.abs(np.asarray(x, dtype=float)).ravel()
    px = basis.x.values(xi, derivatives=0)[0]
    py = basis.y.values(np.asarray(y, dtype=float).ravel(), derivatives=0)[0]
    return np.einsum("mnk,mp,np->pk", coefficients[side], px, py)


def reduced_model(
    modes: GlobalModes,
    n_modes: int | None = None,
    damping: float | tuple[float, ...] = 0.005,
    inertia_fraction: float | None = None,
) -> ReducedModel:
    """Build the reduced model from the first N global modes.

    Parameters
    ----------
    modes : GlobalModes
    n_modes : int, optional
        Number of global modes to keep (lowest first). Give this or ``inertia_fraction``.
    damping : float or sequence of float
        Modal damping ratio zeta, one value for all kept modes or one per mode (0 <= zeta < 1).
    inertia_fraction : float, optional
        Keep modes (lowest first) until this fraction (0 < f < 1) of the panels' mass and inertia
        about the x and y axes is captured (see :mod:`flexsat.structure.modal_identities`).
    """
    from ..structure.modes import GlobalModes

    require("modes", modes, GlobalModes)
    available = modes.omega.size
    if n_modes is not None and inertia_fraction is not None:
        raise ValueError("n_modes and inertia_fraction: give one or the other, not both")
    if inertia_fraction is not None:
        n_modes = select_by_inertia_fraction(modes, inertia_fraction)
    if n_modes is None:
        raise ValueError("n_modes: give the number of modes to keep, or inertia_fraction")
    if isinstance(n_modes, bool) or not isinstance(n_modes, (int, np.integer)) or not 0 <= n_modes <= available:
        raise ValueError(f"n_modes={n_modes!r}: must be an integer in 0..{available} (the truncation's modes)")
    zeta = np.broadcast_to(np.asarray(damping, dtype=float), (n_modes,)).copy() \
        if np.ndim(damping) == 0 else np.asarray(damping, dtype=float)
    if zeta.shape != (n_modes,):
        raise ValueError(f"damping: got {zeta.size} values for {n_modes} kept modes (give one or one per mode)")
    if np.any(~np.isfinite(zeta)) or np.any(zeta < 0) or np.any(zeta >= 1):
        raise ValueError(f"damping={damping!r}: modal damping ratios must lie in [0, 1)")

    kept = tuple(range(n_modes))
    mats = modes.matrices
    _, m_full = mats.full()
    phi = modes.vectors[6:, :n_modes]  # (2 mt nt, N) elastic parts
    omega = modes.omega[:n_modes].copy()
    n = 6 + n_modes
    mass = np.zeros((n, n))
    mass[:6, :6] = mats.rigid_mass
    mass[:6, 6:] = m_full[:6, 6:] @ phi
    mass[6:, :6] = mass[:6, 6:].T
    mass[6:, 6:] = phi.T @ m_full[6:, 6:] @ phi
    mass = 0.5 * (mass + mass.T)
    stiffness = np.zeros((n, n))
    stiffness[6:, 6:] = np.diag(omega**2)
    damp = np.zeros((n, n))
    damp[6:, 6:] = np.diag(2.0 * zeta * omega)
    inputs = np.zeros((n, 6))
    for dof, col in enumerate(_RIGID_INPUT):
        inputs[dof, col] = 1.0
    coef = np.stack(mats.split(modes.vectors[:, :n_modes]))
    geometry = {"right": modes.spacecraft.panel, "left": modes.spacecraft.left_panel or modes.spacecraft.panel}
    tips = np.vstack([
        deflection_matrix(modes, coef, np.array([xs * geometry[panel].length]),
                          np.array([ys * geometry[panel].half_width]), panel)
        for _, panel, xs, ys in TIP_POINTS
    ])
    return ReducedModel(modes, kept, omega, zeta, mass, damp, stiffness, inputs, tips, coef)


#: Panel points (x / L, y / b) where mode shapes are compared, on each panel.
SHAPE_GRID = tuple((xs, ys) for xs in (0.25, 0.5, 0.75, 1.0) for ys in (-1.0, -0.5, 0.0, 0.5, 1.0))
#: Below this MAC a design mode's match in the truth model is reported (a ``warning:``).
MAC_MATCH = 0.9
#: Below this MAC a design mode has no match at all.
MAC_NONE = 0.5


def strain_matrix(model: ReducedModel, points: tuple[int, ...]) -> np.ndarray:
    """Surface strain along x (span-wise) of each kept mode at strain-gauge points, per unit eta:
    eps_x = -z_s d^2 w / dx^2 with z_s = h_c / 2 + h_f the face sheet's outer surface (Kirchhoff plate),
    shape (n_points, N).

    Parameters
    ----------
    model : ReducedModel
    points : tuple of int
        Indices of :data:`STRAIN_POINTS`.
    """
    craft = model.modes.spacecraft
    geometry = {"right": craft.panel, "left": craft.left_panel or craft.panel}
    z_s = 0.5 * craft.honeycomb.core_height + craft.honeycomb.face_thickness
    rows = []
    for i in points:
        _, panel, xs, ys = STRAIN_POINTS[i]
        basis = model.modes.basis if panel == "right" else model.modes.matrices.left_basis
        if basis is None:
            rows.append(np.zeros(model.n_modes))
            continue
        g = geometry[panel]
        pxx = basis.x.values(np.array([abs(xs) * g.length]), derivatives=2)[2]
        py = basis.y.values(np.array([ys * g.half_width]), derivatives=0)[0]
        side = 0 if panel == "right" else 1
        rows.append(-z_s * np.einsum("mnk,mp,np->pk", model.panel_coefficients[side], pxx, py)[0])
    return np.array(rows).reshape(len(points), model.n_modes)


def shape_samples(model: ReducedModel) -> np.ndarray:
    """Each kept mode's elastic deflection (m per unit eta) at :data:`SHAPE_GRID` on both panels,
    in panel coordinates relative to each panel's size, shape (2 x 20, N).

    Parameters
    ----------
    model : ReducedModel
    """
    craft = model.modes.spacecraft
    geometry = {"right": craft.panel, "left": craft.left_panel or craft.panel}
    rows = []
    for panel, sign in (("right", 1.0), ("left", -1.0)):
        g = geometry[panel]
        x = np.array([sign * xs * g.length for xs, _ in SHAPE_GRID])
        y = np.array([ys * g.half_width for _, ys in SHAPE_GRID])
        rows.append(deflection_matrix(model.modes, model.panel_coefficients, x, y, panel))
    return np.vstack(rows)


@dataclass(frozen=True)
class ModeMatch:
    """The truth model's modes matched to the design model's by shape.

    Attributes
    ----------
    index : ndarray of int, shape (N_design,)
        The truth mode matched to each design mode (-1: none).
    mac : ndarray, shape (N_design,)
        Its modal assurance criterion, |a'b|^2 / (a'a b'b) on :func:`shape_samples`.
    map : ndarray, shape (N_design, N_truth)
        eta_design = map eta_truth (a signed selection: shapes aligned).
    labels : tuple of str
        The design modes' labels.
    """

    index: np.ndarray
    mac: np.ndarray
    map: np.ndarray
    labels: tuple[str, ...]

    @property
    def poor(self) -> list[str]:
        """The design modes matched below :data:`MAC_MATCH`, as text."""
        return [f"{lab} (MAC {m:.2f})" for lab, m in zip(self.labels, self.mac, strict=True) if m < MAC_MATCH]

    @property
    def identity(self) -> bool:
        """True when the match is the index order with aligned signs."""
        n = self.map.shape[0]
        return self.map.shape[1] == n and bool(np.allclose(self.map, np.eye(n)))


def assignment(cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``scipy.optimize.linear_sum_assignment(cost)``: the rows and columns of the minimum-cost
    assignment, read from the artefact cache (:mod:`flexsat.common.cache`, keyed by ``cost``) when
    solved before (scipy is imported on a miss only).

    Parameters
    ----------
    cost : ndarray, shape (n, m)
    """
    def solve() -> dict:
        from scipy.optimize import linear_sum_assignment

        rows, cols = linear_sum_assignment(cost)
        return {"rows": rows, "cols": cols}

    out = memoized("assignment", (np.asarray(cost, dtype=float),), solve, (__file__,), ("scipy",))
    return out["rows"], out["cols"]


def match_modes(design: ReducedModel, truth: ReducedModel) -> ModeMatch:
    """Match each design mode to one truth mode by shape: the assignment (Hungarian) maximising the
    total MAC, each pair's sign aligned so the shapes correlate positively.

    Parameters
    ----------
    design, truth : ReducedModel
    """
    a, b = shape_samples(design), shape_samples(truth)
    na, nb = a.shape[1], b.shape[1]
    cross = a.T @ b
    norm = np.outer(np.sum(a * a, axis=0), np.sum(b * b, axis=0))
    mac = np.divide(cross**2, norm, out=np.zeros_like(cross), where=norm > 0)
    index = np.full(na, -1)
    value = np.zeros(na)
    mapping = np.zeros((na, nb))
    if na and nb:
        rows, cols = assignment(-mac)
        for r, c in zip(rows, cols, strict=True):
            if mac[r, c] >= MAC_NONE:
                index[r], value[r] = c, mac[r, c]
                mapping[r, c] = 1.0 if cross[r, c] >= 0 else -1.0
    return ModeMatch(index, value, mapping, design.mode_labels)


#: The code that chooses and checks a Ritz basis (the cache's code tag of :meth:`ModelSpec.basis`).
BASIS_FILES = SOLUTION_FILES + (str(Path(__file__).parent.parent / "structure" / "convergence.py"),
                                str(Path(__file__).parent.parent / "structure" / "modal_identities.py"))

#: The most modes a scenario keeps: 2 (3 + 200) states keep an LQR design within seconds.
MAX_MODES = 200


#: Modal damping ratios: in [0, 1) (an underdamped mode).
_damping_ratios = between(0, 1, open_hi=True, note="damping ratios of underdamped modes")


@dataclass(frozen=True)
class ModelSpec:
    """Which reduced model to build: the ``[model]`` section of a scenario.

    Parameters
    ----------
    mt, nt : int, optional
        Length and width polynomials m_t, n_t of the Ritz basis (Eq. 21). Neither given: chosen from the
        kept modes (:meth:`basis`: the paper's (11, 7) when it resolves them, else the smallest basis of
        :func:`flexsat.structure.convergence.resolving_basis` that does); one given: the other the paper's.
    modes : int, optional
        Global modes kept, lowest first (12 when ``inertia_fraction`` is not given; at most 200,
        beyond which a controller design takes minutes).
    inertia_fraction : float, optional
        Keep modes until this share of the panels' x/y inertia is captured, in (0, 1).
    damping : float or tuple of float
        Modal damping ratio zeta, one for all kept modes or one per mode, in [0, 1).
    """

    mt: int | None = param(None, "-", "length polynomials m_t (11 or, for more modes than (11, 7) resolves, "
                           "the smallest basis that resolves them)", int_range(1, MAX_TERMS))
    nt: int | None = param(None, "-", "width polynomials n_t (7, or as mt)", int_range(1, MAX_TERMS))
    modes: int | None = param(None, "-", "global modes kept (12 unless inertia_fraction is given; at most "
                              f"{MAX_MODES})", int_range(0, MAX_MODES))
    inertia_fraction: float | None = param(None, "-", "keep modes until this share of the panels' x/y "
                                           "inertia is captured", open_unit_interval)
    damping: float | tuple[float, ...] = param(0.005, "-", "modal damping ratio zeta (one, or one per mode)",
                                               _damping_ratios)

    def __post_init__(self) -> None:
        validate(self)
        if self.modes is not None and self.inertia_fraction is not None:
            raise ParameterError("modes", self.modes, "give modes or inertia_fraction, not both")
        if self.modes is None and self.inertia_fraction is None:
            object.__setattr__(self, "modes", 12)

    def build(self, spacecraft, *, cache: bool = False) -> tuple[GlobalModes, ReducedModel]:
        """The global modes of ``spacecraft`` at (mt, nt) and the reduced model this spec keeps.

        Parameters
        ----------
        spacecraft : Spacecraft
        cache : bool
            The eigen-solution through the artefact cache (:func:`flexsat.structure.modes.solve_global_modes`).
        """
        # a given basis is built as given (its check is a warning's, basis_warnings); else the one chosen
        if self.basis_given:
            mt, nt = self.given_basis
        else:
            choice = self.basis(spacecraft, cache=cache)
            mt, nt = choice.mt, choice.nt
        modes = solve_global_modes(spacecraft, mt, nt, cache=cache)
        if self.inertia_fraction is not None:
            return modes, reduced_model(modes, damping=self.damping, inertia_fraction=self.inertia_fraction)
        if self.modes > modes.omega.size:
            raise ParameterError("modes", self.modes, f"the truncation ({mt}, {nt}) has only "
                                 f"{modes.omega.size} global modes")
        try:
            return modes, reduced_model(modes, self.modes, damping=self.damping)
        except ValueError as exc:  # e.g. a damping list of the wrong length
            raise ParameterError("damping", self.damping, str(exc).split(": ", 1)[-1]) from None

    @property
    def basis_given(self) -> bool:
        """True when the file gives ``mt`` or ``nt`` (the basis is then checked, not chosen)."""
        return self.mt is not None or self.nt is not None

    @property
    def given_basis(self) -> tuple[int, int]:
        """(mt, nt) as given, the paper's value for the one not given (with :attr:`basis_given`)."""
        from ..structure.convergence import PAPER_BASIS

        return self.mt or PAPER_BASIS[0], self.nt or PAPER_BASIS[1]

    def basis(self, spacecraft, *, cache: bool = False) -> BasisChoice:
        """The Ritz basis this spec builds on and how well it resolves the kept modes: their frequencies
        against the next larger basis' (:func:`flexsat.structure.convergence.check_basis`), chosen
        (:func:`flexsat.structure.convergence.resolving_basis`) when the spec gives neither mt nor nt.
        Memoised in the artefact cache with ``cache`` (the search's own solves are not stored).

        Parameters
        ----------
        spacecraft : Spacecraft
        cache : bool

        Raises
        ------
        ParameterError
            Naming ``modes`` (or ``inertia_fraction``) when no basis within the limits resolves them.
        """
        from ..structure.convergence import BasisChoice as Choice

        def compute() -> dict:
            return dataclasses.asdict(self._basis(spacecraft))

        if not cache:
            return Choice(**compute())
        found = memoized("basis", (spacecraft, self.mt, self.nt, self.modes, self.inertia_fraction), compute,
                         BASIS_FILES, ("scipy",))
        return Choice(**{k: tuple(v) if isinstance(v, list) else v for k, v in found.items()})

    def _basis(self, spacecraft) -> BasisChoice:
        from ..structure.convergence import check_basis, resolving_basis

        key = "modes" if self.inertia_fraction is None else "inertia_fraction"
        value = self.modes if self.inertia_fraction is None else self.inertia_fraction
        if not self.basis_given:
            return resolving_basis(spacecraft, self._kept, key=key, value=value)
        choice = check_basis(spacecraft, *self.given_basis, self._kept)
        if choice.resolves:
            return choice
        try:
            better = resolving_basis(spacecraft, self._kept, key=key, value=value)
        except ParameterError as exc:
            return dataclasses.replace(choice, instead=None, refusal=exc.reason)
        return dataclasses.replace(choice, instead=(better.mt, better.nt))

    def _kept(self, modes: GlobalModes) -> int:
        """How many of ``modes``' lowest modes this spec keeps (more than it has where the basis falls short)."""
        if self.inertia_fraction is None:
            return int(self.modes)
        try:
            return select_by_inertia_fraction(modes, self.inertia_fraction)
        except ValueError:
            return modes.omega.size + 1
