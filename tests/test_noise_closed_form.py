"""The jitter machinery (flexsat.controllers.jitter on the flown loop of flexsat.controllers.margins) against the
closed form of a rigid double integrator under a sampled PD with white angle noise (issue 38).

Derivation (per axis; the PD's v = -I (w_n^2 e + 2 zeta w_n e') makes each axis theta'' = a, whatever the
inertia): the zero-order hold of h gives theta_k+1 = theta_k + h w_k + h^2 a_k / 2, w_k+1 = w_k + h a_k with
a_k = -k_p (theta_k + v_k) - k_d w_k, k_p = w_n^2, k_d = 2 zeta w_n, v_k white of variance sigma^2. From v to theta,

    H(z) = c (z + 1) / (z^2 + a1 z + a2),   c = -k_p h^2 / 2,
    a1 = (k_p h^2 + 2 k_d h - 4) / 2,   a2 = (2 + k_p h^2 - 2 k_d h) / 2.

With D(z) s = w (w unit white) and theta = c (s_k+1 + s_k) sigma, the Yule-Walker equations of the AR(2) s give
r0 = (1 + a2) / ((1 - a2)((1 + a2)^2 - a1^2)), r1 = -a1 r0 / (1 + a2), so

    var theta = 2 c^2 sigma^2 (r0 + r1) = 2 c^2 sigma^2 / ((1 - a2)(1 + a1 + a2)),

and 1 + a1 + a2 = k_p h^2, 1 - a2 = h (2 k_d - k_p h) / 2:

    sigma_theta^2 = sigma^2 k_p h / (2 k_d - k_p h)

(as h -> 0, sigma^2 w_n h / (4 zeta): white noise of two-sided PSD sigma^2 h through w_n^2 / (s^2 + 2 zeta w_n s +
w_n^2)). The RPE's integral is checked against scipy.integrate.quad of the same H (its PSD 2 h sigma^2 |H|^2).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

SIGMA = 1e-5  # rad, the angle noise


RIGID_PD = """name = "rigid_pd"
[model]
modes = 0
[controller]
type = "pd"
rate_hz = 10.0
bandwidth = 0.3
damping_ratio = 0.7
[simulation]
t_final = 100.0
"""


@pytest.fixture(scope="module")
def rigid_pd(tmp_path_factory):
    """A rigid spacecraft (modes = 0) under a PD (no filter): (scenario, controller, design, model)."""
    from flexsat.app.run import designed_controller
    from flexsat.app.scenario import load_scenario

    path = tmp_path_factory.mktemp("rigid") / "rigid_pd.toml"
    path.write_text(RIGID_PD)
    sc = load_scenario(path)
    controller, design, model = designed_controller(sc)
    assert model.n_modes == 0
    return sc, controller, design, model


def _generic(rigid_pd):
    """The flown loop with the angle noise on the PD's attitude-error inputs, its covariance and input."""
    from flexsat.controllers.jitter import steady_covariance
    from flexsat.controllers.margins import closed_loop_input, flown_closed_loop

    sc, controller, design, model = rigid_pd
    loop = sc.controller.loop
    noise = np.r_[np.full(3, SIGMA), np.zeros(3)]
    dm, fb, flown, slots, a = flown_closed_loop(controller, design, model, loop.dt, loop.delay_steps, 0.0, hardware=sc,
                                         measurement_noise=noise)
    assert list(flown.noise) == ["controller measurement"]
    g, e = flown.noise["controller measurement"]
    b = closed_loop_input((flown.phi, flown.gamma, flown.h), fb, slots, g, e)
    return dm, a, b, steady_covariance(a, b)


def _gains(sc):
    p = sc.controller.params
    return p.bandwidth**2, 2 * p.damping_ratio * p.bandwidth


def test_rigid_pd_angle_noise_variance_closed_form(rigid_pd):
    sc = rigid_pd[0]
    dm, a, b, cov = _generic(rigid_pd)
    kp, kd = _gains(sc)
    h = dm.dt
    closed = SIGMA**2 * kp * h / (2 * kd - kp * h)
    np.testing.assert_allclose(np.diag(cov)[:3], closed, rtol=1e-9)


def test_rigid_pd_psd_integral_and_rpe_against_quadrature(rigid_pd):
    from flexsat.controllers.jitter import output_spectrum, rpe_variance
    from flexsat.controllers.margins import frequency_grid
    from scipy.integrate import quad

    sc = rigid_pd[0]
    dm, a, b, cov = _generic(rigid_pd)
    kp, kd = _gains(sc)
    h = dm.dt
    a1, a2, c = (kp * h * h + 2 * kd * h - 4) / 2, (2 + kp * h * h - 2 * kd * h) / 2, -kp * h * h / 2

    def unit_psd(f):  # per unit sigma^2 (quad's absolute tolerance is 1.5e-8)
        z = np.exp(2j * np.pi * f * h)
        return 2 * h * abs(c * (z + 1) / (z * z + a1 * z + a2)) ** 2

    def psd(f):
        return SIGMA**2 * unit_psd(f)

    nyquist = 0.5 / h
    c_out = np.zeros((3, a.shape[0]))
    c_out[:, :3] = np.eye(3)
    omega = np.r_[0.0, frequency_grid(h, np.linalg.eigvals(a))]
    spec = output_spectrum(a, [b], c_out, h, omega)
    np.testing.assert_allclose(spec.psd[::50, 0], [psd(f) for f in spec.frequency_hz[::50]], rtol=1e-8)
    total = SIGMA**2 * quad(unit_psd, 0, nyquist, limit=400, points=[kd / (2 * np.pi)], epsabs=0, epsrel=1e-12)[0]
    np.testing.assert_allclose(np.diag(cov)[:3], total, rtol=1e-7)
    np.testing.assert_allclose(spec.integral(), total, rtol=1e-4)
    for window in (1.0, 10.0, 100.0):
        kept = SIGMA**2 * quad(lambda f, w=window: unit_psd(f) * np.sinc(f * w) ** 2, 0, nyquist, limit=2000,
                               points=[k / window for k in range(1, 40) if k / window < nyquist], epsabs=0,
                               epsrel=1e-10)[0]
        expected = total - kept
        got = rpe_variance(np.diag(cov)[:3], spec, window)
        np.testing.assert_allclose(got, expected, rtol=2e-3, err_msg=f"window {window} s")
        assert math.isclose(got[0], got[1], rel_tol=1e-9)
