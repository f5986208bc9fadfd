"""Reference profiles (issue #24): bang-coast-bang against its closed form and time optimality, the step,
a user table against the profile it samples, the torque-feasibility warning's shortest duration against
Euler's equation about a principal axis."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from flexsat.app.scenario import ScenarioError, load_scenario
from flexsat.cli.main import main
from flexsat.common.params import ParameterError
from flexsat.model.maneuver import Slew
from flexsat.model.reduced import reduced_model
from flexsat.structure.modes import solve_global_modes
from flexsat.structure.spacecraft import Spacecraft

SMALL = "[model]\nmt = 7\nnt = 3\nmodes = 4\n[simulation]\nt_final = {t}\nmethod = 'linear'\n"


def test_bang_coast_bang_closed_form_and_limits():
    """30 deg at 1 deg/s and 0.1 deg/s^2: T = 30/1 + 1/0.1 = 40 s; 1 deg: triangular, 2 sqrt(1/0.1);
    the rate never exceeds w, |alpha| never a, theta' is the derivative of theta, theta(T) = angle."""
    slew = Slew(axis=(1, 1, 0), angle_deg=-30.0, profile="bang-coast-bang", max_rate_deg_s=1.0, max_accel_deg_s2=0.1)
    assert slew.duration == pytest.approx(40.0)
    tri = Slew(angle_deg=1.0, profile="bang-coast-bang", max_rate_deg_s=1.0, max_accel_deg_s2=0.1)
    assert tri.duration == pytest.approx(2 * math.sqrt(10.0))
    t = np.linspace(0.0, 40.0, 40001)
    theta, rate, acc = slew.angle_profile(t)
    assert np.degrees(theta[-1]) == pytest.approx(-30.0) and np.abs(np.degrees(rate)).max() <= 1.0 + 1e-12
    assert np.abs(np.degrees(acc)).max() == pytest.approx(0.1)
    assert np.allclose(np.gradient(theta, t), rate, atol=1e-5)
    q, w, _ = slew.references(t[[0, 20000, -1]])
    assert np.allclose(w[1], np.radians(-1.0) * np.array([1, 1, 0]) / math.sqrt(2))
    assert np.allclose(q[-1], slew.final_quaternion)


@pytest.mark.parametrize("angle", [1.0, 30.0, 170.0])
def test_bang_coast_bang_is_no_slower_than_a_quintic_within_the_same_limits(angle):
    """Time optimality: a quintic within w and a needs T >= max(15/8 angle / w, sqrt(10 sqrt(3)/3 angle / a))
    (its peak rate and acceleration), never shorter than the bang-coast-bang."""
    w, a = 0.8, 0.05
    bcb = Slew(angle_deg=angle, profile="bang-coast-bang", max_rate_deg_s=w, max_accel_deg_s2=a).duration
    quintic = max(15 / 8 * angle / w, math.sqrt(10 * math.sqrt(3) / 3 * angle / a))
    assert bcb <= quintic
    peak_rate = Slew(angle_deg=angle, duration=quintic).angle_profile(np.array([quintic / 2]))[1][0]
    assert math.degrees(peak_rate) <= w * (1 + 1e-12)


def test_step_is_the_target_from_t_zero_and_the_loop_settles(tmp_path):
    slew = Slew(angle_deg=2.0, profile="step")
    q, w, a = slew.references(np.array([0.0, 5.0]))
    assert slew.duration == 0.0 and np.allclose(q, slew.final_quaternion) and not w.any() and not a.any()
    path = tmp_path / "step.toml"
    # 100 s: the torque-limited step settles to 0.01 deg 57 s in, and below 1e-3 deg by ~81 s (0.00013 deg at 100 s)
    path.write_text(SMALL.format(t=100.0) + "[maneuver]\nprofile = 'step'\nangle_deg = 2.0\n")
    assert main(["simulate", str(path), "--out", str(tmp_path / "o")]) == 0
    m = json.loads((tmp_path / "o" / "summary.json").read_text())["metrics"]
    assert m["max_tracking_error_deg"] == pytest.approx(2.0) and m["final_pointing_error_deg"] < 1e-3


def _quintic_table(tmp_path, with_rate: bool, kind: str = "csv"):
    slew = Slew(axis=(0, 1, 0), angle_deg=20.0, duration=40.0)
    t = np.linspace(0.0, 40.0, 161)
    q, w, _ = slew.references(t)
    if kind == "npz":
        path = tmp_path / "ref.npz"
        np.savez(path, t=t, quaternion=q, **({"rate": w} if with_rate else {}))
    else:
        path = tmp_path / "ref.csv"
        cols = np.column_stack([t, q] + ([w] if with_rate else []))
        head = "t,qx,qy,qz,qw" + (",wx,wy,wz" if with_rate else "")
        np.savetxt(path, cols, delimiter=",", header=head, comments="")
    return slew, path


