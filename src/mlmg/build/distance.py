"""Kovar's windowed point-cloud distance (ARCHITECTURE section 3): a direct reference and a fast,
tiled scan that keeps only what the graph build needs (local minima, OMS block minima).

Alignment convention (used everywhere in mlmg): ``(theta, x0, z0)`` maps clip B's window onto
clip A's. B's points are rotated about the +Y axis by ``theta`` radians by the right-hand rule,

    x' =  x cos(theta) + z sin(theta),   y' = y,   z' = -x sin(theta) + z cos(theta),

(so theta = +pi/2 takes +X to -Z and +Z to +X), then ``(x0, 0, z0)`` is added. The distance is
reported as an RMS point error ``sqrt(D / W)``, ``W = k * sum(w)``, in the points' units. The
same window pair read the other way, (B, j) -> (A, i), has the same distance and the alignment
:func:`inverse_alignment` gives.

How the fast path works (see :func:`scan`). All clips are laid end to end as one frame axis and
the upper triangle of the (window x window) matrix is cut into tiles. Per tile and strip of rows,
two float GEMMs give per-frame-pair sums G1 = sum w(xA xB + zA zB), G2 = sum w(xA zB - zA xB),
G3 = sum w yA yB. Cancellation is kept out of the GEMM: x and z are taken relative to each
frame's weighted horizontal centroid (the centroid part is an exact float64 rank-2 term added
afterwards) and y relative to each joint's mean height. A numba kernel turns each G into a
fixed-point int64 number and keeps the window sums along diagonals with the recurrence
H(i+1, j+1) = H(i, j) + G(i+k, j+k) - G(i, j). Integer sums are exact, so the recurrence never
drifts: H is exactly the sum of its k terms wherever the recurrence started (only BLAS itself
may round a G element differently where the element falls elsewhere in a GEMM, so tile sizes
can change values in the last bits). Windows that straddle two clips are computed and ignored,
which lets the recurrence run across clip borders. The same kernel forms D, detects strict
local minima in the 8-neighbourhood (tiles carry a one-window halo) and folds OMS segment
minima. Tiles run on worker threads (numba's thread count), each with single-threaded BLAS.
"""

from __future__ import annotations

import ctypes
import math
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import dataclass, field

import numba
import numpy as np
from numba import njit
from numpy.typing import ArrayLike

from mlmg.errors import BuildError

__all__ = [
    "ScanResult",
    "apply_alignment",
    "distance_block",
    "find_local_minima",
    "inverse_alignment",
    "reference_window_distance",
    "scan",
]

# Histogram of minima, log-spaced in RMS: bin 0 is [0, _HIST_LO), then _HIST_PER_DECADE bins a
# decade up to _HIST_LO * 10**_HIST_DECADES; the last bin also takes anything larger.
_HIST_LO = 1e-6
_HIST_PER_DECADE = 500
_HIST_DECADES = 14
_HIST_BINS = 1 + _HIST_PER_DECADE * _HIST_DECADES

_STRIP_ROWS = 128  # window rows per GEMM strip: the strip's G stays in L2
_DIAG_TILE = 256  # diagonal tiles are split down to this size so threads stay balanced
_MAX_OMS_CELLS = 1 << 26  # segments x segments table: 512 MiB of float64


# --------------------------------------------------------------------------------------------
# Reference and helpers
# --------------------------------------------------------------------------------------------


def _rotate_y(points: np.ndarray, theta: float) -> np.ndarray:
    """Rotate (..., 3) points about +Y by theta (right-hand rule, see module docstring)."""
    c, s = math.cos(theta), math.sin(theta)
    out = points.copy()
    out[..., 0] = c * points[..., 0] + s * points[..., 2]
    out[..., 2] = -s * points[..., 0] + c * points[..., 2]
    return out


def apply_alignment(points: np.ndarray, theta: float, x0: float, z0: float) -> np.ndarray:
    """Points (..., 3) moved by an alignment: rotate about +Y by theta, then add (x0, 0, z0)."""
    out = _rotate_y(np.asarray(points, dtype=np.float64), theta)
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


def reference_window_distance(
    pa: np.ndarray,
    pb: np.ndarray,
    i: int,
    j: int,
    w: np.ndarray,
    k: int,
    align: bool = True,
) -> tuple[float, float, float, float]:
    """Distance between window i of ``pa`` and window j of ``pb`` straight from the k*J points.

    Kovar, Gleicher & Pighin (2002), with B the cloud that moves: with weighted sums
    xbar = sum w x (A), xbar' = sum w x' (B) and W = sum of all weights,

        theta = atan2(sum w (x z' - x' z) - (xbar zbar' - xbar' zbar) / W,
                      sum w (x x' + z z') - (xbar xbar' + zbar zbar') / W)
        x0 = (xbar - xbar' cos(theta) - zbar' sin(theta)) / W
        z0 = (zbar + xbar' sin(theta) - zbar' cos(theta)) / W

    and D is then summed by actually moving B's points (module docstring convention), so the
    closed form is checked by what it claims. Returns ``(rms, theta, x0, z0)``, rms =
    sqrt(D / W). With ``align=False`` nothing moves: theta = x0 = z0 = 0.
    """
    a = np.asarray(pa, dtype=np.float64)[i : i + k].reshape(-1, 3)
    b = np.asarray(pb, dtype=np.float64)[j : j + k].reshape(-1, 3)
    wt = np.tile(np.asarray(w, dtype=np.float64), k)
    total = wt.sum()
    theta = x0 = z0 = 0.0
    if align:
        xa, za, xb, zb = a[:, 0], a[:, 2], b[:, 0], b[:, 2]
        sxa, sza, sxb, szb = wt @ xa, wt @ za, wt @ xb, wt @ zb
        num = wt @ (xa * zb - xb * za) - (sxa * szb - sxb * sza) / total
        den = wt @ (xa * xb + za * zb) - (sxa * sxb + sza * szb) / total
        theta = math.atan2(num, den)
        c, s = math.cos(theta), math.sin(theta)
        x0 = (sxa - sxb * c - szb * s) / total
        z0 = (sza + sxb * s - szb * c) / total
        b = apply_alignment(b, theta, x0, z0)
    d = float(wt @ np.sum((a - b) ** 2, axis=1))
    return math.sqrt(d / total), float(theta), float(x0), float(z0)


