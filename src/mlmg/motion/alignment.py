"""Planar alignment (theta, x0, z0): the one convention used everywhere in mlmg.

``(theta, x0, z0)`` maps clip B's points onto clip A's: rotate B's points about the +Y axis by
``theta`` radians by the right-hand rule,

    x' =  x cos(theta) + z sin(theta),   y' = y,   z' = -x sin(theta) + z cos(theta),

(so theta = +pi/2 takes +X to -Z and +Z to +X), then add ``(x0, 0, z0)``. A transition's stored
alignment maps its destination clip onto its source clip; the reverse edge has the
:func:`inverse_alignment`; alignments met one after another combine with :func:`compose`.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike
from scipy.ndimage import uniform_filter1d

Alignment = tuple[float, float, float]
IDENTITY: Alignment = (0.0, 0.0, 0.0)
HEADING_SMOOTHING_SECONDS = 1.0


def smoothed_heading(yaw: np.ndarray, fps: float) -> np.ndarray:
    """Where a clip's body is heading per frame: the pelvis' yaw (radians) unwrapped and averaged
    over about a second, so a walking pelvis' twist every step does not count. The splice turns a
    part by it at run time, the build's plausibility phase alike."""
    size = max(1, int(round(HEADING_SMOOTHING_SECONDS * fps)))
    return uniform_filter1d(np.unwrap(yaw), size=size, mode="nearest")


def rotate_y(points: np.ndarray, theta: float) -> np.ndarray:
    """Rotate (..., 3) points about +Y by theta (right-hand rule, see module docstring)."""
    c, s = math.cos(theta), math.sin(theta)
    out = points.copy()
    out[..., 0] = c * points[..., 0] + s * points[..., 2]
    out[..., 2] = -s * points[..., 0] + c * points[..., 2]
    return out


def apply_alignment(points: np.ndarray, theta: float, x0: float, z0: float) -> np.ndarray:
    """Points (..., 3) moved by an alignment: rotate about +Y by theta, then add (x0, 0, z0)."""
    out = rotate_y(np.asarray(points, dtype=np.float64), theta)
    out[..., 0] += x0
    out[..., 2] += z0
    return out


def inverse_alignment(theta: ArrayLike, x0: ArrayLike, z0: ArrayLike) -> tuple:
    """The alignment that undoes ``(theta, x0, z0)`` (scalars or arrays).

    If T maps B onto A then T^-1 maps A onto B: rotate by -theta, then add -R(-theta)(x0, z0).
    This is the alignment of the reverse edge (b, j) -> (a, i).
    """
    c, s = np.cos(theta), np.sin(theta)
    return -theta, -(c * x0 - s * z0), -(s * x0 + c * z0)


def compose(outer: Alignment, inner: Alignment) -> Alignment:
    """``outer o inner``: first ``inner``, then ``outer``."""
    th_o, x_o, z_o = outer
    th_i, x_i, z_i = inner
    c, s = math.cos(th_o), math.sin(th_o)
    return (float(th_o + th_i), float(c * x_i + s * z_i + x_o), float(-s * x_i + c * z_i + z_o))
