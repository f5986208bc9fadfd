"""Quaternion arrays against scipy's Rotation (the reference), for one quaternion (the loop's scalar
path) and for stacks (the array path), including the small-angle branches."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from flexsat.common.rotations import (
    cross3,
    error_rotvec,
    quat_conjugate,
    quat_from_rotvec,
    quat_multiply,
    quat_to_matrix,
    quat_to_rotvec,
)

RNG = np.random.default_rng(11)
VECTORS = np.vstack([RNG.normal(size=(200, 3)) * RNG.uniform(0, 3, size=(200, 1)),
                     [[0, 0, 0], [1e-9, 0, 0], [np.pi - 1e-9, 0, 0]], 1e-6 * RNG.normal(size=(5, 3))])


@pytest.mark.parametrize("stacked", [False, True], ids=["one", "stack"])
def test_quaternion_functions_match_scipy(stacked):
    p = quat_from_rotvec(RNG.normal(size=(VECTORS.shape[0], 3)))
    for i, v in enumerate(VECTORS):
        args = (v[None], p[i][None]) if stacked else (v, p[i])
        q = quat_from_rotvec(args[0])
        ref = Rotation.from_rotvec(v)
        assert np.allclose(np.ravel(q), ref.as_quat(), atol=1e-15)
        assert np.allclose(np.ravel(quat_to_rotvec(q)), ref.as_rotvec(), atol=1e-12)
        assert np.allclose(quat_to_matrix(q).reshape(3, 3), ref.as_matrix(), atol=1e-15)
        prod = Rotation.from_quat(p[i]) * ref
        assert np.allclose(np.ravel(quat_multiply(args[1], q)), prod.as_quat(), atol=1e-15) or \
            np.allclose(np.ravel(quat_multiply(args[1], q)), -prod.as_quat(), atol=1e-15)
        err = (Rotation.from_quat(p[i]).inv() * ref).as_rotvec()
        assert np.allclose(np.ravel(error_rotvec(args[1], q)), err, atol=1e-12)
        assert np.allclose(np.ravel(quat_multiply(quat_conjugate(q), q))[:3], 0, atol=1e-15)


def test_cross3_is_the_cross_product():
    a, b = RNG.normal(size=(2, 3))
    assert np.allclose(cross3(a, b), np.cross(a, b), rtol=1e-15)
