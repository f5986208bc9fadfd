"""[pointing] boresight: any non-zero vector in range is a line of sight (rev38 review)."""

import numpy as np
import pytest

from flexsat.sim.pointing import PointingSpec, pointing_indices


@pytest.mark.parametrize("scale", [1e-300, 5e-324, 1e-160, 1e3])
def test_line_of_sight_is_a_unit_vector_at_any_accepted_scale(scale):
    """A boresight the key accepts (non-zero, |b_i| <= 1e3) normalises to a finite unit vector: |b|^2 under- or
    overflowed to 0 or inf for components below ~1e-154, and the run's indices came out NaN (summary.json then
    failed after the run: 'Out of range float values are not JSON compliant: nan')."""
    spec = PointingSpec(boresight=(scale, 0.0, 0.0))
    b = spec.line_of_sight
    assert np.all(np.isfinite(b))
    np.testing.assert_allclose(b, [1.0, 0.0, 0.0], rtol=0, atol=1e-15)


def test_tiny_boresight_gives_the_same_indices_as_its_unit_vector():
    """The indices of b = 1e-300 (1, 1, 0) equal those of (1, 1, 0) / sqrt(2)."""
    t = np.arange(0.0, 200.0, 0.1)  # 20 windows of 10 s: a drift error over 60 s
    rng = np.random.default_rng(3)
    err = 1e-5 * rng.standard_normal((t.size, 3))
    tiny = pointing_indices(t, err, PointingSpec(boresight=(1e-300, 1e-300, 0.0)), 0.0)
    unit = pointing_indices(t, err, PointingSpec(boresight=(1.0, 1.0, 0.0)), 0.0)
    for name in ("ape", "rpe", "pde"):
        assert tiny.boresight[name]["max"] == pytest.approx(unit.boresight[name]["max"], rel=1e-12)