# --------------------------------------------------------------------------------------------
# Input checks and per-frame / per-window features
# --------------------------------------------------------------------------------------------


def _check_inputs(points: Sequence[np.ndarray], w: np.ndarray, k: int) -> tuple[list, np.ndarray]:
    if int(k) != k or k < 1:
        raise BuildError(f"window length k must be a positive integer, got {k!r}")
    if len(points) == 0:
        raise BuildError("no clips to compare")
    w = np.asarray(w, dtype=np.float64)
    clips = []
    for c, p in enumerate(points):
        p = np.asarray(p, dtype=np.float64)
        if p.ndim != 3 or p.shape[2] != 3:
            raise BuildError(f"clip {c}: points must have shape (frames, joints, 3), got {p.shape}")
        if w.shape != (p.shape[1],):
            raise BuildError(
                f"clip {c}: {p.shape[1]} joints but {w.size} joint weights (shape {w.shape})"
            )
        if p.shape[0] < k:
            raise BuildError(f"clip {c} has {p.shape[0]} frames, fewer than the window of {k}")
        if not np.isfinite(p).all():
            raise BuildError(f"clip {c}: joint positions are not all finite")
        clips.append(p)
    if not np.isfinite(w).all() or (w < 0).any() or w.sum() <= 0:
        raise BuildError("joint weights must be finite, non-negative and not all zero")
    return clips, w


@dataclass
class _Features:
    """Everything the kernel reads, over all clips laid end to end.

    Frame arrays have one entry per frame of the concatenation (clip c's frames start at
    ``frame0[c]``); window arrays one per possible window start, with ``e = inf`` where the
    window is not inside one clip.
    """

    k: int
    align: bool
    w_joint: float  # sum(w)
    frame0: np.ndarray  # (C,) first frame of each clip
    n_frames: np.ndarray  # (C,)
    fa: np.ndarray  # (F, 2J) [w x, w z] (align) or (F, 3J) [w x, w y, w z]: GEMM rows
    fbt: np.ndarray  # (2J, F) [x; z] (align) or (3J, F): GEMM columns
    fa3: np.ndarray  # (F, J) w y (align only)
    fbt3: np.ndarray  # (J, F) y (align only)
    cx: np.ndarray  # (F,) frame centroid x minus its clip's mean (align)
    cz: np.ndarray
    shift: np.ndarray  # (C, 2) the clip means taken off cx, cz
    e: np.ndarray  # (Nw,) window energy about the window centroid, inf if invalid
    cbx: np.ndarray  # (Nw,) window centroid (shifted like cx)
    cbz: np.ndarray
    clip_of: np.ndarray  # (Nw,) clip of the window start, -1 if invalid
    scale12: float  # fixed-point scale of G1, G2 (align) or G (plain)
    scale3: float

    @property
    def n_windows(self) -> int:
        return int(self.e.size)


def _window_sum(v: np.ndarray, k: int) -> np.ndarray:
    return np.lib.stride_tricks.sliding_window_view(v, k, axis=0).sum(axis=-1)


def _fixed_point_scale(bound: float, k: int) -> float:
    """A power of two so that k+1 terms of magnitude <= 2 * bound fit in int64 with room."""
    bound = max(bound, 1e-300)
    return 2.0 ** math.floor(math.log2(2.0**61 / (2.0 * (k + 1) * bound)))


def _features(clips: list[np.ndarray], w: np.ndarray, k: int, align: bool, dtype) -> _Features:
    n = np.array([p.shape[0] for p in clips], dtype=np.int64)
    pad = 1 if k == 1 else 0  # with k >= 2 the straddling windows already separate the clips
    frame0 = np.concatenate([[0], np.cumsum(n + pad)[:-1]]).astype(np.int64)
    n_f = int((n + pad).sum())
    n_joints = w.size
    pts = np.zeros((n_f, n_joints, 3))
    clip_frame = np.full(n_f, -1, dtype=np.int64)
    for c, p in enumerate(clips):
        pts[frame0[c] : frame0[c] + n[c]] = p
        clip_frame[frame0[c] : frame0[c] + n[c]] = c
    real = clip_frame >= 0
    wj = float(w.sum())
    n_w = n_f - k + 1
    clip_of = np.full(n_w, -1, dtype=np.int64)
    for c in range(len(clips)):
        clip_of[frame0[c] : frame0[c] + n[c] - k + 1] = c
    valid = clip_of >= 0

    if align:
        cx = pts[:, :, 0] @ w / wj
        cz = pts[:, :, 2] @ w / wj
        owner = clip_frame[real]
        shift = np.stack([np.bincount(owner, cx[real]), np.bincount(owner, cz[real])], axis=1)
        shift /= n[:, None]
        xh = pts[:, :, 0] - cx[:, None]
        zh = pts[:, :, 2] - cz[:, None]
        yh = pts[:, :, 1] - pts[real, :, 1].mean(axis=0)
        cx = cx - np.where(real, shift[np.maximum(clip_frame, 0), 0], 0.0)
        cz = cz - np.where(real, shift[np.maximum(clip_frame, 0), 1], 0.0)
        qh = (xh**2 + zh**2) @ w
        qy = yh**2 @ w
        cwx = np.lib.stride_tricks.sliding_window_view(cx, k)
        cwz = np.lib.stride_tricks.sliding_window_view(cz, k)
        cbx, cbz = cwx.mean(axis=1), cwz.mean(axis=1)
        spread = wj * (((cwx - cbx[:, None]) ** 2).sum(axis=1) + ((cwz - cbz[:, None]) ** 2).sum(axis=1))
        e = _window_sum(qh + qy, k) + spread
        fa = np.concatenate([xh * w, zh * w], axis=1)
        fbt = np.concatenate([xh.T, zh.T], axis=0)
        fa3, fbt3 = yh * w, yh.T
        scale12 = _fixed_point_scale(float((qh + wj * (cx**2 + cz**2)).max()), k)
        scale3 = _fixed_point_scale(float(qy.max()), k)
    else:
        ph = pts - pts[real].mean(axis=0)
        q = np.einsum("fjd,j->f", ph**2, w)
        e = _window_sum(q, k)
        fa = np.concatenate([ph[:, :, d] * w for d in range(3)], axis=1)
        fbt = np.concatenate([ph[:, :, d].T for d in range(3)], axis=0)
        fa3 = fbt3 = np.zeros((1, 1))
        cx = cz = np.zeros(n_f)
        cbx = cbz = np.zeros(n_w)
        shift = np.zeros((len(clips), 2))
        scale12 = _fixed_point_scale(float(q.max()), k)
        scale3 = 1.0
    e = np.where(valid, e, np.inf)
    return _Features(
        k=k,
        align=align,
        w_joint=wj,
        frame0=frame0,
        n_frames=n,
        fa=np.ascontiguousarray(fa, dtype=dtype),
        fbt=np.ascontiguousarray(fbt, dtype=dtype),
        fa3=np.ascontiguousarray(fa3, dtype=dtype),
        fbt3=np.ascontiguousarray(fbt3, dtype=dtype),
        cx=np.ascontiguousarray(cx),
        cz=np.ascontiguousarray(cz),
        shift=shift,
        e=np.ascontiguousarray(e),
        cbx=np.ascontiguousarray(cbx),
        cbz=np.ascontiguousarray(cbz),
        clip_of=clip_of,
        scale12=scale12,
        scale3=scale3,
    )


