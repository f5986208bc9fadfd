"""The predicted RPE is the RPE the run computes: e minus its mean over windows of N = window_s / dt samples
(rev38 review).

For a stationary sampled error of autocovariance r(k) the average over a window's positions of
var(e_i - mean of the window) is exactly r(0) - (1 / N^2) sum_{i,j} r(i - j) = r(0) - (1 / N) sum_{|k| < N}
(1 - |k| / N) r(k); for the loop x_k+1 = A x_k + B w_k, r(k) = C A^k P C' (P the Lyapunov covariance). In the
PSD this is the kernel (sin(pi f N dt) / (N sin(pi f dt)))^2; the continuous sinc^2(pi f Dt) it replaces overstated
a 2-sample window's RPE by 27 % on the MEKF scenario (0.0983 against 0.0770 urad about x) and a 5-sample window's by
2 %.
"""

import numpy as np
import pytest

RIGID_PD = """name = "rigid_pd"
[model]
modes = 0
[controller]
type = "pd"
rate_hz = 10.0
bandwidth = 3.0
damping_ratio = 0.7
[simulation]
t_final = 100.0
"""


def _exact_rpe(a, b, c, n):
    """r(0) - (1/N) sum_{|k|<N} (1 - |k|/N) r(k), r(k) = C A^k P C', per output."""
    from scipy.linalg import solve_discrete_lyapunov

    p = solve_discrete_lyapunov(a, b @ b.T)
    rk, r = [], p
    for _ in range(n):
        rk.append(np.diag(c @ r @ c.T))
        r = a @ r
    rk = np.array(rk)
    weights = 1.0 - np.arange(n) / n
    kept = (rk[0] + 2 * (weights[1:, None] * rk[1:]).sum(axis=0)) / n
    return rk[0] - kept


@pytest.fixture(scope="module")
def loop(tmp_path_factory):
    """A fast rigid PD (3 rad/s) with white angle noise: a loop whose error has power up to the Nyquist rate."""
    from flexsat.controllers.jitter import steady_covariance
    from flexsat.controllers.margins import closed_loop_input, flown_closed_loop

    from flexsat.app.run import designed_controller
    from flexsat.app.scenario import load_scenario

    path = tmp_path_factory.mktemp("rigid") / "rigid_pd.toml"
    path.write_text(RIGID_PD)
    sc = load_scenario(path)
    controller, design, model = designed_controller(sc)
    lp = sc.controller.loop
    noise = np.r_[np.full(3, 1e-5), np.zeros(3)]
    dm, fb, flown, slots, a = flown_closed_loop(controller, design, model, lp.dt, lp.delay_steps, 0.0, hardware=sc,
                                                measurement_noise=noise)
    g, e = flown.noise["controller measurement"]
    b = closed_loop_input((flown.phi, flown.gamma, flown.h), fb, slots, g, e)
    c = np.zeros((3, a.shape[0]))
    c[:, :3] = np.eye(3)
    return a, b, c, dm.dt, np.diag(c @ steady_covariance(a, b) @ c.T)


@pytest.mark.parametrize("samples", [2, 3, 5, 10, 50])
def test_predicted_rpe_is_the_sampled_windows_rpe_from_the_autocovariance(loop, samples):
    from flexsat.controllers.jitter import output_spectrum, rpe_variance
    from flexsat.controllers.margins import frequency_grid

    a, b, c, dt, var = loop
    omega = np.r_[0.0, frequency_grid(dt, np.linalg.eigvals(a))]
    spec = output_spectrum(a, [b], c, dt, omega)
    got = rpe_variance(var, spec, samples * dt, dt)
    np.testing.assert_allclose(got, _exact_rpe(a, b, c, samples), rtol=2e-3)


@pytest.mark.parametrize("n", [4, 100])
@pytest.mark.parametrize("f0", [1.3, 5.0, 10.0, 13.7, 25.0, 500.0])
def test_a_line_keeps_the_sampled_kernel_share(f0, n):
    """A sinusoid sampled every dt: the mean over N samples of cos(w k dt + p) keeps, averaged over the phase,
    (sin(N w dt / 2) / (N sin(w dt / 2)))^2 of its variance (summed by hand here), in [0, 1] at any frequency:
    at the sample rate and its multiples (10, 500 Hz at 10 Hz) the samples are a constant and the mean keeps all
    (the ratio of two vanishing sincs gave 0.026 at 10 Hz and 5.1 at 500 Hz: a negative RPE variance, and flexsat
    noise failed with 'math domain error')."""
    from flexsat.controllers.jitter import window_sinc2

    dt = 0.1
    phases = np.linspace(0, 2 * np.pi, 4001)[:-1]
    k = np.arange(n)
    means = np.cos(2 * np.pi * f0 * dt * k[None, :] + phases[:, None]).mean(axis=1)
    kept = np.mean(means**2) / 0.5
    assert window_sinc2(f0, n * dt, dt) == pytest.approx(kept, rel=1e-9, abs=1e-12)
