"""The rules that relate settings of different sections, in one table (:data:`RULES`).

Each rule is a named entry: the section and keys it refuses, and ``why(sections)``, the condition and the
refusal's reason in one (the reason while the rule holds, else None). A rule belongs to the stage that can
check it, the stages in the order a run meets them:

``inactive``
    A key a scenario file gives that cannot take effect (``[estimator] initial_bias_sigma_deg_per_h`` with
    ``type = 'truth'``): refused only when the file gives it, ``has no effect`` (:func:`inactive_rules`:
    each registered effector's ``inactive`` rules join these; the scenario and its dispersions read them).
``scenario``
    The scenario's maneuver against its controller and run length (``scenario_from_dict``).
``options``
    The run's sections against each other (:meth:`flexsat.sim.simulator.RunOptions.check`: the library API
    and the scenario files alike).
``plan``
    The integrator against the model and the planned run (its cost and substeps; ``simulate``).

:func:`check` raises the first refusal of a stage, ``[section] key = value: reason``, a
:class:`~flexsat.common.params.ParameterError` whose ``key`` names the key. A new cross-section rule is one
entry here (and a trigger in tests/test_one_definition_rules.py, which checks every rule has one).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..common.params import ParameterError
from ..hardware.sensors import Sensors
from ..model.reduced import STRAIN_POINTS, TIP_POINTS

__all__ = ["Rule", "RULES", "STAGES", "rules", "inactive_rules", "refusal", "check"]

#: The stages a rule is checked at, in the order a run meets them.
STAGES = ("inactive", "scenario", "options", "plan")
#: The solve_ivp integrators that are explicit (their step bounded by the highest kept mode).
EXPLICIT = ("DOP853", "RK45")
#: The longest computation delay accepted, control intervals.
MAX_DELAY_STEPS = 100
#: Right-hand-side evaluations an explicit integrator spends per control interval, at least
#: (measured: ~84 at rtol 1e-9) and per unit of omega_max dt (its stability bound, h omega <~ 3, x 12 stages).
RHS_PER_INTERVAL, RHS_PER_OMEGA_DT = 84.0, 4.0
#: An explicit integration estimated to take longer than this is refused as stiff, s.
MAX_EXPLICIT_SECONDS = 3600.0

#: The refusal of a key given that cannot take effect.
INACTIVE_TEXT = "[{section}] {key} = {value}: has no effect: {reason} (or remove {key})"


@dataclass(frozen=True)
class Rule:
    """One rule relating settings of different sections.

    Parameters
    ----------
    name : str
        What it says, unique in :data:`RULES` (tests name their trigger by it).
    stage : str
        Where it is checked (:data:`STAGES`).
    section : str
        The section of the refused key, as a file names it.
    keys : tuple of str
        The keys it refuses (an ``inactive`` rule: any of them given; else the first, unless ``key`` picks one).
    why : callable
        ``why(sections) -> str or None``: the refusal's reason while the rule holds, else None. ``sections`` maps
        the stage's section names to their objects (:func:`check`).
    show : callable, optional
        ``show(sections) -> str``: the refused value as the refusal shows it (not for ``inactive``: the file's).
    key : callable, optional
        ``key(sections) -> str``: which of ``keys`` is refused (default the first).
    text : str
        The refusal, formatted with ``section``, ``key``, ``value`` and ``reason``.
    """

    name: str
    stage: str
    section: str
    keys: tuple[str, ...]
    why: Callable[[Mapping[str, Any]], str | None]
    show: Callable[[Mapping[str, Any]], str] | None = None
    key: Callable[[Mapping[str, Any]], str] | None = None
    text: str = "[{section}] {key} = {value}: {reason}"

    def __iter__(self):
        """``section, keys, why``: a rule unpacks as the triples :func:`inactive_rules` gave."""
        return iter((self.section, self.keys, self.why))

    def refused(self, sections: Mapping[str, Any]) -> str:
        """The key this rule refuses in ``sections``."""
        return self.key(sections) if self.key is not None else self.keys[0]

    def message(self, key: str, value: str, reason: str) -> str:
        """The refusal's text for ``key`` shown as ``value``."""
        return self.text.format(section=self.section, key=key, value=value, reason=reason)


# ------------------------------------------------------------------------------------------- inactive
def _kalman_off(s: Mapping[str, Any]) -> str | None:
    p = s["controller"].params
    if getattr(p, "modal_feedback", "kalman") != "kalman":
        return ("the controller's Kalman filter is off ([controller] modal_feedback = 'truth'); set "
                "modal_feedback = 'kalman'")
    return None


#: The controller types whose Kalman filter reads the tip accelerometers and strain gauges.
MODAL_READERS = ("lqr", "mpc")


def _modal_unread(s: Mapping[str, Any]) -> str | None:
    ctrl = s["controller"]
    if ctrl.type not in MODAL_READERS:
        return (f"[controller] type = {ctrl.type!r} reads no tip accelerometer or strain gauge (only the Kalman "
                f"filter of {' and '.join(repr(t) for t in MODAL_READERS)} does); set type = 'lqr' or 'mpc'")
    return _kalman_off(s)


def _on_missing_panel(key: str, points) -> Callable[[Mapping[str, Any]], str | None]:
    """The reason a sensor point list cannot take effect on a single wing: its points on the left panel."""
    left = {name for name, panel, *_ in points if panel == "left"}

    def why(s: Mapping[str, Any]) -> str | None:
        missing = [n for n in getattr(s["sensors"], key) or () if n in left]
        if s["spacecraft"].panels == "right" and missing:
            return (f"{', '.join(missing)} on the left panel, which [spacecraft] panels = 'right' does not fly; "
                    "use the right panel's points")
        return None

    return why


def _integral_unused(s: Mapping[str, Any]) -> str | None:
    p = s["controller"].params
    if getattr(p, "integral", False):
        return None
    if hasattr(p, "integral"):
        return "integral = false has no integral state; set integral = true"
    return f"type = '{s['controller'].type}' has no integral action (its weight is unused)"


def _inactive(name: str, section: str, keys: tuple[str, ...], why) -> Rule:
    return Rule(name, "inactive", section, keys, why, text=INACTIVE_TEXT)


_INACTIVE = (
    _inactive("the bias prior needs an MEKF", "estimator", ("initial_bias_sigma_deg_per_h",),
              lambda s: None if s["estimator"].type == "mekf" else "type = 'truth' runs no filter; set type = 'mekf'"),
    _inactive("the star tracker and gyro need an MEKF", "sensors",
              ("star_tracker_noise_deg", "star_tracker_rate_hz", "star_tracker_delay_s", "gyro_bias_deg_per_h",
               "gyro_arw_deg_per_sqrt_h", "gyro_rrw_deg_per_h_per_sqrt_h", "gyro_scale_factor_ppm",
               "star_tracker_misalignment_deg", "gyro_misalignment_deg"),
              lambda s: None if s["estimator"].type == "mekf" else
              "only an MEKF reads the star tracker and the gyro: [estimator] type = 'truth' would ignore it; set "
              "[estimator] type = 'mekf'"),
    _inactive("the modal sensors need a Kalman filter", "sensors",
              ("tip_accelerometers", "accelerometer_noise", "strain_gauges", "strain_noise"), _modal_unread),
    _inactive("accelerometer noise needs accelerometers", "sensors", ("accelerometer_noise",),
              lambda s: None if s["sensors"].tip_accelerometers else "there are no tip_accelerometers; give them"),
    _inactive("strain noise needs strain gauges", "sensors", ("strain_noise",),
              lambda s: None if s["sensors"].strain_gauges else "there are no strain_gauges; give them"),
    _inactive("tip accelerometers on a flown panel", "sensors", ("tip_accelerometers",),
              _on_missing_panel("tip_accelerometers", TIP_POINTS)),
    _inactive("strain gauges on a flown panel", "sensors", ("strain_gauges",),
              _on_missing_panel("strain_gauges", STRAIN_POINTS)),
    _inactive("the linear method has no integrator", "simulation", ("integrator", "rtol", "atol", "compile"),
              lambda s: "method = 'linear' integrates the linear model exactly, with no integrator"
              if s["simulation"].method == "linear" else None),
    _inactive("exp-rk4 has no tolerances", "simulation", ("rtol", "atol"),
              lambda s: "integrator = 'exp-rk4' has a fixed step (the tolerances are solve_ivp's); set a solve_ivp "
              "integrator (e.g. 'DOP853')" if s["simulation"].integrator == "exp-rk4" else None),
    _inactive("only exp-rk4 is compiled", "simulation", ("compile",),
              lambda s: None if s["simulation"].integrator == "exp-rk4" else "only integrator = 'exp-rk4' is compiled"),
    _inactive("the integral weight needs an integral state", "controller", ("integral_weight",), _integral_unused),
    _inactive("the Kalman filter's keys need it on", "controller",
              ("measure_tip", "attitude_noise", "rate_noise", "tip_noise", "torque_noise", "modal_process_noise"),
              _kalman_off),
    _inactive("tip noise needs a measured tip", "controller", ("tip_noise",),
              lambda s: None if getattr(s["controller"].params, "measure_tip", True) else
              "measure_tip = false measures no tip; set measure_tip = true"),
    _inactive("filter_on needs filters", "controller", ("filter_on",),
              lambda s: None if s["controller"].loop.filters else
              "there are no filters to place; give [controller] filters"),
    _inactive("delay compensation needs a delay", "controller", ("delay_compensation",),
              lambda s: None if s["controller"].loop.delay_steps else
              "delay_steps = 0: there is no delay to compensate"),
)


# ------------------------------------------------------------------------------------------- scenario
_SCENARIO = (
    Rule("an open loop needs a slew or a torque profile", "scenario", "maneuver", ("angle_deg",),
         lambda s: "with an open-loop controller and no [controller] torque_profile: there is no slew to make a "
         "bang-bang for; give a torque_profile or a non-zero angle"
         if s["maneuver"] is not None and s["controller"].type == "open-loop"
         and s["controller"].params.torque_profile is None and s["maneuver"].angle_deg == 0.0 else None,
         show=lambda s: "0", text="[{section}] {key} = {value} {reason}"),
    Rule("a torque profile alone needs t_final", "scenario", "simulation", ("t_final",),
         lambda s: "give the run length (s); with a torque profile and no [maneuver] there is no slew duration to "
         "default it from" if s["maneuver"] is None and s["simulation"].t_final is None else None,
         text="[{section}] {key}: {reason}"),
    Rule("a previewing controller needs an eigenaxis slew", "scenario", "maneuver", ("profile",),
         lambda s: f"with [controller] type = {s['controller'].type!r}: the {s['controller'].type} controller "
         "previews an eigenaxis profile (quintic, bang-coast-bang or step)"
         if s["maneuver"] is not None and not s["maneuver"].eigenaxis and s["controller"].type in ("mpc", "shaped")
         else None,
         show=lambda s: repr(s["maneuver"].profile), text="[{section}] {key} = {value} {reason}"),
)


# -------------------------------------------------------------------------------------------- options
def _wheel_count(s: Mapping[str, Any]) -> int:
    wheels = s["actuators"].wheels
    return wheels.count if wheels is not None else 0


def _wheel_speeds(s: Mapping[str, Any]) -> str | None:
    count = _wheel_count(s)
    try:
        s["initial"].wheel_speed(count)  # the count's one check, named with the sections here
    except ParameterError:
        return f"need {count} values, one per [actuators] wheel" + ("" if count else " (there are none: type = "
                                                                      "'torque')")
    return None


def _transport_queue(s: Mapping[str, Any]) -> str | None:
    act, loop = s["actuators"], s["loop"]
    if not act.transport_delay_s:
        return None
    from ..hardware.actuators import transport_split

    whole, fraction = transport_split(act.transport_delay_s, loop.dt)
    if loop.delay_steps + whole + (fraction > 0.0) <= MAX_DELAY_STEPS:
        return None
    return (f"{whole + fraction:.6g} control intervals at the [controller] rate_hz ({loop.rate_hz:g} Hz), with "
            f"delay_steps = {loop.delay_steps}: the commands in flight are at most {MAX_DELAY_STEPS} intervals")


def _sensors_unread(s: Mapping[str, Any]) -> str | None:
    sensors = s["sensors"]
    modal = sensors.tip_accelerometers or sensors.strain_gauges
    if s["estimator"].type != "mekf" and not modal and sensors != Sensors():
        return ("has no effect: only an MEKF reads the star tracker and the gyro, and there are no tip "
                "accelerometers or strain gauges: [estimator] type = 'truth' would ignore it; set [estimator] type = "
                "'mekf' (or leave [sensors] out)")
    return None


def _first_changed_sensor(s: Mapping[str, Any]) -> str:
    """The first ``[sensors]`` key away from its default (the refusal names it, not the section)."""
    default = Sensors()
    return next(f.name for f in dataclasses.fields(Sensors) if getattr(s["sensors"], f.name) != getattr(default,
                                                                                                        f.name))


def _show_sensor(s: Mapping[str, Any]) -> str:
    value = getattr(s["sensors"], _first_changed_sensor(s))
    return repr(list(value) if isinstance(value, tuple) else value)


def _star_tracker_period(s: Mapping[str, Any]) -> int | str:
    """The star tracker's period, control intervals, or why its rate cannot be one."""
    from ..hardware.sensors import star_tracker_period

    try:
        return star_tracker_period(s["sensors"].star_tracker_rate_hz, s["loop"].rate_hz)
    except ParameterError as exc:
        return exc.reason.replace("the controller rate", "the [controller] rate_hz")


def _star_tracker_rate(s: Mapping[str, Any]) -> str | None:
    if s["estimator"].type != "mekf":
        return None
    steps = _star_tracker_period(s)
    return steps if isinstance(steps, str) else None


def _star_tracker_first(s: Mapping[str, Any]) -> str | None:
    """A first attitude that arrives within the run (when its length is given)."""
    steps, sensors = _star_tracker_period(s), s["sensors"]
    t_final, dt = s["simulation"].t_final, s["loop"].dt
    if s["estimator"].type != "mekf" or isinstance(steps, str) or t_final is None:
        return None
    delay = int(round(sensors.star_tracker_delay_s / dt))
    first = max(steps, -(-delay // steps) * steps) * dt  # the first attitude the filter folds in, s
    if first < t_final:
        return None
    return (f"its first attitude (delay {sensors.star_tracker_delay_s:g} s) arrives at t = {first:g} s, not before "
            f"the run ends (t_final = {t_final:g} s): the MEKF would fly on the gyro alone")


_OPTIONS = (
    Rule("one initial wheel speed per wheel", "options", "initial", ("wheel_speed_rpm",), _wheel_speeds,
         show=lambda s: str(list(s["initial"].wheel_speed_rpm))),
    Rule("initial wheel speeds within the wheels' limit", "options", "initial", ("wheel_speed_rpm",),
         lambda s: f"beyond the [actuators] max_speed_rpm ({s['actuators'].max_speed_rpm:g} rpm)"
         if s["initial"].wheel_speed_rpm is not None
         and max(map(abs, s["initial"].wheel_speed_rpm)) > s["actuators"].max_speed_rpm else None,
         show=lambda s: str(list(s["initial"].wheel_speed_rpm))),
    Rule("reaction wheels need the nonlinear plant", "options", "actuators", ("type",),
         lambda s: "reaction wheels need [simulation] method = 'nonlinear' (the linear model has no wheel states)"
         if s["actuators"].wheels is not None and s["simulation"].method != "nonlinear" else None,
         show=lambda s: repr(s["actuators"].type)),
    Rule("turning arrays need the nonlinear plant", "options", "actuators", ("array_drive_rate_deg_s",),
         lambda s: "turning arrays need [simulation] method = 'nonlinear' (the linear model's coupling is frozen "
         "at one drive angle)" if s["actuators"].array_drive_rate_deg_s and s["simulation"].method != "nonlinear"
         else None,
         show=lambda s: f"{s['actuators'].array_drive_rate_deg_s:g}"),
    Rule("the commands in flight within the delay queue", "options", "actuators", ("transport_delay_s",),
         _transport_queue, show=lambda s: f"{s['actuators'].transport_delay_s:g}"),
    Rule("sensors need a reader", "options", "sensors", tuple(f.name for f in dataclasses.fields(Sensors)),
         _sensors_unread, show=_show_sensor, key=_first_changed_sensor),
    Rule("the star tracker reports every whole number of control intervals", "options", "sensors",
         ("star_tracker_rate_hz",), _star_tracker_rate, show=lambda s: f"{s['sensors'].star_tracker_rate_hz:g}"),
    Rule("the star tracker's first attitude within the run", "options", "sensors", ("star_tracker_rate_hz",),
         _star_tracker_first, show=lambda s: f"{s['sensors'].star_tracker_rate_hz:g}"),
)


# ----------------------------------------------------------------------------------------------- plan
def _stiff_for_exp_rk4(s: Mapping[str, Any]) -> str | None:
    """exp-rk4's bound-free substeps for the model within ``MAX_SUBSTEPS``: a run whose substeps do not follow its
    rate bound (``frequency`` None: the turning arrays); the others' are :func:`_substeps_for_rate`'s."""
    sim, model = s["simulation"], s["model"]
    if sim.method != "nonlinear" or sim.integrator != "exp-rk4" or s.get("frequency") is not None:
        return None
    from ..dynamics.stepper import H_OMEGA, MAX_SUBSTEPS, substeps_for

    if substeps_for(model, s["dt"]) <= MAX_SUBSTEPS:
        return None
    fits = int(np.count_nonzero(model.omega * s["dt"] <= MAX_SUBSTEPS * H_OMEGA))  # omega sorted ascending
    return (f"the model is too stiff for its {MAX_SUBSTEPS} substeps per interval (highest kept mode "
            f"{model.omega.max() / (2 * np.pi):.3g} Hz; {fits} modes would run); use integrator = 'Radau', "
            "method = 'linear' or fewer modes")


def _explicit_refused(s: Mapping[str, Any]) -> tuple[float, float] | None:
    """(cost, s; highest kept mode, Hz) of an explicit integration estimated above ``MAX_EXPLICIT_SECONDS``."""
    sim, cost = s["simulation"], s["cost"]
    if sim.method != "nonlinear" or sim.integrator not in EXPLICIT or cost is None or cost <= MAX_EXPLICIT_SECONDS:
        return None
    return cost, float(s["model"].omega.max(initial=0.0)) / (2 * np.pi)  # a rigid model has none


def _stiff_for_explicit(s: Mapping[str, Any]) -> str | None:
    refused = _explicit_refused(s)
    if refused is None or RHS_PER_OMEGA_DT * 2 * np.pi * refused[1] * s["dt"] <= RHS_PER_INTERVAL:
        return None
    cost, f_max = refused
    return (f"the model is stiff for an explicit integrator (highest kept mode {f_max:.3g} Hz, {f_max * s['dt']:.3g} "
            f"periods per control interval): about {cost / 3600:.3g} h; use integrator = 'Radau', method = 'linear' "
            "or fewer modes")


def _long_for_explicit(s: Mapping[str, Any]) -> str | None:
    refused = _explicit_refused(s)
    if refused is None or RHS_PER_OMEGA_DT * 2 * np.pi * refused[1] * s["dt"] > RHS_PER_INTERVAL:
        return None
    cost, f_max = refused
    kept = f"highest kept mode {f_max:.3g} Hz" if s["model"].n_modes else "a rigid model"
    return (f"the run's {s['steps']} control intervals take about {cost / 3600:.3g} h at {RHS_PER_INTERVAL:g} "
            f"right-hand-side evaluations each ({kept}, not stiff: the run's length sets the cost); use integrator = "
            "'exp-rk4', method = 'linear' or a shorter t_final")


def _substeps_for_rate(s: Mapping[str, Any]) -> str | None:
    """The exp-rk4 run's substeps for its rate bound (the initial rate and modal motion and the reference's rates)
    within ``MAX_SUBSTEPS``."""
    sim, rate = s["simulation"], s["rate"]
    if sim.method != "nonlinear" or sim.integrator != "exp-rk4":
        return None
    from ..dynamics.stepper import MAX_SUBSTEPS, substeps_for

    need = substeps_for(s["model"], s["dt"], rate, s.get("frequency"))
    if need <= MAX_SUBSTEPS:
        return None
    return (f"the run can reach {rate:.3g} rad/s (the initial body rate and modal state and the maneuver's rates), "
            f"which needs {need} substeps per interval, more than its {MAX_SUBSTEPS}; use a smaller initial state "
            "(initial.body_rate, initial.modal, initial.modal_rate), integrator = 'DOP853' or 'Radau', or a higher "
            "rate_hz")


def _substeps_for_forcing(s: Mapping[str, Any]) -> str | None:
    """The exp-rk4 run's substeps for the effectors' own forcing frequency (the wheels' imbalance at their speed
    limit, :func:`flexsat.dynamics.effector.forcing_frequency`) within ``MAX_SUBSTEPS``."""
    sim, forcing = s["simulation"], s.get("forcing", 0.0)
    if sim.method != "nonlinear" or sim.integrator != "exp-rk4" or not forcing:
        return None
    from ..dynamics.stepper import H_FORCING, MAX_SUBSTEPS

    need = math.ceil(forcing * s["dt"] / H_FORCING)
    if need <= MAX_SUBSTEPS:
        return None
    return (f"the wheels' imbalance forces the hub at up to {forcing / (2 * np.pi):.3g} Hz (the wheel speed limit, "
            f"[actuators] max_speed_rpm = {forcing * 30 / np.pi:g}), which needs {need} substeps per interval, more "
            f"than its {MAX_SUBSTEPS}; use a lower max_speed_rpm, a higher rate_hz or integrator = 'DOP853' or "
            "'Radau'")


def _plan(name: str, why) -> Rule:
    return Rule(name, "plan", "simulation", ("integrator",), why, show=lambda s: repr(s["simulation"].integrator),
                text="{key} = {value}: {reason}")


_PLAN = (
    _plan("exp-rk4's substeps for the model", _stiff_for_exp_rk4),
    _plan("an explicit integrator on a stiff model", _stiff_for_explicit),
    _plan("an explicit integrator on a long run", _long_for_explicit),
    _plan("exp-rk4's substeps for the run's rates", _substeps_for_rate),
    _plan("exp-rk4's substeps for the wheels' imbalance", _substeps_for_forcing),
)

#: Every rule relating settings of different sections, by stage (:data:`STAGES`), each stage's in the order
#: checked. The registered effectors' own ``inactive`` rules join the ``inactive`` stage (:func:`rules`).
RULES: tuple[Rule, ...] = (*_INACTIVE, *_SCENARIO, *_OPTIONS, *_PLAN)


def rules(stage: str) -> tuple[Rule, ...]:
    """The rules of ``stage`` in the order checked: for ``inactive``, each registered effector's own
    (``Effector.inactive``, on its section; :func:`flexsat.hardware.effectors.registered`) first.

    Parameters
    ----------
    stage : str
        One of :data:`STAGES`.
    """
    if stage not in STAGES:
        raise ParameterError("stage", stage, f"must be one of {', '.join(STAGES)}")
    own = ()
    if stage == "inactive":
        from ..hardware.effectors import registered

        own = tuple(_inactive(f"{name}: {i}", cls.section, tuple(keys), why)
                    for name, cls in registered().items() for i, (keys, why) in enumerate(cls.inactive))
    return own + tuple(r for r in RULES if r.stage == stage)


def inactive_rules() -> tuple[Rule, ...]:
    """Every rule of keys a file may give that cannot take effect (:func:`rules` of ``inactive``); each unpacks
    as ``section, keys, why``."""
    return rules("inactive")


def refusal(stage: str, sections: Mapping[str, Any]) -> tuple[Rule, ParameterError] | None:
    """The first rule of ``stage`` that holds in ``sections`` and its refusal, or None.

    Parameters
    ----------
    stage : str
        ``scenario``, ``options`` or ``plan`` (an ``inactive`` rule needs the file: the scenario applies them).
    sections : mapping
        ``scenario``: the scenario's sections by name; ``options``: ``simulation``, ``loop``, ``initial``,
        ``actuators``, ``sensors``, ``estimator``, ``disturbances``; ``plan``: ``simulation``, ``model``, ``dt`` (s),
        ``steps``, ``cost`` (the explicit integrator's estimated wall time, s, or None) and ``rate`` (rad/s).
    """
    for rule in rules(stage):
        reason = rule.why(sections)
        if reason:
            key = rule.refused(sections)
            exc = ParameterError(key, None, reason)
            exc.args = (rule.message(key, rule.show(sections) if rule.show is not None else "", reason),)
            return rule, exc
    return None


def check(stage: str, sections: Mapping[str, Any]) -> None:
    """Raise the first refusal of ``stage`` (:func:`refusal`): a ParameterError ``[section] key = value: reason``
    whose ``key`` names the key."""
    found = refusal(stage, sections)
    if found is not None:
        raise found[1]
