"""A compiled fixed-step integrator for the large-angle model: one control interval per call.

The large-angle model of :class:`flexsat.dynamics.equations.NonlinearDynamics` is split as y' = A y + B u + g(y):
A, B the reduced model's linear dynamics, stepped exactly with the held input (the ZOH matrices of
:func:`flexsat.dynamics.equations.zoh_matrices`, so no mode limits the step), and g the large-angle
remainder (gyroscopic terms, Bortz kinematics, the rotation of the hub velocity; written in casadi
SX), integrated by Lawson's RK4 over ``substeps`` equal steps of the interval (h omega_max <= 1).
Position is carried in the frame of the interval's start, so g depends on neither R_k nor u. The
result is one function
``step(y, q_k, u) -> (y(t_k + dt), q_k+1)`` that also composes the attitude quaternion.

The model enters as data (the ZOH matrices, rows of M and M^-1, h), so one compiled function serves
every model of the same size: it is compiled to C with the system compiler and loaded back
(``casadi.external``) when a compiler exists and the run is long enough to repay the compile (about
a second, once per state size and substep count: the shared library is cached under
``$XDG_CACHE_HOME/flexsat``, so a Monte Carlo campaign over dispersed models compiles once);
otherwise casadi's virtual machine evaluates it. Calls go through ``Function.buffer`` (~2 µs) on
preallocated float arrays.

casadi is imported here, when a stepper is first built.
"""

from __future__ import annotations

import math
import os
import platform
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from ..model.reduced import ReducedModel
from .equations import zoh_matrices

__all__ = ["IntervalStepper", "substeps_for"]

#: Largest h omega_max of a substep. The linear flow is exact, so this bounds only how fast the
#: modal momenta inside the remainder (omega x delta eta') turn within a substep. Measured: at 1.0 a
#: free tumble at 0.1 rad/s with large modal motion keeps H to 5e-6 (DOP853: 1e-9) and an
#: all-axis bang-bang slew matches DOP853 to ~1e-9 of its peak; the error falls as (h omega)^4.5.
H_OMEGA = 1.0
#: The most substeps per interval; a stiffer model is refused for this integrator (use Radau).
MAX_SUBSTEPS = 64
#: Compile when the interpreted run would take longer than this, s (compiling takes ~1 s, once).
COMPILE_ABOVE_S = 1.0
#: Interpreted cost per substep and mode, measured (~24 µs per substep at 12 modes), s.
VM_SECONDS_PER_SUBSTEP = 2.0e-6


def substeps_for(model: ReducedModel, dt: float) -> int:
    """Substeps per control interval: h omega_max <= 1 (at least 2).

    Parameters
    ----------
    model : ReducedModel
    dt : float
        Control interval, s.
    """
    omega_max = float(model.omega.max()) if model.n_modes else 0.0
    return max(2, math.ceil(omega_max * dt / H_OMEGA))


def _remainder(ca, n: int, mass6, minv6, y, wheels=None):
    """g = f(y) - (A y + B u): what the large-angle model adds to the linear one, in the frame of
    the interval's start (r~' = exp([phi]x) V; so g is independent of R_k and of the input):

        g = [exp([phi]x) V - V, phi'(Bortz) - omega, 0, M^-1 [-omega x p, -omega x h - V x p, 0]].

    With reaction wheels (``wheels`` = (A, [J, b, c, s]), the state ending in the wheel speeds Omega;
    :mod:`flexsat.hardware.actuators`) h includes J A Omega, M^-1 is the free-wheel one, the bearing friction
    f(Omega) enters the torque rows as +A f, and the wheel rows get -f / J - A' (omega' part of g).
    """
    nw = 0 if wheels is None else wheels[0].shape[1]
    nu = y[6 + n : 12 + 2 * n]
    pm = ca.mtimes(mass6, nu)
    p, h = pm[:3], pm[3:]
    v, w = nu[:3], nu[3:6]
    if nw:
        axes, coef = wheels
        speed = y[12 + 2 * n :]
        h = h + coef[0] * ca.mtimes(axes, speed)
        friction = coef[1] * speed + coef[2] * ca.tanh(speed / coef[3])
        gyro = ca.vertcat(-ca.cross(w, p), -ca.cross(w, h) - ca.cross(v, p) + ca.mtimes(axes, friction))
    else:
        gyro = ca.vertcat(-ca.cross(w, p), -ca.cross(w, h) - ca.cross(v, p))
    acc = ca.mtimes(minv6, gyro)
    phi = y[3:6]
    a2 = ca.dot(phi, phi)
    a = ca.sqrt(a2 + 1e-300)
    small = a2 < 1e-8
    c = ca.if_else(small, 1.0 / 12.0 + a2 / 720.0, (1.0 - 0.5 * a / ca.tan(0.5 * a)) / a2)
    sa = ca.if_else(small, 1.0 - a2 / 6.0, ca.sin(a) / a)
    ca_ = ca.if_else(small, 0.5 - a2 / 24.0, (1.0 - ca.cos(a)) / a2)
    cross = ca.cross(phi, w)
    d = ca.cross(phi, v)
    out = ca.vertcat(sa * d + ca_ * ca.cross(phi, d), 0.5 * cross + c * ca.cross(phi, cross), ca.DM.zeros(n), acc)
    if nw:
        out = ca.vertcat(out, -friction / coef[0] - ca.mtimes(axes.T, acc[3:6]))
    return out


