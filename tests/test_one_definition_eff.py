"""Issue 36, "an effector is one module": every registered effector keeps the contract, a new one (the residual
magnetic dipole of tests/magnetic_dipole.py) plugs in by one registry line or one entry point, its torque acts on
every loop (it cannot vanish on the compiled linear one: whether a torque is constant is derived from its
symbolic force), and the recorded external torque is generated from the symbolic forces (no numpy twin)."""

import importlib.metadata
import inspect

import numpy as np
import pytest

from flexsat import ControlLoop, RunOptions, SimulationOptions, Spacecraft, reduced_model, simulate, solve_global_modes
from flexsat.app.scenario import ScenarioError, describe_section, scenario_from_dict
from flexsat.common.params import describe
from flexsat.common.rotations import quat_from_rotvec, quat_to_matrix
from flexsat.dynamics.effector import Effector
from flexsat.dynamics.equations import Equations, Forces
from flexsat.hardware import effectors as registry
from flexsat.hardware.disturbances import Disturbances
from flexsat.hardware.effectors import EFFECTORS, registered
from flexsat.hardware.suite import Hardware
from flexsat.sim.plants import InitialState

from . import magnetic_dipole
from .magnetic_dipole import DipoleSettings, MagneticDipole, field_strength

DIPOLE = (1.0, 2.0, 50.0)  # A m^2
ALTITUDE = 500.0  # km
ATTITUDE = (20.0, -10.0, 35.0)  # deg: the field has components on every body axis


def _quiet():
    """No torque, on either loop: an open-loop profile of one zero row (it has a compiled stage)."""
    from flexsat.app.controller_types import CONTROLLERS

    return CONTROLLERS["open-loop"](torque_profile=((0.0, 0.001, 0.0, 0.0, 0.0),))


@pytest.fixture(scope="module")
def model2():
    return reduced_model(solve_global_modes(Spacecraft.table2(), 7, 3), 2)


@pytest.fixture
def dipole(monkeypatch):
    """The dipole registered the way a newcomer adds it: one line in the registry."""
    monkeypatch.setitem(EFFECTORS, "magnetic_dipole", MagneticDipole)
    return MagneticDipole


def _check_contract(cls, model) -> None:
    """The effector contract (flexsat.dynamics.effector) on ``cls.example()``."""
    assert issubclass(cls, Effector) and registered()[cls.name] is cls
    e = cls.example()
    assert isinstance(e, cls) and e.name == cls.name
    # its settings: a section, keys that exist there (own ones with a unit and a finite range), rules on them
    assert cls.section, cls
    keys = cls.settings_keys()
    assert keys, cls
    listed = {d["name"]: d for d in describe_section(cls.section)}
    assert set(keys) <= set(listed), (cls, set(keys) - set(listed))
    if cls.Settings is not None:
        for d in describe(cls.Settings):
            assert d["unit"] and (d["choices"] or (d["range"] is not None and np.all(np.isfinite(d["range"][:2])))), d
    for rule_keys, why in cls.inactive:
        assert set(rule_keys) <= set(keys) and callable(why), (cls, rule_keys)
    assert set(cls.drivers) <= set(keys), cls
    # its docs: the module's, the class's and every method it defines
    assert inspect.getmodule(cls).__doc__ and cls.__doc__
    for name, member in vars(cls).items():
        if not name.startswith("_") and (inspect.isfunction(member) or isinstance(member, classmethod)):
            assert inspect.getdoc(getattr(cls, name)), (cls, name)
    # mass properties: none, or a symmetric (6 + N) square that keeps M_f positive definite
    nd = model.n_dof
    mass = e.mass(nd)
    assert mass is None or (mass.shape == (nd, nd) and np.allclose(mass, mass.T))
    eq = Equations(model, [e])
    assert np.min(np.linalg.eigvalsh(eq.free_mass)) > 0
    # derivatives, momentum and energy at a state: finite, of the declared sizes
    rng = np.random.default_rng(3)
    y = rng.normal(size=eq.n_states) * 0.1
    y[eq.layout.effector(e)] = e.initial_state() + 0.1 * rng.normal(size=len(e.state_names()))
    q = quat_from_rotvec(np.array([0.3, -0.2, 0.5]))
    rhs = eq.rhs()
    rhs.hold(q, rng.normal(size=eq.n_inputs) * 0.01)
    f = rhs(1.3, y)
    assert f.shape == (eq.n_states,) and np.all(np.isfinite(f))
    assert len(e.initial_state()) == len(e.state_names()) and len(e.data()) == len(e.linear_data())
    state = y.copy()
    state[eq.layout.attitude] = 0.0
    h, energy = eq.momentum_energy(state[None, :], q[None, :])
    assert h.shape == (1, 3) and np.all(np.isfinite(h)) and np.isfinite(energy).all()
    # its torque at a state (an external effector: one without inputs), finite
    if not e.input_names():
        force, torque = Forces([e], model.n_modes)(1.3, q)
        assert np.all(np.isfinite(force)) and np.all(np.isfinite(torque)) and np.abs(torque).max() > 0


