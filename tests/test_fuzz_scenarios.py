"""Property-based fuzz of the scenario sections (issue 21): whatever a file holds, ``flexsat simulate``
ends in a valid result or in one line naming a key, and writes nothing outside ``--out``.

The files are drawn over the hardware, loop, maneuver, controller and output sections (their real keys,
with values of every type and size, extremes, non-finite numbers, wrong lengths, an unknown key now and
then) on a fixed small model (m_t = 4, n_t = 2, two modes) and a 1 s run, so that an example takes
milliseconds to tens of milliseconds; the model and geometry sections have their own limits tests.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from flexsat.app.controller_types import CONTROLLERS
from flexsat.app.scenario import OutputSpec
from flexsat.cli.main import main
from flexsat.common.params import describe
from flexsat.hardware.actuators import Actuators
from flexsat.hardware.disturbances import Disturbances
from flexsat.hardware.estimator import Estimator
from flexsat.hardware.sensors import Sensors
from flexsat.model.maneuver import Slew
from flexsat.sim.plants import InitialState
from flexsat.sim.simulator import ControlLoop, SimulationOptions

hypothesis = pytest.importorskip("hypothesis")
st = hypothesis.strategies

SECTIONS = {"initial": InitialState, "actuators": Actuators, "sensors": Sensors, "estimator": Estimator,
            "disturbances": Disturbances, "maneuver": Slew, "output": OutputSpec, "simulation": SimulationOptions}
FUZZED_TYPES = ("lqr", "pd", "shaped", "open-loop")  # the MPC builds a QP solver: seconds, not milliseconds
MODEL = {"mt": 4, "nt": 2, "modes": 2}

numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1.0, -1.0, 0.5, 2.0, 10.0, 1e-308, 5e-324, 1e308, -1e308, 1e30, 1e-12, 1e12, 3.0, 7.5]),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
)
scalars = st.one_of(numbers, st.booleans(), st.text(max_size=8),
                    st.sampled_from(["torque", "reaction_wheels", "mekf", "truth", "linear", "nonlinear", "RK45",
                                     "exp-rk4", "never", "ZVD", "kalman", "none"]))
values = st.one_of(scalars, st.lists(numbers, min_size=0, max_size=5), st.lists(st.lists(numbers, max_size=5),
                                                                                  max_size=3))


def _classes(section: str, ctype: str) -> tuple[type, ...]:
    return (ControlLoop, CONTROLLERS[ctype].Params) if section == "controller" else (SECTIONS[section],)


def _plausible(d: dict):
    """A value of the key's own kind, mostly inside its range: the valid paths get exercised too."""
    if d["choices"] is not None:
        return st.sampled_from(list(d["choices"]))
    default, bounds = d["default"], d.get("range")
    lo, hi = (bounds[0], bounds[1]) if bounds else (0.0, 1.0)
    lo, hi = max(lo, -1e3), min(hi, 1e3)
    number = st.floats(lo, hi, allow_nan=False) if lo < hi else st.just(lo)
    if isinstance(default, bool):
        return st.booleans()
    if isinstance(default, int):
        return st.integers(int(max(lo, 0)), int(min(hi, 10)))
    if isinstance(default, tuple):
        size = len(default) if default and not isinstance(default[0], tuple) else 3
        return st.lists(number, min_size=size, max_size=size)
    if default is None:  # an optional key: a number, or a pair (a window, two modes' coordinates)
        return st.one_of(number, st.lists(number, min_size=2, max_size=2).map(sorted))
    return number


@st.composite
def _value(draw, d: dict):
    return draw(_plausible(d)) if draw(st.integers(0, 5)) else draw(values)  # one in six hostile


@st.composite
def scenarios(draw) -> dict:
    ctype = draw(st.sampled_from(FUZZED_TYPES))
    data: dict = {"model": dict(MODEL), "controller": {"type": ctype}}
    for section in draw(st.sets(st.sampled_from([*SECTIONS, "controller"]), max_size=4)):
        table = data.setdefault(section, {})
        keys = {d["name"]: d for cls in _classes(section, ctype) for d in describe(cls)}
        for key in draw(st.sets(st.sampled_from(sorted(keys)), min_size=1, max_size=2)):
            table[key] = draw(_value(keys[key]))
        if draw(st.integers(0, 19)) == 0:  # now and then a key that does not exist
            table[draw(st.sampled_from(["rate", "wheel_inertias", "x", "seed2"]))] = draw(values)
    return data


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, str):
        # a TOML basic string: json escapes the control characters below 0x20; TOML also forbids DEL
        return json.dumps(value, ensure_ascii=False).replace("\x7f", "\\u007f")
    return "[" + ", ".join(_toml_value(v) for v in value) + "]"


def _toml(data: dict) -> str:
    lines = []
    for section, table in data.items():
        lines.append(f"[{section}]")
        lines += [f"{key} = {_toml_value(v)}" for key, v in table.items()]
    return "\n".join(lines) + "\n"


