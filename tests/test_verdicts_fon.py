"""Issue 35, structural filters on the feedback only (``[controller] filter_on = "feedback"``): T = T_ff + F(v)
instead of T = F(T_ff + v). The command recomputed from the run's own series is the feed-forward plus the filter
applied to the unfiltered feedback; the compiled and Python loops agree with it; the loop margins are the same
for both placements (the feed-forward is exogenous); a rigid PD gain-stabilised by a 0.12 Hz lowpass tracks
``slew_y_pd``'s slew when the feed-forward bypasses the filter; refusals name ``[controller] filter_on``."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from flexsat.controllers.filters import CommandFilter, FilterSpec
from flexsat.controllers.lqr import LQR
from flexsat.controllers.mpc import MPC
from flexsat.controllers.open_loop import OpenLoop
from flexsat.controllers.pd import RigidPD
from flexsat.controllers.shaping import ShapedPD

from flexsat import ControlLoop, RunOptions, SimulationOptions, Slew, reduced_model, solve_global_modes
from flexsat import simulate as run
from flexsat.common.params import ParameterError
from flexsat.common.rotations import error_rotvec
from flexsat.model.feedforward import reference_torque
from flexsat.model.interface import ControlContext

DT = 0.1
SLEW = Slew(axis=(0.3, 1.0, 0.2), angle_deg=30.0, duration=12.0)
SPECS = (FilterSpec("notch", 1.3, width_hz=0.4, depth_db=17.0), FilterSpec("lowpass", 4.0, order=1))
#: The lowpass that gain-stabilises slew_y_pd at bandwidth 0.18 rad/s (its margins meet every criterion).
LOWPASS = {"type": "lowpass", "frequency_hz": 0.12, "order": 2}


@pytest.fixture(scope="module")
def model3(table2):
    return reduced_model(solve_global_modes(table2, 7, 3), 3)


def _run(model, controller, filters=SPECS, filter_on="command", compile="never", t_final=20.0, slew=SLEW,
         limit=0.5):
    opts = RunOptions(simulation=SimulationOptions(t_final=t_final, compile=compile),
                      loop=ControlLoop(rate_hz=1 / DT, torque_limit=limit, filters=filters, filter_on=filter_on))
    return run(model, controller, slew, opts)


def _pd_split(result, inertia, wn=0.3, zeta=0.7):
    """(T_ff,k, v_k) of the rigid PD recomputed from the run's sampled attitude and rate (the truth estimator:
    what the PD saw), N m, shape (n, 3)."""
    q, r, a = SLEW.references(result.t)
    t_ff = reference_torque(inertia, a, result.body_rate)  # the controllers' feed-forward, no wheels
    e = error_rotvec(q, result.quaternion)
    v = -(wn**2 * e + 2 * zeta * wn * (result.body_rate - r)) @ inertia.T
    return t_ff, v


@pytest.mark.parametrize("compile", ["never", "auto"], ids=["python", "compiled"])
def test_command_is_feedforward_plus_the_filtered_feedback(model3, compile, loop_cache):
    """From the run's own series: T_cmd,k = T_ff,k + F(v)_k, F the cascade stepped over the unfiltered feedback
    v_k = -I (wn^2 e_k + 2 zeta wn (omega_k - omega_ref,k)) from rest (to 1e-9 of its size), and not
    F(T_ff + v) (the command placement, which the same recomputation finds instead)."""
    if compile == "auto":
        from flexsat.dynamics.stepper import _compiler

        if _compiler() is None:
            pytest.skip("no C compiler on this machine")
    inertia = model3.inertia_com
    for placement in ("feedback", "command"):
        result = _run(model3, RigidPD(), filter_on=placement, compile=compile)
        assert result.loop == ("python" if compile == "never" else "compiled")
        t_ff, v = _pd_split(result, inertia)
        filt = CommandFilter.build(SPECS, DT)
        n = result.torque_command.shape[0]
        on_feedback = t_ff[:n] + np.array([filt.step(vk) for vk in v[:n]])
        filt.reset()
        on_command = np.array([filt.step(u) for u in (t_ff + v)[:n]])
        scale = np.abs(result.torque_command).max()
        match, other = (on_feedback, on_command) if placement == "feedback" else (on_command, on_feedback)
        assert np.max(np.abs(result.torque_command - match)) < 1e-9 * scale, placement
        assert np.max(np.abs(result.torque_command - other)) > 1e-2 * scale, placement


@pytest.mark.parametrize("make", [RigidPD, lambda: ShapedPD(shaper="ZVD"), LQR, lambda: LQR(integral=True)],
                         ids=["pd", "shaped-pd", "lqg", "lqg-integral"])
def test_compiled_and_python_loops_agree_with_the_filter_on_the_feedback(model3, make, loop_cache):
    """filter_on = "feedback": the compiled stage (casadi) and the Python loop (numpy) agree to 1e-10 of the
    series' size; and the placement is in the run: the command differs from the command placement's."""
    from flexsat.dynamics.stepper import _compiler

    if _compiler() is None:
        pytest.skip("no C compiler on this machine")
    fast = _run(model3, make(), filter_on="feedback", compile="auto")
    ref = _run(model3, make(), filter_on="feedback", compile="never")
    assert fast.loop == "compiled" and ref.loop == "python"
    for name in ("quaternion", "body_rate", "modal", "torque", "torque_command", "tip_points"):
        a, b = getattr(fast, name), getattr(ref, name)
        assert np.max(np.abs(a - b)) <= 1e-10 * max(np.abs(b).max(), 1e-300), name
    on_command = _run(model3, make(), filter_on="command", compile="auto")
    assert np.max(np.abs(on_command.torque_command - ref.torque_command)) > 1e-3 * np.abs(ref.torque_command).max()


def test_a_unit_dc_filter_on_the_feedback_leaves_a_feedforward_run_alone(table2):
    """Zero initial error on a rigid plant (no modes kept), a 40 s slew within the torque limit: the PD's
    feedback is only the residue of the held feed-forward (1.3e-4 deg of tracking error), so a DC-gain-1
    lowpass on the feedback leaves the run nearly as it is without the filter (2.5e-5 deg), while on the
    command it lags the feed-forward itself and moves the attitude ~90 times as much (2.2e-3 deg)."""
    rigid = reduced_model(solve_global_modes(table2, 7, 3), 0)
    slow = Slew(axis=(0.3, 1.0, 0.2), angle_deg=30.0, duration=40.0)
    lowpass = (FilterSpec("lowpass", 0.3),)

    def attitude(**kw):
        return _run(rigid, RigidPD(), t_final=60.0, slew=slow, limit=10.0, **kw).attitude

    plain = attitude(filters=())
    moved = {p: np.max(np.abs(attitude(filters=lowpass, filter_on=p) - plain)) for p in ("feedback", "command")}
    assert moved["feedback"] < 0.03 * moved["command"], moved


def test_mpc_filters_its_plan_minus_the_feedforward(model3):
    """The MPC with filter_on = "feedback" (Python loop): the filter acts on the plan's torque minus the
    feed-forward it is built about, so a 0.5 Hz lowpass leaves the slew's tracking error about the unfiltered
    MPC's (1.60e-4 against 1.65e-4 deg), where on the whole command it is ~9 times larger."""
    slow = Slew(axis=(0.3, 1.0, 0.2), angle_deg=30.0, duration=40.0)
    lowpass = (FilterSpec("lowpass", 0.5),)

    def tracking(**kw):
        result = _run(model3, MPC(horizon=10), t_final=60.0, slew=slow, limit=10.0, **kw)
        return np.max(np.abs(result.attitude_error))

    plain = tracking(filters=())
    feedback, command = (tracking(filters=lowpass, filter_on=p) for p in ("feedback", "command"))
    assert feedback < 1.2 * plain and command > 5 * feedback, (plain, feedback, command)


