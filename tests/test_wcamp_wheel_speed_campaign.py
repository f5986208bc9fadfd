"""The campaign over wheel speeds (issue 38): scenarios/campaign_wheel_imbalance.toml flown through
``flexsat campaign``, its jitter peaking where the imbalanced wheel's harmonic meets the closed loop's panel mode;
and the uniform dispersion of a three-vector that holds an axis (one wheel's speed dispersed, the others held)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from flexsat.app.dispersions import Dispersion
from flexsat.app.scenario import load_scenario
from flexsat.common.params import ParameterError

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = ROOT / "scenarios" / "campaign_wheel_imbalance.toml"
SPEED = "initial.wheel_speed_rpm.x"


def _closed_loop_modes_hz(scenario) -> tuple[np.ndarray, np.ndarray]:
    """The sampled closed loop's (controller, wheels, truth model) oscillatory poles: frequency |arg z| / (2 pi dt),
    Hz, and damping ratio -ln|z| / (2 pi f dt)."""
    from flexsat.controllers.margins import flown_closed_loop

    from flexsat.app.run import designed_controller

    controller, design, truth = designed_controller(scenario)
    dt = scenario.controller.loop.dt
    z = np.linalg.eigvals(flown_closed_loop(controller, design, truth, dt, hardware=scenario)[-1])
    z = z[z.imag > 0]
    f = np.angle(z) / (2 * np.pi * dt)
    return f, -np.log(np.abs(z)) / (2 * np.pi * f * dt)


@pytest.mark.slow
def test_the_jitter_peaks_at_the_wheel_speed_whose_harmonic_meets_the_closed_loop_panel_mode(tmp_path, capsys):
    pytest.importorskip("dask.distributed")
    from flexsat.cli.main import main

    out = tmp_path / "campaign"
    assert main(["campaign", str(SCENARIO), "--runs", "30", "--seed", "1", "--out", str(out)]) == 0
    with (out / "runs.csv").open() as fh:
        rows = [r for r in csv.DictReader(fh)]
    assert len(rows) == 30 and {r["status"] for r in rows} == {"ok"}
    rpm = np.array([float(r[SPEED]) for r in rows])
    assert {r["initial.wheel_speed_rpm.y"] for r in rows} == {"0.0"} == {r["initial.wheel_speed_rpm.z"] for r in rows}
    assert 42.0 <= rpm.min() and rpm.max() <= 66.0
    harmonic = rpm / 60.0  # Omega / (2 pi), Hz
    # the band's one lightly damped closed-loop mode (AS(1,1), the model's 0.912 Hz panel mode with the loop on)
    freq, zeta = _closed_loop_modes_hz(load_scenario(SCENARIO))
    inband = (freq > harmonic.min()) & (freq < harmonic.max()) & (zeta < 0.1)
    assert inband.sum() == 1
    mode = float(freq[inband][0])
    nearest = int(np.argmin(np.abs(harmonic - mode)))
    ends = [int(np.argmin(harmonic)), int(np.argmax(harmonic))]
    for metric in ("rpe_deg", "ape_deg", "rms_pointing_error_deg"):
        jitter = np.array([float(r[metric]) for r in rows])
        assert int(np.argmax(jitter)) == nearest, (metric, harmonic[np.argmax(jitter)], mode)
        assert jitter[nearest] > 5.0 * jitter[ends].max(), metric
    assert (out / "wheel_speed.png").read_bytes()[:4] == b"\x89PNG"
    printed = capsys.readouterr().out
    peak = rows[nearest]
    assert (f"jitter peak: rpe_deg {float(peak['rpe_deg']):.4g} deg at run {peak['run']}, {SPEED} = "
            f"{float(peak[SPEED]):.4g} rpm") in printed
    from flexsat.app.run import build_model

    model = build_model(load_scenario(SCENARIO))[1]
    panel = model.omega[list(model.mode_labels).index("AS(1,1)")] / (2 * np.pi)
    assert abs(panel - mode) < 0.01 * mode and f"the model's modes there: AS(1,1) {panel:.4g} Hz" in printed
    assert any(line.split()[0] == "rpe_deg" for line in printed.splitlines())


def test_a_uniform_three_vector_dispersion_holds_an_axis_given_low_equal_to_high():
    item = Dispersion(key="initial.wheel_speed_rpm", dist="uniform", low=(42.0, 0.0, -5.0), high=(66.0, 0.0, -5.0))
    draws = np.array([item.draw(np.random.default_rng(k), (54.0, 0.0, -5.0)) for k in range(200)])
    assert np.all(draws[:, 1] == 0.0) and np.all(draws[:, 2] == -5.0)
    assert 42.0 <= draws[:, 0].min() < 45.0 and 63.0 < draws[:, 0].max() <= 66.0


@pytest.mark.parametrize("low,high", [((42.0, 0.0, 0.0), (66.0, -1.0, 0.0)), ((42.0, 0.0, 0.0), (42.0, 0.0, 0.0)),
                                      (2.0, 2.0)])
def test_a_uniform_dispersion_still_needs_low_below_high_somewhere_and_never_above(low, high):
    with pytest.raises(ParameterError, match="low < high"):
        Dispersion(key="initial.wheel_speed_rpm", dist="uniform", low=low, high=high)


def test_the_shipped_wheel_speed_campaign_disperses_the_imbalanced_wheel_only():
    from flexsat.app.campaign import imbalanced_speed_columns

    scenario = load_scenario(SCENARIO)
    assert scenario.dispersions.columns == (SPEED, "initial.wheel_speed_rpm.y", "initial.wheel_speed_rpm.z")
    assert imbalanced_speed_columns(scenario) == (SPEED,)
    # the speed limit just above the band (exp-rk4's substeps follow it) and every draw within it
    assert 66.0 <= scenario.actuators.max_speed_rpm <= 1.1 * 66.0


def test_a_campaign_without_an_imbalanced_wheel_has_no_wheel_speed_columns():
    from flexsat.app.campaign import imbalanced_speed_columns

    assert imbalanced_speed_columns(load_scenario(ROOT / "scenarios" / "campaign_slew_y.toml")) == ()
