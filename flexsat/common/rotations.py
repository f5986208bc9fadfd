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
           "error_rotvec", "cross3"]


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
        px, py, pz, pw = p.tolist()
        qx, qy, qz, qw = q.tolist()
        return np.array([pw * qx + qw * px + py * qz - pz * qy, pw * qy + qw * py + pz * qx - px * qz,
                         pw * qz + qw * pz + px * qy - py * qx, pw * qw - px * qx - py * qy - pz * qz])
    pv, pw = p[..., :3], p[..., 3:]
    qv, qw = q[..., :3], q[..., 3:]
    vec = pw * qv + qw * pv + np.cross(pv, qv)
    scalar = pw * qw - np.sum(pv * qv, axis=-1, keepdims=True)
    return np.concatenate([vec, scalar], axis=-1)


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
        x, y, z = phi.tolist()
        a = math.sqrt(x * x + y * y + z * z)
        k = 0.5 - a * a / 48.0 if a < 1e-4 else math.sin(0.5 * a) / a
        return np.array([k * x, k * y, k * z, math.cos(0.5 * a)])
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
        x, y, z, w = q.tolist()
        if w < 0:
            x, y, z, w = -x, -y, -z, -w
        s = math.sqrt(x * x + y * y + z * z)
        k = 2.0 / w * (1.0 - s * s / (3.0 * w * w)) if s < 1e-6 else 2.0 * math.atan2(s, w) / s
        return np.array([k * x, k * y, k * z])
    q = np.where(q[..., 3:] < 0, -q, q)  # the shorter rotation
    vec, w = q[..., :3], q[..., 3:]
    s = np.linalg.norm(vec, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, w)
    small = s < 1e-6  # then w ~ 1: angle / s = 2 atan(s/w) / s ~ (2 / w) (1 - s^2 / (3 w^2))
    w_safe = np.where(small, w, 1.0)
    scale = np.where(small, 2.0 / w_safe * (1.0 - s**2 / (3.0 * w_safe**2)), angle / np.where(small, 1.0, s))
    return scale * vec


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """The rotation matrix of a unit quaternion (body to reference), shape (..., 3, 3).

    Parameters
    ----------
    q : ndarray, shape (4,) or (n, 4)
    """
    q = np.asarray(q, dtype=float)
    if q.ndim == 1:
        x, y, z, w = q.tolist()
        return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                         [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                         [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b of two 3-vectors (scalar arithmetic; ``np.cross`` costs ~10 µs a call).

    Parameters
    ----------
    a, b : ndarray, shape (3,)
    """
    ax, ay, az = np.asarray(a, dtype=float).tolist()
    bx, by, bz = np.asarray(b, dtype=float).tolist()
    return np.array([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx])


def error_rotvec(q_ref: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Attitude error: the rotation vector of q_ref^-1 * q (body axes, rad), shape (..., 3).

    Parameters
    ----------
    q_ref, q : ndarray, shape (4,) or (n, 4)
        Reference and actual attitude.
    """
    return quat_to_rotvec(quat_multiply(quat_conjugate(q_ref), q))
