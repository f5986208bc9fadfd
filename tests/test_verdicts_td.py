"""Issue 35, the truth's slice: an unmodelled transport delay in the plant (``[actuators] transport_delay_s``) and
a run whose truth loop is unstable failing every requirement (reason ``unstable``)."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys

import numpy as np
import pytest
from flexsat.controllers.pd import RigidPD

from flexsat import (
    ControlLoop,
    RunOptions,
    SimulationOptions,
    Slew,
    Spacecraft,
    reduced_model,
    simulate,
    solve_global_modes,
)
from flexsat.common.params import ParameterError
from flexsat.hardware.actuators import Actuators, transport_split
from flexsat.model.interface import ControlOutput
from flexsat.sim.plants import InitialState

RATE_HZ, DT = 10.0, 0.1
#: The rigid PD of the delay-margin test: omega_n = 2 rad/s, zeta = 0.7 at 10 Hz (its delay margin is ~2 intervals).
WN, ZETA = 2.0, 0.7


@pytest.fixture(scope="module")
def rigid():
    return reduced_model(solve_global_modes(Spacecraft.table2(), 7, 3), 0)


@pytest.fixture(scope="module")
def flexible():
    return reduced_model(solve_global_modes(Spacecraft.table2(), 7, 3), 4)


# ---- the delayed sampled loop of a rigid double integrator under PD, built here from its closed form ----------

def _gamma(h: float) -> np.ndarray:
    """int_0^h e^{A s} ds B of theta'' = u: [h^2 / 2, h]."""
    return np.array([h * h / 2.0, h])


def _phi(h: float) -> np.ndarray:
    return np.array([[1.0, h], [0.0, 1.0]])


def double_integrator_radius(tau: float, wn: float = WN, zeta: float = ZETA, dt: float = DT) -> float:
    """max |z| of theta'' = u, u_k = -(wn^2 theta_k + 2 zeta wn theta'_k) held, reaching the plant tau late: over
    [t_k, t_k + f dt) the plant holds u_k-d-1, then u_k-d (tau = (d + f) dt), on [x, u_k-1 .. u_k-d-1]."""
    d = int(math.floor(tau / dt + 1e-12))
    f = tau / dt - d
    k = -np.array([wn**2, 2 * zeta * wn])
    early = _phi((1 - f) * dt) @ _gamma(f * dt)
    late = _gamma((1 - f) * dt)
    size = 2 + d + 1
    a = np.zeros((size, size))
    a[:2, :2] = _phi(dt)
    a[:2, 2 + d] += early  # u_k-d-1, the oldest held
    if d:
        a[:2, 2 + d - 1] += late  # u_k-d
        a[2, :2] = k  # u_k enters the queue
    else:
        a[:2, :2] += np.outer(late, k)  # u_k itself, after f dt
        a[2, :2] = k
    for j in range(d):
        a[2 + j + 1, 2 + j] = 1.0
    return float(np.max(np.abs(np.linalg.eigvals(a))))


def delay_margin(wn: float = WN, zeta: float = ZETA, dt: float = DT) -> float:
    """The smallest tau at which the loop's spectral radius reaches 1 (bisection to 1e-12 s from a scan)."""
    taus = np.arange(0.0, 2.0, max(dt / 50, 0.005))
    radius = [double_integrator_radius(t, wn, zeta, dt) for t in taus]
    i = next(j for j, r in enumerate(radius) if r >= 1.0)
    lo, hi = taus[i - 1], taus[i]
    while hi - lo > 1e-12:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if double_integrator_radius(mid, wn, zeta, dt) < 1.0 else (lo, mid)
    return 0.5 * (lo + hi)


def test_the_delayed_loop_built_here_meets_the_single_crossing_delay_margin_pm_over_wc_in_continuous_time():
    """The closed form above, checked against Nyquist's DM = PM / omega_c: at a fast sample rate the sampled
    loop tends to the continuous L(s) = (2 zeta wn s + wn^2) / s^2 e^{-s (tau + dt / 2)} (the hold's half interval),
    single crossing: |L(j w_c)| = 1, PM = arctan2(2 zeta wn w_c, wn^2), DM = PM / w_c - dt / 2 (w_c dt = 0.03)."""
    dt = 1e-2
    # |L(jw)| = 1: w^4 = (2 zeta wn w)^2 + wn^4
    b = (2 * ZETA * WN) ** 2
    wc = math.sqrt((b + math.sqrt(b * b + 4 * WN**4)) / 2)
    pm = math.atan2(2 * ZETA * WN * wc, WN**2)  # the PD's lead over -180 deg
    expected = pm / wc - dt / 2
    assert delay_margin(dt=dt) == pytest.approx(expected, rel=2e-3)


def _hold_run(model, tau: float, t_final: float, method: str = "linear", compile: str = "auto"):
    options = RunOptions(simulation=SimulationOptions(t_final=t_final, method=method, compile=compile),
                         loop=ControlLoop(rate_hz=RATE_HZ, torque_limit=1e3),
                         initial=InitialState(body_rate=(1e-3, 1e-3, 1e-3)),
                         actuators=Actuators(transport_delay_s=tau))
    return simulate(model, RigidPD(bandwidth=WN, damping_ratio=ZETA), None, options)


def _envelope(res, t0: float, t1: float) -> float:
    inside = (res.t >= t0) & (res.t <= t1)
    return float(np.abs(res.body_rate[inside]).max())


@pytest.mark.parametrize("method", ["linear", "nonlinear"])
def test_a_transport_delay_just_below_the_delay_margin_decays_and_just_above_grows(rigid, method):
    """The simulation's test of a delay margin: tau = 0.97 DM and 1.03 DM (DM from the eigenvalues of the
    delayed sampled loop built in this file, a fraction of an interval included) on a rigid PD loop."""
    dm = delay_margin()
    whole, fraction = transport_split(dm, DT)
    assert 0.05 < fraction < 0.95  # the margin falls inside an interval: the split hold is what is tested
    below, above = (_hold_run(rigid, s * dm, 120.0, method) for s in (0.97, 1.03))
    first = (0.0, 10.0)
    assert _envelope(below, 110.0, 120.0) < 0.05 * _envelope(below, *first)
    assert _envelope(above, 110.0, 120.0) > 5.0 * _envelope(above, *first)


def test_the_truth_loop_radius_crosses_one_at_the_delay_margin(rigid):
    """flexsat's truth loop (the run's ``truth_spectral_radius``) against the closed form: < 1 at DM - 1 ms,
    > 1 at DM + 1 ms, and equal to it at any delay."""
    from flexsat.controllers.margins import truth_loop

    from flexsat.model.interface import ControlContext

    dm = delay_margin()
    pd = RigidPD(bandwidth=WN, damping_ratio=ZETA)
    pd.reset(ControlContext(model=rigid, dt=DT, torque_limit=np.full(3, 1e3),
                            maneuver=Slew(angle_deg=0.0, duration=10.0)))
    for tau in (0.0, 0.05, dm - 1e-3, dm + 1e-3, 0.2, 0.37):
        got = truth_loop(pd, rigid, rigid, DT, 0, tau)
        assert got["spectral_radius"] == pytest.approx(double_integrator_radius(tau), rel=1e-9)
    assert truth_loop(pd, rigid, rigid, DT, 0, dm - 1e-3)["stable"]
    assert not truth_loop(pd, rigid, rigid, DT, 0, dm + 1e-3)["stable"]


class Late:
    """The controller's whole output ``steps`` control intervals late (zero before): the plant's input delayed
    by k samples, built apart from flexsat's queue (a Python controller: the Python loop)."""

    def __init__(self, inner, steps: int) -> None:
        self.inner, self.steps, self.name = inner, steps, "late"

    def reset(self, context) -> None:
        self.inner.reset(context)
        self.queue = [ControlOutput(np.zeros(3))] * self.steps

    def __call__(self, t, meas, ref):
        self.queue.append(self.inner(t, meas, ref))
        return self.queue.pop(0)


def _slew_options(tau=0.0, method="nonlinear", compile="auto", integrator="exp-rk4", wheels=False):
    act = Actuators(transport_delay_s=tau, type="reaction_wheels" if wheels else "torque")
    return RunOptions(simulation=SimulationOptions(t_final=60.0, method=method, compile=compile, integrator=integrator),
                      loop=ControlLoop(rate_hz=RATE_HZ, torque_limit=1.0), actuators=act)


SLEW = Slew(angle_deg=10.0, duration=40.0)


@pytest.mark.parametrize("wheels", [False, True])
@pytest.mark.parametrize("k", [1, 3])
def test_a_transport_delay_of_k_intervals_is_the_plant_input_delayed_by_k_samples(flexible, k, wheels):
    """transport_delay_s = k dt (3 dt = 0.30000000000000004 s in floats) equals the undelayed run of a controller
    whose output is held back k samples by a queue of its own: on the compiled loop, ideal torque and wheels
    (the wheels' torque command is what is late)."""
    got = simulate(flexible, RigidPD(bandwidth=0.3), SLEW, _slew_options(k * DT, wheels=wheels))
    ref = simulate(flexible, Late(RigidPD(bandwidth=0.3), k), SLEW, _slew_options(0.0, wheels=wheels))
    assert got.loop == "compiled" and ref.loop == "python"
    for name in ("body_rate", "modal", "torque"):
        a, b = getattr(got, name), getattr(ref, name)
        assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max(), name
    slow = simulate(flexible, RigidPD(bandwidth=0.3), SLEW, _slew_options(0.0, wheels=wheels))
    assert np.abs(slow.body_rate - got.body_rate).max() > 1e-3 * np.abs(slow.body_rate).max()  # it is late


@pytest.mark.parametrize("method,wheels", [("nonlinear", False), ("nonlinear", True), ("linear", False)])
def test_a_fractional_transport_delay_gives_the_same_run_on_the_compiled_and_the_python_loop(flexible, method, wheels):
    """tau = 0.25 s at 10 Hz (2.5 intervals): the compiled loop (its TransportLag stage, two steps an interval) and
    the Python loop (two IntervalSteppers, or the linear plant's split hold) agree to rounding."""
    runs = [simulate(flexible, RigidPD(bandwidth=0.3), SLEW, _slew_options(0.25, method, c, wheels=wheels))
            for c in ("auto", "never")]
    assert [r.loop for r in runs] == ["compiled", "python"]
    for name in ("body_rate", "modal", "torque"):
        a, b = getattr(runs[0], name), getattr(runs[1], name)
        assert np.abs(a - b).max() <= 1e-11 * np.abs(b).max(), name
    if wheels:
        assert np.abs(runs[0].wheel_speed - runs[1].wheel_speed).max() <= 1e-11 * np.abs(runs[1].wheel_speed).max()


def test_a_fractional_transport_delay_on_dop853_meets_the_exp_rk4_run(flexible):
    """solve_ivp's two pieces an interval against the exp-rk4 stepper's: the same delayed run to the integrators'
    accuracy (and far from the run without the delay's fraction)."""
    rk = simulate(flexible, RigidPD(bandwidth=0.3), SLEW, _slew_options(0.15))
    dop = simulate(flexible, RigidPD(bandwidth=0.3), SLEW, _slew_options(0.15, integrator="DOP853"))
    whole = simulate(flexible, RigidPD(bandwidth=0.3), SLEW, _slew_options(0.1))
    scale = np.abs(rk.modal).max()
    assert np.abs(rk.modal - dop.modal).max() <= 1e-5 * scale
    assert np.abs(whole.modal - dop.modal).max() > 1e-3 * scale


@pytest.mark.parametrize("value", [-0.1, math.nan, math.inf, 61.0])
def test_a_negative_or_not_finite_transport_delay_is_refused_naming_the_key(value):
    with pytest.raises(ParameterError, match="transport_delay_s"):
        Actuators(transport_delay_s=value)


def test_the_cli_refuses_a_negative_transport_delay_in_one_line(tmp_path):
    path = tmp_path / "neg.toml"
    path.write_text("[actuators]\ntransport_delay_s = -0.05\n")
    out = subprocess.run([sys.executable, "-m", "flexsat", "simulate", str(path), "--out", str(tmp_path / "o")],
                         capture_output=True, text=True)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "transport_delay_s" in lines[0] and "-0.05" in lines[0], out.stderr


def test_a_transport_delay_past_a_hundred_intervals_in_flight_is_refused():
    with pytest.raises(ParameterError, match=r"\[actuators\] transport_delay_s = 10.05"):
        RunOptions(actuators=Actuators(transport_delay_s=10.05))


def test_the_transport_delay_is_in_the_scenario_documentation():
    from flexsat.common.params import describe

    keys = {d["name"]: d for d in describe(Actuators)}
    assert keys["transport_delay_s"]["unit"] == "s" and keys["transport_delay_s"]["range"][:2] == (0, 60)
    from pathlib import Path

    readme = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    assert "transport_delay_s" in readme and "truth_spectral_radius" in readme


# ---- an unstable truth fails its run ------------------------------------------------------------------------------

UNSTABLE_TOML = """
[actuators]
transport_delay_s = 0.4
[simulation]
t_final = 30
method = "linear"
[[requirements]]
name = "rate"
metric = "body_rate_deg_s"
max = 100.0
[[requirements]]
name = "tip"
metric = "tip_deflection_m"
max = 1.0
"""


@pytest.fixture(scope="module")
def unstable_run(tmp_path_factory):
    path = tmp_path_factory.mktemp("unstable") / "unstable.toml"
    path.write_text(UNSTABLE_TOML)
    out = subprocess.run([sys.executable, "-m", "flexsat", "simulate", str(path), "--out", str(path.parent / "o")],
                         capture_output=True, text=True)
    import json

    return out, json.loads((path.parent / "o" / "summary.json").read_text())


def test_an_unstable_truth_fails_every_requirement_its_time_series_would_pass(unstable_run):
    """The default LQG with four unmodelled intervals of delay (past its 0.32 s delay margin since issue 35's
    retune: |z| = 1.0025 at 0.92 Hz, AS(1,1); before it, one interval gave the issue's 1.0045 at 2.715 Hz): 30 s
    of a 100 deg/s and 1 m bound pass on the series, and fail, reason 'unstable'."""
    _, summary = unstable_run
    loop = summary["controller_design"]["truth_loop"]
    assert loop["spectral_radius"] > 1.0 and not loop["stable"] and loop["transport_delay_s"] == 0.4
    for judged in summary["requirements"]:
        assert judged["margin"] > 0  # the series alone would pass
        assert judged["pass"] is False and judged["reason"] == "unstable"


def test_simulate_warns_of_an_unstable_truth_with_its_radius_and_least_stable_mode(unstable_run):
    out, summary = unstable_run
    assert out.returncode == 0, out.stderr
    radius = summary["controller_design"]["truth_loop"]["spectral_radius"]
    lines = [x for x in out.stderr.splitlines() if x.startswith("warning: the truth loop is unstable")]
    assert len(lines) == 1
    assert f"{radius:.6g}" in lines[0] and "Hz" in lines[0] and "unstable" in lines[0]
    assert "(failed: unstable truth)" in out.stdout


def test_a_stable_truth_fails_nothing_for_stability(flexible):
    from flexsat import default_scenario
    from flexsat.app.run import run_scenario
    from flexsat.app.scenario import replace_section

    sc = replace_section(default_scenario(), "simulation", t_final=5.0, method="linear")
    sc = dataclasses.replace(sc, requirements=type(sc.requirements).from_list(
        [{"name": "rate", "metric": "body_rate_deg_s", "max": 100.0}], sc))
    run = run_scenario(sc)
    assert run.truth_loop["stable"] and run.truth_spectral_radius < 1.0
    assert run.requirements[0]["pass"] and "reason" not in run.requirements[0]


def _rows():
    """Four runs.csv rows: 0 stable and passing, 1 unstable and within the bound, 2 unstable and over it, 3 failed."""
    base = {"error": "", "req_rate": 1.0, "pass_rate": 1}
    return [{**base, "run": 0, "status": "ok", "truth_spectral_radius": 0.99},
            {**base, "run": 1, "status": "ok", "truth_spectral_radius": 1.004, "pass_rate": 0},
            {**base, "run": 2, "status": "ok", "truth_spectral_radius": 1.02, "req_rate": 5.0, "pass_rate": 0},
            {"run": 3, "status": "failed", "error": "boom", "truth_spectral_radius": None, "req_rate": None,
             "pass_rate": None}]


def test_verification_counts_unstable_truths_as_failed_runs_and_lists_them_first():
    from flexsat import default_scenario
    from flexsat.app.campaign import Campaign, unstable_truths, verification
    from flexsat.app.requirements import Requirements
    from flexsat.cli.campaign import verification_report

    sc = default_scenario()
    sc = dataclasses.replace(sc, requirements=Requirements.from_list(
        [{"name": "rate", "metric": "body_rate_deg_s", "max": 2.0}], sc))
    rows = _rows()
    rows[1]["pass_rate"] = 1  # a row that says pass on an unstable truth is still counted as failing
    v = verification(rows, ("rate",), 0.95, 0.9)["rate"]
    assert v["passed"] == 1 and v["unstable"] == 2 and v["runs"] == 4
    bad = unstable_truths(rows, sc.requirements)
    assert bad["runs"] == 2 and bad["passing_series"] == 1 and bad["max_spectral_radius"] == 1.02
    assert [x["run"] for x in bad["list"]] == [2, 1]
    campaign = Campaign(sc, runs=4, seed=1)
    assert "truth_spectral_radius" in campaign.columns
    report = verification_report(campaign, rows, {"rate": v}, "x.toml")
    lines = report.splitlines()
    first_table = next(i for i, x in enumerate(lines) if x.startswith("| requirement"))
    unstable_at = lines.index("## Unstable truth: 2 of 4 runs")
    assert unstable_at < first_table
    assert lines[unstable_at + 6].startswith("| 2 | 1.02 | no")
    assert lines[unstable_at + 7].startswith("| 1 | 1.004 | yes")
    worst = lines[lines.index(next(x for x in lines if x.startswith("## Worst runs"))) + 4:]
    assert worst[0].startswith("| 3 |") and "unstable truth" in worst[1] and "unstable truth" in worst[2]
