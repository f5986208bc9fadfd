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

import numpy as np

__all__ = ["Stage", "SIGNALS", "CHUNK"]

#: Control intervals per compiled call (the mapped chunk); a run is ceil((steps + 1) / CHUNK) calls.
CHUNK = 256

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
    # after delay and actuators
    "plant_input": "6+n_w", "delivered": 3,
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
    key: str = ""
    data: list[np.ndarray] = []

    def memory0(self) -> np.ndarray:
        """The memory at t_0, shape (n_memory,)."""
        return np.zeros(self.n_memory)

    def sequence(self, t: np.ndarray) -> np.ndarray:
        """The per-instant data at the instants ``t`` (s), shape (t.size, n_sequence)."""
        return np.zeros((np.asarray(t).size, self.n_sequence))

    def symbolic(self, ca, signals: dict, memory, seq, data: list) -> tuple[dict, object]:
        """The written signals and the next memory as casadi SX expressions (see the class docstring)."""
        raise NotImplementedError