def _function(ca, ns: int, n_modes: int, substeps: int, shapes, n_wheels: int = 0):
    """The interval step as a casadi Function of (y, R_k, u, E_h, G_h, E_h/2, G_h/2, M[:6], M^-1[:, :6], h
    [, A, (J, b, c, s)]): with ``n_wheels`` the state ends in the wheel speeds and u in the motor torques."""
    x = ca.SX.sym("x", ns)
    v = ca.SX.sym("u", 6 + n_wheels)
    names = ("e1", "g1", "e2", "g2", "m6", "mi6", "h", "axes", "wheel")[: len(shapes)]
    syms = [ca.SX.sym(name, *shape) for name, shape in zip(names, shapes, strict=True)]
    e1, g1, e2, g2, mass6, minv6, hh = syms[:7]
    wheels = (syms[7], syms[8]) if n_wheels else None

    def g(z):
        return _remainder(ca, n_modes, mass6, minv6, z, wheels)

    # one Lawson RK4 substep: the linear flow (with the held input) exact, the remainder by RK4
    ex2 = ca.mtimes(e2, x) + ca.mtimes(g2, v)
    ex1 = ca.mtimes(e1, x) + ca.mtimes(g1, v)
    k1 = g(x)
    k2 = g(ex2 + 0.5 * hh * ca.mtimes(e2, k1))
    k3 = g(ex2 + 0.5 * hh * k2)
    k4 = g(ex1 + hh * ca.mtimes(e2, k3))
    nxt = ex1 + (hh / 6.0) * (ca.mtimes(e1, k1) + 2.0 * ca.mtimes(e2, k2 + k3) + k4)
    substep = ca.Function("substep", [x, v, *syms], [nxt])
    y = ca.MX.sym("y", ns)
    q = ca.MX.sym("q", 4)  # R_k as a scalar-last unit quaternion
    u = ca.MX.sym("u", 6 + n_wheels)
    mx = [ca.MX.sym(f"p{i}", *shape) for i, shape in enumerate(shapes)]
    rot = _matrix(ca, q)
    z = ca.vertcat(ca.mtimes(rot.T, y[0:3]), y[3:])  # position in the frame of R_k
    for _ in range(substeps):  # calls of one substep function: the code does not grow with them
        z = substep(z, u, *mx)
    q_next = _compose(ca, q, z[3:6])  # R_k+1 = R_k exp([phi]x), renormalised
    z = ca.vertcat(ca.mtimes(rot, z[0:3]), ca.MX.zeros(3), z[6:])  # phi restarts at zero
    return ca.Function("flexsat_step", [y, q, u, *mx], [z, q_next])


