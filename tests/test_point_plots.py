"""The pointing error's spectrum and plots (issue 38): pointing_psd against known spectra (white noise, a sinusoid),
the RPE against the window, ``simulate --plots``, and the replay's line of sight against R b from the time series."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from flexsat.cli.main import main
from flexsat.sim.pointing import cumulative_rms, pointing_psd, rpe_by_window

from .test_point_indices import POINTING, SMALL


def test_white_noise_psd_is_2_sigma2_h_and_its_integral_the_variance():
    """One-sided PSD of white noise of variance s^2 sampled every h: 2 s^2 h flat; its integral s^2."""
    rng = np.random.default_rng(11)
    h, sigma = 0.1, 2e-6
    t = np.arange(40_000) * h
    x = sigma * rng.standard_normal((t.size, 2))
    f, psd = pointing_psd(t, x)
    assert f[-1] == pytest.approx(0.5 / h) and psd.shape == (f.size, 2)
    assert np.mean(psd[1:-1], axis=0) == pytest.approx(2 * sigma**2 * h, rel=0.02)
    assert cumulative_rms(f, psd)[-1] == pytest.approx(np.sqrt(np.mean(x**2, axis=0)), rel=0.02)


def test_sinusoid_psd_peaks_at_its_frequency_with_its_power():
    """a sin(2 pi f0 t): the peak at f0, the cumulative RMS steps from ~0 to a / sqrt 2 across it."""
    h, a, f0 = 0.1, 5e-6, 0.8
    t = np.arange(20_000) * h
    f, psd = pointing_psd(t, a * np.sin(2 * np.pi * f0 * t))
    assert f[np.argmax(psd)] == pytest.approx(f0, abs=f[1])
    cum = cumulative_rms(f, psd)
    assert cum[-1] == pytest.approx(a / np.sqrt(2), rel=0.01)
    assert cum[f < 0.7 * f0][-1] < 0.01 * a


def test_rpe_against_the_window_of_a_sinusoid():
    """Windows of whole periods: the RPE's 1 sigma is the sine's RMS a / sqrt 2; windows far shorter than a period
    see a near-constant error: RPE -> 0."""
    h, a = 0.1, 1.0
    t = np.arange(2001) * h
    rpe = rpe_by_window(t, a * np.sin(2 * np.pi * t / 4.0)[:, None], 0.0, np.array([0.2, 4.0, 20.0]))
    assert rpe[1, 0] == pytest.approx(a / np.sqrt(2), rel=1e-9) and rpe[2, 0] == pytest.approx(a / np.sqrt(2))
    assert rpe[0, 0] < 0.1 * a


def test_simulate_plots_writes_the_pointing_figure_with_the_run(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text(SMALL + POINTING)
    assert main(["simulate", str(path), "--out", str(tmp_path / "a")]) == 0
    assert not (tmp_path / "a" / "pointing.png").exists()
    assert main(["simulate", str(path), "--plots", "--out", str(tmp_path / "b")]) == 0
    capsys.readouterr()
    png = (tmp_path / "b" / "pointing.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000


def test_replay_draws_the_line_of_sight_and_its_indices(tmp_path, capsys):
    """world/boresight is R b (scipy's rotation of the run's quaternions) from the hub centre, the trace its tip's
    path; the indices' scalars are the summary's, in µrad."""
    rerun_chunk = pytest.importorskip("rerun.chunk")
    path = tmp_path / "s.toml"
    path.write_text(SMALL + POINTING)
    assert main(["simulate", str(path), "--out", str(tmp_path / "o"), "--rerun", str(tmp_path / "r.rrd")]) == 0
    capsys.readouterr()
    ts = np.load(tmp_path / "o" / "timeseries.npz")
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    ent: dict = {}
    for chunk in rerun_chunk.RrdReader(str(tmp_path / "r.rrd")).stream().to_chunks():
        rb = chunk.to_record_batch()
        for name in rb.schema.names:
            ent.setdefault((chunk.entity_path, name), []).extend(rb.column(name).to_pylist())
    b = np.array([1.0, 0.0, 1.0]) / np.sqrt(2.0)
    vectors = np.array([v[0] for v in ent[("/world/boresight", "Arrows3D:vectors")]])
    expected = Rotation.from_quat(ts["quaternion"]).apply(b)
    length = np.linalg.norm(vectors, axis=1)
    assert np.allclose(vectors / length[:, None], expected, atol=1e-6) and np.ptp(length) < 1e-5 * length[0]
    trace = np.array(ent[("/world/boresight_trace", "LineStrips3D:strips")][0][0])
    assert np.allclose(trace, ts["position"] + length[0] * expected, atol=1e-5 * length[0])
    for name in ("ape", "rpe", "pde"):
        logged = ent[(f"/plots/boresight/indices/{name}", "Scalars:scalars")][0][0]
        assert logged == pytest.approx(1e6 * np.deg2rad(summary["metrics"][f"{name}_deg"]), rel=1e-6)
    from .test_telemetry import _view_names

    assert "Boresight error and indices (µrad)" in _view_names(tmp_path / "r.rrd")