def _slew_y_pd(filter_on):
    from flexsat.app.scenario import load_scenario, scenario_path

    sc = load_scenario(scenario_path("slew_y_pd"))
    loop = dataclasses.replace(sc.controller.loop, filters=(FilterSpec(**LOWPASS),), filter_on=filter_on)
    params = dataclasses.replace(sc.controller.params, bandwidth=0.18)
    return dataclasses.replace(sc, controller=dataclasses.replace(sc.controller, loop=loop, params=params))


def test_slew_y_pd_with_a_lowpass_on_the_feedback_tracks(loop_cache):
    """slew_y_pd at bandwidth 0.18 rad/s with a 0.12 Hz order-2 lowpass (margins that meet every criterion):
    the lowpass on the feedback tracks the 75 s quintic within 0.01 deg (0.0046 deg), on the command it lags
    the feed-forward (0.154 deg); summary's controller_design.structural_filter says where it acts."""
    from flexsat.app.run import run_scenario

    out = {p: run_scenario(_slew_y_pd(p)) for p in ("feedback", "command")}
    assert out["feedback"].metrics.max_tracking_error_deg < 0.01
    assert out["command"].metrics.max_tracking_error_deg > 0.1
    for placement, r in out.items():
        said = r.controller.design_summary()["structural_filter"]
        assert said["filter_on"] == placement
        assert said["applied_to"].startswith("feedback only" if placement == "feedback" else "torque command")


