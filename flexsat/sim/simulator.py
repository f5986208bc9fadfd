"""The slew simulator: a controller in the loop, zero-order hold at the controller rate.

The loop is the same for every plant (:data:`flexsat.sim.plants.PLANTS`): measure, ask the controller,
saturate, record, step the plant one interval with the input held.

>>> from flexsat import Spacecraft, solve_global_modes, reduced_model, Slew, simulate
>>> from flexsat import ControlLoop, RunOptions, SimulationOptions
>>> from flexsat.controllers.pd import RigidPD
>>> model = reduced_model(solve_global_modes(Spacecraft.table2(), 7, 3), 4)
>>> options = RunOptions(simulation=SimulationOptions(t_final=60.0, method="linear"),
...                      loop=ControlLoop(rate_hz=10.0, torque_limit=1.0))
>>> res = simulate(model, RigidPD(bandwidth=0.3), Slew(angle_deg=10.0, duration=40.0), options)
>>> res.t.shape, res.body_rate.shape
((601,), (601, 3))
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from ..common.params import ParameterError, between, int_range, param, require, validate
from ..common.rotations import error_rotvec, quat_from_rotvec, quat_to_rotvec
from ..dynamics.effector import forcing_frequency
from ..dynamics.layout import StateLayout
from ..hardware.actuators import Actuators
from ..hardware.disturbances import Disturbances
from ..hardware.estimator import Estimator
from ..hardware.sensors import Sensors
from ..hardware.suite import Hardware
from ..model.interface import ControlContext, Controller
from ..model.maneuver import ReferenceSample, Slew
from ..model.reduced import ReducedModel
from .command_filters import FILTER_ON
from .plan import RunPlan, python_reason
from .plants import PLANTS, DrivePlant, InitialState, measurement
from .result import SimulationResult
from .rules import EXPLICIT, MAX_DELAY_STEPS, RHS_PER_INTERVAL, RHS_PER_OMEGA_DT, check

__all__ = ["simulate", "RunOptions", "SimulationOptions", "ControlLoop", "run_length", "sample_times", "plan_run"]

INTEGRATORS = ("exp-rk4", "DOP853", "RK45", "Radau", "LSODA")
#: The fastest controller rate accepted, Hz.
MAX_RATE_HZ = 1000.0
#: The most time-series memory one run may hold, bytes.
MAX_SERIES_BYTES = 2 * 2**30
#: Wall time of one right-hand-side evaluation of an explicit integrator, s (its evaluations per interval and the
#: longest run accepted: :mod:`flexsat.sim.rules`).
RHS_SECONDS = 20e-6


def _triple(value: float | tuple[float, float, float]) -> tuple[float, float, float]:
    return tuple(value) if isinstance(value, tuple) else (float(value),) * 3


@dataclass(frozen=True)
class ControlLoop:
    """The sampled loop: controller rate and actuator saturation (``[controller]`` common keys).

    Parameters
    ----------
    rate_hz : float
        Controller rate, Hz; the command is held between calls.
    torque_limit : float or tuple of float
        Per-axis torque limit, N m (one for all axes, or three); stored as three.
    delay_steps : int
        Computation delay: the command computed at t_k is applied over [t_k+d, t_k+d+1), d
        intervals late (0: at once); the controllers' stability checks include it.
    filters : tuple of FilterSpec
        Structural filters on the controller's torque command, in cascade (:mod:`flexsat.controllers.filters`,
        :mod:`flexsat.sim.command_filters`; an array of tables ``{ type = "notch", frequency_hz, width_hz,
        depth_db }`` / ``{ type = "lowpass", frequency_hz, order, damping }`` in a scenario); empty: none.
    filter_on : str
        Where the filters act (:data:`flexsat.sim.command_filters.FILTER_ON`): "command" (default), the whole
        command T_k = F(T_ff,k + v_k); "feedback", the feedback only, T_k = T_ff,k + F(v_k) (the feed-forward
        bypasses them; refused for a controller without feedback). The loop margins are the same for both.
    """

    rate_hz: float = param(10.0, "Hz", "controller rate (at most 1000 Hz)", between(0.01, MAX_RATE_HZ))
    torque_limit: float | tuple[float, float, float] = param(1.0, "N m", "per-axis torque limit", between(1e-6, 1e3))
    delay_steps: int = param(0, "-", "control intervals between a command and its application",
                             int_range(0, MAX_DELAY_STEPS))
    filters: tuple = ()
    filter_on: str = param("command", "", "where the structural filters act: the whole command T = F(T_ff + v) or "
                           "the feedback only, T = T_ff + F(v)", choices=tuple(FILTER_ON))

    def __post_init__(self) -> None:
        from .command_filters import parse_filters

        validate(self)
        object.__setattr__(self, "torque_limit", _triple(self.torque_limit))
        object.__setattr__(self, "filters", parse_filters(self.filters, self.rate_hz))

    @property
    def dt(self) -> float:
        """Control interval, s."""
        return 1.0 / self.rate_hz


@dataclass(frozen=True)
class SimulationOptions:
    """How to simulate: the ``[simulation]`` section of a scenario.

    Parameters
    ----------
    t_final : float, optional
        Run length, s (default: the maneuver's duration + 60 s, :func:`run_length`).
    method : str
        Plant, a name of :data:`flexsat.sim.plants.PLANTS` ("nonlinear" or "linear").
    integrator : str
        The nonlinear plant's integrator: "exp-rk4" (default; :mod:`flexsat.dynamics.stepper`, the linear
        flow exact and the large-angle remainder by RK4, compiled) or a ``solve_ivp`` method
        ("DOP853", the reference; "RK45", "Radau", "LSODA").
    rtol, atol : float
        ``solve_ivp`` tolerances.
    compile : str
        "auto" (default): the run is the compiled closed loop (:mod:`flexsat.dynamics.loop`; compiled to C on
        the first run of its structure and size of at least
        :data:`~flexsat.dynamics.loop.COMPILE_FROM_STEPS` intervals, with one note on stderr, loaded
        later, shorter runs included) whenever the
        controller and the hardware have compiled stages and the plant is "linear" or exp-rk4; else the
        Python loop, its exp-rk4 stepper compiled when the run repays it. With no C compiler: the Python
        loop (said once). "always": the same, a failed compile an error, the Python loop's stepper
        compiled. "never": the Python loop with casadi's interpreted stepper (the reference).
    """

    t_final: float | None = param(None, "s", "run length (default: maneuver duration + 60 s)",
                                    between(0, 1e9, open_lo=True))
    method: str = param("nonlinear", "", "plant model", choices=PLANTS)
    integrator: str = param("exp-rk4", "", "nonlinear plant's integrator: exp-rk4 (compiled, exponential "
                            "split) or a solve_ivp method (the reference)", choices=INTEGRATORS)
    rtol: float = param(1e-9, "-", "solve_ivp relative tolerance",
                        between(1e-13, 0.1, note="below 100 machine epsilons scipy cannot honour it"))
    atol: float = param(1e-12, "-", "solve_ivp absolute tolerance",
                        between(1e-15, 1, note="below it a state that stays at zero within rounding cannot "
                                               "meet it and the step collapses"))
    compile: str = param("auto", "", "compile the closed loop to C (auto: on the first run of its structure, then "
                         "cached; never: the Python loop, interpreted)", choices=("auto", "always", "never"))

    def __post_init__(self) -> None:
        validate(self)


def run_length(simulation: SimulationOptions, reference: Slew | None) -> float:
    """The run length, s: ``simulation.t_final``, or the reference's duration + 60 s.

    Parameters
    ----------
    simulation : SimulationOptions
    reference : Slew or None

    Raises
    ------
    ParameterError
        Naming ``t_final`` when it is not given and there is no reference to default it from.
    """
    if simulation.t_final is not None:
        return float(simulation.t_final)
    if reference is None:
        raise ParameterError("t_final", None, "give the run length (s): with no reference (maneuver) there is no "
                             "slew duration to default it from")
    return reference.duration + 60.0


def sample_times(options: RunOptions, reference: Slew | None, n_modes: int) -> np.ndarray:
    """The run's control instants, s: k dt for k = 0 .. round(run_length / dt) (:func:`run_length`, dt = 1 /
    rate_hz), shape (steps + 1,); a ValueError naming ``t_final`` when it is shorter than one interval or its
    time series would exceed ``MAX_SERIES_BYTES``.

    Parameters
    ----------
    options : RunOptions
    reference : Slew or None
    n_modes : int
        The kept modes (the series' size).
    """
    t_final = run_length(options.simulation, reference)
    dt = options.loop.dt
    steps = int(round(t_final / dt))
    if steps < 1:
        raise ValueError(f"t_final = {t_final!r}: shorter than one control interval ({dt:g} s)")
    need = series_bytes(n_modes, steps + 1)
    if need > MAX_SERIES_BYTES:  # refused before anything of its size is allocated
        raise ValueError(f"t_final = {t_final:g} s at {1 / dt:g} Hz is {steps + 1:.3g} samples, "
                         f"{need / 2**30:.3g} GiB of time series; a run holds at most "
                         f"{MAX_SERIES_BYTES / 2**30:g} GiB: shorten it or lower rate_hz")
    return np.arange(steps + 1) * dt


@dataclass(frozen=True)
class RunOptions:
    """How one run is built, besides the model, the controller and the reference: the scenario's sections.

    The same section objects a scenario file makes (:mod:`flexsat.app.scenario`): ``[simulation]``,
    ``[controller]``'s loop keys, ``[initial]``, ``[actuators]``, ``[sensors]``, ``[estimator]`` and
    ``[disturbances]``, each defaulted. Construction checks each section's type and then what the
    sections say against each other, once for the Python API and the scenario files alike
    (:meth:`check`).

    Parameters
    ----------
    simulation : SimulationOptions
        Run length, plant, integrator.
    loop : ControlLoop
        Controller rate, torque limit, computation delay.
    initial : InitialState
        Attitude, rates, modal state and wheel speeds at t = 0.
    actuators : Actuators
        Ideal torque or reaction wheels (nonlinear plant only), array drive.
    sensors : Sensors
        Star tracker and gyro (read by an MEKF), tip accelerometers and strain gauges.
    estimator : Estimator
        "truth" or "mekf": what the controller's attitude and body rate come from.
    disturbances : Disturbances
        External torques on the hub, unseen by the controller.
    effector_settings : tuple of (str, object)
        The own ``Settings`` of registered effectors (name, settings; :mod:`flexsat.hardware.effectors`).

    >>> RunOptions(loop=ControlLoop(rate_hz=2.0), estimator=Estimator(type="mekf"),
    ...            sensors=Sensors(star_tracker_rate_hz=4.0))
    Traceback (most recent call last):
    ...
    flexsat.common.params.ParameterError: [sensors] star_tracker_rate_hz = 4: must be <= the [controller] rate_hz (2 Hz)
    """

    simulation: SimulationOptions = dataclasses.field(default_factory=SimulationOptions)
    loop: ControlLoop = dataclasses.field(default_factory=ControlLoop)
    initial: InitialState = dataclasses.field(default_factory=InitialState)
    actuators: Actuators = dataclasses.field(default_factory=Actuators)
    sensors: Sensors = dataclasses.field(default_factory=Sensors)
    estimator: Estimator = dataclasses.field(default_factory=Estimator)
    disturbances: Disturbances = dataclasses.field(default_factory=Disturbances)
    effector_settings: tuple = ()

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            require(f.name, getattr(self, f.name), _SECTIONS[f.name])
        self.check()

    def check(self) -> None:
        """What the sections say against each other: the ``options`` rules of :mod:`flexsat.sim.rules`.

        Raises
        ------
        ParameterError
            ``[section] key = value: reason``, naming the first combination that cannot run.
        """
        check("options", {f.name: getattr(self, f.name) for f in dataclasses.fields(self)})


_SECTIONS = {"simulation": SimulationOptions, "loop": ControlLoop, "initial": InitialState, "actuators": Actuators,
             "sensors": Sensors, "estimator": Estimator, "disturbances": Disturbances, "effector_settings": tuple}


def _check_types(model, controller, reference, options, design_model, progress) -> None:
    """``simulate``'s arguments by type, at the boundary (a ParameterError naming the argument)."""
    require("model", model, ReducedModel)
    if not (callable(controller) and callable(getattr(controller, "reset", None))):
        raise ParameterError("controller", controller, "must be a controller: reset(context) and "
                             "__call__(t, measurement, reference) (see flexsat.model.interface.Controller)")
    require("reference", reference, Slew, optional=True)
    require("options", options, RunOptions, optional=True)
    require("design_model", design_model, ReducedModel, optional=True)
    if progress is not None and not callable(progress):
        raise ParameterError("progress", progress, "must be a callable progress(done, total) or None")


def simulate(
    model: ReducedModel,
    controller: Controller,
    reference: Slew | None = None,
    options: RunOptions | None = None,
    *,
    design_model: ReducedModel | None = None,
    progress: Callable[[int, int], None] | None = None,
    plan: RunPlan | None = None,
) -> SimulationResult:
    """Run a closed-loop (or open-loop) slew.

    Parameters
    ----------
    model : ReducedModel
        The plant's reduced model (and what the controller designs on).
    controller : Controller
        Called once per interval, see :mod:`flexsat.model.interface`.
    reference : Slew or None
        The maneuver passed to the controller; the metrics use its final attitude. None: hold the
        initial attitude as the reference and report no pointing metrics (an open-loop profile; then
        ``options.simulation.t_final`` must be given).
    options : RunOptions, optional
        The run's sections (the scenario's ``[simulation]``, ``[controller]`` loop keys, ``[initial]``,
        ``[actuators]``, ``[sensors]``, ``[estimator]``, ``[disturbances]``); default: every section at
        its default. The run length is ``options.simulation.t_final``, or the reference's duration + 60 s.
    design_model : ReducedModel, optional
        The model the controller designs on, when it is not the plant's (parameter error,
        truncation spillover). The controller then sees the plant's first N_design modal
        coordinates (zero beyond the plant's) as its own.
    progress : callable, optional
        ``progress(done, total)`` after each interval.
    plan : RunPlan, optional
        The run planned already (:func:`plan_run` of the same model, reference, options and design
        model: ``run_scenario`` plans once for its pre-flight checks and the run); default: planned here.

    Returns
    -------
    SimulationResult
        Its ``loop`` says which loop ran, ``loop_reason`` why the Python loop did (empty on the compiled loop).
    """
    _check_types(model, controller, reference, options, design_model, progress)
    if plan is not None and (plan.model is not model or plan.maneuver is not reference
                             or plan.design is not (design_model if design_model is not None else model)):
        raise ParameterError("plan", plan, "was planned for another model, design model or reference "
                             "(flexsat.sim.simulator.plan_run of this run's arguments)")
    options = options if options is not None else plan.options if plan is not None else RunOptions()
    if options.simulation.t_final is None:  # the star tracker's first fix is checked against the run's length
        t_final = run_length(options.simulation, reference)
        options = dataclasses.replace(options, simulation=dataclasses.replace(options.simulation, t_final=t_final))
    initial = options.initial
    initial.state(model.n_modes)  # the modal state against the kept modes, before any design
    hw = Hardware.build(model, options.simulation, options.loop, options.actuators, options.sensors,
                        options.estimator, options.disturbances, dict(options.effector_settings))
    if plan is None:
        plan = plan_run(model, reference, options, design_model)
    opts, loop, sensors = plan.options.simulation, plan.options.loop, plan.options.sensors
    dt, t, refs = loop.dt, plan.t, plan.refs
    # the integrator against the model and the run (flexsat.sim.rules); turning arrays take the bound-free substeps
    check("plan", {"simulation": opts, "model": model, "dt": dt, "steps": plan.steps, "cost": plan.explicit_cost,
                   "rate": plan.rate, "frequency": None if hw.drive_rate else plan.frequency,
                   "forcing": forcing_frequency(hw.effectors)})
    limit = np.array(loop.torque_limit)
    design = plan.design
    controller.reset(ControlContext(model=design, dt=dt, torque_limit=limit, maneuver=plan.reference,
                                    delay_steps=loop.delay_steps, filters=loop.filters,
                                    filter_on=loop.filter_on, accelerometers=sensors.accelerometer_points,
                                    accelerometer_noise=sensors.accelerometer_noise,
                                    strain_gauges=sensors.strain_points, strain_noise=sensors.strain_noise))
    if loop.filters and getattr(controller, "command_filter", None) is None:
        raise ParameterError("filters", [f.to_dict() for f in loop.filters],
                             f"controller {getattr(controller, 'name', type(controller).__name__)!r} does not apply "
                             "structural filters (flexsat.controllers.base.Controller's reset_filter and filtered do)")
    view = controller_view(controller, design, model, plan)
    rec, reason = _compiled_run(plan, controller, hw, limit, progress, view)
    if rec is None:
        rec = _python_run(model, controller, opts, hw, t, refs, limit, initial, view, progress, plan.rate,
                          plan.frequency)
    if rec.momentum is None:  # the compiled loop records them itself
        hw.system(model, rec)
    return dataclasses.replace(rec.result(t, refs[0], reference, limit, opts.method, model.mode_labels),
                               loop="python" if reason else "compiled", loop_reason=reason or "")


def plan_run(model: ReducedModel, reference: Slew | None, options, design_model: ReducedModel | None = None
             ) -> RunPlan:
    """Plan a run: the run length resolved, the sample times and the reference on them and on the check grid, the
    mode matching, the explicit cost and the rate bound, each computed here once. Raises what
    :func:`flexsat.sim.simulator.sample_times` raises (a ``t_final`` that cannot run).

    Parameters
    ----------
    model : ReducedModel
        The truth.
    reference : Slew or None
    options : RunOptions
    design_model : ReducedModel, optional
        The controller's model, when not the truth.
    """
    t_final = run_length(options.simulation, reference)
    if options.simulation.t_final is None:  # the star tracker's first fix is checked against the run's length
        options = dataclasses.replace(options, simulation=dataclasses.replace(options.simulation, t_final=t_final))
    t = sample_times(options, reference, model.n_modes)
    followed = reference if reference is not None else Slew(angle_deg=0.0, duration=t_final)
    refs = followed.references(t)
    check_t = followed.check_times()
    check_refs = followed.references(check_t)
    design = design_model if design_model is not None else model
    opts = options.simulation
    cost = explicit_seconds(model, options.loop.dt, t.size - 1) \
        if opts.method == "nonlinear" and opts.integrator in EXPLICIT else None
    return RunPlan(model=model, design=design, maneuver=reference, reference=followed, options=options, t=t,
                   refs=refs, check_t=check_t, check_refs=check_refs, explicit_cost=cost,
                   rate=_rate_bound(model, options.initial, check_refs, refs), python_reason=python_reason(opts),
                   frequency=_remainder_frequency(model, options.initial))


def _rate_bound(model, initial, check_refs, refs) -> float:
    """The body rate the run can reach (:func:`flexsat.dynamics.stepper.rate_bound`, the exp-rk4 step's
    substeps) from the initial rate and modal motion and the reference's rates over the run and over its
    whole maneuver: the same for a run cut short as for the whole one, so runs of any length share one
    compiled library."""
    from ..dynamics.stepper import modal_rate, rate_bound

    whole = check_refs[1]  # the reference over its check grid (flexsat.sim.plan.RunPlan.check_refs)
    x, lay = initial.state(model.n_modes), StateLayout(model.n_modes)
    return rate_bound(initial.body_rate, np.vstack([refs[1], whole]),
                      modal_rate(model, x[lay.modal], x[lay.modal_rate]))


def _remainder_frequency(model, initial) -> float:
    """The frequency the exp-rk4 step's remainder carries from the initial modal state, rad/s
    (:func:`flexsat.dynamics.stepper.remainder_frequency`)."""
    from ..dynamics.stepper import remainder_frequency

    x, lay = initial.state(model.n_modes), StateLayout(model.n_modes)
    return remainder_frequency(model, x[lay.modal], x[lay.modal_rate])


def _python_run(model, controller, opts, hw, t, refs, limit, initial, seen, progress, rate=None, frequency=None):
    """The loop in Python: measure, estimate, command, delay, saturate, actuate, disturb, step (the queue holds
    the computation delay and the transport delay's whole intervals, the plant its fraction)."""
    steps, dt = t.size - 1, float(t[1] - t[0])
    ref_q, ref_rate, ref_acc = refs
    if hw.drive_rate:
        plant = DrivePlant(model, dt, hw.drive_rate, integrator=opts.integrator, rtol=opts.rtol, atol=opts.atol,
                           fraction=hw.fraction, effectors=hw.effectors, expected_steps=steps, compile=opts.compile)
        hw.drive, hw.rigid_mass = plant.arrays, model.mass[:6, :6].copy()  # the recorded torques' inertia
    else:  # a plant is the model and its effectors (the wheels, the disturbances)
        cls = PLANTS[opts.method]
        effectors = {"effectors": hw.effectors}
        if opts.method == "nonlinear":  # the rates the run reaches choose the stepper's substeps
            effectors["rate"], effectors["frequency"] = rate, frequency
        plant = cls(model, dt, integrator=opts.integrator, rtol=opts.rtol, atol=opts.atol, expected_steps=steps,
                    compile=opts.compile, fraction=hw.fraction, **effectors)
    plant.reset(initial)
    rec = _Recorder(steps + 1, model.n_modes, hw)
    u = np.zeros(6)
    queue = [(np.zeros(3), None) for _ in range(hw.delay)]
    name = getattr(controller, "name", type(controller).__name__)
    for k in range(steps + 1):
        meas = plant.measure(float(t[k]))
        view = hw.observe(k, meas, dt)
        out = controller(float(t[k]), seen(view) if seen else view, ReferenceSample(ref_q[k], ref_rate[k], ref_acc[k]))
        command = np.asarray(out.torque, dtype=float)
        if command.shape != (3,) or not np.all(np.isfinite(command)):
            raise ValueError(f"controller {name!r} returned torque {out.torque!r}: need three finite values (N m)")
        wheel = getattr(out, "wheel_torque", None)
        if wheel is not None and hw.wheels is None:
            raise ValueError(f"controller {name!r} returned wheel_torque: the run has no reaction wheels "
                             "([actuators] type = 'reaction_wheels')")
        queue.append((np.clip(command, -limit, limit), wheel))
        applied, applied_wheel = queue.pop(0)
        # recorded (the plant evaluates its own), with the current drive angles
        external = hw.torque_at(float(t[k]), meas.quaternion, meas, plant.carried_states())
        rec.store(k, meas, command, out.info)
        rec.store_hardware(k, plant, hw, external)
        rec.store_estimate(k, controller)
        u[:3] = applied
        u[3:] = out.force
        if "drive_torque" in rec.extra:  # at t_k, under the torque held over [t_k, t_k+1)
            if hw.wheels is not None:  # that interval's motor torques (the step distributes them alike)
                plant.delivers(applied) if applied_wheel is None else plant.delivers(applied, applied_wheel)
            rec.extra["drive_torque"][k] = plant.drive_torque(u, external)
        if k == steps:  # no step: what the actuators would make of the last command
            rec.store_actuation(k, plant.delivers(applied) if applied_wheel is None else
                                plant.delivers(applied, applied_wheel), plant)
            break
        if applied_wheel is None:
            plant.step(u)  # distributes the command once (plant.delivered, plant.motor)
        else:
            plant.step(u, None, applied_wheel)
        rec.store_actuation(k, plant.delivered, plant)
        if progress is not None:
            progress(k + 1, steps)
    return rec


def _hardware_stages(hw, opts, dt, limit, motor_commands=False):
    """The compiled stages of the run's sensors/estimator (before the controller) and of its delay and
    actuators (after it) (:func:`flexsat.hardware.stages.hardware_stages`), or the reason some part of the
    hardware has none (then the Python loop runs)."""
    from ..hardware.stages import hardware_stages, no_stage_reason

    if opts.method == "linear" and hw.wheels is not None:
        return "the linear plant has no wheel states"
    varying = [e.name for e in hw.effectors if e.time_varying and not e.input_names()]
    if opts.method == "linear" and varying:  # the Python linear plant integrates them (LinearPlant)
        return f"the compiled linear plant has no time-varying effector ({', '.join(varying)})"
    return no_stage_reason(hw, motor_commands) or hardware_stages(hw, dt, limit, motor_commands)


def _compiled_run(plan, controller, hw, limit, progress, seen):
    """The run on the compiled closed loop (:class:`flexsat.dynamics.loop.CompiledLoop`) and None, or None and the
    reason it cannot run there: ``compile = "never"``, a ``solve_ivp`` integrator (``plan.python_reason``), a
    controller without a compiled stage (``compiled_stage``, or one that declines it: its ``python_loop_reason``),
    hardware without one, casadi missing, or no C compiler (said once)."""
    if plan.python_reason:
        return None, plan.python_reason
    model, t, refs, initial = plan.model, plan.t, plan.refs, plan.options.initial
    opts = plan.options.simulation
    name = getattr(controller, "name", type(controller).__name__)
    declare = getattr(controller, "compiled_stage", None)
    if declare is None:
        return None, f"controller {name!r} has no compiled stage (compiled_stage)"
    from ..dynamics.loop import CompiledLoop, LoopContext
    modal_map = None
    if getattr(controller, "reads_modal_state", False) and plan.match is not None:
        modal_map = None if plan.match.identity else plan.match.map
    stage = declare(LoopContext(model, float(t[1] - t[0]), modal_map))
    if stage is None:
        why = getattr(controller, "python_loop_reason", None)
        return None, (why() if callable(why) else None) or f"controller {name!r} declined a compiled stage"
    hardware = _hardware_stages(hw, opts, float(t[1] - t[0]), limit, "wheel_command" in stage.writes)
    if isinstance(hardware, str):
        return None, hardware
    stages = [*hardware[0], stage, *hardware[1]]
    from ..dynamics.loop import COMPILE_FROM_STEPS

    mode = "cached" if opts.compile == "auto" and t.size - 1 < COMPILE_FROM_STEPS else opts.compile
    effectors, rate, frequency, arrays = hw.effectors, plan.rate, plan.frequency, None
    if hw.drive_rate:  # the turning arrays after the run's effectors, the substeps as the Python loop's plant's
        from ..dynamics.drive import TurningArrays
        from .plants import TURNING_SUBSTEPS_RATE

        arrays = TurningArrays.from_model(model, hw.drive_rate)
        hw.drive, hw.rigid_mass = arrays, model.mass[:6, :6].copy()  # the recorded torques' inertia
        effectors, rate, frequency = [*hw.effectors, arrays], TURNING_SUBSTEPS_RATE, None
    try:
        loop = CompiledLoop(model, opts.method, float(t[1] - t[0]), stages, effectors=effectors,
                            compile=mode, label=getattr(stage, "label", ""),
                            rate=rate, fraction=hw.fraction, frequency=frequency)
    except ImportError:  # casadi is not importable: the Python loop needs no compiler
        return None, "casadi is not importable"
    if not loop.compiled:
        return None, loop.reason
    n = model.n_modes
    lay = StateLayout(n)
    y0 = initial.state(n)
    if opts.method == "linear":
        y0[lay.attitude] = np.deg2rad(initial.attitude_deg)
        q0 = np.array([0.0, 0.0, 0.0, 1.0])
    else:
        q0 = initial.quaternion
    y0 = loop.state0(y0, initial.wheel_speed(hw.wheels.count) if hw.wheels is not None else None)

    def measure(k, y, q):  # what the controller is shown at instant k (a stage's resolve)
        if opts.method == "linear":
            q = quat_from_rotvec(y[lay.attitude])
        meas = measurement(y, q, float(t[k]), n, model.tip_matrix)
        return seen(meas) if seen else meas

    out = loop.run(t, refs, y0, q0, progress, measure)
    ys = out["y"]
    rec = _Recorder(t.size, n, hw)
    rec.quat, rec.pos, rec.vel = out["q"].copy(), ys[:, lay.position].copy(), ys[:, lay.velocity].copy()
    rec.body_rate, rec.modal = ys[:, lay.body_rate].copy(), ys[:, lay.modal].copy()
    rec.modal_rate = ys[:, lay.modal_rate].copy()
    rec.tips = rec.modal @ model.tip_matrix.T
    rec.command, rec.torque = out["command"].copy(), out["delivered"].copy()
    if "momentum" in out and not hw.drive_rate:  # else Hardware.system computes them after the run
        rec.momentum, rec.energy = out["momentum"].copy(), out["energy"][:, 0].copy()
    wheel = getattr(loop.layout, "wheel_speed", None)
    if "wheel_speed" in rec.extra and wheel is not None:
        rec.extra["wheel_speed"] = ys[:, wheel].copy()
    for s in stages:
        for name in s.records:
            rec.extra[name] = out[name].copy()
        compiled = {name: out[name][:, 0].copy() for name in s.info}
        rec.info.update(compiled)
        if hasattr(s, "info_series"):
            rec.info.update(s.info_series(t.size, loop.seconds_per_interval, compiled))
    turned = None if arrays is None else ys[:, loop.layout.effector(arrays)]
    if arrays is not None:  # the angles, and the motors' torques at t_k under the input held over [t_k, t_k+1)
        from ..dynamics.equations import evaluate

        eq, torque = loop._eq, arrays.torque_function(loop._eq)
        rec.extra["drive_angle"] = arrays.angles(turned)
        rec.extra["drive_torque"] = np.array([evaluate(torque, yk, uk, float(tk), qk, *eq.data)[0].ravel()
                                              for yk, uk, tk, qk in zip(ys, out["plant_input"], t, out["q"],
                                                                        strict=True)])
    if "disturbance_torque" in rec.extra:
        motion = [SimpleNamespace(velocity=v, body_rate=w, modal=m, modal_rate=r) for v, w, m, r in
                  zip(rec.vel, rec.body_rate, rec.modal, rec.modal_rate, strict=True)]
        states = [None] * t.size if arrays is None else [{arrays: x} for x in turned]
        rec.extra["disturbance_torque"][:] = [hw.torque_at(float(tk), qk, mk, sk)
                                              for tk, qk, mk, sk in zip(t, rec.quat, motion, states, strict=True)]
    return rec, None


def controller_view(controller, design: ReducedModel, model: ReducedModel, plan=None):
    """What the controller's measurement shows of the flexible states: None when it may see the
    plant's own (the controller reads none, or its modes are the plant's, in order); else a map of
    measurements to the controller's view.

    A controller declaring ``reads_modal_state`` (full-state feedback on the truth) gets the truth
    model's modal coordinates matched to its design model's modes by shape
    (:func:`flexsat.model.reduced.match_modes`, signs aligned); a design mode without a match (MAC < 0.5)
    is refused with a ``ValueError``. Any other controller gets NaN modal coordinates: a flight
    computer measures none.

    Parameters
    ----------
    controller : Controller
    design, model : ReducedModel
        The controller's model and the plant's.
    plan : RunPlan, optional
        The run's plan (:mod:`flexsat.sim.plan`): its mode matching, made once per run.
    """
    from ..model.reduced import match_modes

    if getattr(controller, "reads_modal_state", False):
        if design is model:
            return None
        match = plan.match if plan is not None else match_modes(design, model)
        missing = [lab for lab, i in zip(match.labels, match.index, strict=True) if i < 0]
        if missing:
            raise ValueError(f"modal_feedback = 'truth': design mode(s) {', '.join(missing)} match no mode of the "
                             "truth model by shape (MAC < 0.5); use modal_feedback = 'kalman'")
        if match.identity:
            return None
        mapping = match.map

        def mapped(meas):
            return dataclasses.replace(meas, modal=mapping @ meas.modal, modal_rate=mapping @ meas.modal_rate)

        return mapped
    hidden = np.full(design.n_modes, np.nan)

    def blind(meas):
        return dataclasses.replace(meas, modal=hidden, modal_rate=hidden)

    return blind


def series_bytes(n_modes: int, samples: int) -> int:
    """Memory the time series of a run take (the recorder and the result's derived arrays), bytes.

    Parameters
    ----------
    n_modes : int
    samples : int
    """
    return 8 * samples * (48 + 2 * n_modes)


def explicit_seconds(model: ReducedModel, dt: float, steps: int) -> float:
    """Estimated wall time of an explicit integrator on the nonlinear plant, s: its step is bounded
    by the highest kept frequency (h omega_max <~ 3), so a stiff model costs ~omega_max dt evaluations.

    Parameters
    ----------
    model : ReducedModel
    dt : float
        Control interval, s.
    steps : int
        Control intervals.
    """
    omega_max = float(model.omega.max()) if model.n_modes else 0.0
    return steps * max(RHS_PER_INTERVAL, RHS_PER_OMEGA_DT * omega_max * dt) * RHS_SECONDS


class _Recorder:
    """Preallocated time series, filled once per control instant."""

    def __init__(self, n_samples: int, n_modes: int, hw=None) -> None:
        self.n = n_samples
        self.quat = np.zeros((n_samples, 4))
        self.body_rate, self.pos, self.vel = (np.zeros((n_samples, 3)) for _ in range(3))
        self.torque, self.command = np.zeros((n_samples, 3)), np.zeros((n_samples, 3))
        self.modal, self.modal_rate = np.zeros((n_samples, n_modes)), np.zeros((n_samples, n_modes))
        self.tips = np.zeros((n_samples, 6))
        self.info: dict[str, np.ndarray] = {}
        self.extra: dict[str, np.ndarray] = {}
        self.momentum, self.energy = None, None
        self.wheel_limit = None
        if hw is not None:
            if hw.disturbed:
                self.extra["disturbance_torque"] = np.zeros((n_samples, 3))
            if hw.wheels is not None:
                self.wheel_limit = hw.wheels.max_speed
                for key in ("wheel_speed", "wheel_torque"):
                    self.extra[key] = np.zeros((n_samples, hw.wheels.count))
            if hw.drive_rate:
                for key in ("drive_angle", "drive_torque"):
                    self.extra[key] = np.zeros((n_samples, 1 if hw.drive is None else hw.drive.n_panels))
            if hw.mekf is not None:
                self.extra["attitude_estimate"] = np.zeros((n_samples, 4))
                for key in ("gyro_bias", "gyro_bias_estimate"):
                    self.extra[key] = np.zeros((n_samples, 3))
                self.extra["estimate_sigma"] = np.zeros((n_samples, 6))

    def store(self, k, meas, command, info) -> None:
        self.quat[k] = meas.quaternion
        self.body_rate[k] = meas.body_rate
        self.pos[k] = meas.position
        self.vel[k] = meas.velocity
        self.command[k] = command
        self.modal[k] = meas.modal
        self.modal_rate[k] = meas.modal_rate
        self.tips[k] = meas.tip
        for key, value in info.items():
            if key not in self.info:
                self.info[key] = np.full(self.n, np.nan)
            self.info[key][k] = value

    def store_hardware(self, k, plant, hw, external) -> None:
        x = self.extra
        if "disturbance_torque" in x:
            x["disturbance_torque"][k] = external
        if "wheel_speed" in x:
            x["wheel_speed"][k] = plant.speed
        if "drive_angle" in x:
            x["drive_angle"][k] = plant.drive_angle
        if "attitude_estimate" in x:
            x["attitude_estimate"][k] = hw.mekf.quaternion
            x["gyro_bias"][k], x["gyro_bias_estimate"][k] = hw.true_bias, hw.mekf.bias
            x["estimate_sigma"][k] = hw.mekf.sigma

    def store_estimate(self, k, controller) -> None:
        """The controller's own attitude-error estimate at t_k (its Kalman filter's, ``attitude_estimate()``), when it
        has one: ``controller_attitude_estimate``."""
        estimate = getattr(controller, "attitude_estimate", None)
        value = estimate() if callable(estimate) else None
        if value is None:
            return
        if "controller_attitude_estimate" not in self.extra:
            self.extra["controller_attitude_estimate"] = np.zeros((self.n, 3))
        self.extra["controller_attitude_estimate"][k] = value

    def store_actuation(self, k, delivered, plant) -> None:
        """The hub torque the actuators delivered over [t_k, t_k+1) (and the wheels' motor torques)."""
        self.torque[k] = delivered
        if "wheel_torque" in self.extra:
            self.extra["wheel_torque"][k] = plant.motor

    def result(self, t, ref_q, maneuver: Slew | None, limit, method, labels) -> SimulationResult:
        target = maneuver.final_rotvec if maneuver is not None else None
        return SimulationResult(
            t=t, attitude=quat_to_rotvec(self.quat), quaternion=self.quat, reference=quat_to_rotvec(ref_q),
            attitude_error=error_rotvec(ref_q, self.quat), body_rate=self.body_rate, position=self.pos,
            velocity=self.vel, torque=self.torque, torque_command=self.command, modal=self.modal,
            modal_rate=self.modal_rate, tip_points=self.tips, info=self.info, target=target,
            maneuver_end=maneuver.duration if maneuver is not None else 0.0, torque_limit=limit, method=method,
            mode_labels=labels, angular_momentum_inertial=self.momentum, energy=self.energy,
            wheel_speed_limit=self.wheel_limit, **self.extra,
        )