@pytest.mark.parametrize("with_rate,kind", [(True, "csv"), (False, "csv"), (True, "npz")])
def test_table_reproduces_the_profile_it_samples(tmp_path, with_rate, kind):
    """A quintic of 20 deg over 40 s sampled every h = 0.25 s: slerp gives the attitude back to the linear
    interpolation error h^2 max|theta''| / 8 = 1e-5 rad (quaternion components: half of it), the rates to
    h^2 max|theta'''| / 8 = 3e-6 rad/s (from the quaternions alone: the same order); T, axis and target
    come from the table."""
    slew, path = _quintic_table(tmp_path, with_rate, kind)
    table = Slew(profile="table", table=str(path))
    assert table.duration == 40.0 and np.allclose(table.axis, slew.axis) and table.angle_deg == pytest.approx(20.0)
    t = np.linspace(0.0, 45.0, 901)
    q0, w0, a0 = slew.references(t)
    q1, w1, a1 = table.references(t)
    assert np.allclose(q1, q0, atol=6e-6) and np.allclose(w1, w0, atol=2e-5) and np.allclose(a1, a0, atol=1e-4)


def test_table_scenario_flies_like_the_quintic_it_samples(tmp_path):
    _, path = _quintic_table(tmp_path, True)
    base = SMALL.format(t=60.0)
    (tmp_path / "q.toml").write_text(base + "[maneuver]\nangle_deg = 20.0\nduration = 40.0\n")
    (tmp_path / "t.toml").write_text(base + "[maneuver]\nprofile = 'table'\ntable = 'ref.csv'\n")
    out = {}
    for name in ("q", "t"):
        assert main(["simulate", str(tmp_path / f"{name}.toml"), "--out", str(tmp_path / name)]) == 0
        out[name] = json.loads((tmp_path / name / "summary.json").read_text())["metrics"]
    for key in ("final_pointing_error_deg", "max_tracking_error_deg", "residual_tip_amplitude_m"):
        assert out["t"][key] == pytest.approx(out["q"][key], rel=0.02, abs=1e-6)


@pytest.mark.parametrize("text,needle", [
    ("profile = 'bang-coast-bang'\nmax_rate_deg_s = 1.0\nmax_accel_deg_s2 = 0.1\nduration = 30.0", "no effect"),
    ("profile = 'bang-coast-bang'\nmax_rate_deg_s = 1.0", "needs max_rate_deg_s and max_accel_deg_s2"),
    ("max_rate_deg_s = 1.0", "belong to profile = 'bang-coast-bang'"),
    ("profile = 'table'", "needs table"),
    ("profile = 'table'\ntable = 'missing.csv'", "cannot read"),
    ("profile = 'table'\ntable = 'r.csv'\nangle_deg = 3.0", "angle_deg"),
])
def test_bad_profiles_are_refused_naming_the_key(tmp_path, text, needle):
    (tmp_path / "r.csv").write_text("t,qx,qy,qz,qw\n0,0,0,0,1\n1,0,0,0,1\n")
    path = tmp_path / "s.toml"
    path.write_text(f"[maneuver]\n{text}\n")
    with pytest.raises(ScenarioError, match=r"\[maneuver\]") as info:
        load_scenario(path)
    assert needle in str(info.value)


def test_table_with_mpc_is_refused(tmp_path):
    (tmp_path / "r.csv").write_text("t,qx,qy,qz,qw\n0,0,0,0,1\n1,0,0,0,1\n")
    path = tmp_path / "s.toml"
    path.write_text("[maneuver]\nprofile = 'table'\ntable = 'r.csv'\n[controller]\ntype = 'mpc'\n")
    with pytest.raises(ScenarioError, match="eigenaxis"):
        load_scenario(path)
    with pytest.raises(ParameterError, match="CSV header"):
        (tmp_path / "bad.csv").write_text("time,a,b\n0,1,2\n")
        Slew(profile="table", table=str(tmp_path / "bad.csv"))


@pytest.fixture(scope="module")
def inertia_y():
    model = reduced_model(solve_global_modes(Spacecraft.table2(), 11, 7), 12)
    return model.attitude_matrices()[0][1, 1]


