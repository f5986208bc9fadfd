"""The imbalance keys on the ideal torque actuator are refused for what they are, not for their length (rev38).

Before: `type = "torque"` with `dynamic_imbalance_kg_m2 = [1e-6, 1e-6, 1e-6]` was refused with 'need 4 values (one
per wheel of axes)' (the default pyramid's four wheels, which the torque actuator does not have); given four, the
user then learned that the key has no effect.
"""

import pytest

from flexsat.app.scenario import ScenarioError, load_scenario

BASE = """name = "tq"
[model]
mt = 7
nt = 3
modes = 2
[actuators]
type = "torque"
{key} = {value}
"""


@pytest.mark.parametrize("key, value", [("dynamic_imbalance_kg_m2", "[1e-6, 1e-6, 1e-6]"),
                                        ("static_imbalance_kg_m", "[1e-6]"),
                                        ("dynamic_imbalance_kg_m2", "[1e-6, 1e-6, 1e-6, 1e-6]")])
def test_imbalance_on_the_torque_actuator_has_no_effect_whatever_its_length(tmp_path, key, value):
    path = tmp_path / "s.toml"
    path.write_text(BASE.format(key=key, value=value))
    with pytest.raises(ScenarioError) as exc:
        load_scenario(path)
    text = str(exc.value)
    assert f"[actuators] {key}" in text and "has no effect" in text and "type = 'torque'" in text
    assert "need 4 values" not in text


def test_wrong_length_on_reaction_wheels_is_still_refused(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(BASE.format(key="dynamic_imbalance_kg_m2", value="[1e-6, 1e-6, 1e-6]").replace(
        'type = "torque"', 'type = "reaction_wheels"'))
    with pytest.raises(ScenarioError, match=r"dynamic_imbalance_kg_m2 .*need 4 values"):
        load_scenario(path)
