"""Issue 35, the Kalman filter documented as built and the margins of the loop that flies.

1. The filter's gain rebuilt by a python-control user from ``flexsat statespace`` and the scenario's noise
   keys by the README's formulas (``control.dlqe``), to 1e-9: no hidden process-noise floor.
2. The truth loop with the MEKF, the star tracker's rate and the wheels (linearised), against the nonlinear
   simulation's loop gain measured by sine injection at the plant input.
"""

from __future__ import annotations

import numpy as np
import pytest

from flexsat.app.run import designed_controller
from flexsat.app.scenario import ScenarioError, default_scenario, scenario_from_dict
from flexsat.cli.main import main


@pytest.fixture(autouse=True)
def _no_artefact_cache(monkeypatch):
    """Every design solved here, not read back from an earlier run's cache."""
    monkeypatch.setenv("FLEXSAT_CACHE", "off")


# ---------------------------------------------------------------- 1. the Kalman filter as built


def _dlqe_gain(export: dict, params) -> np.ndarray:
    """The README's recipe: the discrete model at the control interval from the export, H the attitude and
    rate rows, G = [Gamma, E] (E the modal coordinates' columns), QN = diag(torque_noise^2 I3,
    modal_process_noise^2 I_N), RN = diag(attitude_noise^2 I3, rate_noise^2 I3), control.dlqe's P, then the
    measurement-update gain L = P H' (H P H' + RN)^-1."""
    import control

    names = [str(s) for s in export["state_names"]]
    phi, gamma = export["A"], export["B"]
    measured = [names.index(s) for s in ("theta_x", "theta_y", "theta_z", "theta_x_dot", "theta_y_dot",
                                         "theta_z_dot")]
    modal = [i for i, s in enumerate(names) if s.startswith("eta_") and not s.endswith("_dot")]
    h = np.eye(len(names))[measured]
    e = np.eye(len(names))[:, modal]
    qn = np.diag([params.torque_noise**2] * 3 + [params.modal_process_noise**2] * len(modal))
    rn = np.diag([params.attitude_noise**2] * 3 + [params.rate_noise**2] * 3)
    _, p, _ = control.dlqe(phi, np.hstack([gamma, e]), h, qn, rn)
    return p @ h.T @ np.linalg.inv(h @ p @ h.T + rn)


@pytest.mark.parametrize("modal_process_noise", [None, 0.0, 3e-6])
def test_the_kalman_gain_rebuilt_from_the_statespace_export_with_dlqe(tmp_path, modal_process_noise):
    """The flown filter's gain is control.dlqe's from the discrete export (--dt 0.1, the default's control
    interval) and the scenario's noise keys, to 1e-9 of its largest entry: the default modal_process_noise,
    none (torque noise only: the old hidden 1e-12 I floor on every state made this differ) and another value."""
    out = tmp_path / "attitude_d.npz"
    assert main(["statespace", "--modes", "12", "--no-translation", "--outputs", "full-state", "--dt", "0.1",
                 "--out", str(out)]) == 0
    export = dict(np.load(out))
    sc = default_scenario() if modal_process_noise is None else scenario_from_dict(
        {"controller": {"type": "lqr", "modal_process_noise": modal_process_noise}})
    ctl, _, _ = designed_controller(sc)
    gain = _dlqe_gain(export, ctl.params)
    assert ctl.kf.gain.shape == gain.shape
    assert np.abs(ctl.kf.gain - gain).max() <= 1e-9 * np.abs(gain).max()


def test_the_process_noise_is_the_torques_and_the_modes_only():
    """Q = torque_noise^2 Gamma Gamma' + modal_process_noise^2 on each modal coordinate's diagonal: nothing on
    theta, omega or the modal rates beyond the torque's own (the 1e-12 floor exceeded sigma^2 Gamma Gamma' on
    theta_y by 1e4)."""
    from flexsat.controllers.design import kalman_process_noise

    ctl, _, _ = designed_controller(default_scenario())
    dm, p = ctl.dm, ctl.params
    q = kalman_process_noise(dm, p.torque_noise, p.modal_process_noise)
    torque = p.torque_noise**2 * dm.gamma @ dm.gamma.T
    rest = q - torque
    n = dm.n_modes
    assert np.allclose(np.diag(rest)[3 : 3 + n], p.modal_process_noise**2, rtol=1e-12)
    rest[np.arange(3, 3 + n), np.arange(3, 3 + n)] = 0.0
    assert not rest.any()
    assert q[1, 1] == torque[1, 1]


def test_modal_process_noise_is_a_scenario_key_refused_out_of_range_and_where_it_cannot_act():
    with pytest.raises(ScenarioError, match=r"modal_process_noise = -1"):
        scenario_from_dict({"controller": {"type": "lqr", "modal_process_noise": -1.0}})
    with pytest.raises(ScenarioError, match=r"modal_process_noise.*no effect|modal_process_noise.*has no"):
        scenario_from_dict({"controller": {"type": "lqr", "modal_feedback": "truth", "modal_process_noise": 1e-6}})
    sc = scenario_from_dict({"controller": {"type": "mpc", "modal_process_noise": 2e-6}})
    assert sc.controller.params.modal_process_noise == 2e-6


def test_a_filter_without_a_stabilising_riccati_solution_is_refused_naming_its_noise_keys():
    """Exactly undamped modes that neither the torque nor the attitude and rate sensors reach stay on |z| = 1:
    the filter's Riccati equation has no stabilising solution whatever the noise (no floor hides it), refused
    in one line naming modal_process_noise and [model] damping (the LQR's own refusal comes first in a run)."""
    from flexsat.controllers.design import design_model
    from flexsat.controllers.lqr import design_kalman

    from flexsat.app.run import build_model

    model = build_model(scenario_from_dict({"model": {"mt": 3, "nt": 2, "modes": 3, "damping": 0.0}}))[1]
    with pytest.raises(ValueError) as info:
        design_kalman(design_model(model, 0.1), 1e-5, 1e-6, 1e-2, modal_process_noise=0.0)
    text = str(info.value)
    assert text.startswith("Kalman filter: ") and "\n" not in text
    assert "modal_process_noise" in text and "[model] damping" in text
