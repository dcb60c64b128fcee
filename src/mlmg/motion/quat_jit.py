"""Scalar quaternion helpers for numba kernels, (x, y, z, w) order as in ``quat``: the same
maths as the vectorized functions there, on tuples, so a fused loop over joints and characters
never builds a small array."""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True, inline="always")
def qmul(a0, a1, a2, a3, b0, b1, b2, b3):  # noqa: ANN001, ANN201 - the Hamilton product a * b
    return (
        a3 * b0 + a0 * b3 + a1 * b2 - a2 * b1,
        a3 * b1 - a0 * b2 + a1 * b3 + a2 * b0,
        a3 * b2 + a0 * b1 - a1 * b0 + a2 * b3,
        a3 * b3 - a0 * b0 - a1 * b1 - a2 * b2,
    )


@njit(cache=True, inline="always")
def qrot(q0, q1, q2, q3, x, y, z):  # noqa: ANN001, ANN201 - rotate (x, y, z) by a unit quaternion
    tx = 2.0 * (q1 * z - q2 * y)
    ty = 2.0 * (q2 * x - q0 * z)
    tz = 2.0 * (q0 * y - q1 * x)
    return (
        x + q3 * tx + q1 * tz - q2 * ty,
        y + q3 * ty + q2 * tx - q0 * tz,
        z + q3 * tz + q0 * ty - q1 * tx,
    )


@njit(cache=True, inline="always")
def matrix_rotate(x, y, z, w, vx, vy, vz, transpose):  # noqa: ANN001, ANN201
    """``quat.to_matrix(q) @ v`` (or its transpose times v), written out as ``to_matrix`` does."""
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    m00, m01, m02 = 1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy)
    m10, m11, m12 = 2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx)
    m20, m21, m22 = 2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)
    if transpose:
        return m00 * vx + m10 * vy + m20 * vz, m01 * vx + m11 * vy + m21 * vz, m02 * vx + m12 * vy + m22 * vz
    return m00 * vx + m01 * vy + m02 * vz, m10 * vx + m11 * vy + m12 * vz, m20 * vx + m21 * vy + m22 * vz


@njit(cache=True, inline="always")
def slerp(a0, a1, a2, a3, b0, b1, b2, b3, t):  # noqa: ANN001, ANN201 - as quat.slerp, the short way round
    dot = a0 * b0 + a1 * b1 + a2 * b2 + a3 * b3
    if dot < 0:
        b0, b1, b2, b3 = -b0, -b1, -b2, -b3
    dot = abs(dot)
    if dot > 0.9995:
        wa, wb = 1.0 - t, t
    else:
        omega = math.acos(min(max(dot, -1.0), 1.0))
        s = math.sin(omega)
        wa, wb = math.sin((1.0 - t) * omega) / s, math.sin(t * omega) / s
    o0, o1, o2, o3 = wa * a0 + wb * b0, wa * a1 + wb * b1, wa * a2 + wb * b2, wa * a3 + wb * b3
    n = math.sqrt(o0 * o0 + o1 * o1 + o2 * o2 + o3 * o3)
    return o0 / n, o1 / n, o2 / n, o3 / n


@njit(cache=True, inline="always")
def about_y(theta):  # noqa: ANN001, ANN201
    return 0.0, math.sin(theta / 2), 0.0, math.cos(theta / 2)
