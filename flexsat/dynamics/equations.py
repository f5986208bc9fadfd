"""Equations of motion of the reduced model: large-angle nonlinear and exact linear stepping.

Nonlinear model (quasi-velocities, Boltzmann–Hamel form). With nu = [V, omega, eta'] (hub velocity
and angular velocity in body axes, modal rates) the kinetic energy is T = nu' M nu / 2 with the
reduced model's constant mass matrix M (zero-order approximate coupling, as in Sect. 2.1), so

    p = dT/dV,  h = dT/domega  (linear momentum; angular momentum about the hub centre o),
    p' + omega x p = F,
    h' + omega x h + V x p = T,
    M_eta,nu nu' + C eta' + K eta = 0,

i.e. M nu' = [F - omega x p, T - omega x h - V x p, -C eta' - K eta]. The hub position r_o (inertial)
follows r_o' = R V. The attitude is R = R_k exp([phi]x) with R_k the attitude at the start of the
control interval (a unit quaternion) and phi the rotation vector since then,
integrated with Bortz's equation (:func:`bortz_rate`, the one implementation)
phi' = omega + phi x omega / 2 + c(|phi|) phi x (phi x omega),
c(a) = (1 - (a/2) cot(a/2)) / a^2. phi stays small within an interval, so no singularity arises,
and the intervals are composed as quaternion products.

This Lagrangian is invariant under rotations and translations, so the inertial linear momentum
R p and angular momentum R h + r_o x R p are conserved in free motion, as is T + eta' K eta / 2
when C = 0.

Linear model: x' = A x + B u (``ReducedModel.state_space_matrices``) stepped exactly under a
zero-order hold, x_{k+1} = Phi x_k + Gamma u_k with [Phi Gamma] from one matrix exponential.
"""

from __future__ import annotations

import weakref
from types import SimpleNamespace

import numpy as np

from ..common.rotations import MATH, cross, matrix_rows
from ..model.reduced import ReducedModel, zoh_matrices
from .build import dense_product
from .effector import Effector, Terms, reference_to_body

__all__ = ["Equations", "Forces", "zoh_matrices", "casadi_ops", "bortz_rate", "rotate_by_rotvec", "evaluate",
           "linear_plant"]

#: The most structures whose casadi Functions a process keeps (:meth:`Equations.function`).
MAX_STRUCTURES = 32
#: The casadi Functions of each structure, built once per process: pure functions of the data (the model
#: enters as data), so a campaign over dispersed models builds them once, not once a run.
_BY_STRUCTURE: dict = {}
#: casadi Function -> what :func:`evaluate` reads of it (:func:`_signature`), while the Function lives.
_SIGNATURES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()

#: Samples per call of :meth:`Equations.momentum_energy`'s mapped function (one map over a whole run built in
#: time growing with its length: 1351 samples at 96 modes 12.6 s, in chunks of 32 1.9 s, the same numbers).
MOMENTUM_CHUNK = 32


def casadi_ops(ca) -> SimpleNamespace:
    """The scalar operations of the generic formulas (:data:`flexsat.common.rotations.MATH`'s) on casadi
    symbols: both branches of ``select`` are built and ``if_else`` picks one.

    Parameters
    ----------
    ca : module
        casadi.
    """
    return SimpleNamespace(sqrt=ca.sqrt, sin=ca.sin, cos=ca.cos, tan=ca.tan, atan2=ca.atan2,
                           select=lambda c, a, b: ca.if_else(c, a(), b()), norm=lambda a2: ca.sqrt(a2 + 1e-300))


def _signature(function) -> tuple:
    """What :func:`evaluate` needs of ``function``, read once per Function (each query is a 1-3 us call into
    casadi): the inputs' sizes and densities, and per output its nonzeros, its shape and where they go."""
    found = _SIGNATURES.get(function)
    if found is None:
        inputs = tuple((function.numel_in(i), function.sparsity_in(i).is_dense(), function.size1_in(i),
                        function.size2_in(i)) for i in range(function.n_in()))
        outputs = []
        for i in range(function.n_out()):
            sp = function.sparsity_out(i)
            where = None if sp.is_dense() else np.asarray(sp.find(), dtype=np.intp)
            outputs.append((sp.nnz(), (sp.size1(), sp.size2()), where))
        found = _SIGNATURES[function] = (inputs, tuple(outputs))
    return found


def evaluate(function, *args) -> list[np.ndarray]:
    """``function(*args)`` of a casadi Function on float arrays, each output a dense float array of its
    (rows, columns), through ``Function.buffer``: ~10 us a call where numpy arguments cost 40-90 us each way
    (their conversion to and from DM; a run's plant data take four such calls, ~0.8 ms).

    Parameters
    ----------
    function : casadi.Function
        Its inputs dense; an output of another sparsity has its structural zeros filled in.
    *args : array_like
        One per input, of the input's shape (a vector may be flat).

    Raises
    ------
    ValueError
        When the arguments do not match the inputs in number or shape.
    RuntimeError
        When the evaluation fails.
    """
    inputs, outputs = _signature(function)
    if len(args) != len(inputs):
        raise ValueError(f"{function.name()}: {len(args)} arguments for {len(inputs)} inputs")
    buffer, trigger = function.buffer()
    keep = []
    for i, (a, (numel, dense, rows, cols)) in enumerate(zip(args, inputs, strict=True)):
        a = np.asarray(a, dtype=float)
        vector = a.ndim <= 1 and (rows == 1 or cols == 1)  # a flat vector (or a scalar) for a row or column
        if not dense or (a.shape != (rows, cols) and not (vector and a.size == numel)):
            raise ValueError(f"{function.name()}: argument {i} has shape {a.shape}, the input is "
                             f"{rows} x {cols} {'dense' if dense else 'sparse'}")
        column = np.ascontiguousarray(a.ravel(order="F"))  # casadi is column-major
        keep.append(column)
        buffer.set_arg(i, memoryview(column))
    nonzeros = [np.empty(nnz) for nnz, _, _ in outputs]
    for i, nz in enumerate(nonzeros):
        buffer.set_res(i, memoryview(nz))
    trigger()
    if buffer.ret():
        raise RuntimeError(f"{function.name()}: the evaluation failed (status {buffer.ret()})")
    out = []
    for nz, (_, shape, where) in zip(nonzeros, outputs, strict=True):
        dense = nz
        if where is not None:
            dense = np.zeros(shape[0] * shape[1])
            dense[where] = nz
        out.append(dense.reshape(shape, order="F"))
    return out


