"""Design criteria (issue #35): the verdicts an engineer signs a loop on, computed in one place from the margins
(:func:`flexsat.controllers.margins.design_and_truth_margins`) and the modal robustness
(:func:`flexsat.app.modal_robustness.modal_robustness`) of the loop on its design model and on the truth.

Each criterion has a value, a bound and ``passed``:

- ``gain_margin_db`` (per axis): the smallest gain change in either direction, increase or reduction, that puts
  the axis loop on -1 (dB): ``min(gain_margin_db, gain_reduction_margin_db)`` of the axis, over every -180 deg
  phase crossing; none (infinite) when the loop never crosses the negative real axis. Passed when >= the bound.
- ``phase_margin_deg`` (per axis): the smallest |phase margin| over every 0 dB crossing
  (``gain_crossings_hz``), a lag or a lead; infinite when |l| never crosses 1. Passed when >= the bound.
- ``delay_margin_intervals`` (per axis and ``all``, a common delay on every input): the delay margin in control
  intervals, ``delay_margin_s / dt``. Passed when >= the bound.
- ``frequency_scale`` (per kept mode, and ``all_modes`` for every modal frequency scaled together): the stable
  interval of frequency scale ``stable_scale``; passed when it contains the bound interval.
- ``damping_scale``: the stable interval of all damping ratios scaled together; passed when it contains the bound.

A loop that is unstable on a model fails every criterion there (value None). A robustness search skipped
(``[output] modal_robustness``: "auto" on a large loop, "none") leaves ``frequency_scale`` and ``damping_scale``
not evaluated: ``passed`` None, ``verdict`` "not evaluated" (never a pass), and the whole ``passed`` None unless
another criterion fails; a ``warning:`` for each such criterion the scenario names. The truth's robustness is the
loop as flown scaled; the design's, the controller on its own design model scaled (the same numbers when the
controller designs on the truth).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from flexsat.common.params import ParameterError, as_dict, param, unknown_key, validate

__all__ = ["DesignCriteria", "parse_criteria", "criteria_verdicts", "criteria_warnings", "CRITERIA",
           "ROBUSTNESS_CRITERIA"]


def _interval(value: Any) -> str | None:
    lo, hi = value
    return None if lo <= 1.0 <= hi else "must be [lo, hi] with lo <= 1 <= hi"


def _bounds(lo: float, hi: float):
    def check(value: Any) -> str | None:
        values = value if isinstance(value, tuple) else (value,)
        for v in values:
            if not lo <= v <= hi:
                return f"must be in [{lo:g}, {hi:g}]"
        return _interval(value) if isinstance(value, tuple) else None
    return check


@dataclass(frozen=True)
class DesignCriteria:
    """``[controller] criteria``: the bounds a designed loop must meet on its design model and on the truth
    (module docstring); ``criteria = { gain_margin_db = 6, phase_margin_deg = 30, delay_margin_intervals = 2,
    frequency_scale = [0.9, 1.1], damping_scale = [0.5, 2] }``, any subset."""

    gain_margin_db: float = param(6.0, "dB", "least gain margin, either direction, every axis", _bounds(0, 60))
    phase_margin_deg: float = param(30.0, "deg", "least phase margin over every 0 dB crossing, every axis",
                                    _bounds(0, 90))
    delay_margin_intervals: float = param(2.0, "-", "least delay margin, control intervals, every axis and all "
                                          "together", _bounds(0, 100))
    frequency_scale: tuple[float, float] = param((0.9, 1.1), "-", "modal frequency scale [lo, hi] over which each "
                                                 "mode and all together must stay stable", _bounds(0.5, 2.0))
    damping_scale: tuple[float, float] = param((0.5, 2.0), "-", "modal damping scale [lo, hi] over which the loop "
                                               "must stay stable", _bounds(0.5, 2.0))

    def __post_init__(self) -> None:
        validate(self)

    def to_dict(self) -> dict[str, Any]:
        """The criteria as a TOML-like table."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in as_dict(self).items()}


#: The criteria's names, the keys of ``[controller] criteria``.
CRITERIA = ("gain_margin_db", "phase_margin_deg", "delay_margin_intervals", "frequency_scale", "damping_scale")
#: The criteria judged on the modal robustness (the rest, and ``closed_loop_stable``, on the margins alone): a
#: search may judge the margins first and compute the robustness only for a loop that passes them.
ROBUSTNESS_CRITERIA = ("frequency_scale", "damping_scale")


