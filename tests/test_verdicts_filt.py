"""Issue 35, structural filters (``[controller] filters``, flexsat.controllers.filters): a notch's depth and a
lowpass's gain measured on the loop's frequency response against the Tustin-prewarp identity
H_d(exp(j w dt)) = H(j w); the bilinear map of every other frequency against the continuous prototype;
the estimator fed the filtered command (the separation principle: the loop's poles hold the Kalman
filter's (I - L H) Phi); the simulated loop equal to closed_loop_matrix's; the compiled and Python loops
equal; refusals naming ``[controller] filters[i].key``."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from flexsat.controllers.design import design_model
from flexsat.controllers.filters import CommandFilter, FilterSpec, series
from flexsat.controllers.lqr import LQR
from flexsat.controllers.margins import closed_loop_matrix, loop_response
from flexsat.controllers.mpc import MPC
from flexsat.controllers.open_loop import OpenLoop
from flexsat.controllers.pd import RigidPD

from flexsat import (
    ControlLoop,
    InitialState,
    RunOptions,
    SimulationOptions,
    Slew,
    reduced_model,
    solve_global_modes,
)
from flexsat import simulate as run
from flexsat.model.interface import ControlContext

DT = 0.1
SLEW = Slew(axis=(0.3, 1.0, 0.2), angle_deg=30.0, duration=12.0)
NOTCH = FilterSpec("notch", 1.3, width_hz=0.4, depth_db=17.0)


@pytest.fixture(scope="module")
def model3(table2):
    return reduced_model(solve_global_modes(table2, 7, 3), 3)


def _reset(controller, model, filters=(), delay=0):
    controller.reset(ControlContext(model, DT, np.ones(3), SLEW, delay_steps=delay, filters=tuple(filters)))
    return controller


def _db(loop):
    """|L_ii| in dB, each axis (the diagonal: the symmetric spacecraft's off-diagonal terms may be zero)."""
    return 20 * np.log10(np.abs(np.diagonal(loop, axis1=1, axis2=2)))


@pytest.mark.parametrize("make", [RigidPD, lambda: LQR(modal_feedback="truth")], ids=["pd", "lqr-full-state"])
def test_notch_depth_measured_on_the_loop_response(model3, make):
    """|L_with(e^jwT)| / |L_without| at frequency_hz is depth_db (to 1e-6 dB): Tustin prewarped at f maps
    s = j 2 pi f onto z = exp(j 2 pi f dt) exactly, and H(j w) = zeta_z / zeta_p = 10^(-depth/20); unity
    (0 dB) at DC and at the Nyquist rate (H(0) = H(inf) = 1). A static law: L_with = H L_without."""
    dm = design_model(model3, DT)
    plain = _reset(make(), model3).feedback()
    filtered = _reset(make(), model3, (NOTCH,)).feedback()
    w = 2 * np.pi * np.array([NOTCH.frequency_hz, 1e-7, 0.5 / DT])
    ratio = _db(loop_response(dm, filtered, w)) - _db(loop_response(dm, plain, w))
    assert np.all(np.abs(ratio[0] + NOTCH.depth_db) < 1e-6), ratio[0]
    assert np.all(np.abs(ratio[1:]) < 1e-6), ratio[1:]


@pytest.mark.parametrize("order, damping, expected_db", [(1, None, 20 * np.log10(np.sqrt(0.5))),
                                                         (2, 0.35, -20 * np.log10(2 * 0.35))])
def test_lowpass_gain_at_its_frequency_on_the_loop(model3, order, damping, expected_db):
    """Order 1: -3.0103 dB (1 / sqrt 2) at f; order 2: 1 / (2 zeta) at f (prewarped: exact in the sampled
    loop, to 1e-9 dB); 0 dB at DC."""
    spec = FilterSpec("lowpass", 2.2, order=order, damping=damping)
    dm = design_model(model3, DT)
    w = 2 * np.pi * np.array([spec.frequency_hz, 1e-7])
    ratio = (_db(loop_response(dm, _reset(RigidPD(), model3, (spec,)).feedback(), w))
             - _db(loop_response(dm, _reset(RigidPD(), model3).feedback(), w)))
    assert np.all(np.abs(ratio[0] - expected_db) < 1e-9), ratio[0]
    assert np.all(np.abs(ratio[1]) < 1e-9)


def test_tustin_prewarp_maps_every_frequency_to_the_prototype():
    """The bilinear transform s = k (z - 1) / (z + 1), k = w_f / tan(w_f dt / 2): at z = exp(j W dt) the discrete
    filter is the continuous H(s) at s = j k tan(W dt / 2) (Oppenheim & Schafer, Sect. 7.1.2), at every W; the
    cascade is the product of its filters."""
    specs = (NOTCH, FilterSpec("lowpass", 3.1, order=1), FilterSpec("lowpass", 0.7, damping=0.9))
    cascade = CommandFilter.build(specs, DT)
    big_w = 2 * np.pi * np.array([0.01, 0.3, 1.0, 1.3, 2.9, 4.5])
    expected = np.ones(big_w.size, dtype=complex)
    for spec in specs:
        wf = 2 * np.pi * spec.frequency_hz
        s = 1j * wf / np.tan(wf * DT / 2) * np.tan(big_w * DT / 2)
        num, den = spec.continuous()
        expected *= np.polyval(num, s) / np.polyval(den, s)
    assert np.max(np.abs(cascade.response(big_w) - expected)) < 1e-12
    # the notch's formulas: zeta_p = width / (2 f), zeta_z = zeta_p 10^(-depth / 20)
    num, den = NOTCH.continuous()
    w = 2 * np.pi * NOTCH.frequency_hz
    assert np.allclose([den[1], num[1]], [2 * w * 0.4 / 2.6, 2 * w * 0.4 / 2.6 * 10 ** (-17 / 20)], rtol=1e-14)


@pytest.mark.parametrize("make", [LQR, lambda: MPC(horizon=10)], ids=["lqg", "mpc"])
def test_the_kalman_filter_is_fed_the_filtered_command(model3, make):
    """The separation principle: with the estimator's prior fed the command the plant really gets (the filter's
    output), the estimation error obeys e+ = Phi (I - L H) e, so the loop's poles include the Kalman filter's
    eig((I - L H) Phi) exactly; with the filter put after a law whose estimator is fed the unfiltered command
    they do not (the test can fail)."""
    dm = design_model(model3, DT)
    specs = (NOTCH, FilterSpec("lowpass", 3.0))
    lqg = _reset(make(), model3, specs)
    kf = lqg.observer.kf
    estimator = np.linalg.eigvals((np.eye(dm.n_states) - kf.gain @ kf.h) @ dm.phi)
    poles = np.linalg.eigvals(closed_loop_matrix(dm, lqg.feedback()))
    assert np.max(np.abs(poles)) < 1.0  # the default's LQG with a notch and a lowpass stays stable

    def nearest(p, z):
        return np.min(np.abs(p[:, None] - z[None, :]), axis=0)

    assert np.max(nearest(poles, estimator)) < 1e-8
    wrong = series(_reset(make(), model3).feedback(), lqg.command_filter)  # estimator fed the unfiltered command
    assert np.max(nearest(np.linalg.eigvals(closed_loop_matrix(dm, wrong)), estimator)) > 1e-4


def test_default_lqg_with_a_notch_stays_stable():
    """The default scenario's LQG with a 20 dB notch at 3.705 Hz (AS(3,1)'s alias of the PD baseline) in its
    loop: the sampled closed loop on its design model is stable (margins computed)."""
    from flexsat.app.run import scenario_margins
    from flexsat.app.scenario import default_scenario

    sc = default_scenario()
    loop = dataclasses.replace(sc.controller.loop, filters=(FilterSpec("notch", 3.705, width_hz=1.0, depth_db=20.0),))
    out = scenario_margins(dataclasses.replace(sc, controller=dataclasses.replace(sc.controller, loop=loop)))
    assert out["design"]["closed_loop_stable"] and out["design"]["closed_loop_spectral_radius"] < 1.0
    assert out["structural_filter"]["filters"][0]["frequency_hz"] == 3.705


@pytest.mark.parametrize("make", [RigidPD, LQR], ids=["pd", "lqg"])
def test_simulated_loop_with_a_filter_is_closed_loop_matrix(model3, make):
    """The linear plant's run of the PD (and the LQG: its Kalman prior fed the filtered command) with a notch and
    a lowpass, from a small attitude offset at rest: its sampled attitude is the propagation x_k+1 = A_cl x_k of
    closed_loop_matrix (plant, last input, controller and filter states zero at t = 0) to 1e-5 of its size (the
    feed-forward's omega x I omega, second order in the rates, is the rest); without the filter in A_cl it is
    not (the filter moves the response by far more)."""
    specs = (NOTCH, FilterSpec("lowpass", 2.0, order=1))
    theta0 = np.array([2e-5, -1e-5, 3e-5])  # rad
    opts = RunOptions(simulation=SimulationOptions(t_final=30.0, method="linear", compile="never"),
                      loop=ControlLoop(rate_hz=1 / DT, torque_limit=10.0, filters=specs),
                      initial=InitialState(attitude_deg=tuple(np.degrees(theta0))))
    result = run(model3, make(), Slew(angle_deg=0.0, duration=30.0), opts)
    from flexsat.common.rotations import quat_to_rotvec

    simulated = quat_to_rotvec(result.quaternion)
    dm = design_model(model3, DT)

    def propagated(fb):
        a = closed_loop_matrix(dm, fb)
        x = np.zeros(a.shape[0])
        x[:3] = theta0
        out = []
        for _ in range(simulated.shape[0]):
            out.append(x[:3].copy())
            x = a @ x
        return np.array(out)

    scale = np.abs(simulated).max()
    assert np.max(np.abs(propagated(_reset(make(), model3, specs).feedback()) - simulated)) < 1e-5 * scale
    assert np.max(np.abs(propagated(_reset(make(), model3).feedback()) - simulated)) > 1e-3 * scale


@pytest.mark.parametrize("make", [RigidPD, LQR, lambda: LQR(integral=True), OpenLoop],
                         ids=["pd", "lqg", "lqg-integral", "open-loop"])
def test_compiled_and_python_loops_agree_with_filters(model3, make, loop_cache):
    """The compiled stage's filter (casadi, the same filter_step) against the Python loop's (numpy): the run's
    series agree to 1e-10 of their size (the compiled-loop tests' tolerance)."""
    from flexsat.dynamics.stepper import _compiler

    if _compiler() is None:
        pytest.skip("no C compiler on this machine")
    specs = (NOTCH, FilterSpec("lowpass", 4.0, order=1))
    out = []
    for compile in ("auto", "never"):
        opts = RunOptions(simulation=SimulationOptions(t_final=20.0, compile=compile),
                          loop=ControlLoop(rate_hz=10.0, torque_limit=0.5, filters=specs))
        out.append(run(model3, make(), SLEW, opts))
    fast, ref = out
    assert fast.loop == "compiled" and ref.loop == "python"
    for name in ("quaternion", "body_rate", "modal", "torque", "torque_command", "tip_points"):
        a, b = getattr(fast, name), getattr(ref, name)
        assert np.max(np.abs(a - b)) <= 1e-10 * max(np.abs(b).max(), 1e-300), name
    # and the filter is in the run: the command differs from the unfiltered run's
    opts = RunOptions(simulation=SimulationOptions(t_final=20.0, compile="never"),
                      loop=ControlLoop(rate_hz=10.0, torque_limit=0.5))
    plain = run(model3, make(), SLEW, opts)
    assert np.max(np.abs(plain.torque_command - ref.torque_command)) > 1e-3 * np.abs(ref.torque_command).max()


BAD = [
    ('{ type = "notch", frequency_hz = 5.0, width_hz = 1.0, depth_db = 20.0 }', "filters[0].frequency_hz",
     "Nyquist"),
    ('{ type = "notch", frequency_hz = 3.0, width_hz = 1.0, depth_db = 0.0 }', "filters[0].depth_db", "(0, 300]"),
    ('{ type = "notch", frequency_hz = 3.0, width_hz = 1.0, depth_db = -6.0 }', "filters[0].depth_db", "(0, 300]"),
    ('{ type = "notch", frequency_hz = 3.0, width_hz = 0.0, depth_db = 20.0 }', "filters[0].width_hz", "(0, "),
    ('{ type = "bandstop", frequency_hz = 3.0 }', "filters[0].type", "notch, lowpass"),
    ('{ type = "notch", frequency_hz = 3.0, width = 1.0, depth_db = 20.0 }', "filters[0].width", "width_hz"),
    ('{ type = "lowpass", frequency_hz = 3.0, order = 3 }', "filters[0].order", "1..2"),
    ('{ type = "lowpass", frequency_hz = 3.0, order = 1, damping = 0.5 }', "filters[0].damping", "first-order"),
    ('{ type = "lowpass", frequency_hz = 3.0, depth_db = 3.0 }', "filters[0].depth_db", "not a key"),
    ('{ type = "notch", frequency_hz = 3.0, depth_db = 20.0 }', "filters[0].width_hz", "required"),
    ('{ frequency_hz = 3.0 }', "filters[0].type", "required"),
]


@pytest.mark.parametrize("entry, key, reason", BAD, ids=[b[1] + "-" + str(i) for i, b in enumerate(BAD)])
def test_bad_filters_refused_naming_the_key(tmp_path, capsys, entry, key, reason):
    """One line on stderr, exit 2, naming the file, ``[controller] filters[i].key`` and what is allowed."""
    from flexsat.cli.main import main

    path = tmp_path / "s.toml"
    path.write_text(f'[controller]\ntype = "pd"\nfilters = [{{ type = "lowpass", frequency_hz = 1.0 }}, {entry}]\n'
                    .replace("filters[0]", "filters[1]"))
    assert main(["margins", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert f"{path}: [controller] {key.replace('[0]', '[1]')} = " in err and reason in err, err


def test_a_controller_that_does_not_filter_is_refused(model3):
    """A user's controller (no reset_filter / filtered) given [controller] filters: refused, not ignored."""
    from flexsat.model.interface import ControlOutput

    class Mine:
        name = "mine"

        def reset(self, context):
            pass

        def __call__(self, t, meas, ref):
            return ControlOutput(torque=np.zeros(3))

    opts = RunOptions(simulation=SimulationOptions(t_final=1.0), loop=ControlLoop(filters=(NOTCH,)))
    with pytest.raises(ValueError, match=r"filters = .*'mine' does not apply structural filters"):
        run(model3, Mine(), SLEW, opts)


def test_filter_statespace_interconnects_with_the_plant_by_name(model3):
    """CommandFilter.to_statespace: a discrete python-control system T_cmd_* -> T_* (the plant's input names);
    interconnected with the ZOH plant it is the plant with the filter in series: its response at f is the
    plant's times the notch's depth."""
    import control

    filt = CommandFilter.build((NOTCH,), DT)
    fs = filt.to_statespace()
    assert fs.input_labels == ["T_cmd_x", "T_cmd_y", "T_cmd_z"] and fs.output_labels == ["T_x", "T_y", "T_z"]
    plant = control.c2d(model3.to_statespace(translation=False), DT, method="zoh")
    both = control.interconnect([fs, plant], inplist=fs.input_labels, outlist=plant.output_labels)
    w = 2 * np.pi * NOTCH.frequency_hz
    z = np.exp(1j * w * DT)
    coupled = np.abs(plant(z)) > 1e-12  # the symmetric spacecraft's zero entries aside
    assert coupled.sum() >= 3
    ratio = np.abs(both(z))[coupled] / np.abs(plant(z))[coupled]
    assert np.allclose(ratio, 10 ** (-NOTCH.depth_db / 20), rtol=1e-9)
