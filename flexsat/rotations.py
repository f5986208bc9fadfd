"""Unit quaternions on plain arrays, for the simulation loop (no object per operation).

Quaternions are scalar-last, q = [x, y, z, w] (scipy's convention, so ``Rotation.from_quat(q)``
reads them at the edges), and rotate body vectors into the reference frame. Every function works
on one quaternion (shape (4,)) or a stack (shape (n, 4)), time along axis 0.

    q(phi) = [sin(|phi|/2) phi/|phi|, cos(|phi|/2)]          (rotation vector phi, rad)
    p * q  = [p_w q_v + q_w p_v + p_v x q_v, p_w q_w - p_v . q_v]   (Hamilton product)
"""

from __future__ import annotations

import numpy as np

__all__ = ["quat_multiply", "quat_conjugate", "quat_from_rotvec", "quat_to_rotvec", "quat_to_matrix",
           "error_rotvec"]


def quat_multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product p * q (apply q, then p), shape (..., 4).

    Parameters
    ----------
    p, q : ndarray, shape (4,) or (n, 4)
        Scalar-last quaternions.
    """
    p, q = np.asarray(p, dtype=float), np.asarray(q, dtype=float)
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
    return np.concatenate([-q[..., :3], q[..., 3:]], axis=-1)


def quat_from_rotvec(phi: np.ndarray) -> np.ndarray:
    """The unit quaternion of rotation vector ``phi`` (rad), shape (..., 4).

    Parameters
    ----------
    phi : ndarray, shape (3,) or (n, 3)
    """
    phi = np.asarray(phi, dtype=float)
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
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def error_rotvec(q_ref: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Attitude error: the rotation vector of q_ref^-1 * q (body axes, rad), shape (..., 3).

    Parameters
    ----------
    q_ref, q : ndarray, shape (4,) or (n, 4)
        Reference and actual attitude.
    """
    return quat_to_rotvec(quat_multiply(quat_conjugate(q_ref), q))