def parse_criteria(value: Any, key: str = "criteria") -> DesignCriteria:
    """``[controller] criteria`` as :class:`DesignCriteria`: a table of any of :data:`CRITERIA`, each refused
    naming ``criteria.key`` (an unknown key, a value out of range, an interval not containing 1).

    Parameters
    ----------
    value : mapping, DesignCriteria or None (the defaults)
    key : str
        The name refusals use.
    """
    if value is None:
        return DesignCriteria()
    if isinstance(value, DesignCriteria):
        return value
    if not hasattr(value, "items"):
        raise ParameterError(key, value, "must be a table, e.g. { gain_margin_db = 6, phase_margin_deg = 30 }")
    for k, v in value.items():
        if k not in CRITERIA:
            raise ParameterError(f"{key}.{k}", v, unknown_key(str(k), CRITERIA))
    try:
        return DesignCriteria(**dict(value))
    except ParameterError as exc:
        raise ParameterError(f"{key}.{exc.key}", exc.value, exc.reason, exc.doc) from None


def _inf(value):
    return float("inf") if value is None else float(value)


def _model_verdicts(res: dict, robust: dict | None, dt: float, c: DesignCriteria) -> list[dict]:
    out = []
    stable = bool(res.get("closed_loop_stable"))
    out.append({"criterion": "closed_loop_stable", "where": "loop", "value": res.get("closed_loop_spectral_radius"),
                "bound": 1.0, "passed": stable})
    for axis, m in res.get("axes", {}).items():
        gms = [g for g in (m.get("gain_margin_db"), m.get("gain_reduction_margin_db")) if g is not None]
        gm = min(gms) if gms else None
        pms = [abs(x["phase_margin_deg"]) for x in m.get("gain_crossings_hz", ())]
        pm = min(pms) if pms else None
        dm = None if m.get("delay_margin_s") is None else m["delay_margin_s"] / dt
        out += [{"criterion": "gain_margin_db", "where": axis, "value": gm, "bound": c.gain_margin_db,
                 "passed": _inf(gm) >= c.gain_margin_db},
                {"criterion": "phase_margin_deg", "where": axis, "value": pm, "bound": c.phase_margin_deg,
                 "passed": _inf(pm) >= c.phase_margin_deg},
                {"criterion": "delay_margin_intervals", "where": axis, "value": dm,
                 "bound": c.delay_margin_intervals, "passed": _inf(dm) >= c.delay_margin_intervals}]
    if stable:
        every = res["all_axes"].get("delay_margin_s")
        dm = None if every is None else every / dt
        out.append({"criterion": "delay_margin_intervals", "where": "all", "value": dm,
                    "bound": c.delay_margin_intervals, "passed": _inf(dm) >= c.delay_margin_intervals})
    if not stable:
        for name in ("gain_margin_db", "phase_margin_deg", "delay_margin_intervals"):
            bound = getattr(c, name)
            out.append({"criterion": name, "where": "loop", "value": None, "bound": bound, "passed": False})

    def contains(entry, bound):
        scale = None if entry is None else entry.get("stable_scale")
        ok = scale is not None and scale[0] <= bound[0] and scale[1] >= bound[1]
        return scale, ok

    lo_hi = list(c.frequency_scale)
    if robust is not None and "skipped" in robust:
        return out + [{"criterion": name, "where": where, "value": None, "bound": bound, "passed": None,
                       "verdict": "not evaluated", "note": robust["note"]}
                      for name, where, bound in (("frequency_scale", "modes", lo_hi),
                                                 ("damping_scale", "damping", list(c.damping_scale)))]
    if robust is None or "modes" not in robust:
        for name, where, bound in (("frequency_scale", "modes", lo_hi), ("damping_scale", "damping",
                                                                          list(c.damping_scale))):
            note = "" if robust is None else robust.get("note", "")
            out.append({"criterion": name, "where": where, "value": None, "bound": bound, "passed": False,
                        **({"note": note} if note else {})})
        return out
    for m in robust["modes"]:
        scale, ok = contains(m, lo_hi)
        out.append({"criterion": "frequency_scale", "where": m["label"], "value": scale, "bound": lo_hi,
                    "passed": ok})
    scale, ok = contains(robust["all_modes"], lo_hi)
    out.append({"criterion": "frequency_scale", "where": "all_modes", "value": scale, "bound": lo_hi, "passed": ok})
    scale, ok = contains(robust["damping"], list(c.damping_scale))
    out.append({"criterion": "damping_scale", "where": "damping", "value": scale, "bound": list(c.damping_scale),
                "passed": ok})
    return out


def _passed(found: list[dict]) -> bool | None:
    """False if a criterion failed, else None if one was not evaluated, else True."""
    values = [v["passed"] for v in found]
    return False if False in values else None if None in values else True