@pytest.mark.parametrize("name", sorted(registered()))
def test_every_registered_effector_keeps_the_contract(name, model2):
    """Mass properties, momentum, energy, derivatives and torque at a state; settings with units and ranges in a
    section; rules and drivers on its own keys; docstrings (every effector the registry holds, entry points
    included)."""
    _check_contract(registered()[name], model2)


def test_the_dipole_keeps_the_contract(dipole, model2):
    _check_contract(dipole, model2)


def _m_cross_b(quaternions: np.ndarray) -> np.ndarray:
    """m x R^T B_ref recomputed here: B_ref = (0, -B_0 (R_E / r)^3, 0), R from each quaternion."""
    b_ref = np.array([0.0, -field_strength(ALTITUDE), 0.0])
    return np.array([np.cross(DIPOLE, quat_to_matrix(q).T @ b_ref) for q in quaternions])


def _dipole_run(model, method="nonlinear", compile="auto", t_final=20.0):
    opts = RunOptions(simulation=SimulationOptions(t_final=t_final, method=method, compile=compile),
                      loop=ControlLoop(rate_hz=10.0), initial=InitialState(attitude_deg=ATTITUDE),
                      disturbances=Disturbances(orbit_altitude_km=ALTITUDE),
                      effector_settings=(("magnetic_dipole", DipoleSettings(residual_dipole=DIPOLE)),))
    return simulate(model, _quiet(), None, opts)


@pytest.mark.parametrize("loop", ["python", "compiled"])
def test_the_dipole_torque_equals_m_cross_b_on_the_python_and_the_compiled_loop(dipole, model2, loop):
    """The recorded external torque is m x B at every control instant, and it acts: the whole system's inertial
    angular momentum changes by the integral of R T (the gravity gradient is on too: its part is recorded
    with it; the trapezoid over 0.1 s samples of a slowly turning body is good to ~1e-6 of the change)."""
    res = _dipole_run(model2, compile="never" if loop == "python" else "always")
    assert res.loop == loop
    n = Disturbances(orbit_altitude_km=ALTITUDE).orbit_rate
    from flexsat.hardware.disturbances import gravity_gradient

    inertia = model2.attitude_matrices()[0][:3, :3]
    expected = _m_cross_b(res.quaternion) + np.array([gravity_gradient(n, t, q, inertia)
                                                      for t, q in zip(res.t, res.quaternion, strict=True)])
    recorded = res.disturbance_torque
    assert np.abs(recorded - expected).max() <= 1e-15 * np.abs(expected).max() + 1e-20
    assert np.abs(_m_cross_b(res.quaternion)).max() > 5e-4  # the dipole's part: ~1e-3 N m
    inertial = np.einsum("kij,kj->ki", quat_to_matrix(res.quaternion), recorded)
    change = res.angular_momentum_inertial[-1] - res.angular_momentum_inertial[0]
    integral = np.trapezoid(inertial, res.t, axis=0)
    assert np.abs(change - integral).max() <= 1e-5 * np.abs(integral).max()


def test_the_dipole_cannot_vanish_on_the_linear_loop(dipole, model2):
    """The old hazard: a new effector whose ``constant`` flag was forgotten ran on the compiled linear loop with
    only [disturbances] torque held, its own torque dropped. Now constancy is derived from the symbolic force:
    the dipole's depends on the attitude, so the run leaves the compiled linear loop (the Python loop holds the
    generated torque) and the torque acts: the body rate grows by I^-1 times its integral."""
    res = _dipole_run(model2, method="linear", compile="always")
    assert res.loop == "python"
    held = res.disturbance_torque
    assert np.abs(held - _m_cross_b(res.quaternion)).max() > 0  # the gravity gradient is in it too
    quiet = _dipole_run(model2, method="linear", t_final=0.1)  # the rate it starts at (zero)
    assert not quiet.body_rate[0].any()
    inertia = model2.attitude_matrices()[0][:3, :3]
    predicted = np.linalg.solve(inertia, np.sum(held[:-1], axis=0) * 0.1)
    assert np.abs(res.body_rate[-1] - predicted).max() <= 0.05 * np.abs(predicted).max()
    assert np.abs(res.body_rate[-1]).max() > 1e-5


