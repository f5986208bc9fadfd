"""A compiled fixed-step integrator for the large-angle model: one control interval per call.

The large-angle model f of :class:`flexsat.dynamics.equations.Equations` (with its effectors) is split as
y' = A y + B u + c + g(y, t): A, B, c its linear part at rest (derived from f,
:meth:`~flexsat.dynamics.equations.Equations.linear_part`: the reduced model's state space with the
effectors' linear terms and the constant forces), stepped exactly with the held input (the ZOH matrices
of :func:`flexsat.dynamics.equations.zoh_matrices`, so no mode limits the step), and g = f - A y - B u - c
the remainder (gyroscopic terms, Bortz kinematics, the rotation of the hub velocity, friction, the
time- and attitude-dependent disturbances), integrated by Lawson's RK4 over ``substeps`` equal steps of
the interval (h omega_max <= 1), each stage at its own time and attitude. Position is carried in the
frame of the interval's start. The result is one function
``step(y, q_k, u, t_k) -> (y(t_k + dt), q_k+1)`` that also composes the attitude quaternion.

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

from ..common.rotations import exp_components, hamilton, matrix_rows
from ..model.reduced import ReducedModel
from .equations import Equations, casadi_ops, zoh_matrices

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
#: Interpreted cost per substep and mode, s (was 2e-6, ~24 µs per substep at 12 modes, for the hand-written
#: remainder; the remainder derived from f, g = f - A y - B u - c, costs 1.8x that interpreted, measured).
VM_SECONDS_PER_SUBSTEP = 3.6e-6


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


def _function(ca, eq: Equations, substeps: int):
    """The interval step as a casadi Function of (y, R_k, u, t_k, E_h, G_h, E_h/2, G_h/2, A, [B c], h, *data):
    y(t_k + dt) and R_k+1 by ``substeps`` Lawson RK4 substeps of y' = A y + [B c] [u; 1] + g(y, t),
    g = f - A y - [B c] [u; 1] with f the one symbolic right-hand side of ``eq``
    (:meth:`flexsat.dynamics.equations.Equations.expression`, the position in the frame of R_k), evaluated
    at each stage's time and attitude."""
    ns, ni = eq.n_states, eq.n_inputs
    x = ca.SX.sym("x", ns)
    v = ca.SX.sym("u", ni)
    tt = ca.SX.sym("t")
    qq = ca.SX.sym("q", 4)
    flows = [ca.SX.sym(name, *shape) for name, shape in zip(("e1", "g1", "e2", "g2", "a", "b"),
                                                             [(ns, ns), (ns, ni + 1)] * 3, strict=True)]
    e1, g1, e2, g2, a, b = flows
    hh = ca.SX.sym("h")
    data = [ca.SX.sym(f"d{i}", *shape) for i, shape in enumerate(eq.shapes)]
    va = ca.vertcat(v, 1.0)
    nd = eq.layout.nu.start  # the coordinate rows of the linear part are q' = nu (plant_parameters checks)
    lin_u = ca.mtimes(b[nd:, :], va)

    def g(z, time):
        lin = ca.vertcat(z[nd : 2 * nd], ca.mtimes(a[nd:, :], z) + lin_u)
        return eq.expression(ca, z, v, time, qq, data) - lin

    # one Lawson RK4 substep: the linear flow (with the held input) exact, the remainder by RK4
    ex2 = ca.mtimes(e2, x) + ca.mtimes(g2, va)
    ex1 = ca.mtimes(e1, x) + ca.mtimes(g1, va)
    k1 = g(x, tt)
    k2 = g(ex2 + 0.5 * hh * ca.mtimes(e2, k1), tt + 0.5 * hh)
    k3 = g(ex2 + 0.5 * hh * k2, tt + 0.5 * hh)
    k4 = g(ex1 + hh * ca.mtimes(e2, k3), tt + hh)
    nxt = ex1 + (hh / 6.0) * (ca.mtimes(e1, k1) + 2.0 * ca.mtimes(e2, k2 + k3) + k4)
    substep = ca.Function("substep", [x, v, tt, qq, *flows, hh, *data], [nxt], {"cse": True})
    y = ca.MX.sym("y", ns)
    q = ca.MX.sym("q", 4)  # R_k as a scalar-last unit quaternion
    u = ca.MX.sym("u", ni)
    t0 = ca.MX.sym("t0")
    mx = [ca.MX.sym(f"p{i}", *shape) for i, shape in enumerate([(ns, ns), (ns, ni + 1)] * 3 + [(1, 1)] + eq.shapes)]
    h = mx[6]
    rot = _matrix(ca, q)
    z = ca.vertcat(ca.mtimes(rot.T, y[0:3]), y[3:])  # position in the frame of R_k
    for j in range(substeps):  # calls of one substep function: the code does not grow with them
        z = substep(z, u, t0 + j * h, q, *mx)
    q_next = _compose(ca, q, z[3:6])  # R_k+1 = R_k exp([phi]x), renormalised
    z = ca.vertcat(ca.mtimes(rot, z[0:3]), ca.MX.zeros(3), z[6:])  # phi restarts at zero
    return ca.Function("flexsat_step", [y, q, u, t0, *mx], [z, q_next])