def criteria_verdicts(margins: dict, robustness_truth: dict | None, robustness_design: dict | None, dt: float,
                      criteria: DesignCriteria | None = None, given: tuple[str, ...] = ()) -> dict:
    """The verdict of each criterion (module docstring) on the design model and on the truth: the one place
    they are computed (``flexsat margins``, ``flexsat robustness``, ``summary.json``
    ``controller_design.criteria``).

    Parameters
    ----------
    margins : dict
        :func:`flexsat.controllers.margins.design_and_truth_margins`.
    robustness_truth, robustness_design : dict or None
        :func:`flexsat.app.modal_robustness.modal_robustness` of the loop on the truth and on the design model
        (the same dict when the controller designs on the truth); None: not computed (those criteria fail); a
        search skipped (its ``skipped`` entry): those criteria not evaluated.
    dt : float
        The control interval, s.
    criteria : DesignCriteria, optional
        The bounds (default: :class:`DesignCriteria`'s).
    given : tuple of str
        The criteria the scenario named (``[controller] criteria``): one not evaluated is a warning.

    Returns
    -------
    dict
        ``{"bounds": {...}, "same_model": bool (the truth's verdicts are the design's), "passed": bool,
        "design": {"passed", "criteria": [{"criterion", "where", "value", "bound", "passed"}, ...]}, ``passed``
        None where not evaluated (module docstring),
        "truth": {...}, "warnings": [...]}`` (:func:`criteria_warnings`);
        ``{"note": ...}`` for a loop without feedback.
    """
    c = criteria or DesignCriteria()
    if "design" not in margins:
        return {"note": margins.get("note", "no feedback loop: no criteria")}
    same = margins["truth"] is margins["design"] and robustness_truth is robustness_design
    out: dict = {"bounds": c.to_dict(), "same_model": same}
    for which, robust in (("design", robustness_design), ("truth", robustness_truth)):
        found = _model_verdicts(margins[which], robust, dt, c)
        out[which] = {"passed": _passed(found), "criteria": found}
    out["passed"] = _passed([out["design"], out["truth"]])
    out["warnings"] = criteria_warnings(out) + _not_evaluated(out, (robustness_design, robustness_truth), given)
    return out


def _not_evaluated(verdicts: dict, robust: tuple, given: tuple[str, ...]) -> list[str]:
    """A warning for each criterion named in ``given`` that a skipped robustness search left not evaluated."""
    out = []
    for which, found in (("design", robust[0]), ("truth", robust[1])):
        if which == "truth" and verdicts["same_model"] or found is None or "skipped" not in found:
            continue
        skipped = found["skipped"]
        why = ('[output] modal_robustness = "none"' if skipped["setting"] == "none" else
               f"its closed loop has {skipped['closed_loop_states']} states, above the "
               f"{skipped['max_auto_states']} that modal_robustness = \"auto\" searches, "
               f"~{skipped['estimated_s']:.0f} s")
        model = "design model (the truth)" if verdicts["same_model"] else f"{which} model"
        for name in ROBUSTNESS_CRITERIA:
            if name in given:
                out.append(f"design criterion {name} not evaluated on the {model}: the modal robustness search was "
                           f'skipped ({why}); set [output] modal_robustness = "full" to evaluate it')
    return out


def _show(value) -> str:
    if value is None:
        return "none"
    if isinstance(value, list):
        return f"[{value[0]:.4g}, {value[1]:.4g}]"
    return f"{value:.4g}"


_TEXT = {"closed_loop_stable": "closed loop max |z| {value} (must be < 1)",
         "gain_margin_db": "gain margin {value} dB under {bound:g} dB",
         "phase_margin_deg": "phase margin {value} deg under {bound:g} deg",
         "delay_margin_intervals": "delay margin {value} control intervals under {bound:g}",
         "frequency_scale": "stable for frequency scale {value}, not over [{b0:g}, {b1:g}]",
         "damping_scale": "stable for damping scale {value}, not over [{b0:g}, {b1:g}]"}


def criteria_warnings(verdicts: dict) -> list[str]:
    """One text (the ``warning:`` line without its prefix) for each failed criterion of :func:`criteria_verdicts`.

    Parameters
    ----------
    verdicts : dict
        :func:`criteria_verdicts`.
    """
    out = []
    for which in ("design",) if verdicts.get("same_model") else ("design", "truth"):
        if which not in verdicts:
            continue
        for v in verdicts[which]["criteria"]:
            if v["passed"] or v["passed"] is None:  # passed, or not evaluated (_not_evaluated)
                continue
            bound = v["bound"]
            b0, b1 = (bound if isinstance(bound, list) else (0, 0))
            text = _TEXT[v["criterion"]].format(value=_show(v["value"]), bound=bound if not isinstance(bound, list)
                                                else 0, b0=b0, b1=b1)
            where = v["where"]
            model = "design model (the truth)" if verdicts.get("same_model") else f"{which} model"
            out.append(f"design criterion failed on the {model}, {where}: {text}")
    return out