def test_margins_are_the_same_for_both_placements(tmp_path, capsys):
    """``flexsat margins --json`` of a PD with a lowpass: every number identical for "command" and "feedback"
    (the feed-forward is exogenous to the loop); only structural_filter's filter_on / applied_to differ, and the
    text says where the filter acts."""
    from flexsat.cli.main import main

    out = {}
    for placement in ("command", "feedback"):
        path = tmp_path / f"{placement}.toml"
        path.write_text(f'[model]\nmodes = 6\n[controller]\ntype = "pd"\nbandwidth = 0.18\n'
                        f'filter_on = "{placement}"\nfilters = [{{ type = "lowpass", frequency_hz = 0.12 }}]\n')
        assert main(["margins", "--json", str(path)]) == 0
        out[placement] = json.loads(capsys.readouterr().out)
        assert main(["margins", str(path)]) == 0
        text = capsys.readouterr().out
        assert ("structural filters on the feedback only" in text) == (placement == "feedback"), text
    said = {p: out[p].pop("structural_filter") for p in out}
    assert said["feedback"]["filter_on"] == "feedback" and said["command"]["filter_on"] == "command"
    assert said["feedback"]["filters"] == said["command"]["filters"]
    assert out["command"]["design"]["closed_loop_stable"]
    assert out["command"] == out["feedback"]


@pytest.mark.parametrize("body, reason", [
    ('type = "pd"\nfilters = [{ type = "lowpass", frequency_hz = 1.0 }]\nfilter_on = "both"',
     "[controller] filter_on = 'both': must be one of command, feedback"),
    ('type = "open-loop"\nfilters = [{ type = "lowpass", frequency_hz = 1.0 }]\nfilter_on = "feedback"',
     "[controller] filter_on = 'feedback': type = 'open-loop' has no feedback"),
    ('type = "pd"\nfilter_on = "feedback"', "[controller] filter_on = 'feedback': has no effect"),
], ids=["bad-value", "open-loop", "no-filters"])
def test_bad_filter_on_refused_naming_the_key(tmp_path, capsys, body, reason):
    """One line on stderr, exit 2, naming the file and ``[controller] filter_on``."""
    from flexsat.cli.main import main

    path = tmp_path / "s.toml"
    path.write_text(f"[controller]\n{body}\n")
    assert main(["margins", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"{path}: {reason}" in err, err


def test_open_loop_with_the_filter_on_the_feedback_refused_in_python(model3):
    """The Python API too: OpenLoop.reset with filter_on = "feedback" is a ParameterError naming filter_on (the
    same refusal as the scenario's), "command" filters its profile."""
    ctx = ControlContext(model3, DT, np.ones(3), SLEW, filters=SPECS, filter_on="feedback")
    with pytest.raises(ParameterError, match=r"^filter_on = 'feedback': type = 'open-loop' has no feedback"):
        OpenLoop().reset(ctx)
    OpenLoop().reset(dataclasses.replace(ctx, filter_on="command"))
    with pytest.raises(ValueError, match="filter_on = 'sideways': must be one of command, feedback"):
        ControlLoop(filter_on="sideways")


def test_the_placement_is_in_the_resolved_scenario_only_with_filters(tmp_path):
    """Scenario.to_dict (summary.json's scenario, the campaign fingerprint) carries filter_on beside the filters
    and reads back to the same loop; without filters it carries neither (as before the key existed)."""
    from flexsat.app.scenario import default_scenario, load_scenario, scenario_from_dict

    path = tmp_path / "s.toml"
    path.write_text('[controller]\ntype = "pd"\nfilters = [{ type = "lowpass", frequency_hz = 1.0 }]\n'
                    'filter_on = "feedback"\n')
    sc = load_scenario(path)
    table = sc.to_dict()["controller"]
    assert table["filter_on"] == "feedback"
    again = scenario_from_dict({"controller": {k: v for k, v in table.items() if k != "criteria"}})
    assert again.controller.loop == sc.controller.loop
    assert "filter_on" not in default_scenario().to_dict()["controller"]