def _matrix(ca, q):
    """The rotation matrix of a scalar-last unit quaternion (:func:`flexsat.common.rotations.matrix_rows`)."""
    return ca.vertcat(*[ca.horzcat(*row) for row in matrix_rows([q[i] for i in range(4)])])


def _compose(ca, q, phi):
    """q * exp(phi), normalised (:func:`flexsat.common.rotations.hamilton` of ``exp_components``)."""
    ops = casadi_ops(ca)
    out = ca.vertcat(*hamilton([q[i] for i in range(4)], exp_components([phi[i] for i in range(3)], ops)))
    return out / ca.norm_2(out)


def plant_parameters(eq: Equations, dt: float, substeps: int) -> list[np.ndarray]:
    """The data of the step function: E_h, G_h, E_h/2, G_h/2 (the exact flows of the linear part
    A y + [B c] [u; 1], :meth:`flexsat.dynamics.equations.Equations.linear_part`), A, [B c], h, then the
    equations' data.

    Parameters
    ----------
    eq : Equations
    dt : float
        Control interval, s.
    substeps : int
    """
    h = dt / substeps
    a, b, c = eq.linear_part()
    b = np.column_stack([b, c])
    nd = eq.layout.nu.start
    kinematic = np.zeros((nd, a.shape[1]))
    kinematic[:, nd : 2 * nd] = np.eye(nd)
    if not (np.array_equal(a[:nd], kinematic) and not b[:nd].any()):  # _function relies on it
        raise ValueError("the linear part's coordinate rows are not q' = nu: an effector adds a force to a "
                         "coordinate rate")
    e1, g1 = zoh_matrices(a, b, h)
    e2, g2 = zoh_matrices(a, b, 0.5 * h)
    return [e1, g1, e2, g2, a, b, np.array([[h]]), *eq.data]


def _host(effectors=()) -> str:
    """This machine and this code, for the cache name: -march=native builds must not be shared across
    CPUs (a home folder shared by a cluster's nodes), and a library generated by another version of
    the equations (the modules that build them, :func:`generating_files`) or of casadi must never be loaded."""
    node = "".join(c if c.isalnum() else "-" for c in platform.node())[:40] or "host"
    return f"{node}_{_code_tag(effectors)}"


#: The modules (below flexsat/) whose code generates every compiled function; each effector's own
#: module is added by :func:`generating_files`.
GENERATING = ("dynamics/stepper.py", "dynamics/loop.py", "dynamics/equations.py",
              "dynamics/effector.py",
              "dynamics/layout.py", "common/rotations.py",
              "model/feedforward.py",  # the compiled closed loop's feed-forward is generated from it
              "hardware/actuators.py")  # the wheels' bearing friction (bearing_friction)