def test_warning_names_the_shortest_feasible_quintic(tmp_path, capsys, inertia_y):
    """About principal y the quintic needs I_y 10 sqrt(3)/3 angle / T^2: the shortest within 1 N m is
    T* = sqrt(I_y 10 sqrt(3)/3 angle / 1 N m)."""
    path = tmp_path / "s.toml"
    path.write_text("[maneuver]\nangle_deg = 30.0\nduration = 20.0\n[simulation]\nt_final = 0.5\nmethod = 'linear'\n")
    assert main(["simulate", str(path), "--out", str(tmp_path / "o")]) == 0
    shortest = math.sqrt(inertia_y * 10 * math.sqrt(3) / 3 * math.radians(30.0) / 1.0)
    assert f"the shortest feasible quintic slew takes {shortest:.4g} s" in capsys.readouterr().err


def test_warning_names_the_shortest_feasible_bang_coast_bang(tmp_path, capsys, inertia_y):
    """About principal y the bang-coast-bang needs I_y a: within 1 N m, a* = 1 / I_y rad/s^2 and its duration."""
    path = tmp_path / "s.toml"
    path.write_text("[maneuver]\nangle_deg = 30.0\nprofile = 'bang-coast-bang'\nmax_rate_deg_s = 1.0\n"
                    "max_accel_deg_s2 = 0.5\n[simulation]\nt_final = 0.5\nmethod = 'linear'\n")
    assert main(["simulate", str(path), "--out", str(tmp_path / "o")]) == 0
    a = math.degrees(1.0 / inertia_y)
    shortest = Slew(angle_deg=30.0, profile="bang-coast-bang", max_rate_deg_s=1.0, max_accel_deg_s2=a).duration
    err = capsys.readouterr().err
    assert "exceeds the 1 N m limit" in err and f"at 1 deg/s takes {shortest:.4g} s" in err


@pytest.mark.parametrize("slew", [Slew(axis=(0.0, 1.0, 0.0), angle_deg=30.0, duration=75.0),
                                  Slew(angle_deg=-30.0, profile="bang-coast-bang", max_rate_deg_s=1.0,
                                       max_accel_deg_s2=0.1),
                                  Slew(angle_deg=20.0, profile="step")], ids=lambda s: s.profile)
def test_references_at_rest_are_the_profile_at_each_instant(slew):
    """references(t) fills the rests before t = 0 and from t = duration on from one instant each: every row
    equals the profile evaluated at that instant alone (``at``), the rests at the start and at the target."""
    t = np.concatenate([[-3.0, -0.5], np.arange(0.0, slew.duration + 200.0, 0.25)])
    q, rate, acc = slew.references(t)
    for k in range(t.size):
        one = slew.at(float(t[k]))
        assert np.array_equal(q[k], one.quaternion) and np.array_equal(rate[k], one.rate)
        assert np.array_equal(acc[k], one.acceleration)
    after = t >= slew.duration
    assert np.allclose(q[after], slew.final_quaternion, atol=1e-15) and not rate[after].any() and not acc[after].any()
    assert np.array_equal(q[0], [0.0, 0.0, 0.0, 1.0]) and not rate[t < 0].any()
    shuffled = np.random.default_rng(0).permutation(t.size)  # any order: the same rows
    again = slew.references(t[shuffled])
    assert all(np.array_equal(a[shuffled], b) for a, b in zip((q, rate, acc), again, strict=True))


def test_remembered_references_are_read_only_copies_of_the_computed_ones_and_not_pickled():
    """references(t) remembers its last REFERENCE_MEMO grids: a second call returns the same values, read-only
    (a caller writing into them fails loudly instead of changing the next caller's reference); the oldest
    grid is forgotten first; a pickled slew carries no memo and computes the same values again."""
    import pickle

    from flexsat.model.maneuver import REFERENCE_MEMO

    slew = Slew(axis=(0.3, 1.0, 0.2), angle_deg=40.0, duration=30.0)
    t = np.arange(0.0, 60.0, 0.1)
    first = slew.references(t)
    fresh = Slew(axis=(0.3, 1.0, 0.2), angle_deg=40.0, duration=30.0)._references(t)
    assert all(np.array_equal(a, b) for a, b in zip(first, fresh, strict=True))
    assert slew.references(t.copy())[0] is first[0]
    with pytest.raises(ValueError, match="read-only"):
        first[1][0, 0] = 1.0
    for k in range(REFERENCE_MEMO):
        slew.references(t + k + 1.0)
    assert slew.references(t)[0] is not first[0]  # forgotten, computed again
    copy = pickle.loads(pickle.dumps(slew))
    assert copy._memo == {} and copy == slew
    assert all(np.array_equal(a, b) for a, b in zip(copy.references(t), first, strict=True))
