"""The compiled closed loop: a run as a chain of stages, compiled once per structure and size.

Per control interval k (t_k = k dt) the compiled loop runs the order of the Python loop
(:func:`flexsat.sim.simulator._python_run`): plant state -> sensor/estimator stages (what the
controller is shown, :meth:`flexsat.hardware.suite.Hardware.observe`) -> the controller stage (the
command) -> the delay stage (computation delay) -> the saturation/actuator stage (ideal torque clip, or
reaction wheels) -> the plant's interval step (:func:`flexsat.dynamics.stepper._function` with the
plant's effectors: the constant, sinusoid and gravity-gradient disturbances are effectors inside it).

Each part is a :class:`Stage` (see its docstring: the implementer's contract). :class:`CompiledLoop`
chains them with the plant into one casadi function of one interval, maps it with ``mapaccum`` over a
fixed chunk of :data:`CHUNK` intervals (one library per structure and size serves every run length),
compiles the chunk to C once per host (cached like :mod:`flexsat.dynamics.stepper`) and calls it
once per chunk; the Python side sets up, calls, and converts the recorded series once.

casadi is imported here, when a loop is first built.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import inspect
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..common.rotations import hamilton, rotvec_components
from .equations import casadi_ops
from .layout import MemoryLayout

__all__ = ["Stage", "SIGNALS", "CHUNK", "CompiledLoop", "TruthSensor", "Delay", "TransportLag", "IdealTorque",
           "LoopContext",
           "rotvec", "conj_mul", "feedforward"]

#: A run of fewer control intervals than this compiles no new library under ``compile = "auto"`` (a
#: compile takes ~5 s at 2 modes, ~40 s of CPU at 12; the Python loop does 200 intervals in ~0.1 s):
#: it loads one compiled already, else runs the Python loop.
COMPILE_FROM_STEPS = 200
#: Control intervals per compiled call: progress is reported and the state checked for finiteness between calls.
CHUNK = 2048

#: The signal vocabulary: name -> size (N the modes, n_w the wheels; "N"/"n_w" resolved per run).
SIGNALS = {
    # the plant at t_k
    "t": 1, "quaternion": 4, "body_rate": 3, "position": 3, "velocity": 3, "modal": "N", "modal_rate": "N",
    "tip": 6, "wheel_speed": "n_w", "wheel_momentum": 3,
    # the reference at t_k
    "ref_quaternion": 4, "ref_rate": 3, "ref_acceleration": 3,
    # what the controller is shown (default: the truth)
    "seen_quaternion": 4, "seen_rate": 3,
    # the controller's output
    "command": 3, "wheel_command": "n_w",
    # the command the actuators get this interval (after the computation delay; default: ``command``)
    "held_command": 3,
    # > 0.5: stop before this instant, for the stage's ``resolve`` (default 0)
    "stop": 1,
    # after delay and actuators
    "plant_input": "6+n_w", "delivered": 3,
    # the plant's input over [t_k, t_k + f dt) under a transport delay's fraction f (:class:`TransportLag`)
    "early_input": "6+n_w",
}


class Stage:
    """Base class of a compiled-loop stage: one part of the per-interval chain (the implementer's contract).

    A stage is a discrete-time system evaluated once per control instant t_k, inside the compiled
    chunk: it reads named signals, writes named signals, and carries a memory from instant to instant.
    A subclass sets the attributes and implements the methods below; the framework
    (:class:`CompiledLoop`) wires the stages in the order given (sensors/estimators, controller,
    delay, actuator), evaluates the plant step last, and records what the result needs.

    Attributes
    ----------
    n_memory : int
        Length of its discrete state carried from interval to interval (filter estimate, covariance,
        integrator, delay line, last gyro sample...), float64. 0: stateless.
    n_sequence : int
        Length of its per-interval data known before the run (pre-drawn noise, reference-derived
        terms): one row per control instant. 0: none.
    reads : tuple of str
        The signals it needs (names of :data:`SIGNALS`, or a signal an earlier stage writes). A stage
        may read only signals of the plant and the reference, or written by a stage before it.
    writes : dict of str to int
        The signals it adds or overrides -> size. A later stage (and the framework's recording) sees
        the overridden value; e.g. an estimator writes ``seen_quaternion``/``seen_rate``, a
        controller ``command``, an actuator ``plant_input`` and ``delivered``.
    records : dict of str to int
        Signals the run's result keeps per instant -> size: each becomes ``result.extra[name]``
        (``SimulationResult`` keyword of that name, e.g. ``wheel_speed``, ``attitude_estimate``,
        ``gyro_bias``, ``gyro_bias_estimate``, ``estimate_sigma``), shape (steps + 1, size). A record
        must be a signal the stage writes (write a memory slice as a signal to record it).
    info : dict of str to int
        Like ``records`` (size 1 each), kept in the result's ``info`` (the controller's diagnostics,
        e.g. ``tip_bound_active``).
    key : str
        What fixes its symbolic structure (sizes, flags, not numbers), for the compiled library's
        cache name: two stages with the same class and key must give the same expressions for any
        ``data``.
    data : list of ndarray
        Numeric parameters passed as function inputs (gains, noise levels, matrices), so one compiled
        library serves every model and design of the same structure. Pass matrices as matrices
        (casadi multiplies them as data), not as per-element expressions of numbers.

    Methods
    -------
    memory0() -> ndarray, shape (n_memory,)
        The memory at t_0.
    sequence(t) -> ndarray, shape (t.size, n_sequence)
        The per-instant data for the instants ``t`` (s): random numbers are drawn here, in exactly
        the order the Python loop draws them, so both loops give the same run to rounding.
    symbolic(ca, signals, memory, seq, data) -> (dict of str to SX, SX)
        casadi expressions: ``signals`` maps every readable name to an SX column; ``memory`` is an SX
        column (n_memory,), ``seq`` an SX column (n_sequence,) (this instant's row), ``data`` SX
        symbols shaped like ``self.data``. Returns the signals it writes (each an SX column of the
        declared size) and its next memory (SX column (n_memory,), the memory at t_k+1).

    resolve(k, memory, measurement, row) -> ndarray, shape (n_sequence,) (only a stage that writes ``stop``)
        A stage may write the signal ``stop`` (1): where it is > 0.5 the compiled call returns *before*
        instant k is applied (plant, memories and records still at t_k). The framework then calls
        ``resolve`` with the stage's memory at t_k and what the controller is shown at t_k (a
        :class:`flexsat.model.interface.Measurement`) and its sequence row at k; the stage does that
        instant in Python (e.g. the MPC's QP) and returns its new sequence row for instant k, which
        must make the instant go through (e.g. a "forced command" flag and value); the call resumes at
        k. ``info_series(n, seconds, compiled)`` (optional) then gives the controller's ``info``
        series (n instants; ``seconds`` the compiled loop's wall time per
        interval; the stage's recorded ``info`` signals as a third argument).

    Notes
    -----
    Semantics per instant k (the Python loop's): the stage sees the plant at t_k (before the step),
    writes its outputs for the interval [t_k, t_k+1), and its next memory is what it holds at t_k+1.
    At the final instant (k = steps) the chain runs and is recorded, the plant's step is discarded.
    Expressions must be branch-free casadi (``ca.if_else``, ``ca.fmin``/``fmax``), SX only.
    A stage that cannot be expressed (a user's Python controller) has no stage: the run uses the
    Python loop.
    """

    n_memory: int = 0
    n_sequence: int = 0
    reads: tuple[str, ...] = ()
    writes: dict[str, int] = {}
    records: dict[str, int] = {}
    info: dict[str, int] = {}
    key: str = ""
    data: list[np.ndarray] = []

    def memory0(self) -> np.ndarray:
        """The memory at t_0, shape (n_memory,) (zeros unless a stage says otherwise)."""
        return np.zeros(self.n_memory)

    def sequence(self, t: np.ndarray) -> np.ndarray:
        """The per-instant data at the instants ``t``, shape (t.size, n_sequence).

        Parameters
        ----------
        t : ndarray, shape (n,)
            s.
        """
        return np.zeros((np.asarray(t).size, self.n_sequence))

    def symbolic(self, ca, signals: dict, memory, seq, data: list) -> tuple[dict, object]:
        """The written signals and the next memory as casadi SX expressions (see the class docstring).

        Parameters
        ----------
        ca : module
            casadi.
        signals : dict of str to SX
        memory, seq : SX
        data : list of SX
        """
        raise NotImplementedError


def rotvec(ca, q):
    """The rotation vector of a unit quaternion, the shorter way (:func:`flexsat.common.rotations.rotvec_components`
    on casadi symbols).

    Parameters
    ----------
    ca : module
        casadi.
    q : SX, shape (4, 1)
        Scalar-last.
    """
    return ca.vertcat(*rotvec_components([q[i] for i in range(4)], casadi_ops(ca)))


def conj_mul(ca, p, q):
    """p^-1 * q for unit quaternions (:func:`flexsat.common.rotations.hamilton`).

    Parameters
    ----------
    ca : module
        casadi.
    p, q : SX, shape (4, 1)
        Scalar-last.
    """
    return ca.vertcat(*hamilton([-p[0], -p[1], -p[2], p[3]], [q[i] for i in range(4)]))


def feedforward(ca, inertia, acceleration, rate, wheel_momentum):
    """T_ff = I alpha + omega x (I omega + h_w) on casadi symbols, from the one definition
    (:func:`flexsat.model.feedforward.reference_torque` on object arrays of casadi scalars).

    Parameters
    ----------
    ca : module
        casadi.
    inertia : SX, shape (3, 3)
        kg m^2.
    acceleration, rate, wheel_momentum : SX, shape (3, 1)
        rad/s^2, rad/s, N m s.
    """
    from ..model.feedforward import reference_torque

    elements = np.array([[inertia[i, j] for j in range(3)] for i in range(3)], dtype=object)

    def column(v):
        return np.array([v[i] for i in range(3)], dtype=object)

    torque = reference_torque(elements, column(acceleration), column(rate), column(wheel_momentum))
    return ca.vertcat(*torque)


@dataclass(frozen=True)
class LoopContext:
    """What a controller's compiled stage may know of the run besides its own design.

    Parameters
    ----------
    model : ReducedModel
        The plant (truth) model: its modal signals are the plant's.
    dt : float
        Control interval, s.
    modal_map : ndarray, shape (N_design, N), optional
        The controller's modal coordinates from the plant's (``modal_feedback = "truth"`` on another
        model, :func:`flexsat.model.reduced.match_modes`); None: the identity.
    """

    model: object
    dt: float
    modal_map: np.ndarray | None = None


class TruthSensor(Stage):
    """The default sensor: the controller is shown the true attitude and rate (``seen_* = truth``)."""

    reads = ("quaternion", "body_rate")
    writes = {"seen_quaternion": 4, "seen_rate": 3}
    key = "truth"

    def symbolic(self, ca, signals, memory, seq, data):
        """The written signals and the next memory as casadi expressions (:meth:`flexsat.dynamics.loop.Stage.symbolic`).

        Parameters
        ----------
        ca : module
            casadi.
        signals : dict of str to SX
        memory, seq : SX
        data : list of SX
        """
        return {"seen_quaternion": signals["quaternion"], "seen_rate": signals["body_rate"]}, memory


class Delay(Stage):
    """The computation delay: the command issued at t_k is held over [t_k+d, t_k+d+1); zero before
    (the Python loop's queue of d commands, oldest first, as the memory).

    Parameters
    ----------
    steps : int
        d >= 1, control intervals.
    """

    reads = ("command",)
    writes = {"held_command": 3}

    def __init__(self, steps: int) -> None:
        self.steps = int(steps)
        #: The queue: the command issued d intervals ago (applied now), then the d - 1 later ones.
        self.memory_layout = MemoryLayout([("oldest", 3), ("later", 3 * (self.steps - 1))])
        self.n_memory = self.memory_layout.size
        self.key = f"delay{self.steps}"

    def symbolic(self, ca, signals, memory, seq, data):
        """The written signals and the next memory as casadi expressions (:meth:`flexsat.dynamics.loop.Stage.symbolic`).

        Parameters
        ----------
        ca : module
            casadi.
        signals : dict of str to SX
        memory, seq : SX
        data : list of SX
        """
        lay = self.memory_layout
        return {"held_command": memory[lay["oldest"]]}, ca.vertcat(memory[lay["later"]], signals["command"])


class TransportLag(Stage):
    """The fraction f of a transport delay (``[actuators] transport_delay_s``, its whole intervals are in
    :class:`Delay`'s queue): the plant holds the previous interval's input over [t_k, t_k + f dt), written as
    ``early_input`` (the memory: the last ``plant_input``, zero before t_0); the framework then steps the
    interval in two pieces (:class:`CompiledLoop`'s ``fraction``). Placed after the actuator.

    Parameters
    ----------
    n_inputs : int
        The plant input's size, 6 + n_w.
    """

    reads = ("plant_input",)

    def __init__(self, n_inputs: int) -> None:
        self.n_memory = int(n_inputs)
        self.writes = {"early_input": self.n_memory}
        self.key = f"lag{self.n_memory}"

    def symbolic(self, ca, signals, memory, seq, data):
        """The written signals and the next memory as casadi expressions (:meth:`flexsat.dynamics.loop.Stage.symbolic`).

        Parameters
        ----------
        ca : module
            casadi.
        signals : dict of str to SX
        memory, seq : SX
        data : list of SX
        """
        return {"early_input": memory}, signals["plant_input"]


class IdealTorque(Stage):
    """The ideal torque actuator: each axis of the held command clipped at the limit, delivered whole.

    Parameters
    ----------
    limit : ndarray, shape (3,)
        Per-axis torque limit, N m.
    """

    reads = ("held_command",)
    writes = {"plant_input": 6, "delivered": 3}
    key = "ideal"

    def __init__(self, limit) -> None:
        self.data = [np.asarray(limit, dtype=float).reshape(3, 1)]

    def symbolic(self, ca, signals, memory, seq, data):
        """The written signals and the next memory as casadi expressions (:meth:`flexsat.dynamics.loop.Stage.symbolic`).

        Parameters
        ----------
        ca : module
            casadi.
        signals : dict of str to SX
        memory, seq : SX
        data : list of SX
        """
        limit = data[0]
        applied = ca.fmin(ca.fmax(signals["held_command"], -limit), limit)
        return {"plant_input": ca.vertcat(applied, ca.SX.zeros(3)), "delivered": applied}, memory


_DRIVER = r"""
#include <stdlib.h>
#include <string.h>
int flexsat_loop_abi(void) { return FLEXSAT_ABI; }
/* up to n intervals from (y, q, mem): records rec[k] of each instant, state advanced in place; returns the
   intervals done (fewer than n where a stage said stop), or -1 when the casadi function failed. */
int flexsat_loop_run(int n, const casadi_real* const* data, casadi_real* y, casadi_real* q, casadi_real* mem,
                     const casadi_real* t, const casadi_real* ref, const casadi_real* seq, casadi_real* rec) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  int k, i, flag = 0;
  flexsat_interval_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
  const casadi_real** arg = malloc(sizeof(casadi_real*) * (sz_arg > 6 + NDATA ? sz_arg : 6 + NDATA));
  casadi_real** res = malloc(sizeof(casadi_real*) * (sz_res > 5 ? sz_res : 5));
  casadi_int* iw = malloc(sizeof(casadi_int) * (sz_iw + 1));
  casadi_real* w = malloc(sizeof(casadi_real) * (sz_w + NS + 4 + NM + 2));
  casadi_real* yn = w + sz_w;
  casadi_real* qn = yn + NS;
  casadi_real* stop = qn + 4;
  casadi_real* mn = stop + 1;
  for (i = 0; i < NDATA; ++i) arg[6 + i] = data[i];
  for (k = 0; k < n; ++k) {
    arg[0] = y; arg[1] = q; arg[2] = mem; arg[3] = t + k; arg[4] = ref + 10 * k; arg[5] = seq + NSEQ * k;
    res[0] = yn; res[1] = qn; res[2] = mn; res[3] = rec + NREC * k; res[4] = stop;
    if (flexsat_interval(arg, res, iw, w, 0)) { flag = -1; break; }
    if (*stop > 0.5) break;
    memcpy(y, yn, sizeof(casadi_real) * NS);
    memcpy(q, qn, sizeof(casadi_real) * 4);
    if (NM) memcpy(mem, mn, sizeof(casadi_real) * NM);
  }
  free(arg); free(res); free(iw); free(w);
  return flag ? flag : k;
}
"""
#: Bumped when the driver's calling convention changes: a cached library of another ABI is rebuilt.
ABI = 2
_SAID: set = set()  # the once-per-process notes already printed


def _note_once(text: str) -> None:
    from ..common.inputs import note_once

    note_once(text, _SAID)


@functools.lru_cache(maxsize=16)
def _loaded(path: str, inode: int, mtime_ns: int, size: int):
    """:meth:`CompiledLoop._load` of the file ``path`` as it is (its inode, modification time and size):
    verified, mapped and its ABI checked once per process (a campaign run read and hashed the library again
    each time), else removed and None. A file rebuilt or replaced at the same path is verified again, but
    this process keeps the library it mapped first (``dlopen`` of a path already loaded returns that one); a
    library's name carries a digest of everything that generates it, so the two are the same code."""
    import ctypes

    from .build import discard, verified

    library = Path(path)
    if not verified(library):
        return None
    try:
        lib = ctypes.CDLL(path)
        if lib.flexsat_loop_abi() != ABI:
            raise OSError("ABI")
    except (OSError, AttributeError) as exc:
        if str(exc) != "ABI":
            discard(library, f"it does not load: {exc}")
        else:  # an older build of the same name: replaced quietly
            with contextlib.suppress(OSError):
                library.unlink(missing_ok=True)
        return None
    lib.flexsat_loop_run.restype = ctypes.c_int
    return lib


class CompiledLoop:
    """The whole closed loop of a run, compiled: the stages and the plant's step per interval, looped in C.

    The interval function (casadi) maps (y_k, q_k, memory_k, t_k, ref_k, seq_k, data) to (y_k+1, q_k+1,
    memory_k+1, record_k); it is generated to C together with a driver loop over the intervals
    (``flexsat_loop_run``), compiled once per host and structure (the stages' keys, the sizes, the
    substeps' capacity, :func:`~flexsat.dynamics.stepper.capacity_for`; the data, the substep count
    among them, are inputs: the stages', the model's tip matrix and mass matrix (the ``tip`` signal, the
    recorded energy) and the plant's, so no number of a model is in the code) and cached under
    ``$XDG_CACHE_HOME/flexsat``; a run calls the
    driver once per :data:`CHUNK` intervals through ctypes, with pointers to preallocated arrays.

    Parameters
    ----------
    model : ReducedModel
        The plant.
    kind : {"nonlinear", "linear"}
    dt : float
        Control interval, s.
    stages : list of Stage
        In order: sensors/estimators, the controller, the delay, the actuator (the one writing
        ``plant_input`` and ``delivered``).
    effectors : sequence of Effector
        The plant's effectors (:mod:`flexsat.dynamics.effector`); the linear plant takes the external ones that are
        not time-varying, in its linear part (:class:`flexsat.sim.plants.LinearPlant`: a constant force, a
        sinusoid's phase states).
    compile : {"auto", "always", "cached"}
        "auto": compile on the first run of this structure (one line on stderr), load later; "always":
        the same, but a failure to compile raises ``RuntimeError``; "cached": load a library compiled
        already, else ``compiled`` is False (silently).
    label : str
        What the note on stderr calls the loop (e.g. "lqr+kalman").
    rate : float, optional
        The body rate the run can reach, rad/s (:func:`flexsat.dynamics.stepper.rate_bound`): the
        exp-rk4 step's substeps, as the Python loop's plant takes them.
    fraction : float
        f, 0 <= f < 1, a transport delay's part of an interval: the plant steps [t_k, t_k + f dt) under the
        stages' ``early_input`` (:class:`TransportLag`), then the rest under ``plant_input`` (the linear
        plant by :func:`flexsat.model.reduced.split_zoh`, the nonlinear one by two calls of its step at
        the whole interval's substeps; f dt is data, so one library serves every f > 0).
    frequency : float, optional
        The frequency the exp-rk4 step's remainder carries with ``rate``, rad/s
        (:func:`flexsat.dynamics.stepper.remainder_frequency`; default omega_max).

    Attributes
    ----------
    compiled : bool
        False when no C compiler exists (then the caller runs the Python loop).
    """

    def __init__(self, model, kind: str, dt: float, stages: list, effectors=(),
                 compile: str = "auto", label: str = "", rate: float | None = None, fraction: float = 0.0,
                 frequency: float | None = None) -> None:
        from ..common.cache import cache_dir
        from .stepper import _compiler, _files_tag, _host

        self.model, self.kind, self.dt, self.stages = model, kind, float(dt), list(stages)
        self.fraction = float(fraction)
        if bool(self.fraction) != any("early_input" in s.writes for s in self.stages):
            raise ValueError(f"fraction = {self.fraction!r}: a split interval needs a stage writing early_input "
                             "(TransportLag), and that stage a fraction > 0")
        self.effectors = list(effectors) if kind == "nonlinear" else \
            [e for e in effectors if not e.input_names() and not e.time_varying]
        n = model.n_modes
        self._plant(model, kind, dt, rate, frequency)
        self.n_memory = sum(s.n_memory for s in self.stages)
        self.n_sequence = sum(s.n_sequence for s in self.stages)
        self.record_sizes = {"y": self.ns, "q": 4, "command": 3, "delivered": 3}
        for s in self.stages:
            self.record_sizes.update(s.records)
            self.record_sizes.update(s.info)
        #: With an effector whose mass changes with its states (the turning arrays) the plant's input is recorded
        #: instead of the momentum and energy: the drive torque under it and the system's momentum and energy are
        #: evaluated after the run (the simulator; fewer instructions to compile).
        self.records_input = kind == "nonlinear" and self._eq.varying_mass
        if self.records_input:
            self.record_sizes["plant_input"] = self.n_inputs
        elif kind == "nonlinear":  # the whole system's inertial momentum and energy at each instant
            self.record_sizes.update({"momentum": 3, "energy": 1})
        self.n_record = sum(self.record_sizes.values())
        # the model's own numbers the signals and the records use (the truth's tip matrix, its mass matrix for the
        # energy) are data like the stages' and the plant's: one library serves every model of the structure
        own = [model.tip_matrix] if n else []
        if kind == "nonlinear":
            own.append(model.mass)
        self.n_stage_data = sum(len(s.data) for s in self.stages)
        self.data = [np.asfortranarray(np.atleast_2d(np.asarray(d, dtype=float).T).T) for s in self.stages
                     for d in s.data] + [np.asfortranarray(np.asarray(d, dtype=float)) for d in own] + \
            [np.asfortranarray(p) for p in self.params]
        structure = [(type(s).__qualname__, s.key, s.n_memory, s.n_sequence, sorted(s.records.items()),
                      sorted(s.info.items()))
                     for s in self.stages]
        digest = hashlib.sha256(repr((ABI, kind, self.ns, n, self.capacity, self.n_inputs, bool(self.fraction),
                                      structure, [d.shape for d in self.data])).encode())
        # the stages' modules (their digest memoised per process, as the generating files')
        digest.update(_files_tag(tuple(sorted({inspect.getfile(type(s)) for s in self.stages}))).encode())
        self.library = cache_dir() / f"loop_v1_{_host(self.effectors)}_{kind}_m{n}_{digest.hexdigest()[:12]}.so"
        self.compiled = False
        self.reason = "no C compiler"  # why the loop is not compiled (the run's loop_reason), until it is
        if not _compiler():
            if compile == "always":
                raise RuntimeError("compile = 'always': no C compiler found ($CC, cc, gcc, clang)")
            _note_once("note: no C compiler found ($CC, cc, gcc, clang): running interpreted")
            return
        seconds = None  # the compile's wall time, when this run compiled
        try:
            self._lib = self._load()
            if self._lib is None and compile == "cached":
                self.reason = (f"a run shorter than {COMPILE_FROM_STEPS} control intervals loads a compiled loop only, "
                               "and none of its structure is cached")
                return
            if self._lib is None:
                start = time.perf_counter()
                if self._build(_compiler()):
                    self._lib = self._load()
                seconds = time.perf_counter() - start
        except OSError as exc:  # a cache that cannot be used (read-only, full, not a folder): a note, not a failure
            from .build import unusable

            unusable(self.library.parent, exc)
            self._lib = None
            self.reason = "the compile cache cannot be used"
            return
        if self._lib is None:
            if compile == "always":
                raise RuntimeError(f"compile = 'always': compiling the closed loop failed ({self.library})")
            _note_once("note: compiling the closed loop failed: running the Python loop")
            self.reason = "compiling the closed loop failed"
            return
        if seconds is not None:
            where = str(self.library.parent).replace(os.path.expanduser("~"), "~", 1)
            print(f"note: compiling the closed loop ({label or 'controller'}, {n} modes, {kind}) for this machine, "
                  f"once: {seconds:.1f} s (cached in {where})", file=sys.stderr)
        self.compiled, self.reason = True, None

    def _plant(self, model, kind, dt, rate=None, frequency=None) -> None:
        from .effector import forcing_frequency
        from .equations import Equations, linear_plant, zoh_matrices
        from .stepper import N_PLANT, _function, capacity_for, plant_parameters, substeps_for

        f = self.fraction
        if kind == "linear":
            from ..model.reduced import split_zoh

            eq, a, w = linear_plant(model, self.effectors)  # linearised at rest, the constant forces on a unit input
            phi, gamma = zoh_matrices(a, w, dt)
            self.params = [phi, gamma]
            if f:  # [Phi, Gamma, Gamma_early, Gamma_late]
                self.params += list(split_zoh(a, w, dt, f)[1:])
            self.ns, self.n_inputs, self.layout = eq.n_states, 6, eq.layout
            self.substeps = self.capacity = 0
            self._step = None
        else:
            self._eq = eq = Equations(model, self.effectors)
            self.substeps = substeps_for(model, dt, rate=rate, frequency=frequency,
                                         forcing=forcing_frequency(self.effectors))
            self.capacity = capacity_for(self.substeps)  # the count is data: one library per capacity
            params = plant_parameters(eq, dt, self.substeps)
            if f:  # the pieces' data at the interval's substeps: [first's own, f dt, second's with the equations']
                params = [*plant_parameters(eq, f * dt, self.substeps)[:N_PLANT], np.array([[f * dt]]),
                          *plant_parameters(eq, (1.0 - f) * dt, self.substeps)]
            self.params = [np.asarray(p, dtype=float).reshape(p.shape if p.ndim == 2 else (p.size, 1))
                           for p in params]
            self.ns, self.n_inputs, self.layout = eq.n_states, eq.n_inputs, eq.layout
            self._step = lambda ca: _function(ca, eq, self.capacity)

    def _signals(self, ca, y, q, t, ref, tips):
        """The plant's and the reference's signals at t_k (SX); ``tips`` the truth's tip matrix (SX data, (6, N))."""
        lay, n = self.layout, self.model.n_modes
        if self.kind == "linear":
            from .stepper import _compose

            q = _compose(ca, ca.DM([0.0, 0.0, 0.0, 1.0]), y[lay.attitude])
        modal = y[lay.modal] if n else ca.SX(0, 1)
        out = {"t": t, "quaternion": q, "body_rate": y[lay.body_rate], "position": y[lay.position],
               "velocity": y[lay.velocity], "modal": modal, "modal_rate": y[lay.modal_rate] if n else ca.SX(0, 1),
               "tip": ca.mtimes(tips, modal) if n else ca.SX.zeros(6), "wheel_momentum": ca.SX.zeros(3),
               "ref_quaternion": ref[0:4], "ref_rate": ref[4:7], "ref_acceleration": ref[7:10]}
        wheel = getattr(lay, "wheel_speed", None)
        if wheel is not None and wheel.stop > wheel.start:
            out["wheel_speed"] = y[wheel]
        return out

    def function(self, ca):
        """The interval as a casadi Function (y, q, memory, t, ref, seq, *data) -> (y+, q+, memory+, record, stop).

        Parameters
        ----------
        ca : module
            casadi.
        """
        y, q = ca.SX.sym("y", self.ns), ca.SX.sym("q", 4)
        mem, t = ca.SX.sym("mem", self.n_memory), ca.SX.sym("t")
        ref, seq = ca.SX.sym("ref", 10), ca.SX.sym("seq", self.n_sequence)
        data = [ca.SX.sym(f"d{i}", *d.shape) for i, d in enumerate(self.data)]
        model_data = data[self.n_stage_data: len(data) - len(self.params)]  # [tip matrix (N > 0)], [M (nonlinear)]
        signals = self._signals(ca, y, q, t, ref, model_data[0] if self.model.n_modes else None)
        nxt, im, iq, idat = [], 0, 0, 0
        for s in self.stages:
            own = data[idat: idat + len(s.data)]
            idat += len(s.data)
            m, z = mem[im: im + s.n_memory], seq[iq: iq + s.n_sequence]
            im, iq = im + s.n_memory, iq + s.n_sequence
            if "held_command" in s.reads and "held_command" not in signals:
                signals["held_command"] = signals["command"]
            written, m_next = s.symbolic(ca, signals, m, z, own)
            for name, size in s.writes.items():
                if written[name].shape != (size, 1):
                    raise ValueError(f"stage {type(s).__name__} wrote {name} of shape {written[name].shape}, "
                                     f"declared ({size}, 1)")
            signals.update(written)
            nxt.append(m_next)
        system = []
        if self.kind == "nonlinear" and not self.records_input:  # H and E (Equations.momentum_energy), its data last
            system = self._eq.function(ca, "system")(y, q, model_data[-1], *data[len(data) - len(self._eq.data):])
        record = ca.vertcat(y, signals["quaternion"], signals["command"], signals["delivered"],
                            *[signals[name] for s in self.stages for name in (*s.records, *s.info)], *system,
                            *([signals["plant_input"]] if self.records_input else []))
        stop = signals.get("stop", ca.SX(0.0))
        early = signals.get("early_input", signals["plant_input"])
        chain = ca.Function("flexsat_chain", [y, q, mem, t, ref, seq, *data],
                            [signals["plant_input"], ca.vertcat(*nxt) if nxt else ca.SX(0, 1), record, stop, early],
                            {"cse": True})
        my, mq, mm, mt = ca.MX.sym("y", self.ns), ca.MX.sym("q", 4), ca.MX.sym("mem", self.n_memory), ca.MX.sym("t")
        mref, mseq = ca.MX.sym("ref", 10), ca.MX.sym("seq", self.n_sequence)
        mdata = [ca.MX.sym(f"d{i}", *d.shape) for i, d in enumerate(self.data)]
        u, m_next, rec, stop, u_early = chain(my, mq, mm, mt, mref, mseq, *mdata)
        plant = mdata[len(mdata) - len(self.params):]
        if self.kind == "linear":
            phi, gamma = plant[:2]
            one = ca.MX.ones(1)  # the constant forces' input
            if self.fraction:  # the input split at f dt (split_zoh), the constant forces over the whole interval
                y_next = ca.mtimes(phi, my) + ca.mtimes(plant[2], ca.vertcat(u_early, one)) \
                    + ca.mtimes(plant[3], ca.vertcat(u, one))
            else:
                y_next = ca.mtimes(phi, my) + ca.mtimes(gamma, ca.vertcat(u, one))
            q_next = mq
        elif self.fraction:  # two pieces: [t_k, t_k + f dt) under the early input, then the rest
            from .stepper import N_PLANT

            step = self._step(ca)
            first, offset, second = [*plant[:N_PLANT], *plant[2 * N_PLANT + 1:]], plant[N_PLANT], plant[N_PLANT + 1:]
            y_mid, q_mid = step(my, mq, u_early, mt, *first)
            y_next, q_next = step(y_mid, q_mid, u, mt + offset, *second)
        else:
            y_next, q_next = self._step(ca)(my, mq, u, mt, *plant)
        return ca.Function("flexsat_interval", [my, mq, mm, mt, mref, mseq, *mdata],
                           [y_next, q_next, m_next, rec, stop])

    def _load(self):
        """The cached library, or None (absent, truncated, corrupt or of another ABI: then it is removed).

        A library is loaded only when its SHA-256 matches the one written beside it after its build
        (:func:`flexsat.dynamics.build.verified`: a truncated shared object can load and crash on first
        use, so it is never mapped); once per process and file (:func:`_loaded`)."""
        try:
            st = self.library.stat()
        except OSError:
            return None
        return _loaded(str(self.library), st.st_ino, st.st_mtime_ns, st.st_size)

    def _build(self, compiler: str) -> bool:
        import casadi as ca

        from .build import compile_function

        defines = (f"#define FLEXSAT_ABI {ABI}\n#define NDATA {len(self.data)}\n#define NS {self.ns}\n"
                   f"#define NM {self.n_memory}\n#define NSEQ {self.n_sequence}\n#define NREC {self.n_record}\n")
        return compile_function(ca, self.function(ca), self.library, compiler, defines + _DRIVER)

    def state0(self, reduced: np.ndarray, wheel_speed: np.ndarray | None = None) -> np.ndarray:
        """The plant's whole state at t_0: the reduced model's ``reduced`` (12 + 2 N), each effector's own
        initial states (e.g. a sinusoid's phase) and the wheel speeds (rad/s), as the Python plant's reset.

        Parameters
        ----------
        reduced : ndarray, shape (12 + 2 N,)
        wheel_speed : ndarray, shape (n_w,), optional
        """
        y = np.zeros(self.ns)
        for e in self.effectors:
            y[self.layout.effector(e)] = e.initial_state()
        y[self.layout.reduced] = reduced
        if wheel_speed is not None and self.kind != "linear":
            y[self.layout.wheel_speed] = wheel_speed
        return y

    def run(self, t: np.ndarray, refs, y0: np.ndarray, q0: np.ndarray, progress=None, measure=None) -> dict:
        """The whole run: every instant of ``t`` recorded (the plant's step after the last one discarded).

        Parameters
        ----------
        t : ndarray, shape (steps + 1,)
            The control instants, s.
        refs : tuple of ndarray
            The reference's quaternions (steps + 1, 4), rates and accelerations (steps + 1, 3).
        y0 : ndarray, shape (n_states,)
            The whole state (:meth:`state0`).
        q0 : ndarray, shape (4,)
        progress : callable, optional
            ``progress(done, steps)`` after each chunk.
        measure : callable, optional
            ``measure(k, y, q)``: what the controller is shown at instant k (a Measurement), for a
            stage's ``resolve`` (needed only with a stage that writes ``stop``).

        Returns
        -------
        dict of str to ndarray
            "y" (steps + 1, n_states), "q", "command", "delivered" and each stage's records, time along axis 0.

        Raises
        ------
        RuntimeError
            When the state stops being finite.
        """
        import ctypes

        steps = t.size - 1
        total = steps + 1
        ref = np.ascontiguousarray(np.column_stack(refs), dtype=float)
        seq = np.ascontiguousarray(np.column_stack([s.sequence(t) for s in self.stages]
                                                   + [np.zeros((total, 0))]), dtype=float)
        y, q = np.array(y0, dtype=float), np.array(q0, dtype=float)
        mem = np.concatenate([np.asarray(s.memory0(), dtype=float) for s in self.stages] + [np.zeros(0)])
        # the C loop trusts these sizes: check them once here
        if y.shape != (self.ns,) or q.shape != (4,) or mem.shape != (self.n_memory,):
            raise ValueError(f"state {y.shape}, quaternion {q.shape}, memory {mem.shape}: need ({self.ns},), (4,), "
                             f"({self.n_memory},)")
        if ref.shape != (total, 10) or seq.shape != (total, self.n_sequence):
            raise ValueError(f"reference {ref.shape}, sequence {seq.shape}: need ({total}, 10), "
                             f"({total}, {self.n_sequence}) (each stage's sequence(t) one row per instant)")
        rec = np.empty((total, self.n_record))
        tt = np.ascontiguousarray(t, dtype=float)
        keep = [np.ascontiguousarray(d.ravel(order="F")) for d in self.data]
        scratch = np.zeros(1)
        # the driver's ``const double* const* data``: the arrays' addresses (kept alive by ``keep``) in one array
        addresses = np.array([d.ctypes.data for d in keep] or [scratch.ctypes.data], dtype=np.uintp)
        data = ctypes.c_void_p(addresses.ctypes.data)

        def ptr(a):
            return ctypes.c_void_p((a if a.size else scratch).ctypes.data)

        stopper = [(s, sum(x.n_memory for x in self.stages[:i]), sum(x.n_sequence for x in self.stages[:i]))
                   for i, s in enumerate(self.stages) if "stop" in s.writes]
        done, seconds = 0, 0.0
        if progress is not None:  # the stepping starts (a progress bar, FLEXSAT_PROFILE's stepping phase)
            progress(0, steps)
        while done < total:
            n = min(CHUNK, total - done)
            start = time.perf_counter()
            k = self._lib.flexsat_loop_run(ctypes.c_int(n), data, ptr(y), ptr(q), ptr(mem), ptr(tt[done:]),
                                           ptr(ref[done:]), ptr(seq[done:]) if seq.shape[1] else ptr(scratch),
                                           ptr(rec[done:]))
            seconds += time.perf_counter() - start
            if k < 0:
                raise RuntimeError(f"the compiled closed loop failed near t = {t[done]:g} s")
            block = rec[done: done + k, : self.ns]
            if not np.all(np.isfinite(block)):
                bad = done + int(np.flatnonzero(~np.all(np.isfinite(block), axis=1))[0])
                raise RuntimeError(f"integration failed near t = {t[bad]:g} s: the state is no longer finite")
            done += k
            if k < n:  # a stage stopped at instant `done`: it resolves that instant in Python
                stage, m0, s0 = stopper[0]
                seen = measure(done, y.copy(), q.copy())
                row = seq[done, s0: s0 + stage.n_sequence].copy()
                memory = mem[m0: m0 + stage.n_memory].copy()
                seq[done, s0: s0 + stage.n_sequence] = stage.resolve(done, memory, seen, row)
                continue
            if progress is not None:
                progress(min(done, steps), steps)
        self.seconds_per_interval = seconds / total
        out, i = {}, 0
        for name, size in self.record_sizes.items():
            out[name] = rec[:, i: i + size]
            i += size
        return out
