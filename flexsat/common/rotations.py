"""Unit quaternions on plain arrays, for the simulation loop (no object per operation).

Quaternions are scalar-last, q = [x, y, z, w] (scipy's convention, so ``Rotation.from_quat(q)``
reads them at the edges), and rotate body vectors into the reference frame. Every function works
on one quaternion (shape (4,)) or a stack (shape (n, 4)), time along axis 0.

    q(phi) = [sin(|phi|/2) phi/|phi|, cos(|phi|/2)]          (rotation vector phi, rad)
    p * q  = [p_w q_v + q_w p_v + p_v x q_v, p_w q_w - p_v . q_v]   (Hamilton product)
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["quat_multiply", "quat_conjugate", "quat_from_rotvec", "quat_to_rotvec", "quat_to_matrix",
           "error_rotvec", "cross3", "MATH", "hamilton", "matrix_rows", "exp_components", "rotvec_components",
           "cross"]


class _MathOps:
    """The scalar operations of the generic formulas below on Python floats: ``select`` evaluates only
    the branch taken (a casadi namespace, :func:`flexsat.dynamics.equations.casadi_ops`, evaluates both)."""

    sqrt, sin, cos, tan, atan2 = math.sqrt, math.sin, math.cos, math.tan, math.atan2

    @staticmethod
    def select(cond, when_true, when_false):
        return when_true() if cond else when_false()

    @staticmethod
    def norm(a2):
        """sqrt(a2) (casadi's adds 1e-300 so its derivative stays finite at 0)."""
        return math.sqrt(a2)


#: The generic formulas' operations on floats.
MATH = _MathOps()


# The generic formulas: pure arithmetic on sequences of scalars (floats or casadi SX/MX elements), the
# transcendental functions and branches through ``ops``. Every quaternion and rotation-vector formula of
# flexsat is written here once; the numpy functions below, the stepper and the closed loop call them.

def cross(a, b) -> tuple:
    """a x b of two 3-sequences of scalars.

    Parameters
    ----------
    a, b : sequence of 3 scalars
    """
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def hamilton(p, q) -> tuple:
    """The Hamilton product p * q of scalar-last quaternions (the module docstring), as a 4-tuple.

    Parameters
    ----------
    p, q : sequence of 4 scalars
    """
    px, py, pz, pw = p[0], p[1], p[2], p[3]
    qx, qy, qz, qw = q[0], q[1], q[2], q[3]
    return (pw * qx + qw * px + py * qz - pz * qy, pw * qy + qw * py + pz * qx - px * qz,
            pw * qz + qw * pz + px * qy - py * qx, pw * qw - px * qx - py * qy - pz * qz)


def matrix_rows(q) -> tuple:
    """The rotation matrix (body to reference) of a unit quaternion, as three 3-tuples (rows).

    Parameters
    ----------
    q : sequence of 4 scalars
    """
    x, y, z, w = q[0], q[1], q[2], q[3]
    return ((1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
            (2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
            (2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)))


def exp_components(phi, ops=MATH) -> tuple:
    """q(phi) = [sin(a/2) phi / a, cos(a/2)], a = |phi| (the series 1/2 - a^2/48 below 1e-4 rad).

    Parameters
    ----------
    phi : sequence of 3 scalars
        Rotation vector, rad.
    ops : namespace
        The scalar operations (:data:`MATH`, or casadi's).
    """
    x, y, z = phi[0], phi[1], phi[2]
    a = ops.norm(x * x + y * y + z * z)
    k = ops.select(a < 1e-4, lambda: 0.5 - a * a / 48.0, lambda: ops.sin(0.5 * a) / a)
    return (k * x, k * y, k * z, ops.cos(0.5 * a))


def rotvec_components(q, ops=MATH) -> tuple:
    """The rotation vector of a unit quaternion, the shorter way (angle in [0, pi]), as a 3-tuple.

    Parameters
    ----------
    q : sequence of 4 scalars
    ops : namespace
        The scalar operations (:data:`MATH`, or casadi's).
    """
    x, y, z, w = q[0], q[1], q[2], q[3]
    sign = ops.select(w < 0, lambda: -1.0, lambda: 1.0)
    x, y, z, w = sign * x, sign * y, sign * z, sign * w
    s = ops.norm(x * x + y * y + z * z)
    k = ops.select(s < 1e-6, lambda: 2.0 / w * (1.0 - s * s / (3.0 * w * w)), lambda: 2.0 * ops.atan2(s, w) / s)
    return (k * x, k * y, k * z)


_CONJUGATE = np.array([-1.0, -1.0, -1.0, 1.0])


def quat_multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product p * q (apply q, then p), shape (..., 4).

    Parameters
    ----------
    p, q : ndarray, shape (4,) or (n, 4)
        Scalar-last quaternions.
    """
    p, q = np.asarray(p, dtype=float), np.asarray(q, dtype=float)
    if p.ndim == 1 and q.ndim == 1:  # one quaternion: scalar arithmetic is ~20x faster than array calls
        return np.array(hamilton(p.tolist(), q.tolist()))
    px, py, pz, pw = (p[..., i] for i in range(4))
    qx, qy, qz, qw = (q[..., i] for i in range(4))
    out = np.empty(np.broadcast_shapes(p.shape, q.shape))
    # p_w q_v + q_w p_v + p_v x q_v and p_w q_w - p_v . q_v, component by component (half the time of
    # np.cross and a concatenation, the same sums)
    out[..., 0] = (pw * qx + qw * px) + (py * qz - pz * qy)
    out[..., 1] = (pw * qy + qw * py) + (pz * qx - px * qz)
    out[..., 2] = (pw * qz + qw * pz) + (px * qy - py * qx)
    out[..., 3] = pw * qw - ((px * qx + py * qy) + pz * qz)
    return out


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    """q^-1 of a unit quaternion, shape (..., 4).

    Parameters
    ----------
    q : ndarray, shape (4,) or (n, 4)
    """
    q = np.asarray(q, dtype=float)
    if q.ndim == 1:
        return q * _CONJUGATE
    return np.concatenate([-q[..., :3], q[..., 3:]], axis=-1)


def quat_from_rotvec(phi: np.ndarray) -> np.ndarray:
    """The unit quaternion of rotation vector ``phi`` (rad), shape (..., 4).

    Parameters
    ----------
    phi : ndarray, shape (3,) or (n, 3)
    """
    phi = np.asarray(phi, dtype=float)
    if phi.ndim == 1:
        return np.array(exp_components(phi.tolist()))
    angle = np.linalg.norm(phi, axis=-1, keepdims=True)
    small = angle < 1e-4
    safe = np.where(small, 1.0, angle)
    # sin(a/2)/a, its series below 1e-4 rad (error < 1e-18)
    scale = np.where(small, 0.5 - angle**2 / 48.0, np.sin(0.5 * angle) / safe)
    return np.concatenate([scale * phi, np.cos(0.5 * angle)], axis=-1)


def quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    """The rotation vector (rad, angle in [0, pi]) of a unit quaternion, shape (..., 3).

    Parameters
    ----------
    q : ndarray, shape (4,) or (n, 4)
    """
    q = np.asarray(q, dtype=float)
    if q.ndim == 1:
        return np.array(rotvec_components(q.tolist()))
    q = q * np.where(q[..., 3:] < 0, -1.0, 1.0)  # the shorter rotation (a sign flip, exact)
    vec, w = q[..., :3], q[..., 3:]
    x, y, z = q[..., 0:1], q[..., 1:2], q[..., 2:3]
    s = np.sqrt((x * x + y * y) + z * z)  # |vec| as np.linalg.norm sums it, without its temporaries
    small = s < 1e-6  # then w ~ 1: angle / s = 2 atan(s/w) / s ~ (2 / w) (1 - s^2 / (3 w^2))
    with np.errstate(divide="ignore", invalid="ignore"):  # s = 0 rows: replaced by the series below
        scale = 2.0 * np.arctan2(s, w) / s
    if small.any():  # the few rows near the identity
        ws, ss = w[small], s[small]
        scale[small] = 2.0 / ws * (1.0 - ss**2 / (3.0 * ws**2))
    return scale * vec


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """The rotation matrix of a unit quaternion (body to reference), shape (..., 3, 3).

    Parameters
    ----------
    q : ndarray, shape (4,) or (n, 4)
    """
    q = np.asarray(q, dtype=float)
    if q.ndim == 1:
        return np.array(matrix_rows(q.tolist()))
    rows = matrix_rows((q[..., 0], q[..., 1], q[..., 2], q[..., 3]))
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b of two 3-vectors (scalar arithmetic; ``np.cross`` costs ~10 µs a call).

    Parameters
    ----------
    a, b : ndarray, shape (3,)
    """
    return np.array(cross(np.asarray(a, dtype=float).tolist(), np.asarray(b, dtype=float).tolist()))


def error_rotvec(q_ref: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Attitude error: the rotation vector of q_ref^-1 * q (body axes, rad), shape (..., 3).

    Parameters
    ----------
    q_ref, q : ndarray, shape (4,) or (n, 4)
        Reference and actual attitude.
    """
    return quat_to_rotvec(quat_multiply(quat_conjugate(q_ref), q))