def bortz_components(phi, omega, ops=MATH) -> tuple:
    """phi' for R = R_k exp([phi]x) and body rate omega: Bortz's equation (the inverse right Jacobian),

    phi' = omega + phi x omega / 2 + c(|phi|) phi x (phi x omega), c(a) = (1 - (a/2) cot(a/2)) / a^2

    (the series 1/12 + a^2/720 below a^2 = 1e-8), generic over floats and casadi (a 3-tuple), rad/s.
    """
    a2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]

    def exact():
        a = ops.norm(a2)
        return (1.0 - 0.5 * a / ops.tan(0.5 * a)) / a2

    c = ops.select(a2 < 1e-8, lambda: 1.0 / 12.0 + a2 / 720.0, exact)
    d = cross(phi, omega)
    e = cross(phi, d)
    return tuple(omega[i] + 0.5 * d[i] + c * e[i] for i in range(3))


def rodrigues_components(phi, v, ops=MATH) -> tuple:
    """exp([phi]x) v by Rodrigues' formula, v + (sin a / a) phi x v + ((1 - cos a) / a^2) phi x (phi x v)
    (series below a^2 = 1e-8), generic over floats and casadi (a 3-tuple)."""
    a2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]
    small = a2 < 1e-8
    sa = ops.select(small, lambda: 1.0 - a2 / 6.0, lambda: ops.sin(ops.norm(a2)) / ops.norm(a2))
    ca_ = ops.select(small, lambda: 0.5 - a2 / 24.0, lambda: (1.0 - ops.cos(ops.norm(a2))) / a2)
    d = cross(phi, v)
    e = cross(phi, d)
    return tuple(v[i] + sa * d[i] + ca_ * e[i] for i in range(3))