class ConstantBias(Effector):
    """A test effector: a constant torque declared with no flag (its force depends on its data alone)."""

    name = block = "constant_bias"
    section, keys = "disturbances", ("torque",)

    @classmethod
    def from_settings(cls, settings, sections, inertia):
        """Twice [disturbances] torque, when it is set."""
        return cls() if any(settings.torque) else None

    @classmethod
    def example(cls):
        """The one instance."""
        return cls()

    def data(self):
        """Its torque, N m."""
        return [np.array([[0.0], [0.002], [0.0]])]

    def force(self, s):
        """(None, T)."""
        return None, s.p[0]


def test_a_constant_new_torque_is_held_on_the_compiled_linear_loop(monkeypatch, model2):
    """The other way round: an effector whose force depends on its data alone is derived constant, stays on the
    compiled linear loop and its torque is held there with [disturbances] torque (the sum of both), as the
    Python loop holds it."""
    monkeypatch.setitem(EFFECTORS, "constant_bias", ConstantBias)
    opts = RunOptions(simulation=SimulationOptions(t_final=5.0, method="linear", compile="always"),
                      loop=ControlLoop(rate_hz=10.0),
                      disturbances=Disturbances(torque=(0.001, 0.0, 0.0)))
    hw = Hardware.build(model2, opts.simulation, opts.loop, opts.actuators, opts.sensors, opts.estimator,
                        opts.disturbances)
    assert hw.constant and np.array_equal(hw.constant_torque, [0.001, 0.002, 0.0])
    compiled = simulate(model2, _quiet(), None, opts)
    python = simulate(model2, _quiet(), None, RunOptions(
        simulation=SimulationOptions(t_final=5.0, method="linear", compile="never"), loop=opts.loop,
        disturbances=opts.disturbances))
    assert compiled.loop == "compiled" and python.loop == "python"
    assert np.abs(compiled.body_rate - python.body_rate).max() <= 1e-12 * np.abs(python.body_rate).max()
    assert python.body_rate[-1, 1] > 0 and python.body_rate[-1, 0] > 0


def test_the_held_torque_is_the_formula_recomputed_here():
    """Hardware.torque_at (the symbolic forces evaluated, no numpy twin) equals T_c + A sin(2 pi f t) +
    3 n^2 c x (I c) written out here in numpy, bit for bit on random attitudes and times."""
    rng = np.random.default_rng(11)
    inertia = np.array([[700.0, 5.0, 1.0], [5.0, 800.0, -3.0], [1.0, -3.0, 1400.0]])
    dist = Disturbances(torque=(0.01, 0.0, -0.02), sinusoid_amplitude=(0.0, 0.3, 0.1), sinusoid_frequency_hz=2.7,
                        orbit_altitude_km=600.0)
    hw = Hardware(None, dist, inertia)
    n = dist.orbit_rate
    for _ in range(200):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        t = rng.uniform(0.0, 6000.0)
        c = quat_to_matrix(q).T @ np.array([-np.sin(n * t), 0.0, np.cos(n * t)])
        expected = (np.array(dist.torque) + np.array(dist.sinusoid_amplitude) * np.sin(2 * np.pi * 2.7 * t)
                    + 3 * n * n * np.cross(c, inertia @ c))
        assert np.allclose(hw.torque_at(t, q), expected, rtol=1e-13, atol=1e-17)
    assert not hasattr(Disturbances, "torque_at") and not hasattr(Disturbances, "constant")


def test_the_dipole_is_a_scenario_key_with_its_rules(dipole, tmp_path):
    """One module and one registry line make [disturbances] residual_dipole a key: parsed into the dipole's
    Settings, listed by describe_section with its unit and range, misspelt with a suggestion, refused without
    the orbit its field needs, out of range refused naming it, written in the resolved scenario."""
    sc = scenario_from_dict({"disturbances": {"orbit_altitude_km": 500.0, "residual_dipole": [0.0, 0.0, 5.0]}})
    assert dict(sc.effector_settings)["magnetic_dipole"] == DipoleSettings(residual_dipole=(0.0, 0.0, 5.0))
    assert sc.options.effector_settings == sc.effector_settings
    assert sc.to_dict()["disturbances"]["residual_dipole"] == [0.0, 0.0, 5.0]
    entry = next(d for d in describe_section("disturbances") if d["name"] == "residual_dipole")
    assert entry["unit"] == "A m^2" and entry["effector"] == "magnetic_dipole" and entry["range"][1] == 1e3
    with pytest.raises(ScenarioError, match=r"residual_dipol.*did you mean 'residual_dipole'"):
        scenario_from_dict({"disturbances": {"orbit_altitude_km": 500.0, "residual_dipol": [0.0, 0.0, 5.0]}})
    with pytest.raises(ScenarioError, match=r"\[disturbances\] residual_dipole = .*no effect: no orbit_altitude_km"):
        scenario_from_dict({"disturbances": {"residual_dipole": [0.0, 0.0, 5.0]}})
    with pytest.raises(ScenarioError, match=r"\[disturbances\] residual_dipole"):
        scenario_from_dict({"disturbances": {"orbit_altitude_km": 500.0, "residual_dipole": [0.0, 0.0, 5e3]}})
    assert sc.inactive_reason("disturbances", "residual_dipole") is None
    from flexsat.app.run import _drivers

    assert "[disturbances] residual_dipole = (0.0, 0.0, 5.0)" in _drivers(sc)