def _alignment(feat: _Features, r: np.ndarray, c: np.ndarray, a: np.ndarray, b: np.ndarray):
    """(theta, x0, z0) for window pairs (r, c) from the centred cross sums a and b."""
    if not feat.align:
        return np.zeros(r.shape), np.zeros(r.shape), np.zeros(r.shape)
    theta = np.arctan2(b, a)
    ca, cb = feat.clip_of[r], feat.clip_of[c]
    xa, za = feat.cbx[r] + feat.shift[ca, 0], feat.cbz[r] + feat.shift[ca, 1]
    xb, zb = feat.cbx[c] + feat.shift[cb, 0], feat.cbz[c] + feat.shift[cb, 1]
    cos, sin = np.cos(theta), np.sin(theta)
    return theta, xa - (cos * xb + sin * zb), za - (-sin * xb + cos * zb)


def _rms(d: np.ndarray, total_weight: float) -> np.ndarray:
    return np.sqrt(np.maximum(d, 0.0) / total_weight)


def distance_block(
    pa: np.ndarray,
    pb: np.ndarray,
    w: np.ndarray,
    k: int,
    align: bool = True,
    dtype=np.float64,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Full (windows of A) x (windows of B) matrices ``(rms, theta, x0, z0)`` for two clips.

    For plots and tests on small clips: it holds whole matrices. Same features and formula as
    :func:`scan` (GEMM in ``dtype``), but windows are summed plainly in float64 with numpy.
    """
    clips, w = _check_inputs([pa, pb], w, k)
    feat = _features(clips, w, k, align, dtype)
    ra = np.arange(feat.frame0[0], feat.frame0[0] + feat.n_frames[0])
    rb = np.arange(feat.frame0[1], feat.frame0[1] + feat.n_frames[1])
    na, nb = ra.size - k + 1, rb.size - k + 1
    g = (feat.fa[ra] @ feat.fbt[:, rb]).astype(np.float64)
    wj = feat.w_joint
    if align:
        half = w.size
        g2 = (feat.fa[ra] @ np.concatenate([feat.fbt[half:, rb], -feat.fbt[:half, rb]])).astype(np.float64)
        g3 = (feat.fa3[ra] @ feat.fbt3[:, rb]).astype(np.float64)
        g += wj * (np.outer(feat.cx[ra], feat.cx[rb]) + np.outer(feat.cz[ra], feat.cz[rb]))
        g2 += wj * (np.outer(feat.cx[ra], feat.cz[rb]) - np.outer(feat.cz[ra], feat.cx[rb]))
        h = [sum(m[t : t + na, t : t + nb] for t in range(k)) for m in (g, g2, g3)]
        r, c = np.meshgrid(ra[:na], rb[:nb], indexing="ij")
        tw = k * wj
        a = h[0] - tw * (feat.cbx[r] * feat.cbx[c] + feat.cbz[r] * feat.cbz[c])
        b = h[1] - tw * (feat.cbx[r] * feat.cbz[c] - feat.cbz[r] * feat.cbx[c])
        d = feat.e[r] + feat.e[c] - 2.0 * h[2] - 2.0 * np.hypot(a, b)
        theta, x0, z0 = _alignment(feat, r, c, a, b)
    else:
        h = sum(g[t : t + na, t : t + nb] for t in range(k))
        d = feat.e[ra[:na], None] + feat.e[None, rb[:nb]] - 2.0 * h
        theta = x0 = z0 = np.zeros((na, nb))
    return _rms(d, k * wj), theta, x0, z0


# --------------------------------------------------------------------------------------------
# The numba kernel
# --------------------------------------------------------------------------------------------


@njit(cache=True)
def _q(g, term, scale):
    """A frame-pair sum in fixed point: GEMM part plus its exact float64 centroid part."""
    return np.int64((np.float64(g) + term) * scale)


@njit(cache=True)
def _exact(g12, g3, align, wc, gr, gc, fr, fc, k, cx, cz, wj, s12, s3):
    """Window sums H1, H2, H3 at one pair from its k frame pairs (start of a recurrence).

    Must round exactly like :func:`_advance_aligned` so both give the same integers."""
    h1 = np.int64(0)
    h2 = np.int64(0)
    h3 = np.int64(0)
    for t in range(k):
        if align:
            xr, zr, xc, zc = cx[fr + t], cz[fr + t], cx[fc + t], cz[fc + t]
            h1 += _q(g12[gr + t, gc + t], wj * (xr * xc + zr * zc), s12)
            h2 += _q(g12[gr + t, wc + gc + t], wj * (xr * zc - zr * xc), s12)
            h3 += _q(g3[gr + t, gc + t], 0.0, s3)
        else:
            h1 += _q(g12[gr + t, gc + t], 0.0, s12)
    return h1, h2, h3


@njit(nogil=True, cache=True)
def _advance_aligned(h1, h2, h3, g1h, g2h, g3h, g1t, g2t, g3t, xr_h, zr_h, xr_t, zr_t,
                     xh, zh, xt, zt, wj, s12, s3):
    """H(r, c) = H(r-1, c-1) + G(r-1+k, c-1+k) - G(r-1, c-1) along one row (1-D views:
    h* at the row's diagonals, g*h / g*t the head / tail G rows, xh.. the column centroids)."""
    for c in range(h1.size):
        h1[c] += _q(g1h[c], wj * (xr_h * xh[c] + zr_h * zh[c]), s12) - _q(
            g1t[c], wj * (xr_t * xt[c] + zr_t * zt[c]), s12
        )
        h2[c] += _q(g2h[c], wj * (xr_h * zh[c] - zr_h * xh[c]), s12) - _q(
            g2t[c], wj * (xr_t * zt[c] - zr_t * xt[c]), s12
        )
        h3[c] += _q(g3h[c], 0.0, s3) - _q(g3t[c], 0.0, s3)


@njit(nogil=True, cache=True)
def _advance_plain(h1, g1h, g1t, s12):
    for c in range(h1.size):
        h1[c] += _q(g1h[c], 0.0, s12) - _q(g1t[c], 0.0, s12)


@njit(nogil=True, cache=True)
def _d_aligned(drow, arow, brow, h1, h2, h3, er, xr, zr, e, cbx, cbz, tw, i12, i3):
    """D, a, b of one row (1-D views); a and b are the centred cross sums, theta = atan2(b, a)."""
    for c in range(drow.size):
        a = np.float64(h1[c]) * i12 - tw * (xr * cbx[c] + zr * cbz[c])
        b = np.float64(h2[c]) * i12 - tw * (xr * cbz[c] - zr * cbx[c])
        drow[c] = er + e[c] - 2.0 * (np.float64(h3[c]) * i3) - 2.0 * np.sqrt(a * a + b * b)
        arow[c] = a
        brow[c] = b


@njit(nogil=True, cache=True)
def _d_plain(drow, h1, er, e, i12):
    for c in range(drow.size):
        drow[c] = er + e[c] - 2.0 * (np.float64(h1[c]) * i12)


@njit(nogil=True, cache=True, fastmath={"nnan", "nsz"})
def _run_min(d):
    m = np.inf
    for v in d:
        m = min(m, v)
    return m


@njit(nogil=True, cache=True)
def _minimum_flags(up, mid, dn, flags):
    """flags[p] = 1 where mid[p] is below its 8 neighbours (vectorizes; positions 1..n)."""
    for p in range(1, mid.size - 1):
        m = min(min(min(mid[p - 1], mid[p + 1]), min(up[p - 1], up[p])),
                min(min(up[p + 1], dn[p - 1]), min(dn[p], dn[p + 1])))
        flags[p] = mid[p] < m


@njit(nogil=True, cache=True)
def _detect(dr, ar, br, flags, rm, c_lo, c_hi, p_off, clip_of, gap, thr, tw, hist, out_i, out_c,
            n_out):
    """Strict 8-neighbour minima of row rm (ring slot rm % 3 of D) in columns [c_lo, c_hi):
    counted in the histogram, recorded if D <= thr. Returns the new record count.

    Minima are rare (about one pair in a thousand), so the flags are scanned 8 at a time."""
    mid, arow, brow = dr[rm % 3], ar[rm % 3], br[rm % 3]
    _minimum_flags(dr[(rm + 2) % 3], mid, dr[(rm + 1) % 3], flags)
    words = flags.view(np.uint64)
    for u in range((c_lo + p_off) // 8, (c_hi + p_off + 7) // 8):
        if words[u] == 0:
            continue
        for p in range(max(8 * u, c_lo + p_off), min(8 * u + 8, c_hi + p_off)):
            c = p - p_off
            if flags[p] == 0 or (clip_of[rm] == clip_of[c] and c - rm < gap):
                continue
            v = mid[p]
            rms = math.sqrt(max(v, 0.0) / tw)
            b = 0
            if rms >= _HIST_LO:
                b = min(_HIST_BINS - 1, 1 + int(_HIST_PER_DECADE * math.log10(rms / _HIST_LO)))
            hist[b] += 1
            if v <= thr:
                out_i[n_out, 0] = rm
                out_i[n_out, 1] = c
                out_c[n_out, 0] = v
                out_c[n_out, 1] = arow[p]
                out_c[n_out, 2] = brow[p]
                n_out += 1
    return n_out


@njit(nogil=True, cache=True)
def _strip(align, g12, g3, g_r0, g_c0, sr0, sr1, geo, k, fpar, cx, cz, e, cbx, cbz, clip_of,
           seg, gap, h, dr, ar, br, flags, hist, out_i, out_c, runs, mloc):
    """Rows [sr0, sr1) of one tile; returns how many minima it recorded in out_i / out_c.

    ``g12`` / ``g3`` hold G for frame rows from g_r0 and frame columns from g_c0 (G1 then G2
    side by side in g12 when aligning). ``geo`` = (rc0, rc1, ri0, ri1, cc0, cc1, ci0, ci1,
    diag, oms, seg_r0): computed and interior rows and columns (interior plus a one-window
    halo), whether the tile is on the diagonal (there only columns >= row - 1 are needed),
    whether to fold OMS minima into ``mloc``. ``fpar`` = (sum w, W, s12, 1/s12, s3, 1/s3, D
    threshold). The state carried from strip to strip: ``h`` (window sums by diagonal) and the
    last three rows of D, a, b (``dr``, ``ar``, ``br``, indexed by column + 1 - ci0).
    """
    rc0, rc1, ri0, ri1, cc0, cc1, ci0, ci1, diag, oms, seg_r0 = (
        geo[0], geo[1], geo[2], geo[3], geo[4], geo[5], geo[6], geo[7], geo[8], geo[9], geo[10]
    )
    wj, tw, s12, i12, s3, i3, thr = fpar[0], fpar[1], fpar[2], fpar[3], fpar[4], fpar[5], fpar[6]
    wc = g12.shape[1] // 2 if align else g12.shape[1]
    p_off = 1 - ci0
    count = 0
    h1, h2, h3 = h[0], h[min(1, h.shape[0] - 1)], h[h.shape[0] - 1]
    for r in range(sr0, sr1):
        lo = max(cc0, r - 1) if diag else cc0
        if lo >= cc1:
            break
        i_off = rc1 - 1 - cc0 - r  # H(r, c) is h[:, c + i_off]: one slot per diagonal
        gr = r - g_r0
        # window sums H(r, c), c in [lo, cc1): exactly on the first row and column, else by
        # the recurrence from row r - 1
        first = lo
        if r == rc0 or lo == cc0:
            last = cc1 if r == rc0 else lo + 1
            for c in range(lo, last):
                v1, v2, v3 = _exact(g12, g3, align, wc, gr, c - g_c0, r, c, k, cx, cz, wj, s12, s3)
                h1[c + i_off] = v1
                if align:
                    h2[c + i_off] = v2
                    h3[c + i_off] = v3
            first = last
        if first < cc1:
            hs, he = first + i_off, cc1 + i_off
            gh, gt = gr - 1 + k, gr - 1
            ch, ct = first - 1 + k - g_c0, first - 1 - g_c0
            n = cc1 - first
            if align:
                fh, ft = r - 1 + k, r - 1
                _advance_aligned(
                    h1[hs:he], h2[hs:he], h3[hs:he],
                    g12[gh, ch : ch + n], g12[gh, wc + ch : wc + ch + n], g3[gh, ch : ch + n],
                    g12[gt, ct : ct + n], g12[gt, wc + ct : wc + ct + n], g3[gt, ct : ct + n],
                    cx[fh], cz[fh], cx[ft], cz[ft],
                    cx[first - 1 + k : cc1 - 1 + k], cz[first - 1 + k : cc1 - 1 + k],
                    cx[first - 1 : cc1 - 1], cz[first - 1 : cc1 - 1], wj, s12, s3,
                )
            else:
                _advance_plain(h1[hs:he], g12[gh, ch : ch + n], g12[gt, ct : ct + n], s12)
        # D of row r (inf where the row's window is not inside one clip)
        slot = r % 3
        drow = dr[slot, lo + p_off : cc1 + p_off]
        hs, he = lo + i_off, cc1 + i_off
        if e[r] == np.inf:
            drow[:] = np.inf
        elif align:
            _d_aligned(drow, ar[slot, lo + p_off : cc1 + p_off], br[slot, lo + p_off : cc1 + p_off],
                       h1[hs:he], h2[hs:he], h3[hs:he], e[r], cbx[r], cbz[r],
                       e[lo:cc1], cbx[lo:cc1], cbz[lo:cc1], tw, i12, i3)
        else:
            _d_plain(drow, h1[hs:he], e[r], e[lo:cc1], i12)
        # OMS: segment minima of row r
        if oms and ri0 <= r < ri1 and seg[r] >= 0:
            srow = mloc[seg[r] - seg_r0]
            for u in range(runs.shape[0]):
                c_a, c_b = max(runs[u, 0], lo), runs[u, 1]
                if c_a < c_b:
                    srow[runs[u, 2]] = min(srow[runs[u, 2]], _run_min(dr[slot, c_a + p_off : c_b + p_off]))
        # minima of row r - 1 now that its lower neighbours are known; the last interior
        # row, when no halo row follows it (bottom of the matrix), against a row of inf
        if ri0 <= r - 1 < ri1:
            count = _detect(dr, ar, br, flags, r - 1, max(ci0, r), ci1, p_off,
                            clip_of, gap, thr, tw, hist, out_i, out_c, count)
        if r == ri1 - 1 and rc1 == ri1:
            dr[(r + 1) % 3, :] = np.inf
            count = _detect(dr, ar, br, flags, r, max(ci0, r + 1), ci1, p_off,
                            clip_of, gap, thr, tw, hist, out_i, out_c, count)
    return count


@njit(cache=True)
def _matrix_minima(d, out_i, out_c):
    """Feed a whole matrix through :func:`_detect`, row by row, as :func:`_strip` does."""
    rows, cols = d.shape
    dr = np.full((3, cols + 2), np.inf)
    ab = np.zeros((3, cols + 2))
    flags = np.zeros(-(-(cols + 2) // 8) * 8, dtype=np.uint8)
    hist = np.zeros(_HIST_BINS, dtype=np.int64)
    own_clip = np.arange(max(rows, cols))  # every window its own clip, gap 0: no gap rule
    if rows:
        dr[0, 1 : cols + 1] = d[0]
    count = 0
    for r in range(rows):
        dr[(r + 1) % 3, :] = np.inf
        if r + 1 < rows:
            dr[(r + 1) % 3, 1 : cols + 1] = d[r + 1]
        count = _detect(dr, ab, ab, flags, r, 0, cols, 1, own_clip, 0, np.inf, 1.0, hist, out_i,
                        out_c, count)
    return count


def find_local_minima(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of the strict local minima of a matrix in the 8-neighbourhood.

    A cell is a minimum if it is below each neighbour that exists (a plateau of equal values
    has none; inf is never a minimum). It runs the detector of :func:`scan`'s kernel, so the
    rule can be checked on a hand-made surface.
    """
    d = np.ascontiguousarray(d, dtype=np.float64)
    if d.ndim != 2:
        raise BuildError(f"find_local_minima needs a matrix, got shape {d.shape}")
    cap = (d.shape[0] // 2 + 1) * (d.shape[1] // 2 + 1)
    out_i = np.empty((cap, 2), dtype=np.int64)
    n = _matrix_minima(d, out_i, np.empty((cap, 3)))
    return out_i[:n, 0].copy(), out_i[:n, 1].copy()


# --------------------------------------------------------------------------------------------
# Driver
# --------------------------------------------------------------------------------------------


@dataclass
class ScanResult:
    """Output of :func:`scan`.

    Candidates: strict local minima of every (clip A, clip B) block with rms <= keep_below, one
    row per unordered window pair, ``clip_a < clip_b`` or ``clip_a == clip_b`` and ``frame_a <
    frame_b``, sorted by (clip_a, frame_a, clip_b, frame_b). ``(theta, x0, z0)`` maps window
    (clip_b, frame_b) onto (clip_a, frame_a); the reverse edge (b, j) -> (a, i) has the same rms
    and the alignment :func:`inverse_alignment` gives.

    ``hist_counts`` counts *all* strict minima (before keep_below) by rms in the bins
    ``hist_edges`` (log-spaced, 0.46 % wide), for picking a threshold as a quantile.
    ``oms`` is the clips x clips Overall Motion Similarity (rms units) or None.
    ``timings``: wall seconds of "prepare", "tiles", "finish", "total", and thread-seconds
    (summed over the worker threads) of "gemm" and "kernel". ``stats``: "pairs" (window pairs
    covered, a <= b, diagonal included), "gemm_flops", "tiles", "strips", "threads".
    """

    clip_a: np.ndarray
    frame_a: np.ndarray
    clip_b: np.ndarray
    frame_b: np.ndarray
    rms: np.ndarray
    theta: np.ndarray
    x0: np.ndarray
    z0: np.ndarray
    oms: np.ndarray | None
    hist_edges: np.ndarray
    hist_counts: np.ndarray
    timings: dict[str, float] = field(default_factory=dict)
    stats: dict[str, float] = field(default_factory=dict)

    @property
    def size(self) -> int:
        return int(self.rms.size)

    @property
    def n_minima(self) -> int:
        """All strict local minima found, whether or not under keep_below."""
        return int(self.hist_counts.sum())

    def minima_quantile(self, q: ArrayLike) -> float | np.ndarray:
        """Approximate quantile(s) of all minima rms (geometric interpolation within a bin)."""
        q = np.asarray(q, dtype=np.float64)
        if self.n_minima == 0:
            raise BuildError("the distance pass found no local minima: are the clips longer than the window?")
        cum = np.cumsum(self.hist_counts)
        target = np.clip(q, 0.0, 1.0) * (self.n_minima - 1) + 0.5
        b = np.searchsorted(cum, target, side="right").clip(0, _HIST_BINS - 1)
        before = np.where(b > 0, cum[b - 1], 0)
        frac = (target - before) / np.maximum(self.hist_counts[b], 1)
        lo, hi = self.hist_edges[b], self.hist_edges[b + 1]
        value = np.where(b == 0, hi * frac, lo * (hi / np.maximum(lo, 1e-300)) ** frac)
        return float(value) if value.ndim == 0 else value


def _hist_edges() -> np.ndarray:
    return np.concatenate([[0.0], _HIST_LO * 10.0 ** (np.arange(_HIST_BINS) / _HIST_PER_DECADE)])


def _diagonal_tiles(lo: int, hi: int, size: int) -> Iterator[tuple[int, int, int, int, bool]]:
    """Cover the upper triangle of the square [lo, hi)^2 with small diagonal tiles and
    rectangles, halving, so no tile is mostly empty."""
    if hi - lo <= size:
        yield lo, hi, lo, hi, True
        return
    mid = lo + (hi - lo) // 2
    yield from _diagonal_tiles(lo, mid, size)
    yield lo, mid, mid, hi, False
    yield from _diagonal_tiles(mid, hi, size)


def _tiles(n_w: int, tile: int) -> list[tuple[int, int, int, int, bool]]:
    """(row lo, row hi, col lo, col hi, diagonal) tiles covering the upper triangle."""
    out = []
    for r0 in range(0, n_w, tile):
        r1 = min(r0 + tile, n_w)
        out.extend(_diagonal_tiles(r0, r1, min(tile, _DIAG_TILE)))
        out.extend((r0, r1, c0, min(c0 + tile, n_w), False) for c0 in range(r1, n_w, tile))
    return out


def _segments(feat: _Features, s: int) -> tuple[np.ndarray, np.ndarray]:
    """Global segment id of every window start (-1 if invalid) and each clip's first segment."""
    n_w = feat.n_frames - feat.k + 1
    n_seg = -(-n_w // s)
    seg0 = np.concatenate([[0], np.cumsum(n_seg)]).astype(np.int64)
    seg = np.full(feat.n_windows, -1, dtype=np.int64)
    for c in range(n_w.size):
        seg[feat.frame0[c] : feat.frame0[c] + n_w[c]] = seg0[c] + np.arange(n_w[c]) // s
    return seg, seg0


def _openblas_thread_control() -> tuple[Callable, Callable] | None:
    """OpenBLAS' (set, get) number-of-threads functions, if an OpenBLAS is loaded (Linux)."""
    try:
        with open("/proc/self/maps") as maps:
            libs = sorted({line.split()[-1] for line in maps if "openblas" in line.lower()})
    except OSError:
        return None
    names = [(f"{p}_set_num_threads{s}", f"{p}_get_num_threads{s}")
             for p in ("scipy_openblas", "openblas") for s in ("64_", "")]
    for path in libs:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for set_name, get_name in names:
            if hasattr(lib, set_name) and hasattr(lib, get_name):
                return getattr(lib, set_name), getattr(lib, get_name)
    return None


@contextmanager
def _blas_single_threaded() -> Iterator[None]:
    """Run OpenBLAS single-threaded meanwhile (no-op for another BLAS).

    The scan runs one tile per worker thread. OpenBLAS' own threads, spinning between the
    many small GEMMs, fight those workers: measured here, GEMM ran 30x slower."""
    control = _openblas_thread_control()
    if control is None:
        yield
        return
    set_threads, get_threads = control
    before = int(get_threads())
    set_threads(1)
    try:
        yield
    finally:
        set_threads(before)


@dataclass
class _TileOut:
    found_i: np.ndarray  # (n, 2) window starts (row, column) of recorded minima
    found_c: np.ndarray  # (n, 3) D, a, b
    hist: np.ndarray
    mloc: np.ndarray | None  # segment minima of D, rows from seg_r0, columns from seg_c0
    seg_r0: int
    seg_c0: int
    t_gemm: float
    t_kernel: float
    flops: float
    strips: int


class _Scanner:
    """Runs single tiles of one scan (thread-safe: a tile's state is its own)."""

    def __init__(self, feat: _Features, *, thr: float, gap: int, seg: np.ndarray | None):
        self.feat = feat
        self.gap = gap
        self.seg = seg
        tw = feat.k * feat.w_joint
        self.fpar = np.array(
            [feat.w_joint, tw, feat.scale12, 1 / feat.scale12, feat.scale3, 1 / feat.scale3, thr]
        )

    def run(self, r0: int, r1: int, c0: int, c1: int, diag: bool) -> _TileOut:
        feat, k = self.feat, self.feat.k
        n_w = feat.n_windows
        rc0, rc1 = max(r0 - 1, 0), min(r1 + 1, n_w)
        cc0, cc1 = max(c0 - 1, 0), min(c1 + 1, n_w)
        f0, f1 = cc0, cc1 + k - 1
        wc = f1 - f0
        # GEMM columns: [x; z | z; -x] and y (align) or [x; y; z] (plain)
        if feat.align:
            half = feat.fbt.shape[0] // 2
            b12 = np.empty((2 * half, 2 * wc), dtype=feat.fbt.dtype)
            b12[:, :wc] = feat.fbt[:, f0:f1]
            b12[:half, wc:] = feat.fbt[half:, f0:f1]
            b12[half:, wc:] = -feat.fbt[:half, f0:f1]
            b3 = np.ascontiguousarray(feat.fbt3[:, f0:f1])
        else:
            b12 = np.ascontiguousarray(feat.fbt[:, f0:f1])
        rows = min(_STRIP_ROWS, rc1 - rc0) + k
        g12_buf = np.empty((rows, b12.shape[1]), dtype=b12.dtype)
        g3_buf = np.empty((rows, wc), dtype=b12.dtype) if feat.align else g12_buf
        width = c1 - c0 + 2
        h = np.zeros((3 if feat.align else 1, (cc1 - cc0) + (rc1 - rc0)), dtype=np.int64)
        dr = np.full((3, width), np.inf)
        ar = np.zeros((3, width) if feat.align else (1, 1))
        br = np.zeros_like(ar)
        flags = np.zeros(-(-width // 8) * 8, dtype=np.uint8)
        runs, mloc, seg_r0, seg_c0 = self._oms_runs(r0, r1, c0, c1)
        geo = np.array([rc0, rc1, r0, r1, cc0, cc1, c0, c1, int(diag), int(mloc is not None), seg_r0])
        cap = (_STRIP_ROWS // 2 + 2) * (width // 2 + 2)
        out_i = np.empty((cap, 2), dtype=np.int64)
        out_c = np.empty((cap, 3))
        hist = np.zeros(_HIST_BINS, dtype=np.int64)
        found_i, found_c = [], []
        t_gemm = t_kernel = flops = 0.0
        strips = 0
        seg = self.seg if self.seg is not None else np.zeros(1, dtype=np.int64)
        mloc_k = mloc if mloc is not None else np.zeros((1, 1))
        for sr0 in range(rc0, rc1, _STRIP_ROWS):
            sr1 = min(sr0 + _STRIP_ROWS, rc1)
            g_r0 = max(sr0 - 1, rc0)
            g_r1 = sr1 + k - 1
            nr = g_r1 - g_r0
            t0 = time.perf_counter()
            g12 = g12_buf[:nr]
            np.matmul(feat.fa[g_r0:g_r1], b12, out=g12)
            flops += 2.0 * nr * b12.shape[0] * b12.shape[1]
            if feat.align:
                g3 = g3_buf[:nr]
                np.matmul(feat.fa3[g_r0:g_r1], b3, out=g3)
                flops += 2.0 * nr * b3.shape[0] * wc
            else:
                g3 = g12
            t1 = time.perf_counter()
            n_out = _strip(
                feat.align, g12, g3, g_r0, f0, sr0, sr1, geo, k, self.fpar, feat.cx, feat.cz,
                feat.e, feat.cbx, feat.cbz, feat.clip_of, seg, self.gap, h, dr, ar, br, flags, hist,
                out_i, out_c, runs, mloc_k,
            )
            t_kernel += time.perf_counter() - t1
            t_gemm += t1 - t0
            strips += 1
            if n_out:
                found_i.append(out_i[:n_out].copy())
                found_c.append(out_c[:n_out].copy())
        return _TileOut(
            found_i=np.concatenate(found_i) if found_i else np.zeros((0, 2), dtype=np.int64),
            found_c=np.concatenate(found_c) if found_c else np.zeros((0, 3)),
            hist=hist,
            mloc=mloc,
            seg_r0=seg_r0,
            seg_c0=seg_c0,
            t_gemm=t_gemm,
            t_kernel=t_kernel,
            flops=flops,
            strips=strips,
        )

    def _oms_runs(self, r0: int, r1: int, c0: int, c1: int):
        """Runs of interior columns inside one segment, (lo, hi, segment - seg_c0), and the
        tile's table of segment minima (None without OMS)."""
        if self.seg is None:
            return np.zeros((0, 3), dtype=np.int64), None, 0, 0
        rows = self.seg[r0:r1][self.seg[r0:r1] >= 0]
        s = self.seg[c0:c1]
        cut = np.flatnonzero(np.diff(s)) + 1
        lo = np.concatenate([[0], cut])
        hi = np.concatenate([cut, [s.size]])
        keep = s[lo] >= 0
        lo, hi, sid = lo[keep], hi[keep], s[lo[keep]]
        if rows.size == 0 or sid.size == 0:
            return np.zeros((0, 3), dtype=np.int64), None, 0, 0
        seg_r0, seg_c0 = int(rows.min()), int(sid.min())
        runs = np.stack([c0 + lo, c0 + hi, sid - seg_c0], axis=1).astype(np.int64)
        mloc = np.full((int(rows.max()) - seg_r0 + 1, int(sid.max()) - seg_c0 + 1), np.inf)
        return runs, mloc, seg_r0, seg_c0


def scan(
    points: Sequence[np.ndarray],
    w: np.ndarray,
    k: int = 10,
    *,
    align: bool = True,
    keep_below: float | None = None,
    oms_segment: int | None = None,
    same_clip_gap: int | None = None,
    tile: int = 2048,
    dtype=np.float32,
    progress: Callable[[int, int], None] | None = None,
) -> ScanResult:
    """Compare every window of every clip with every other, keeping only what the build needs.

    ``points[c]`` is clip c's joint positions (n_c, J, 3), ``w`` the joint weights (J,), ``k``
    the window length. ``align=True`` minimises over rotation about Y and horizontal
    translation (full body, world space); ``align=False`` compares points as given (a child
    layer in its attachment's frame). Candidates are the strict local minima (8-neighbourhood)
    of each (clip A, clip B) block with rms <= ``keep_below`` (None: all), minus same-clip
    pairs with |i - j| < ``same_clip_gap`` (default k). With ``oms_segment = s`` each clip's
    window starts are cut into runs of s and OMS(A, B) = mean over segment pairs (u, v) of the
    min rms over u x v (OMS(A, A) included, no gap rule). ``tile`` is the tile edge in
    windows; ``dtype`` the GEMM precision (float32 fast, float64 for tests). ``progress(done,
    total)`` is called after each tile. Raises BuildError for bad input (a clip shorter than k
    names its index and length).
    """
    t_start = time.perf_counter()
    clips, w = _check_inputs(points, w, k)
    k = int(k)
    gap = k if same_clip_gap is None else int(same_clip_gap)
    if gap < 1:
        raise BuildError(f"same_clip_gap must be at least 1, got {same_clip_gap}")
    if int(tile) != tile or tile < 2:
        raise BuildError(f"tile must be an integer >= 2, got {tile!r}")
    if oms_segment is not None and (int(oms_segment) != oms_segment or oms_segment < 1):
        raise BuildError(f"oms_segment must be a positive integer, got {oms_segment!r}")
    if keep_below is not None and not keep_below >= 0:
        raise BuildError(f"keep_below must be a non-negative rms, got {keep_below!r}")
    dtype = np.dtype(dtype)
    if dtype not in (np.float32, np.float64):
        raise BuildError(f"dtype must be float32 or float64, got {dtype}")
    feat = _features(clips, w, k, align, dtype)
    tw = k * feat.w_joint
    seg = seg0 = None
    n_seg = 0
    if oms_segment is not None:
        seg, seg0 = _segments(feat, int(oms_segment))
        n_seg = int(seg0[-1])
        if n_seg * n_seg > _MAX_OMS_CELLS:
            raise BuildError(
                f"oms_segment = {oms_segment} gives {n_seg} segments, too many for the OMS table: "
                "use longer segments"
            )
    thr = np.inf if keep_below is None else float(keep_below) ** 2 * tw
    scanner = _Scanner(feat, thr=thr, gap=gap, seg=seg)
    table = np.full((n_seg, n_seg), np.inf) if seg is not None else None
    hist = np.zeros(_HIST_BINS, dtype=np.int64)
    found_i, found_c = [], []
    t_gemm = t_kernel = flops = 0.0
    strips = 0
    t_prep = time.perf_counter()
    tiles = _tiles(feat.n_windows, int(tile))
    pool = ThreadPoolExecutor(numba.get_num_threads())
    try:
        with _blas_single_threaded():
            futures = [pool.submit(scanner.run, *t) for t in tiles]
            for done, future in enumerate(as_completed(futures), 1):
                out = future.result()
                found_i.append(out.found_i)
                found_c.append(out.found_c)
                hist += out.hist
                if out.mloc is not None:
                    rows, cols = out.mloc.shape
                    block = table[out.seg_r0 : out.seg_r0 + rows, out.seg_c0 : out.seg_c0 + cols]
                    np.minimum(block, out.mloc, out=block)
                t_gemm += out.t_gemm
                t_kernel += out.t_kernel
                flops += out.flops
                strips += out.strips
                if progress is not None:
                    progress(done, len(tiles))
    finally:
        pool.shutdown(wait=True, cancel_futures=True)  # an interrupt drops the queued tiles
    t_tiles = time.perf_counter()

    found_i = np.concatenate(found_i)
    found_c = np.concatenate(found_c)
    r, c = found_i[:, 0], found_i[:, 1]
    clip_a, clip_b = feat.clip_of[r], feat.clip_of[c]
    frame_a, frame_b = r - feat.frame0[clip_a], c - feat.frame0[clip_b]
    order = np.lexsort((frame_b, clip_b, frame_a, clip_a))
    theta, x0, z0 = _alignment(feat, r, c, found_c[:, 1], found_c[:, 2])
    oms = None
    if table is not None:
        mins = _rms(np.minimum(table, table.T), tw)
        sums = np.add.reduceat(np.add.reduceat(mins, seg0[:-1], axis=0), seg0[:-1], axis=1)
        counts = np.diff(seg0).astype(np.float64)
        oms = np.triu(sums / np.outer(counts, counts))
        oms += np.triu(oms, 1).T  # one value per clip pair, so the table is exactly symmetric
    n_w = feat.n_frames - k + 1
    t_end = time.perf_counter()
    return ScanResult(
        clip_a=clip_a[order].astype(np.int32),
        frame_a=frame_a[order].astype(np.int32),
        clip_b=clip_b[order].astype(np.int32),
        frame_b=frame_b[order].astype(np.int32),
        rms=_rms(found_c[order, 0], tw),
        theta=theta[order],
        x0=x0[order],
        z0=z0[order],
        oms=oms,
        hist_edges=_hist_edges(),
        hist_counts=hist,
        timings={
            "prepare": t_prep - t_start,
            "gemm": t_gemm,
            "kernel": t_kernel,
            "tiles": t_tiles - t_prep,
            "finish": t_end - t_tiles,
            "total": t_end - t_start,
        },
        stats={
            "pairs": float((n_w.sum() ** 2 + n_w.sum()) / 2),
            "gemm_flops": flops,
            "tiles": float(len(tiles)),
            "strips": float(strips),
            "threads": float(numba.get_num_threads()),
        },
    )
