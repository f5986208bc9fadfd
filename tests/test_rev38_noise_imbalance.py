"""flexsat noise on wheels with an imbalance: the prediction leaves the imbalance out, and says so (rev38 review).

Before: a scenario flying an MEKF on imbalanced wheels printed the sensors' budget alone, with no word that the
wheels' imbalance (a force and a torque at each wheel's speed: the micro-vibration of issue 38) is not in it.
"""

import json

import pytest

from flexsat.cli.main import main

WHEELS = """name = "imbalanced"
[model]
mt = 7
nt = 3
modes = 2
[controller]
type = "pd"
rate_hz = 10.0
bandwidth = 0.2
damping_ratio = 0.7
[actuators]
type = "reaction_wheels"
wheel_inertia = 0.08
max_torque = 0.6
max_speed_rpm = 6000.0
wheel_speed_bias_rpm = 2000.0
{imbalance}
[sensors]
star_tracker_noise_deg = 0.002
star_tracker_rate_hz = 5.0
gyro_arw_deg_per_sqrt_h = 0.01
[estimator]
type = "mekf"
[simulation]
t_final = 100.0
integrator = "DOP853"
"""


@pytest.mark.parametrize("imbalance", ["dynamic_imbalance_kg_m2 = [1e-6, 0.0, 0.0, 1e-6]",
                                       "static_imbalance_kg_m = [1e-5, 1e-5, 1e-5, 1e-5]"])
def test_noise_warns_that_the_imbalance_is_not_predicted(tmp_path, capsys, imbalance):
    path = tmp_path / "s.toml"
    path.write_text(WHEELS.format(imbalance=imbalance))
    assert main(["noise", str(path)]) == 0
    cap = capsys.readouterr()
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("warning: imbalanced: the wheels' imbalance")
    assert "not predicted" in lines[0] and "total" in cap.out
    assert main(["noise", str(path), "--json"]) == 0
    cap = capsys.readouterr()
    out = json.loads(cap.out)
    assert len(out["warnings"]) == 1 and "imbalance" in out["warnings"][0] and cap.err.startswith("warning: ")


def test_balanced_wheels_give_no_warning(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text(WHEELS.format(imbalance=""))
    assert main(["noise", str(path), "--json"]) == 0
    cap = capsys.readouterr()
    assert "warning" not in cap.err and json.loads(cap.out)["warnings"] == []


def test_imbalance_alone_is_refused_naming_it(tmp_path, capsys):
    """No sensor noise (no MEKF): nothing to predict; the refusal says the imbalance is not predicted either."""
    text = WHEELS.format(imbalance="dynamic_imbalance_kg_m2 = [1e-6, 0.0, 0.0, 1e-6]")
    text = text[:text.index("[sensors]")] + text[text.index("[simulation]"):]
    path = tmp_path / "s.toml"
    path.write_text(text)
    assert main(["noise", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no noise source" in err[0] and "imbalance" in err[0] and "not predicted" in err[0]