def generating_files(effectors=()) -> list[Path]:
    """The source files the compiled code of a plant with ``effectors`` is generated from."""
    import inspect

    here = Path(__file__).resolve().parent.parent
    files = [here / name for name in GENERATING]
    for e in effectors:
        path = Path(inspect.getfile(type(e))).resolve()
        if path not in files:
            files.append(path)
    return files


def _code_tag(effectors=()) -> str:
    """A digest of casadi's version and of the files that generate the compiled functions."""
    import hashlib
    from importlib.metadata import version

    digest = hashlib.sha256(version("casadi").encode())
    for path in generating_files(effectors):
        digest.update(path.read_bytes())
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
    """y(t_k + dt) from y(t_k) with the input held, Lawson RK4 over equal substeps.

    Parameters
    ----------
    model : ReducedModel
    dt : float
        Control interval, s.
    expected_steps : int
        How many intervals the run takes (decides whether compiling pays).
    compile : {"auto", "always", "never"}
        "auto": compile when a compiler exists and the interpreted run would exceed 1 s, or the
        library is cached already.
    effectors : sequence of Effector
        The plant's effectors (:mod:`flexsat.dynamics.effector`): reaction wheels append their speeds to
        the state and their motor torques to the input; disturbances act inside the substeps.
    """

    def __init__(self, model: ReducedModel, dt: float, expected_steps: int = 0, compile: str = "auto",
                 effectors=()) -> None:
        import casadi as ca

        eq = Equations(model, effectors)
        self.equations, self.layout = eq, eq.layout
        self.n_states = ns = eq.n_states
        self.substeps = substeps_for(model, dt)
        # the model enters as data, so one compiled function serves every model of this size
        params = plant_parameters(eq, dt, self.substeps)
        self._params = [np.asfortranarray(m, dtype=float).ravel(order="F") for m in params]
        tag = f"_{eq.tag}" if eq.tag else ""
        library = _cache_dir() / f"step_v3_{_host(eq.effectors)}{tag}_n{ns}_m{model.n_modes}_s{self.substeps}.so"
        interpreted = expected_steps * self.substeps * VM_SECONDS_PER_SUBSTEP * max(model.n_modes, 1)
        want = compile == "always" or (compile == "auto" and (library.exists() or interpreted > COMPILE_ABOVE_S))
        if want and library.exists():  # cached: load it, no graph to build
            self.compiled = True
        else:
            function = _function(ca, eq, self.substeps)
            self.compiled = bool(want and _compiler() and _build_library(ca, function, library))
        self.function = ca.external("flexsat_step", str(library)) if self.compiled else function
        self._y = np.zeros(self.n_states)
        self._q = np.zeros(4)
        self._u = np.zeros(eq.n_inputs)
        self._t = np.zeros(1)
        self._out = np.zeros(self.n_states)
        self._q_out = np.zeros(4)
        self._buffer, self._trigger = self.function.buffer()
        for i, arr in enumerate([self._y, self._q, self._u, self._t, *self._params]):
            self._buffer.set_arg(i, memoryview(arr))
        self._buffer.set_res(0, memoryview(self._out))
        self._buffer.set_res(1, memoryview(self._q_out))

    def step(self, y: np.ndarray, quaternion: np.ndarray, u: np.ndarray,
             t: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """One control interval from t_k = ``t``.

        Parameters
        ----------
        y : ndarray, shape (n_states,)
            State at t_k (phi = 0), in the layout ``self.layout``.
        quaternion : ndarray, shape (4,)
            R_k, scalar-last.
        u : ndarray, shape (6 + effector inputs,)
            [T (N m), F (N)], body axes, held (then the effectors' inputs, e.g. motor torques, N m).
        t : float
            t_k, s (the time-varying effectors' clock).

        Returns
        -------
        y : ndarray, shape (n_states,)
            At t_k + dt, phi = 0 again (new arrays).
        quaternion : ndarray, shape (4,)
            R_k+1 = R_k exp([phi]x), unit.
        """
        self._y[:] = y
        self._q[:] = quaternion
        self._u[:] = u
        self._t[0] = t
        self._trigger()
        return self._out.copy(), self._q_out.copy()
