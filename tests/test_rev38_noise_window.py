"""flexsat noise's RPE windows are the run's: two control intervals or more (rev38 review).

Before: `[pointing] window_s = 0.05` on a 10 Hz loop, which `flexsat simulate` refuses, was predicted (an RPE for
a window of under one sample), and with a sinusoid the kept share above 1 gave a negative variance and 'math
domain error'; the RPE curve's windows under a control interval (0.1 s on a 2 Hz loop) came out NaN.
"""

import warnings

import numpy as np
import pytest

from flexsat.cli.main import main

RIGID = """name = "rigid_sin"
[model]
modes = 0
[controller]
type = "pd"
rate_hz = {rate}
bandwidth = 0.1
damping_ratio = 0.7
[disturbances]
sinusoid_amplitude = [0.0, 1e-3, 0.0]
sinusoid_frequency_hz = 0.33
[simulation]
t_final = 100.0
"""


@pytest.mark.parametrize("window", [0.05, 0.1, 0.19])
def test_window_under_two_samples_is_refused_as_the_run_refuses_it(tmp_path, capsys, window):
    path = tmp_path / "s.toml"
    path.write_text(RIGID.format(rate=10.0) + f"[pointing]\nwindow_s = {window}\ndrift_interval_s = {window}\n")
    assert main(["noise", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"[pointing] window_s = {window:g}" in err[0] and "at least two" in err[0]
    assert main(["simulate", str(path), "--out", str(tmp_path / "o")]) == 2  # the same refusal
    assert capsys.readouterr().err.strip().splitlines()[-1].split(": ", 2)[-1] == err[0].split(": ", 2)[-1]


def test_rpe_curve_holds_windows_of_two_samples_or_more_all_finite(tmp_path):
    from flexsat.app.noise import predict_noise
    from flexsat.app.scenario import load_scenario

    path = tmp_path / "s.toml"
    path.write_text(RIGID.format(rate=2.0))
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        pred = predict_noise(load_scenario(path))
    windows, rpe = pred.rpe_curve
    assert windows.min() >= 1.0 - 1e-9 and windows.size > 30
    assert np.all(np.isfinite(rpe)) and np.all(rpe >= 0)
    assert np.all(rpe[:, 1] <= pred.sigma_rad[1] * (1 + 1e-12))