def _given_keys(data: dict) -> set[str]:
    return {k for table in data.values() for k in table} | set(data)


def _contract(data: dict, root: Path, capsys) -> None:
    """simulate the file: a valid result (summary.json, timeseries.npz, only warnings and a first compile's note on
    stderr) or
    one line naming the file and a section or key it gives; nothing outside --out, nothing left over."""
    path = root / "s.toml"
    path.write_text(_toml(data))
    out = root / "out"
    code = main(["simulate", str(path), "--out", str(out), "--t-final", "1"])
    _, err = capsys.readouterr()
    written = {str(p.relative_to(root)) for p in root.rglob("*")}
    if code == 0:
        summary = json.loads((out / "summary.json").read_text())  # strict JSON, every metric finite or null
        assert summary["scenario"]["simulation"]["t_final"] == 1.0
        assert written == {"s.toml", "out", "out/summary.json", "out/timeseries.npz"}, written
        # warnings, and the one-line note of a first compile (issue #23: said once, on stderr)
        assert all(line.startswith(("warning: ", "note: compiling the closed loop")) for line in err.splitlines()), err
        return
    assert code in (1, 2), (code, err)
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert str(path) in err, err  # the file
    named = {word.strip("[]=:,'\"()") for word in err.split()}
    assert named & _given_keys(data), (err, data)  # the section or key
    assert written == {"s.toml"}, written  # nothing half-written, no staging folder left


FUZZ = {"deadline": None, "derandomize": True, "database": None,
        "suppress_health_check": [hypothesis.HealthCheck.function_scoped_fixture, hypothesis.HealthCheck.too_slow]}


@hypothesis.settings(max_examples=20, **FUZZ)  # about 4 s
@hypothesis.given(data=scenarios())
def test_any_scenario_gives_a_result_or_one_line_naming_a_key_and_writes_only_into_out(data, tmp_path_factory,
                                                                                        capsys):
    _contract(data, tmp_path_factory.mktemp("fuzz"), capsys)


@pytest.mark.slow
@hypothesis.settings(max_examples=300, **{**FUZZ, "derandomize": False})  # about a minute, new examples each run
@hypothesis.given(data=scenarios())
def test_the_contract_holds_over_many_more_scenarios(data, tmp_path_factory, capsys):
    _contract(data, tmp_path_factory.mktemp("fuzz"), capsys)


def test_the_toml_writer_round_trips():
    import tomllib

    data = {"initial": {"body_rate": [0.0, 1e-308, -1.5], "wheel_speed_rpm": []}, "x": {"s": "a\u0000\"b\x7f", "n": 3}}
    assert tomllib.loads(_toml(data)) == data
    assert math.isnan(tomllib.loads(_toml({"a": {"v": float("nan")}}))["a"]["v"])
    assert Path(__file__).name.startswith("test_")


def test_the_fuzzed_scenario_whose_tolerance_no_step_can_meet_is_refused(tmp_path, capsys):
    """CI's random fuzz drew atol = 2.95e-109 with DOP853 and turning arrays: the run collapsed its steps
    (over 20 min for 1 s). atol below 1e-15 is refused, one line naming the key, nothing written."""
    data = {"model": {"mt": 4, "nt": 2, "modes": 2},
            "controller": {"type": "pd", "rate_hz": 723.8122818961725, "bandwidth": 44.322366209024324},
            "simulation": {"atol": 2.950252592584471e-109, "integrator": "DOP853"},
            "actuators": {"array_drive_rate_deg_s": -1.0597219989975866, "type": "torque"},
            "maneuver": {"axis": [2.717581583697631e-284, -757.9298393853157, 365.4468473069958]}}
    path = tmp_path / "s.toml"
    path.write_text(_toml(data))
    assert main(["simulate", str(path), "--out", str(tmp_path / "out"), "--t-final", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "atol" in err and "1e-15" in err and not (tmp_path / "out").exists(), err


def test_the_fuzzed_scenario_whose_window_misses_the_run_is_refused_in_one_line(tmp_path, capsys):
    """CI's random fuzz drew an [output] window of 2..3 s for a 1 s run on under-powered wheels: the reference's
    torque warning was printed, and then the window refused after the run (two lines). The window is checked
    against the run's instants before the run: one line naming it, nothing written."""
    data = {"model": {"mt": 4, "nt": 2, "modes": 2}, "controller": {"type": "lqr"}, "output": {"window": [2.0, 3.0]},
            "initial": {"attitude_deg": [0.0, 0.0, 0.0]}, "actuators": {"type": "reaction_wheels"}}
    path = tmp_path / "s.toml"
    path.write_text(_toml(data))
    assert main(["simulate", str(path), "--out", str(tmp_path / "out"), "--t-final", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "[output] window" in err and not (tmp_path / "out").exists(), err