def _matrix(ca, q):
    """The rotation matrix of a scalar-last unit quaternion (as :func:`flexsat.common.rotations.quat_to_matrix`)."""
    x, y, z, w = q[0], q[1], q[2], q[3]
    return ca.vertcat(
        ca.horzcat(1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
        ca.horzcat(2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
        ca.horzcat(2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)))


def _compose(ca, q, phi):
    """q * exp(phi), normalised (as :func:`flexsat.common.rotations.quat_multiply` of ``quat_from_rotvec``)."""
    a = ca.sqrt(ca.dot(phi, phi))
    k = ca.if_else(a < 1e-4, 0.5 - a * a / 48.0, ca.sin(0.5 * a) / (a + 1e-300))
    px, py, pz, pw = q[0], q[1], q[2], q[3]
    qx, qy, qz, qw = k * phi[0], k * phi[1], k * phi[2], ca.cos(0.5 * a)
    out = ca.vertcat(pw * qx + qw * px + py * qz - pz * qy, pw * qy + qw * py + pz * qx - px * qz,
                     pw * qz + qw * pz + px * qy - py * qx, pw * qw - px * qx - py * qy - pz * qz)
    return out / ca.norm_2(out)


def plant_parameters(model: ReducedModel, dt: float, substeps: int, wheels=None) -> list[np.ndarray]:
    """The data of the step function: E_h, G_h, E_h/2, G_h/2 (exact linear flows), M[:6], M^-1[:, :6], h
    (and with reaction wheels their axes A and [J, b, c, s], s the Coulomb smoothing speed).

    Parameters
    ----------
    model : ReducedModel
    dt : float
        Control interval, s.
    substeps : int
    wheels : ReactionWheels, optional
    """
    h = dt / substeps
    if wheels is None:
        a, b, _, _ = model.state_space_matrices()
        minv = np.linalg.inv(model.mass)
    else:
        a, b, minv = wheel_linear_system(model, wheels)
    e1, g1 = zoh_matrices(a, b, h)
    e2, g2 = zoh_matrices(a, b, 0.5 * h)
    out = [e1, g1, e2, g2, model.mass[:6], minv[:, :6], np.array([[h]])]
    if wheels is not None:
        out += [wheels.axes, np.array([[wheels.inertia], [wheels.viscous], [wheels.coulomb], [wheels.smoothing]])]
    return out


def wheel_linear_system(model: ReducedModel, wheels) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The linear part of the model with reaction wheels, state [q, q', Omega], input [T, F, tau]:
    M_f q'' + C q' + K q = B_q [T - A tau, F] with M_f the free-wheel mass matrix (M - J A A' on the
    omega block), and Omega' = tau / J - A' omega' (:mod:`flexsat.hardware.actuators`).

    Parameters
    ----------
    model : ReducedModel
    wheels : ReactionWheels

    Returns
    -------
    A : ndarray, shape (2 (6 + N) + n_w, same)
    B : ndarray, shape (same, 6 + n_w)
    M_f^-1 : ndarray, shape (6 + N, 6 + N)
    """
    from ..model.reduced import first_order

    axes, inertia = wheels.axes, wheels.inertia
    nw, nd = axes.shape[1], model.n_dof
    free = model.mass.copy()
    free[3:6, 3:6] -= inertia * axes @ axes.T
    bq = np.zeros((nd, 6 + nw))
    bq[:, :6] = model.input_matrix
    bq[:, 6:] = -model.input_matrix[:, 0:3] @ axes  # the motors' reaction on the hub, -A tau
    a_q, b_q = first_order(free, model.damping_matrix, model.stiffness, bq)
    ns = 2 * nd
    a = np.zeros((ns + nw, ns + nw))
    b = np.zeros((ns + nw, 6 + nw))
    a[:ns, :ns], b[:ns] = a_q, b_q
    omega_rows = slice(nd + 3, nd + 6)
    a[ns:, :ns] = -axes.T @ a_q[omega_rows]
    b[ns:] = -axes.T @ b_q[omega_rows]
    b[ns:, 6:] += np.eye(nw) / inertia
    return a, b, np.linalg.inv(free)


def _host() -> str:
    """This machine and this code, for the cache name: -march=native builds must not be shared across
    CPUs (a home folder shared by a cluster's nodes), and a library generated by another version of
    the equations (this package's modules that build them) or of casadi must never be loaded."""
    node = "".join(c if c.isalnum() else "-" for c in platform.node())[:40] or "host"
    return f"{node}_{_code_tag()}"


def _code_tag() -> str:
    """A digest of casadi's version and of the modules that generate the compiled functions."""
    import hashlib
    from importlib.metadata import version

    digest = hashlib.sha256(version("casadi").encode())
    here = Path(__file__).resolve().parent.parent
    for name in ("dynamics/stepper.py", "dynamics/closed_loop.py", "hardware/actuators.py", "dynamics/equations.py",
                 "common/rotations.py"):
        digest.update((here / name).read_bytes())
    return digest.hexdigest()[:12]


def _build_library(ca, function, library: Path) -> bool:
    """Generate C for ``function``, compile it to ``library`` (atomically); False if compiling fails."""
    if library.exists():
        return True
    library.parent.mkdir(parents=True, exist_ok=True)
    name = function.name()
    with tempfile.TemporaryDirectory(dir=library.parent) as tmp:
        gen = ca.CodeGenerator(f"{name}.c")
        gen.add(function)
        gen.generate(tmp + os.sep)
        target = Path(tmp) / library.name
        cmd = [_compiler(), "-O3", "-march=native", "-fPIC", "-shared", str(Path(tmp) / f"{name}.c"),
               "-o", str(target)]
        if subprocess.run(cmd, capture_output=True).returncode != 0:
            return False
        os.replace(target, library)
    return True


def _cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "flexsat"


def _compiler() -> str | None:
    return shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc") or shutil.which("clang")


class IntervalStepper:
    """y(t_k + dt) from y(t_k) with the torque and force held, RK4 over equal substeps.

    Parameters
    ----------
    model : ReducedModel
    dt : float
        Control interval, s.
    expected_steps : int
        How many intervals the run takes (decides whether compiling pays).
    compile : {"auto", "always", "never"}
        "auto": compile when a compiler exists and the interpreted run would exceed 1.5 s, or the
        library is cached already.
    wheels : ReactionWheels, optional
        Reaction wheels: the state ends in their speeds (rad/s) and the input in their motor
        torques (N m), :func:`wheel_linear_system`.
    """

    def __init__(self, model: ReducedModel, dt: float, expected_steps: int = 0, compile: str = "auto",
                 wheels=None) -> None:
        import casadi as ca

        nw = 0 if wheels is None else wheels.count
        self.n_states = ns = model.n_states + nw
        self.substeps = substeps_for(model, dt)
        # the model enters as data, so one compiled function serves every model of this size
        params = plant_parameters(model, dt, self.substeps, wheels)
        self._params = [np.asfortranarray(m, dtype=float).ravel(order="F") for m in params]
        shapes = [m.shape for m in params]
        tag = f"_w{nw}" if nw else ""
        library = _cache_dir() / f"step_v2_{_host()}_n{ns}_m{model.n_modes}_s{self.substeps}{tag}.so"
        interpreted = expected_steps * self.substeps * VM_SECONDS_PER_SUBSTEP * max(model.n_modes, 1)
        want = compile == "always" or (compile == "auto" and (library.exists() or interpreted > COMPILE_ABOVE_S))
        if want and library.exists():  # cached: load it, no graph to build
            self.compiled = True
        else:
            function = _function(ca, ns, model.n_modes, self.substeps, shapes, nw)
            self.compiled = bool(want and _compiler() and _build_library(ca, function, library))
        self.function = ca.external("flexsat_step", str(library)) if self.compiled else function
        self._y = np.zeros(self.n_states)
        self._q = np.zeros(4)
        self._u = np.zeros(6 + nw)
        self._out = np.zeros(self.n_states)
        self._q_out = np.zeros(4)
        self._buffer, self._trigger = self.function.buffer()
        self._buffer.set_arg(0, memoryview(self._y))
        self._buffer.set_arg(1, memoryview(self._q))
        self._buffer.set_arg(2, memoryview(self._u))
        self._buffer.set_res(0, memoryview(self._out))
        self._buffer.set_res(1, memoryview(self._q_out))
        for i, param in enumerate(self._params):
            self._buffer.set_arg(3 + i, memoryview(param))

    def step(self, y: np.ndarray, quaternion: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One control interval.

        Parameters
        ----------
        y : ndarray, shape (12 + 2 N [+ n_w],)
            State at t_k (phi = 0), :class:`flexsat.dynamics.equations.NonlinearDynamics` layout (then the
            wheel speeds).
        quaternion : ndarray, shape (4,)
            R_k, scalar-last.
        u : ndarray, shape (6 [+ n_w],)
            [T (N m), F (N)], body axes, held (then the motor torques, N m).

        Returns
        -------
        y : ndarray, shape (12 + 2 N,)
            At t_k + dt, phi = 0 again (new arrays).
        quaternion : ndarray, shape (4,)
            R_k+1 = R_k exp([phi]x), unit.
        """
        self._y[:] = y
        self._q[:] = quaternion
        self._u[:] = u
        self._trigger()
        return self._out.copy(), self._q_out.copy()
