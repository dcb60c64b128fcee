"""Vectorized quaternion helpers in scipy's (x, y, z, w) order.

scipy's Rotation is the reference and is used for conversions it does well; these cover the
hot paths (Euler to quaternion while loading, products and matrices in forward kinematics and
at run time) where building Rotation objects per joint costs more than the maths.
"""

from __future__ import annotations

import numpy as np

_AXIS = {"X": 0, "Y": 1, "Z": 2}


def multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b (apply b first, then a), broadcasting over leading axes."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        (
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ),
        axis=-1,
    )


def from_euler(order: str, degrees: np.ndarray) -> np.ndarray:
    """Quaternions for intrinsic rotations in ``order`` (BVH channel order), angles in degrees.

    ``degrees`` has shape (..., len(order)); the result is R = R_order[0] * R_order[1] * ...,
    the same as ``Rotation.from_euler(order.upper(), degrees, degrees=True)``.
    """
    half = np.radians(degrees) * 0.5
    out = np.zeros(degrees.shape[:-1] + (4,))
    out[..., 3] = 1.0
    for k, axis in enumerate(order.upper()):
        q = np.zeros_like(out)
        q[..., _AXIS[axis]] = np.sin(half[..., k])
        q[..., 3] = np.cos(half[..., k])
        out = multiply(out, q)
    return out


def to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4)."""
    x, y, z, w = np.moveaxis(q, -1, 0)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    m = np.stack(
        (
            1 - 2 * (yy + zz),
            2 * (xy - wz),
            2 * (xz + wy),
            2 * (xy + wz),
            1 - 2 * (xx + zz),
            2 * (yz - wx),
            2 * (xz - wy),
            2 * (yz + wx),
            1 - 2 * (xx + yy),
        ),
        axis=-1,
    )
    return m.reshape(q.shape[:-1] + (3, 3))


def conjugate(q: np.ndarray) -> np.ndarray:
    """The inverse of a unit quaternion."""
    return q * np.array([-1.0, -1.0, -1.0, 1.0])


def about_y(theta: np.ndarray | float) -> np.ndarray:
    """Quaternions for rotations by ``theta`` radians about +Y (right-hand rule)."""
    theta = np.asarray(theta, dtype=np.float64)
    out = np.zeros(theta.shape + (4,))
    out[..., 1] = np.sin(theta / 2)
    out[..., 3] = np.cos(theta / 2)
    return out


def rotate_y(theta: np.ndarray | float, v: np.ndarray) -> np.ndarray:
    """Vectors ``v`` (..., 3) rotated about +Y by ``theta`` radians."""
    c, s = np.cos(theta), np.sin(theta)
    x, y, z = np.moveaxis(v, -1, 0)
    return np.stack((c * x + s * z, y, -s * x + c * z), axis=-1)


def slerp(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Spherical interpolation from ``a`` (t=0) to ``b`` (t=1), the short way round.

    ``t`` broadcasts against the quaternions' leading axes (shape (...,) or (..., 1)).
    """
    t = np.asarray(t, dtype=np.float64)
    if t.ndim == a.ndim - 1:
        t = t[..., None]
    dot = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(dot < 0, -b, b)
    dot = np.abs(dot)
    close = dot > 0.9995
    omega = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_omega = np.where(close, 1.0, np.sin(omega))
    wa = np.where(close, 1.0 - t, np.sin((1.0 - t) * omega) / sin_omega)
    wb = np.where(close, t, np.sin(t * omega) / sin_omega)
    out = wa * a + wb * b
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def yaw(q: np.ndarray) -> np.ndarray:
    """The heading (radians about +Y) of the rotated +Z axis, for facing and alignment: the
    entries (0, 2) and (2, 2) of :func:`to_matrix`, computed alone."""
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.arctan2(2 * (x * z + w * y), 1 - 2 * (x * x + y * y))


def to_rotvec(q: np.ndarray) -> np.ndarray:
    """Rotation vectors (..., 3), axis times angle in radians (the short way round), of unit quaternions."""
    q = np.where(q[..., 3:4] < 0, -q, q)
    s = np.linalg.norm(q[..., :3], axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., 3:4])
    scale = np.where(s > 1e-12, angle / np.maximum(s, 1e-12), 2.0)  # small angles: 2 / w ~ 2
    return q[..., :3] * scale


def from_rotvec(v: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) of rotation vectors (..., 3)."""
    angle = np.linalg.norm(v, axis=-1, keepdims=True)
    half = 0.5 * angle
    scale = np.where(angle > 1e-12, np.sin(half) / np.maximum(angle, 1e-12), 0.5)
    return np.concatenate([v * scale, np.cos(half)], axis=-1)
