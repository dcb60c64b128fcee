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
            1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy),
            2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx),
            2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy),
        ),
        axis=-1,
    )
    return m.reshape(q.shape[:-1] + (3, 3))
