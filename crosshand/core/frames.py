"""Units and frames, stated once.

Units: SI everywhere (m, s, kg, N, Pa, rad).
World frame: z up, gravity along -z; the table top is z = 0 unless a scene says otherwise.
Quaternions: (w, x, y, z), scalar first, unit norm — the order SAPIEN and pytorch-kinematics use.
A pose is (p, q): position [3] and quaternion [4]; as a matrix, the 4x4 homogeneous transform
T such that x_parent = T @ x_child. Arrays may carry leading batch dimensions.
"""
from __future__ import annotations

import numpy as np

QUAT_ORDER = "wxyz"


def quat_normalize(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n < 1e-12):
        raise ValueError("zero-norm quaternion")
    return q / n


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = np.moveaxis(quat_normalize(q), -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Rotation matrix [...,3,3] -> unit quaternion [...,4] (w >= 0), Shepperd's stable branch choice."""
    R = np.asarray(R, dtype=np.float64)
    batch = R.shape[:-2]
    R = R.reshape(-1, 3, 3)
    q = np.empty((R.shape[0], 4))
    tr = np.trace(R, axis1=1, axis2=2)
    for i, (m, t) in enumerate(zip(R, tr)):
        if t > 0:
            s = np.sqrt(t + 1.0) * 2
            q[i] = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
        elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
            s = np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
            q[i] = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
        elif m[1, 1] > m[2, 2]:
            s = np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
            q[i] = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
        else:
            s = np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
            q[i] = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    return q.reshape(*batch, 4)


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = np.moveaxis(np.asarray(a, float), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b, float), -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], -1)


def axis_angle_to_quat(axis: np.ndarray, angle: np.ndarray | float) -> np.ndarray:
    axis = np.asarray(axis, float)
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    half = np.asarray(angle, float)[..., None] / 2
    return np.concatenate([np.cos(half), np.sin(half) * axis], -1)


def pose_to_matrix(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    p = np.asarray(p, float)
    T = np.zeros(p.shape[:-1] + (4, 4))
    T[..., :3, :3] = quat_to_matrix(q)
    T[..., :3, 3] = p
    T[..., 3, 3] = 1.0
    return T


def matrix_to_pose(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    T = np.asarray(T, float)
    return T[..., :3, 3].copy(), matrix_to_quat(T[..., :3, :3])


def transform_points(T: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Apply [...,4,4] transforms to points [...,N,3]."""
    T = np.asarray(T, float)
    return np.einsum("...ij,...nj->...ni", T[..., :3, :3], pts) + T[..., None, :3, 3]


def quat_slerp(q0: np.ndarray, q1: np.ndarray, lam: np.ndarray | float) -> np.ndarray:
    """Shortest-arc spherical interpolation of unit quaternions [..., 4] at fraction lam, where lam
    broadcasts against q[..., :1] (give it a trailing axis of 1). Falls back to nlerp when the two
    rotations (nearly) coincide, where slerp's weights are 0/0."""
    q0 = np.asarray(q0, float)
    lam = np.asarray(lam, float)
    d = np.sum(q0 * q1, -1, keepdims=True)
    q1 = np.where(d < 0, -np.asarray(q1, float), q1)
    th = np.arccos(np.clip(np.abs(d), 0.0, 1.0))
    s = np.sin(th)
    small = s < 1e-9
    w0 = np.where(small, 1.0 - lam, np.sin((1.0 - lam) * th) / np.where(small, 1.0, s))
    w1 = np.where(small, lam, np.sin(lam * th) / np.where(small, 1.0, s))
    out = w0 * q0 + w1 * q1
    return out / np.linalg.norm(out, axis=-1, keepdims=True)