class _EntryPoints:
    """importlib.metadata.entry_points for the test: the given entry points of the group, and a count of calls."""

    def __init__(self, *points):
        self.points, self.calls = points, 0

    def __call__(self, group=None, **_):
        self.calls += 1
        return [p for p in self.points if p.group == group]


def _entry(name, value):
    return importlib.metadata.EntryPoint(name=name, value=value, group=registry.ENTRY_POINT_GROUP)


def test_an_entry_point_registers_the_dipole_read_once(monkeypatch):
    fake = _EntryPoints(_entry("magnetic_dipole", "tests.magnetic_dipole:MagneticDipole"))
    monkeypatch.setattr(importlib.metadata, "entry_points", fake)
    monkeypatch.setattr(registry, "_ENTRY_POINTS", None)
    assert registered()["magnetic_dipole"] is magnetic_dipole.MagneticDipole
    sc = scenario_from_dict({"disturbances": {"orbit_altitude_km": 500.0, "residual_dipole": [0.0, 0.0, 5.0]}})
    assert dict(sc.effector_settings)["magnetic_dipole"].residual_dipole == (0.0, 0.0, 5.0)
    assert "magnetic_dipole" not in EFFECTORS and fake.calls == 1


@pytest.mark.parametrize("value,reason", [("tests.no_such_module:Thing", "cannot be loaded (ModuleNotFoundError"),
                                          ("tests.magnetic_dipole:DipoleSettings", "is not a subclass"),
                                          ("tests.test_one_definition_eff:ConstantBias", "registered as 'dipole'")])
def test_a_broken_entry_point_is_a_clear_error_naming_it(monkeypatch, capsys, tmp_path, value, reason):
    """A scenario load names the entry point and why, every time (read once); the CLI prints one line, exit 2."""
    fake = _EntryPoints(_entry("dipole", value))
    monkeypatch.setattr(importlib.metadata, "entry_points", fake)
    monkeypatch.setattr(registry, "_ENTRY_POINTS", None)
    for _ in range(2):
        with pytest.raises(ValueError, match=rf"entry point dipole = '{value}' \(group flexsat.effectors\): .*"
                                             + reason.replace("(", r"\(")):
            scenario_from_dict({})
    assert fake.calls == 1
    from flexsat.cli.main import main

    assert main(["simulate", "slew_y_pd", "--t-final", "1", "--out", str(tmp_path / "out")]) == 2
    assert not (tmp_path / "out").exists()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "entry point dipole" in err[0], err


class Thrust(Effector):
    """A test effector: a constant body force on the hub (no torque)."""

    name = block = "thrust"
    section, keys = "disturbances", ("torque",)

    @classmethod
    def from_settings(cls, settings, sections, inertia):
        """On with [disturbances] torque."""
        return cls() if any(settings.torque) else None

    @classmethod
    def example(cls):
        """The one instance."""
        return cls()

    def data(self):
        """Its force, N."""
        return [np.array([[0.01], [0.0], [0.0]])]

    def force(self, s):
        """(F, None)."""
        return s.p[0], None


def test_a_body_force_pushes_the_linear_plant_as_the_nonlinear_one(monkeypatch, model2):
    """The linear plant is Equations linearised: an effector's constant body force is in its constant term c (it
    was refused there, held as a torque only), on the Python and the compiled linear loop, and pushes the hub as on
    the nonlinear plant."""
    monkeypatch.setitem(EFFECTORS, "thrust", Thrust)
    runs = {}
    for method, compile in (("linear", "never"), ("linear", "always"), ("nonlinear", "auto")):
        runs[method, compile] = simulate(model2, _quiet(), None, RunOptions(
            simulation=SimulationOptions(t_final=1.0, method=method, compile=compile), loop=ControlLoop(rate_hz=10.0),
            disturbances=Disturbances(torque=(0.001, 0.0, 0.0))))
    assert runs["linear", "never"].loop == "python" and runs["linear", "always"].loop == "compiled"
    v = runs["nonlinear", "auto"].velocity[-1, 0]
    assert v > 0  # pushed along x
    for key in (("linear", "never"), ("linear", "always")):
        assert abs(runs[key].velocity[-1, 0] - v) <= 1e-6 * v, key