def bortz_rate(phi: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """:func:`bortz_components` on numpy 3-vectors, shape (3,), rad/s.

    Parameters
    ----------
    phi : ndarray, shape (3,)
        rad.
    omega : ndarray, shape (3,)
        rad/s.
    """
    return np.array(bortz_components(np.asarray(phi, dtype=float).tolist(), np.asarray(omega, dtype=float).tolist()))


def rotate_by_rotvec(phi: np.ndarray, v: np.ndarray) -> np.ndarray:
    """:func:`rodrigues_components` on numpy 3-vectors, shape (3,).

    Parameters
    ----------
    phi : ndarray, shape (3,)
        rad.
    v : ndarray, shape (3,)
    """
    return np.array(rodrigues_components(np.asarray(phi, dtype=float).tolist(), np.asarray(v, dtype=float).tolist()))


def gyroscopic(nu6, momenta, torque, force) -> tuple:
    """[F - omega x p, T - omega x h - V x p] (a 6-tuple), generic over floats and casadi: the rigid
    rows of the Boltzmann–Hamel equations (the module docstring)."""
    v, w = nu6[0:3], nu6[3:6]
    p, h = momenta[0:3], momenta[3:6]
    wp, wh, vp = cross(w, p), cross(w, h), cross(v, p)
    return tuple([force[i] - wp[i] for i in range(3)] + [torque[i] - wh[i] - vp[i] for i in range(3)])


class Equations:
    """The equations of motion of the reduced model with its effectors, written once in casadi SX.

    State y = [r_o (3, m), phi (3, rad), eta (N), V (3, m/s, body), omega (3, rad/s, body), eta' (N),
    then each effector's states], input u = [T (3, N m), F (3, N), then each effector's inputs]. The
    right-hand side (the module docstring, with the effectors' momentum, mass and forces added)

        p, h = M[:6] nu + sum dp, dh;
        M_f nu' = [F - omega x p, T - omega x h - V x p, -C eta' - K eta] + sum (F_e, T_e, 0),
        M_f = M + sum M_e;   phi' = Bortz(phi, omega);   r~' = exp([phi]x) V;   effector rates,

    is one symbolic expression ``f(y, u, t, q_k, data)`` with the position r~ in the frame of R_k = q_k;
    from it come the ``solve_ivp`` right-hand side (inertial position, r_o' = R_k r~'; :meth:`rhs`), the
    linear part A y + B u + c at rest (:meth:`linear_part`, the stepper's exact flow), the stepper's
    remainder g = f - A y - B u - c (:mod:`flexsat.dynamics.stepper`) and the inertial momentum and
    energy (:meth:`momentum_energy`).

    Parameters
    ----------
    model : ReducedModel
    effectors : sequence of Effector
    """

    def __init__(self, model: ReducedModel, effectors=()) -> None:
        from .layout import MemoryLayout, StateLayout

        self.model = model
        self.effectors = tuple(effectors)
        for e in self.effectors:
            if not isinstance(e, Effector):
                raise TypeError(f"effector {e!r}: not a flexsat.dynamics.effector.Effector")
        self.layout = StateLayout(model.n_modes, self.effectors)
        self.n = model.n_modes
        self.n_states = self.layout.size
        #: u = [T (3), F (3)] then each effector's inputs, by its name (e.g. "reaction_wheels": the motor torques).
        self.inputs = MemoryLayout([("torque", 3), ("force", 3)]
                                   + [(e.name, len(e.input_names())) for e in self.effectors if e.input_names()])
        self.n_inputs = self.inputs.size
        nd = 6 + self.n
        free = model.mass.copy()
        for e in self.effectors:
            extra = e.mass(nd)
            if extra is not None:
                free = free + extra
        if np.min(np.linalg.eigvalsh(0.5 * (free + free.T))) <= 0.0:
            names = ", ".join(e.name for e in self.effectors if e.mass(nd) is not None)
            raise ValueError(f"the mass matrix with the effectors ({names}) is not positive definite: an effector "
                             "takes more inertia than the hub has (e.g. wheel_inertia too large)")
        self.free_mass = free
        core = [model.mass[:6], np.linalg.inv(free), np.diag(model.stiffness)[6:, None].copy(),
                np.diag(model.damping_matrix)[6:, None].copy()]
        self.data = [np.atleast_2d(np.asarray(d, dtype=float)) for d in core]
        self.data += [np.atleast_2d(np.asarray(d, dtype=float)) for e in self.effectors for d in e.data()]
        #: An effector's mass changes with its states (the turning arrays): nu' solves M_f + sum dM_e(y) by the
        #: rigid block's Schur complement, from M_f's rigid rows and the modal block's inverse (data after the
        #: effectors'; the modal block does not change).
        self.varying_mass = any(type(e).mass_change is not Effector.mass_change for e in self.effectors)
        if self.varying_mass:
            self.data.append(free[:6].copy())
            if self.n:
                self.data.append(np.linalg.inv(free[6:, 6:]))
        self.shapes = [d.shape for d in self.data]
        self.tag = "_".join(e.tag() for e in self.effectors)
        self._functions = {}

    # -- the one symbolic definition -------------------------------------------------------------------

    def symbols(self, ca):
        """Fresh SX symbols (y, u, t, q_k, data list).

        Parameters
        ----------
        ca : module
            casadi.
        """
        return (ca.SX.sym("y", self.n_states), ca.SX.sym("u", self.n_inputs), ca.SX.sym("t"), ca.SX.sym("q", 4),
                [ca.SX.sym(f"d{i}", *shape) for i, shape in enumerate(self.shapes)])

    def _terms(self, ca, y, u, t, q, data, effectors):
        """The Terms of each effector (in ``effectors``, a subset of the plant's, in order)."""
        ops = casadi_ops(ca)
        n, lay = self.n, self.layout
        phi = [y[3 + i] for i in range(3)]
        rows = matrix_rows([q[i] for i in range(4)])

        def to_body(v):  # R^T v = exp(-[phi]x) R_k^T v
            local = reference_to_body(rows, v)
            return rodrigues_components([-a for a in phi], local, ops)

        out, d, ui, every = [], 4, 6, []
        for e in self.effectors:
            k = len(e.data())
            ni = len(e.input_names())
            sl = lay.effector(e)
            terms = Terms(ca, ops, t, y[lay.velocity], y[lay.body_rate], y[lay.modal], y[lay.modal_rate],
                          y[sl], u[ui : ui + ni], data[d : d + k], to_body)
            d, ui = d + k, ui + ni
            every.append((e, terms))
            if e in effectors:
                out.append((e, terms))
        self._mass_change = None
        if self.varying_mass:
            changes = [c for c in (e.mass_change(s) for e, s in every) if c is not None]
            change = changes[0]
            for c in changes[1:]:
                change = change + c
            self._mass_change = change
            base = data[d][:, :6]
            inertia = _condensed_inertia(ca, base + change[:6, :6]) - _condensed_inertia(ca, base)
            for _, s in every:
                s.inertia_change = inertia
        return out, ops, phi, n

    def expression(self, ca, y, u, t, q, data, effectors=None):
        """f(y, u, t, q_k) with the position in the frame of R_k (the class docstring), SX, shape (n_states,).

        Parameters
        ----------
        ca : module
            casadi.
        y, u, t, q : SX
            State, input, time (s) and R_k (scalar-last quaternion).
        data : list of SX
            Shaped as ``self.shapes``.
        effectors : sequence of Effector, optional
            The subset of the plant's effectors to include (default all).
        """
        parts = self.parts(ca, y, u, t, q, data, effectors)
        return ca.vertcat(parts.position_rate, parts.attitude_rate, parts.modal_rate, parts.acceleration(),
                          parts.effector_rates(parts.acceleration()))

    def parts(self, ca, y, u, t, q, data, effectors=None) -> SimpleNamespace:
        """The pieces of f (:meth:`expression`) before M_f^-1 is applied, for the stepper's remainder:
        ``position_rate`` r~' = exp([phi]x) V, ``attitude_rate`` phi' (Bortz), ``modal_rate`` eta',
        ``forces`` the generalized forces [F - omega x p, T - omega x h - V x p, -C eta' - K eta] with the
        effectors' (SX, shape (6 + N,)), ``acceleration()`` nu' = M_f^-1 forces and
        ``effector_rates(acc)`` the effectors' state rates given nu' (zero for those left out) and
        ``momenta`` the body [p + sum dp, h + sum dh] (:meth:`body_momenta`).

        Parameters
        ----------
        ca : module
            casadi.
        y, u, t, q : SX
            State, input, time (s) and R_k (scalar-last quaternion).
        data : list of SX
            Shaped as ``self.shapes``.
        effectors : sequence of Effector, optional
            The subset of the plant's effectors to include (default all).
        """
        effectors = self.effectors if effectors is None else tuple(effectors)
        terms, ops, phi, n = self._terms(ca, y, u, t, q, data, effectors)
        lay = self.layout
        m6, minv, stiff, damp = data[:4]
        nu = y[lay.nu]
        pm = ca.mtimes(m6, nu)
        torque, force = u[0:3], u[3:6]
        for e, s in terms:
            mom = e.momentum(s)
            if mom is not None:
                dp, dh = mom
                pm = pm + ca.vertcat(ca.SX.zeros(3) if dp is None else dp, ca.SX.zeros(3) if dh is None else dh)
            fr = e.force(s)
            if fr is not None:
                f_e, t_e = fr
                force = force if f_e is None else force + f_e
                torque = torque if t_e is None else torque + t_e
        rigid = gyroscopic([nu[i] for i in range(6)], [pm[i] for i in range(6)], [torque[i] for i in range(3)],
                           [force[i] for i in range(3)])
        gen = ca.vertcat(*rigid, -damp * y[lay.modal_rate] - stiff * y[lay.modal])
        for e, s in terms:
            extra = e.velocity_forces(s)
            if extra is not None:
                gen = gen + extra
        v, w = [nu[i] for i in range(3)], [nu[3 + i] for i in range(3)]
        memo = {}
        change = self._mass_change

        def acceleration():
            if "acc" not in memo:
                memo["acc"] = ca.mtimes(minv, gen) if change is None else self._solve_varying(ca, data, change, gen)
            return memo["acc"]

        def effector_rates(acc):
            rates = {e: e.rates(s, acc) for e, s in terms}
            return ca.vertcat(ca.SX(0, 1), *[rates[e] if e in rates else ca.SX.zeros(len(e.state_names()))
                                             for e in self.effectors])

        return SimpleNamespace(position_rate=ca.vertcat(*rodrigues_components(phi, v, ops)),
                               attitude_rate=ca.vertcat(*bortz_components(phi, w, ops)),
                               modal_rate=y[lay.modal_rate], forces=gen, acceleration=acceleration,
                               effector_rates=effector_rates, momenta=pm)

    def _solve_varying(self, ca, data, change, gen):
        """nu' = (M_f + dM)^-1 gen with dM (``change``) zero on the modal block: by the Schur complement of the
        constant modal block E, S = A - B E^-1 B' (6 x 6), a_r = S^-1 (g_r - B E^-1 g_e), a_e = E^-1 (g_e - B' a_r),
        [A B] = M_f[:6] + dM[:6] (SX, shape (6 + N,))."""
        n = self.n
        top = data[-2 if n else -1] + change[:6, :]
        a, g_r = top[:, :6], gen[:6]
        if not n:
            return ca.solve(a, g_r)
        b, e_inv, g_e = top[:, 6:], data[-1], gen[6:]
        be = ca.mtimes(b, e_inv)
        a_r = ca.solve(a - ca.mtimes(be, b.T), g_r - ca.mtimes(be, g_e))
        return ca.vertcat(a_r, ca.mtimes(e_inv, g_e - ca.mtimes(b.T, a_r)))

    def function(self, ca, name: str = "f"):
        """The casadi Function (name, in order): "f" (y, u, t, q, *data) -> f (position in the frame of R_k),
        "rhs" the same with the inertial position rate, "linear" (*data) -> (A, B, c) the linear part at
        rest, "forces_linear" (*data) -> (G_y, G_u, G_c) the generalized forces' (:meth:`parts`) linear
        part at rest, "system" (y, q, M, *data) -> (H inertial, E) with M the reduced model's mass matrix.

        Parameters
        ----------
        ca : module
            casadi.
        name : str
        """
        if name in self._functions:
            return self._functions[name]
        fn = self.shared(name, lambda: self._build_function(ca, name))
        self._functions[name] = fn
        return fn

    @property
    def structure(self) -> tuple:
        """What fixes the symbolic form of every Function of these equations: the sizes, the effectors'
        types and tags (their numbers are data)."""
        return (self.n, tuple(self.shapes), self.tag, tuple(type(e).__qualname__ for e in self.effectors),
                tuple(e.time_varying for e in self.effectors))

    def shared(self, name: str, build):
        """``build()`` (a casadi Function of the data), built once per process for this structure.

        Parameters
        ----------
        name : str
            The Function's name within the structure.
        build : callable
            Builds it (pure: the model enters only as the Function's data inputs).
        """
        key = (name, self.structure)
        fn = _BY_STRUCTURE.get(key)
        if fn is None:
            if len(_BY_STRUCTURE) >= MAX_STRUCTURES * 8:
                _BY_STRUCTURE.clear()
            fn = _BY_STRUCTURE[key] = build()
        return fn

    def effector_output(self, name: str, effector, output):
        """A casadi Function (y, u, t, q, *data) -> ``output(terms, parts)`` of one of this plant's effectors
        (``terms`` its :class:`flexsat.dynamics.effector.Terms`, ``parts`` :meth:`parts`), built once per process
        for this structure (:meth:`shared`): e.g. the turning arrays' motor torque from the accelerations.

        Parameters
        ----------
        name : str
            The Function's name within the structure.
        effector : Effector
            One of ``self.effectors``.
        output : callable
            (terms, parts) -> its symbolic value.
        """
        import casadi as ca

        def build():
            y, u, t, q, data = self.symbols(ca)
            parts = self.parts(ca, y, u, t, q, data)
            terms = dict(self._terms(ca, y, u, t, q, data, [effector])[0])
            return ca.Function(name, [y, u, t, q, *data], [output(terms[effector], parts)])

        return self.shared(name, build)

    def _build_function(self, ca, name: str):
        y, u, t, q, data = self.symbols(ca)
        if name == "f":
            fn = ca.Function("f", [y, u, t, q, *data], [self.expression(ca, y, u, t, q, data)])
        elif name == "rhs":
            f = self.expression(ca, y, u, t, q, data)
            rows = matrix_rows([q[i] for i in range(4)])
            r_dot = ca.vertcat(*[rows[i][0] * f[0] + rows[i][1] * f[1] + rows[i][2] * f[2] for i in range(3)])
            fn = ca.Function("rhs", [t, y, q, u, *data], [ca.vertcat(r_dot, f[3:])])
        elif name == "linear":
            steady = [e for e in self.effectors if not e.time_varying]
            f = self.expression(ca, y, u, t, q, data, steady)
            at = ca.vertcat(y, u, q, t)
            rest = ca.vertcat(ca.DM.zeros(self.n_states + self.n_inputs), ca.DM([0, 0, 0, 1]), 0.0)
            outs = [ca.substitute(expr, at, rest) for expr in (ca.jacobian(f, y), ca.jacobian(f, u), f)]
            fn = ca.Function("linear", data, outs)
        elif name == "forces_linear":
            steady = [e for e in self.effectors if not e.time_varying]
            gen = self.parts(ca, y, u, t, q, data, steady).forces
            at = ca.vertcat(y, u, q, t)
            rest = ca.vertcat(ca.DM.zeros(self.n_states + self.n_inputs), ca.DM([0, 0, 0, 1]), 0.0)
            outs = [ca.substitute(expr, at, rest) for expr in (ca.jacobian(gen, y), ca.jacobian(gen, u), gen)]
            fn = ca.Function("forces_linear", data, outs)
        elif name == "system":
            mass = ca.SX.sym("M", *self.model.mass.shape)
            fn = ca.Function("system", [y, q, mass, *data], list(self._system(ca, y, q, data, mass)),
                             {"cse": True})
        else:
            raise ValueError(f"function {name!r}: one of 'f', 'rhs', 'linear', 'forces_linear', 'system'")
        return fn

    def _body_momenta(self, ca, y, q, data, terms):
        """[p + sum dp, h + sum dh] (body axes), SX, shape (6,)."""
        pm = ca.mtimes(data[0], y[self.layout.nu])
        for e, s in terms:
            mom = e.momentum(s)
            if mom is not None:
                dp, dh = mom
                pm = pm + ca.vertcat(ca.SX.zeros(3) if dp is None else dp, ca.SX.zeros(3) if dh is None else dh)
        return pm

    def local_momentum(self, ca, y, q, data, momenta=None):
        """The inertial angular momentum about the inertial origin in the frame of R_k = q,
        R_k^T H = exp([phi]x) (h + sum dh) + r~ x exp([phi]x) (p + sum dp) (r~ = R_k^T r_o; the module
        docstring's invariant), SX, shape (3,): the stepper's projection (:mod:`flexsat.dynamics.stepper`).

        Parameters
        ----------
        ca : module
            casadi.
        y, q : SX
            State (phi the rotation since R_k, the position in the frame of R_k) and R_k.
        data : list of SX
        momenta : SX, shape (6,), optional
            Body [p, h] to use instead of the state's (:meth:`body_momenta`): H is linear in them.
        """
        pm = self.body_momenta(ca, y, q, data) if momenta is None else momenta
        phi = [y[3 + i] for i in range(3)]
        ops = casadi_ops(ca)
        rp = rodrigues_components(phi, [pm[i] for i in range(3)], ops)
        rh = rodrigues_components(phi, [pm[3 + i] for i in range(3)], ops)
        rxp = cross([y[i] for i in range(3)], rp)
        return ca.vertcat(*[rh[i] + rxp[i] for i in range(3)])

    def body_momenta(self, ca, y, q, data):
        """[p + sum dp, h + sum dh], body axes (kg m/s, kg m^2/s about the hub centre), SX, shape (6,);
        ValueError if an effector's momentum depends on the time.

        Parameters
        ----------
        ca : module
            casadi.
        y, q : SX
            State and R_k.
        data : list of SX
        """
        t = ca.SX.sym("t")
        terms, ops, phi, n = self._terms(ca, y, ca.SX.zeros(self.n_inputs), t, q, data, self.effectors)
        pm = self._body_momenta(ca, y, q, data, terms)
        if ca.depends_on(pm, t):
            raise ValueError("an effector's momentum depends on the time: the stepper's projection needs H(y)")
        return pm

    def forces_linear_part(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """G_y, G_u, G_c of the generalized forces Q (:meth:`parts`) ~ G_y y + G_u u + G_c at rest, as
        :meth:`linear_part` (A = [0 I; M_f^-1 G_y] on the rate rows).

        Returns
        -------
        G_y : ndarray, shape (6 + N, n_states)
        G_u : ndarray, shape (6 + N, n_inputs)
        G_c : ndarray, shape (6 + N,)
        """
        import casadi as ca

        gy, gu, gc = evaluate(self.function(ca, "forces_linear"), *self.rest_data())
        return gy, gu, gc.ravel()

    def _system(self, ca, y, q, data, mass):
        """H = R (h + sum dh) + r_o x R (p + sum dp) and E = nu' M nu / 2 + eta' K eta / 2 + sum E_e, with M the
        locked-effector mass matrix ``mass`` (the reduced model's, an input: one Function serves every model of
        the structure)."""
        lay = self.layout
        t = ca.SX.sym("t")
        u = ca.SX.zeros(self.n_inputs)
        terms, ops, phi, n = self._terms(ca, y, u, t, q, data, self.effectors)
        m6, stiff = data[0], data[2]
        nu = y[lay.nu]
        pm = ca.mtimes(m6, nu)
        # M nu as a call of the never-inlined dense product (the mass matrix a pointer), not (6 + N)^2 scalar
        # multiply-adds written into every Function that records the energy (the compiled loop's chain)
        energy = 0.5 * ca.dot(nu, dense_product(ca, mass, nu)) + 0.5 * ca.dot(stiff * y[lay.modal], y[lay.modal])
        for e, s in terms:
            mom = e.momentum(s)
            if mom is not None:
                dp, dh = mom
                pm = pm + ca.vertcat(ca.SX.zeros(3) if dp is None else dp, ca.SX.zeros(3) if dh is None else dh)
            en = e.energy(s)
            if en is not None:
                energy = energy + en
        rows = matrix_rows([q[i] for i in range(4)])

        def rot(v):
            return [rows[i][0] * v[0] + rows[i][1] * v[1] + rows[i][2] * v[2] for i in range(3)]

        rp = rot([pm[i] for i in range(3)])
        rh = rot([pm[3 + i] for i in range(3)])
        r = [y[i] for i in range(3)]
        rxp = cross(r, rp)
        return ca.vertcat(*[rh[i] + rxp[i] for i in range(3)]), energy

    # -- numbers ---------------------------------------------------------------------------------------

    def rest_data(self) -> list[np.ndarray]:
        """The data of the linear parts at rest (:meth:`linear_part`, :meth:`forces_linear_part`, the stepper's
        dH/dt): the model's four arrays, then each effector's ``linear_data``, then the varying mass matrix's
        rigid rows and modal block inverse (with an effector whose mass changes with its states)."""
        extra = (1 + bool(self.n)) if self.varying_mass else 0
        return self.data[:4] + [np.atleast_2d(np.asarray(d, dtype=float)) for e in self.effectors
                                for d in e.linear_data()] + self.data[len(self.data) - extra:]

    def linear_part(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A, B, c of f ~ A y + B u + c at rest (y = 0, u = 0, R = I, t = 0), the time-varying effectors
        left out and the others with their ``linear_data``: the reduced model's state space (with the
        effectors' linear terms) and the constant forces.

        Returns
        -------
        A : ndarray, shape (n_states, n_states)
        B : ndarray, shape (n_states, n_inputs)
        c : ndarray, shape (n_states,)
        """
        import casadi as ca

        a, b, c = evaluate(self.function(ca, "linear"), *self.rest_data())
        return a, b, c.ravel()

    def rhs(self) -> RightHandSide:
        """The ``solve_ivp`` right-hand side ``f(t, y, q_k, u)`` (inertial position rate), compiled or
        interpreted by casadi through ``Function.buffer``."""
        import casadi as ca

        return RightHandSide(self.function(ca, "rhs"), self.n_states, self.n_inputs, self.data)

    def momentum_energy(self, states: np.ndarray, quaternions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Whole-system inertial angular momentum about the inertial origin (N m s) and mechanical energy
        (J) along a run (time along axis 0): H = R (h + sum dh) + r_o x R p, E = T + U (:meth:`function`
        "system").

        Parameters
        ----------
        states : ndarray, shape (n, n_states)
            phi = 0 (the attitude in the quaternions).
        quaternions : ndarray, shape (n, 4)
        """
        import casadi as ca

        fn = self.function(ca, "system")
        count = states.shape[0]
        chunk = min(count, MOMENTUM_CHUNK)  # a map over the whole run costs ~2 ms a sample to build at 48 modes
        mapped = fn.map(chunk)
        data = [self.model.mass, *[np.asarray(d) for d in self.data]]
        h, e = np.empty((count, 3)), np.empty(count)
        for i in range(0, count, chunk):
            x, q = states[i : i + chunk], quaternions[i : i + chunk]
            k = x.shape[0]
            if k < chunk:  # the last chunk padded with its last sample, the padding dropped
                x, q = np.vstack([x, np.repeat(x[-1:], chunk - k, 0)]), np.vstack([q, np.repeat(q[-1:], chunk - k, 0)])
            hk, ek = mapped(x.T, q.T, *data)
            h[i : i + k], e[i : i + k] = np.array(hk).T[:k], np.array(ek).ravel()[:k]
        return h, e


def _condensed_inertia(ca, rigid):
    """The inertia about the centre of mass of a rigid mass matrix [[m I, S'], [S, J_o]] (SX, 6 x 6):
    J_o - S m^-1 S' (as :meth:`flexsat.model.reduced.ReducedModel.attitude_matrices`), SX, shape (3, 3)."""
    return rigid[3:, 3:] - ca.mtimes(rigid[3:, :3], ca.solve(rigid[:3, :3], rigid[:3, 3:]))


class RightHandSide:
    """dy/dt = f(t, y, q_k, u) for ``solve_ivp``: a casadi Function called through ``Function.buffer``
    (~2 µs a call) on preallocated arrays.

    Parameters
    ----------
    function : casadi.Function
        (t, y, q, u, *data) -> dy/dt.
    n_states, n_inputs : int
    data : list of ndarray
    """

    def __init__(self, function, n_states: int, n_inputs: int, data) -> None:
        self.function = function
        self._t, self._y, self._q, self._u = np.zeros(1), np.zeros(n_states), np.zeros(4), np.zeros(n_inputs)
        self._out = np.zeros(n_states)
        self._data = [np.asfortranarray(d, dtype=float).ravel(order="F") for d in data]
        self._buffer, self._trigger = function.buffer()
        for i, arr in enumerate([self._t, self._y, self._q, self._u, *self._data]):
            self._buffer.set_arg(i, memoryview(arr))
        self._buffer.set_res(0, memoryview(self._out))

    def hold(self, quaternion: np.ndarray, u: np.ndarray) -> None:
        """Set R_k (scalar-last quaternion) and the input held over the interval."""
        self._q[:] = quaternion
        self._u[:] = u

    def __call__(self, t: float, y: np.ndarray) -> np.ndarray:
        """dy/dt at time t (s), state y (:class:`Equations` layout), with the held R_k and u."""
        self._t[0] = t
        self._y[:] = y
        self._trigger()
        return self._out.copy()


#: (N, each external effector's type, tag and sizes) -> (Function, constant, has_force), built once per process.
_FORCES: dict = {}


def linear_plant(model: ReducedModel, effectors=()) -> tuple[Equations, np.ndarray, np.ndarray]:
    """The linear plant's equations (:class:`flexsat.sim.plants.LinearPlant`, the compiled linear loop): Equations
    of the model and the external effectors that are not time-varying, linearised about rest, y' = A y + W [u, 1]
    with W = [B, c] (the constant forces ride on a unit input). With no such effector A, B are the reduced model's
    state space (:meth:`~flexsat.model.reduced.ReducedModel.state_space_matrices`, the Jacobians at rest to 1e-12),
    on numpy: no casadi.

    Parameters
    ----------
    model : ReducedModel
    effectors : sequence of Effector
        The run's; those with inputs (wheels) and the time-varying ones are left out.

    Returns
    -------
    equations : Equations
    A : ndarray, shape (n_states, n_states)
    W : ndarray, shape (n_states, 7)
    """
    eq = Equations(model, [e for e in effectors if not e.input_names() and not e.time_varying])
    if eq.effectors:
        a, b, c = eq.linear_part()
    else:
        a, b, _, _ = model.state_space_matrices()
        c = np.zeros(a.shape[0])
    return eq, a, np.column_stack([b, c])


class Forces:
    """The summed body force and torque of effectors on the hub, generated from their symbolic ``force`` (the
    one definition: no numpy twin), evaluated on numpy at a time, an attitude and a motion; and which of
    them is constant (its force depends on nothing but its data).

    Effectors with inputs (actuators: the reaction wheels) are left out: the rest are the external forces. An
    effector whose mass changes with its states (``Effector.mass_change``: the turning arrays) puts no force on
    the hub but gives the others the inertia change it makes (``Terms.inertia_change``, as in :class:`Equations`:
    the gravity gradient with the inertia of the current drive angles); it needs ``mass``.

    Parameters
    ----------
    effectors : sequence of Effector
    n_modes : int
        N, the modal coordinates the Terms carry.
    mass : ndarray, shape (6, 6), optional
        The reduced model's rigid mass matrix M_rr (kg, kg m, kg m^2) the mass changes are added to; needed with
        an effector that changes the mass.

    Attributes
    ----------
    effectors : list of Effector
        The external effectors, in order.
    carriers : list of Effector
        The effectors whose mass changes with their states, in order.
    constant : list of bool
        Per effector: its force depends on nothing but its data (not on t, the attitude, the motion or its states).
    has_force : list of bool
        Per effector: it gives a body force (not only a torque) on the hub.
    """

    def __init__(self, effectors, n_modes: int = 0, mass=None) -> None:
        external = [e for e in effectors if not e.input_names()]
        self.carriers = [e for e in external if type(e).mass_change is not Effector.mass_change]
        self.effectors = [e for e in external if e not in self.carriers]
        self.n_modes = int(n_modes)
        if self.carriers and mass is None:
            raise ValueError(f"Forces: effector {self.carriers[0].name!r} changes the mass: give the rigid mass "
                             "matrix (mass)")
        tail = [np.asarray(mass, dtype=float).reshape(6, 6)] if self.carriers else []
        data = [np.atleast_2d(np.asarray(d, dtype=float)) for e in self.effectors + self.carriers for d in e.data()]
        self.data = np.concatenate([np.zeros(0), *[d.ravel(order="F") for d in data + tail]])  # column-major
        key = (self.n_modes, *[tuple((type(e).__module__, type(e).__qualname__, e.tag(), len(e.state_names()),
                                      tuple(np.atleast_2d(d).shape for d in e.data())) for e in group)
                               for group in (self.effectors, self.carriers)])
        if key not in _FORCES:
            if len(_FORCES) >= 64:
                _FORCES.clear()
            _FORCES[key] = self._build()
        self.function, self.constant, self.has_force = _FORCES[key]
        from .layout import MemoryLayout

        #: The function's point, [t, q, V, omega, eta, eta', each effector's states, each carrier's], by name.
        self.point = MemoryLayout([("t", 1), ("quaternion", 4), ("velocity", 3), ("body_rate", 3),
                                   ("modal", self.n_modes), ("modal_rate", self.n_modes)]
                                  + [(f"x{k}", len(e.state_names())) for k, e in enumerate(self.effectors)]
                                  + [(f"m{k}", len(e.state_names())) for k, e in enumerate(self.carriers)])

    def _build(self):
        """(Function, constant, has_force) of this structure (the numbers are data)."""
        import casadi as ca

        ops, sx = casadi_ops(ca), ca.SX.sym
        t, q, v, w = sx("t"), sx("q", 4), sx("V", 3), sx("omega", 3)
        eta, eta_rate = sx("eta", self.n_modes), sx("eta_rate", self.n_modes)
        rows = matrix_rows([q[i] for i in range(4)])

        def terms_of(x, own):
            return Terms(ca, ops, t, v, w, eta, eta_rate, x, ca.SX(0, 1), own, lambda r: reference_to_body(rows, r))

        def parts(group, prefix):
            out = [(e, sx(f"{prefix}{k}", len(e.state_names())),
                    [sx(f"{prefix}{k}_{i}", *np.atleast_2d(d).shape) for i, d in enumerate(e.data())])
                   for k, e in enumerate(group)]
            return out, [x for _, x, _ in out], [d for _, _, own in out for d in own]

        forcing, states, data = parts(self.effectors, "p")
        carried, carried_states, carried_data = parts(self.carriers, "c")
        inertia, base = None, []
        if carried:
            base = [sx("mass", 6, 6)]
            change = sum((e.mass_change(terms_of(x, own)) for e, x, own in carried), ca.SX.zeros(6 + self.n_modes,
                                                                                              6 + self.n_modes))
            inertia = _condensed_inertia(ca, base[0] + change[:6, :6]) - _condensed_inertia(ca, base[0])
        constant, has_force = [], []
        force, torque = ca.SX.zeros(3), ca.SX.zeros(3)
        for e, x, own in forcing:
            terms = terms_of(x, own)
            terms.inertia_change = inertia
            f_e, t_e = e.force(terms) or (None, None)
            has_force.append(f_e is not None)
            f_e = ca.SX.zeros(3) if f_e is None else ca.SX(f_e)
            t_e = ca.SX.zeros(3) if t_e is None else ca.SX(t_e)
            constant.append(not ca.depends_on(ca.vertcat(f_e, t_e), ca.vertcat(t, q, v, w, eta, eta_rate, x)))
            force, torque = force + f_e, torque + t_e
        point = ca.vertcat(t, q, v, w, eta, eta_rate, *states, *carried_states)
        function = ca.Function("external_forces", [point, ca.vertcat(ca.SX(0, 1), *[ca.vec(d) for d in
                                                                                    data + carried_data + base])],
                               [ca.vertcat(force, torque)])
        return function, constant, has_force

    @property
    def all_constant(self) -> bool:
        """True when every external force is constant (none, too)."""
        return all(self.constant)

    def __call__(self, t: float, quaternion, motion=None, states=None) -> tuple[np.ndarray, np.ndarray]:
        """(F, T): the summed body force (N) and torque (N m) at time t, the attitude ``quaternion`` and the
        ``motion`` (anything with ``velocity``, ``body_rate``, ``modal``, ``modal_rate``, e.g. a Measurement;
        None: at rest), each effector's states from ``states`` or at t from :meth:`Effector.state_at`.

        Parameters
        ----------
        t : float
            s.
        quaternion : ndarray, shape (4,)
        motion : object, optional
        states : mapping, optional
            Effector -> its states now (a plant's: e.g. the turning arrays' angles turned), ndarray.
        """
        lay = self.point
        point = np.zeros(lay.size)
        point[lay.index("t")] = t
        point[lay["quaternion"]] = quaternion
        if motion is not None:
            for name in ("velocity", "body_rate", "modal", "modal_rate"):
                point[lay[name]] = getattr(motion, name)
        states = states or {}
        for prefix, group in (("x", self.effectors), ("m", self.carriers)):
            for k, e in enumerate(group):
                if e.state_names():
                    point[lay[f"{prefix}{k}"]] = states[e] if e in states else e.state_at(t)
        out = evaluate(self.function, point, self.data)[0].ravel()
        return out[:3], out[3:]


def mass_change_at(effector: Effector, n_modes: int, states) -> np.ndarray:
    """An effector's change of the mass matrix (:meth:`flexsat.dynamics.effector.Effector.mass_change`) evaluated at
    its ``states`` (e.g. the turning arrays' angles turned, rad), shape (6 + N, 6 + N); casadi is imported here, in
    the equations, not in the effector's module.

    Parameters
    ----------
    effector : Effector
        One with a ``mass_change``.
    n_modes : int
        N, the reduced model's kept modes.
    states : array_like
        The effector's states.
    """
    import casadi as ca

    x = ca.SX.sym("x", len(effector.state_names()))
    params = [ca.SX.sym(f"p{i}", *np.atleast_2d(d).shape) for i, d in enumerate(effector.data())]
    zero = ca.SX.zeros(int(n_modes))
    terms = Terms(ca, casadi_ops(ca), 0.0, ca.SX.zeros(3), ca.SX.zeros(3), zero, zero, x, ca.SX(0, 1), params, None)
    fn = ca.Function("mass_change", [x, *params], [effector.mass_change(terms)])
    return np.asarray(evaluate(fn, np.asarray(states, dtype=float), *effector.data())[0])
