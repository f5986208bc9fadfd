"""A compiled closed-loop step for controllers with an affine law (the simulator's fast path).

A controller whose command is T = T_ff - K (x - x_ref), T_ff = I alpha_ref + omega x I omega (the one
feed-forward, :func:`flexsat.model.feedforward.reference_torque`, at the measured rate; the fast path
runs on ideal torque only, so h_w = 0), with x the
design model's state [e_att, eta, omega, eta'] (e_att the rotation vector of q_ref^-1 q) and
x_ref = [0, -(alpha_ref M_theta,eta) / omega_k^2, omega_ref, 0], declares it through
``affine_law()`` (:class:`AffineLaw`): the full-state LQR and the rigid PD do. Then one control
interval (measure, command, saturate at the limit, step the plant with the held input) is one
casadi function, compiled to C once per size like :mod:`flexsat.dynamics.stepper` and called from a thin
loop. Results equal the Python loop's to rounding (a test holds them to 1e-12).

casadi is imported here, when the fast path is first built.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..common.rotations import hamilton, rotvec_components
from ..model.reduced import ReducedModel
from .equations import Equations, casadi_ops
from .layout import StateLayout
from .stepper import _build_library, _cache_dir, _compiler, _compose, _function, _host, substeps_for

__all__ = ["AffineLaw", "ClosedLoopStepper"]


@dataclass(frozen=True)
class AffineLaw:
    """T = I alpha_ref + omega x I omega - K (x - x_ref) on the design model's state (the feed-forward
    :func:`flexsat.model.feedforward.reference_torque` at the measured rate, no wheels).

    Parameters
    ----------
    gain : ndarray, shape (3, 2 (3 + N))
        K on [e_att, eta, omega, eta'].
    inertia : ndarray, shape (3, 3)
        The feed-forward inertia, kg m^2.
    coupling : ndarray, shape (3, N)
        M_theta,eta of the design model (the quasi-static modal reference).
    modal_stiffness : ndarray, shape (N,)
        omega_k^2, 1/s^2.
    """

    gain: np.ndarray
    inertia: np.ndarray
    coupling: np.ndarray
    modal_stiffness: np.ndarray


def _rotvec(ca, q):
    """The rotation vector of a unit quaternion, the shorter way (:func:`flexsat.common.rotations.rotvec_components`
    on casadi symbols)."""
    return ca.vertcat(*rotvec_components([q[i] for i in range(4)], casadi_ops(ca)))


def _conj_mul(ca, p, q):
    """p^-1 * q for unit quaternions (:func:`flexsat.common.rotations.hamilton`)."""
    return ca.vertcat(*hamilton([-p[0], -p[1], -p[2], p[3]], [q[i] for i in range(4)]))


def _feedforward(ca):
    """T_ff(I, alpha_ref, omega) as a casadi function, built from the one definition
    (:func:`flexsat.model.feedforward.reference_torque` on object arrays of casadi scalars)."""
    from ..model.feedforward import reference_torque

    inertia, acc, rate = ca.SX.sym("I", 3, 3), ca.SX.sym("a", 3), ca.SX.sym("w", 3)
    elements = np.array([[inertia[i, j] for j in range(3)] for i in range(3)], dtype=object)
    torque = reference_torque(elements, np.array([acc[i] for i in range(3)], dtype=object),
                              np.array([rate[i] for i in range(3)], dtype=object))
    return ca.Function("flexsat_feedforward", [inertia, acc, rate], [ca.vertcat(*torque)])


def _closed_function(ca, kind: str, ns: int, n: int, substeps: int, plant_shapes, eq: Equations | None = None):
    y = ca.MX.sym("y", ns)
    q = ca.MX.sym("q", 4)
    ref = ca.MX.sym("ref", 10)  # q_ref (4), omega_ref (3), alpha_ref (3)
    gain = ca.MX.sym("K", 3, 6 + 2 * n)
    inertia = ca.MX.sym("I", 3, 3)
    coupling = ca.MX.sym("C", 3, n) if n else ca.MX(3, 0)
    kinv = ca.MX.sym("kinv", n) if n else ca.MX(0, 1)
    limit = ca.MX.sym("lim", 3)
    dist = ca.MX.sym("dist", 3)
    plant = [ca.MX.sym(f"p{i}", *shape) for i, shape in enumerate(plant_shapes)]
    if kind == "linear":
        q_meas = _compose(ca, ca.DM([0.0, 0.0, 0.0, 1.0]), y[StateLayout(n).attitude])
    else:
        q_meas = q
    q_ref, w_ref, a_ref = ref[0:4], ref[4:7], ref[7:10]
    lay = StateLayout(n)
    eta, omega, eta_dot = y[lay.modal], y[lay.body_rate], y[lay.modal_rate]
    e_att = _rotvec(ca, _conj_mul(ca, q_ref, q_meas))
    eta_qs = -(ca.mtimes(coupling.T, a_ref)) * kinv if n else ca.MX(0, 1)
    x_err = ca.vertcat(e_att, eta - eta_qs, omega - w_ref, eta_dot)
    command = _feedforward(ca)(inertia, a_ref, omega) - ca.mtimes(gain, x_err)
    applied = ca.fmin(ca.fmax(command, -limit), limit)
    u = ca.vertcat(applied + dist, ca.MX.zeros(3))
    if kind == "linear":
        phi, gam = plant
        y_next, q_next = ca.mtimes(phi, y) + ca.mtimes(gam, u), q
    else:
        step = _function(ca, eq, substeps)
        y_next, q_next = step(y, q, u, 0.0, *plant)
    inputs = [y, q, ref, gain, inertia, coupling, kinv, limit, dist, *plant]
    return ca.Function("flexsat_closed", inputs, [y_next, q_next, command, applied])


class ClosedLoopStepper:
    """One compiled closed-loop interval; see the module docstring.

    Parameters
    ----------
    model : ReducedModel
        The plant (and the design model: the fast path needs them to be the same).
    kind : {"nonlinear", "linear"}
    dt : float
        Control interval, s.
    law : AffineLaw
    limit, disturbance : ndarray, shape (3,)
        Torque limit (N m) and constant disturbance torque (N m).
    compile : {"always", "cached", "never"}
        "cached": use a compiled library only if one of this size exists already.
    rate : float, optional
        A bound on the run's body rate, rad/s: the stepper's substeps
        (:func:`flexsat.dynamics.stepper.substeps_for`, as the Python loop's plant).
    """

    def __init__(self, model: ReducedModel, kind: str, dt: float, law: AffineLaw, limit: np.ndarray,
                 disturbance: np.ndarray, compile: str = "auto", rate: float | None = None) -> None:
        import casadi as ca

        from .equations import zoh_matrices
        from .stepper import plant_parameters

        ns, n = model.n_states, model.n_modes
        eq = None
        if kind == "linear":
            substeps = 0
            a, b, _, _ = model.state_space_matrices()
            params = [np.asarray(m, dtype=float) for m in zoh_matrices(a, b, dt)]
        else:
            substeps = substeps_for(model, dt, rate)
            eq = Equations(model)
            params = plant_parameters(eq, dt, substeps)
        shapes = [p.shape if p.ndim == 2 else (p.size, 1) for p in params]
        kinv = 1.0 / law.modal_stiffness if n else np.zeros(0)
        data = [law.gain, law.inertia, law.coupling, kinv, limit, disturbance, *params]
        self._data = [np.asfortranarray(np.atleast_1d(np.asarray(d, dtype=float))).ravel(order="F") for d in data]
        library = _cache_dir() / f"closed_v2_{_host()}_{kind}_n{ns}_m{n}_s{substeps}.so"
        if compile != "never" and library.exists():
            self.compiled = True
        elif compile == "cached":  # only an existing library; no compile, no interpreter
            self.compiled = False
            return
        else:
            function = _closed_function(ca, kind, ns, n, substeps, shapes, eq)
            self.compiled = bool(compile != "never" and _compiler() and _build_library(ca, function, library))
        self.function = ca.external("flexsat_closed", str(library)) if self.compiled else function
        self.y, self.q, self.ref = np.zeros(ns), np.zeros(4), np.zeros(10)
        self.y_out, self.q_out, self.command, self.applied = np.zeros(ns), np.zeros(4), np.zeros(3), np.zeros(3)
        self._buffer, self.trigger = self.function.buffer()
        for i, arr in enumerate([self.y, self.q, self.ref, *self._data]):
            self._buffer.set_arg(i, memoryview(arr))
        for i, arr in enumerate([self.y_out, self.q_out, self.command, self.applied]):
            self._buffer.set_res(i, memoryview(arr))
