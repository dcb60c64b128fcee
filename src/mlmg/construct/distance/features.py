"""Per-frame and per-window features of clips laid end to end: what the GEMMs and the kernel read.

Cancellation is kept out of the GEMM: x and z are taken relative to each frame's weighted
horizontal centroid (the centroid part is an exact float64 rank-2 term added later), and the
other coordinates relative to a reference point per joint. Every value here is a function of one
frame (or one window) and of per-clip or per-scan constants only, summed in a fixed order, so a
window's features are the same bits whichever other clips share its layout: that is what lets a
tile's result be cached by its clips' content and be the same for any tiling.

The GEMM is exact. Its operands are rounded to a grid of powers of two (:class:`Grid`, one per
scan) so fine that every product and every partial sum of a row-column dot product is a whole
number of grid units below 2**52: float64 holds each exactly, so BLAS gives the same bits in
any summation order, blocking, kernel (FMA or not) or thread count, on any CPU. The window
energies are the GEMMs' own exact self-products, so the cancellation in D sees one rounding of
the points, not two. The grid's step is about 2**-22 of the points' extent (1e-5 cm on a
figure), far below any distance a threshold tells apart.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit

from mlmg.errors import BuildError


def check_inputs(points: Sequence[np.ndarray], w: np.ndarray, k: int) -> tuple[list, np.ndarray]:
    if int(k) != k or k < 1:
        raise BuildError(f"window length k must be a positive integer, got {k!r}")
    if len(points) == 0:
        raise BuildError("no clips to compare")
    w = np.asarray(w, dtype=np.float64)
    clips = []
    for c, p in enumerate(points):
        # contiguous: a layer's points (an einsum's strided result) would compile the kernels again
        p = np.ascontiguousarray(p, dtype=np.float64)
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


def reference_point(clips: Sequence[np.ndarray]) -> np.ndarray:
    """Per joint, a point near the data's mean (J, 3), rounded to a coarse power-of-two grid.

    Coordinates are taken relative to it so the GEMM's operands stay small (a finer grid, see
    :class:`Grid`). Rounding makes it stable: one clip more or less almost never moves it, so
    cached tiles stay valid.
    """
    total = sum(p.sum(axis=0) for p in clips)
    mean = total / sum(p.shape[0] for p in clips)
    spread = max(float(np.abs(mean).max()), 1e-300)
    grid = 2.0 ** (np.floor(np.log2(spread)) - 3)
    return np.round(mean / grid) * grid


EXACT_BITS = 52  # a dot product's partial sums stay below 2**EXACT_BITS grid units: exact in float64


@dataclass(frozen=True)
class Grid:
    """The GEMM operands' rounding: row operands (weighted) are multiples of 1 / ``a``, column
    operands of 1 / ``b`` (``a3``, ``b3`` for the heights' GEMM), all powers of two."""

    a: float
    b: float
    a3: float
    b3: float


def _scales(bound_b: float, w_max: float, width: int) -> tuple[float, float]:
    """Powers of two (row, column) that put |w v| <= w_max bound_b and |v| <= bound_b on grids
    whose dot products of ``width`` terms stay below 2**EXACT_BITS units."""
    bits = EXACT_BITS - math.ceil(math.log2(max(width, 1)))
    bits_a, bits_b = bits // 2, bits - bits // 2
    top_b = math.ceil(math.log2(bound_b)) if bound_b > 0 else 0
    top_a = math.ceil(math.log2(bound_b * w_max)) if bound_b * w_max > 0 else 0
    return 2.0 ** (bits_a - top_a), 2.0 ** (bits_b - top_b)


def exact_grid(clips: Sequence[np.ndarray], w: np.ndarray, ref: np.ndarray, align: bool) -> Grid:
    """The grid for a scan of ``clips``, from bounds on what the GEMMs see: a joint's horizontal
    offset from its frame's weighted centroid is at most the frame's extent, a height or a
    plain coordinate its distance to the reference point. Only the bounds' powers of two
    matter, so the grid (and cached tiles) stays put as clips come and go."""
    w_max = float(np.max(w))
    j = w.size
    if align:
        reach = max(float(max(np.ptp(p[:, :, 0], axis=1).max(), np.ptp(p[:, :, 2], axis=1).max())) for p in clips)
        height = max(float(np.abs(p[:, :, 1] - ref[:, 1]).max()) for p in clips)
        a, b = _scales(reach, w_max, 2 * j)
        a3, b3 = _scales(height, w_max, j)
        return Grid(a, b, a3, b3)
    reach = max(float(np.abs(p - ref).max()) for p in clips)
    a, b = _scales(reach, w_max, 3 * j)
    return Grid(a, b, 1.0, 1.0)


def _on_grid(x: np.ndarray, scale: float) -> np.ndarray:
    """``x`` rounded to multiples of 1 / ``scale`` (a power of two: both steps are exact)."""
    return np.rint(x * scale) / scale


def clip_shift(p: np.ndarray, w: np.ndarray) -> np.ndarray:
    """A clip's mean weighted horizontal centroid (x, z): taken off its centroids, added back to
    the alignment's translation."""
    cx, cz = _centroids(p, w)
    return np.array([_mean(cx), _mean(cz)])


@njit(cache=True)
def _mean(v):
    s = 0.0
    for x in v:
        s += x
    return s / v.size


@njit(cache=True)
def _centroids(p, w):
    """Per frame, in a fixed order: the weighted horizontal centroid (x, z)."""
    n, nj = p.shape[0], p.shape[1]
    wj = 0.0
    for j in range(nj):
        wj += w[j]
    cx = np.zeros(n)
    cz = np.zeros(n)
    for f in range(n):
        sx = 0.0
        sz = 0.0
        for j in range(nj):
            sx += w[j] * p[f, j, 0]
            sz += w[j] * p[f, j, 2]
        cx[f] = sx / wj
        cz[f] = sz / wj
    return cx, cz


@njit(cache=True)
def _window_sums(cx, cz, q, k, wj):
    """Per window start: centroid means cbx, cbz and e = sum q + wj * (centroid spread)."""
    nw = q.size - k + 1
    cbx = np.zeros(nw)
    cbz = np.zeros(nw)
    e = np.zeros(nw)
    for i in range(nw):
        sx = 0.0
        sz = 0.0
        sq = 0.0
        for t in range(k):
            sx += cx[i + t]
            sz += cz[i + t]
            sq += q[i + t]
        mx = sx / k
        mz = sz / k
        spread = 0.0
        for t in range(k):
            dx = cx[i + t] - mx
            dz = cz[i + t] - mz
            spread += dx * dx + dz * dz
        cbx[i] = mx
        cbz[i] = mz
        e[i] = sq + wj * spread
    return cbx, cbz, e


@dataclass
class Features:
    """Everything the kernel reads about one layout of clip pieces laid end to end.

    Frame arrays have one entry per frame of the layout; window arrays one per window start,
    with ``e = inf`` where the window is not inside one piece. ``clip_of``/``frame_of`` name each
    valid window by its piece's clip (an index the caller chose) and frame within that clip.
    """

    k: int
    align: bool
    w_joint: float  # sum(w)
    frame0: np.ndarray  # (P,) first layout frame of each piece
    n_frames: np.ndarray  # (P,) frames of each piece
    fa: np.ndarray  # (F, 2J) [w x, w z] (align) or (F, 3J) [w x, w y, w z]: GEMM rows
    fbt: np.ndarray  # (2J, F) [x; z] (align) or (3J, F): GEMM columns
    fbt2: np.ndarray  # (2J, F) [z; -x] (align only): columns of the cross sum G2
    fa3: np.ndarray  # (F, J) w y (align only)
    fbt3: np.ndarray  # (J, F) y (align only)
    cx: np.ndarray  # (F,) frame centroid x minus its clip's shift (align)
    cz: np.ndarray
    shift: np.ndarray  # (P, 2) the clip shift taken off cx, cz, per piece
    e: np.ndarray  # (Nw,) window energy about the window centroid, inf if invalid
    cbx: np.ndarray  # (Nw,) window centroid (shifted like cx)
    cbz: np.ndarray
    piece_of: np.ndarray  # (Nw,) piece of the window start, -1 if invalid
    clip_of: np.ndarray  # (Nw,) clip of the window start, -1 if invalid
    frame_of: np.ndarray  # (Nw,) the window's first frame within its clip, -1 if invalid

    @property
    def n_windows(self) -> int:
        return int(self.e.size)


def window_features(
    pieces: Sequence[np.ndarray],
    w: np.ndarray,
    k: int,
    align: bool,
    *,
    ref: np.ndarray | None = None,
    grid: Grid | None = None,
    shifts: np.ndarray | None = None,
    clips: Sequence[int] | None = None,
    first_frames: Sequence[int] | None = None,
) -> Features:
    """Features of ``pieces`` (each (n, J, 3), frames of one clip) laid end to end.

    ``ref`` is the per-joint reference point (default :func:`reference_point` of the pieces),
    ``grid`` the GEMM operands' rounding (default :func:`exact_grid` of the pieces), ``shifts``
    each piece's clip shift (default its own :func:`clip_shift`), ``clips`` and
    ``first_frames`` each piece's clip and the clip frame of its first frame (default: piece
    index, 0). Between pieces at least one window is invalid, so minima never span two pieces.
    """
    n = np.array([p.shape[0] for p in pieces], dtype=np.int64)
    pad = 1 if k == 1 else 0  # with k >= 2 the straddling windows already separate the pieces
    frame0 = np.concatenate([[0], np.cumsum(n + pad)[:-1]]).astype(np.int64)
    n_f = int((n + pad).sum())
    n_joints = w.size
    ref = reference_point(pieces) if ref is None else np.asarray(ref, dtype=np.float64)
    grid = exact_grid(pieces, w, ref, align) if grid is None else grid
    if shifts is None:
        shifts = np.array([clip_shift(p, w) for p in pieces]) if align else np.zeros((len(pieces), 2))
    clips = range(len(pieces)) if clips is None else clips
    first_frames = [0] * len(pieces) if first_frames is None else first_frames
    wj = float(w.sum())
    n_w = n_f - k + 1
    piece_of = np.full(n_w, -1, dtype=np.int64)
    clip_of = np.full(n_w, -1, dtype=np.int64)
    frame_of = np.full(n_w, -1, dtype=np.int64)
    e = np.full(n_w, np.inf)
    cbx = np.zeros(n_w)
    cbz = np.zeros(n_w)
    cx = np.zeros(n_f)
    cz = np.zeros(n_f)
    width = 2 * n_joints if align else 3 * n_joints
    fa = np.zeros((n_f, width))
    fbt = np.zeros((width, n_f))
    fbt2 = np.zeros((width, n_f) if align else (1, 1))
    fa3 = np.zeros((n_f, n_joints) if align else (1, 1))
    fbt3 = np.zeros((n_joints, n_f) if align else (1, 1))
    for i, p in enumerate(pieces):
        lo, hi, wn = int(frame0[i]), int(frame0[i] + n[i]), int(n[i] - k + 1)
        if align:
            pcx, pcz = _centroids(p, w)
            xh = p[:, :, 0] - pcx[:, None]
            zh = p[:, :, 2] - pcz[:, None]
            yh = p[:, :, 1] - ref[:, 1]
            pcx = pcx - shifts[i, 0]
            pcz = pcz - shifts[i, 1]
            rows = _on_grid(np.concatenate([xh * w, zh * w], axis=1), grid.a)
            cols = _on_grid(np.concatenate([xh, zh], axis=1), grid.b)
            rows3, cols3 = _on_grid(yh * w, grid.a3), _on_grid(yh, grid.b3)
            fa[lo:hi], fbt[:, lo:hi], fa3[lo:hi], fbt3[:, lo:hi] = rows, cols.T, rows3, cols3.T
            fbt2[:, lo:hi] = np.concatenate([cols[:, n_joints:], -cols[:, :n_joints]], axis=1).T
            cx[lo:hi], cz[lo:hi] = pcx, pcz
            # the GEMMs' own self-products (exact sums, so in any order): G(f, f) to the bit
            q = (rows * cols).sum(axis=1) + (rows3 * cols3).sum(axis=1)
        else:
            ph = p - ref
            rows = _on_grid(np.concatenate([ph[:, :, d] * w for d in range(3)], axis=1), grid.a)
            cols = _on_grid(np.concatenate([ph[:, :, d] for d in range(3)], axis=1), grid.b)
            fa[lo:hi], fbt[:, lo:hi] = rows, cols.T
            pcx = pcz = np.zeros(p.shape[0])
            q = (rows * cols).sum(axis=1)
        wcx, wcz, we = _window_sums(pcx, pcz, q, k, wj)
        e[lo : lo + wn], cbx[lo : lo + wn], cbz[lo : lo + wn] = we, wcx, wcz
        piece_of[lo : lo + wn] = i
        clip_of[lo : lo + wn] = clips[i]
        frame_of[lo : lo + wn] = first_frames[i] + np.arange(wn)
    return Features(
        k=k,
        align=align,
        w_joint=wj,
        frame0=frame0,
        n_frames=n,
        fa=fa,
        fbt=fbt,
        fbt2=fbt2,
        fa3=fa3,
        fbt3=fbt3,
        cx=cx,
        cz=cz,
        shift=np.asarray(shifts, dtype=np.float64).reshape(len(pieces), 2),
        e=e,
        cbx=cbx,
        cbz=cbz,
        piece_of=piece_of,
        clip_of=clip_of,
        frame_of=frame_of,
    )


def pair_alignment(fr: Features, fc: Features, r: np.ndarray, c: np.ndarray, a: np.ndarray, b: np.ndarray):
    """(theta, x0, z0) for window pairs (r of ``fr``, c of ``fc``) from the centred cross sums."""
    if not fr.align:
        return np.zeros(r.shape), np.zeros(r.shape), np.zeros(r.shape)
    theta = np.arctan2(b, a)
    pa, pb = fr.piece_of[r], fc.piece_of[c]
    xa, za = fr.cbx[r] + fr.shift[pa, 0], fr.cbz[r] + fr.shift[pa, 1]
    xb, zb = fc.cbx[c] + fc.shift[pb, 0], fc.cbz[c] + fc.shift[pb, 1]
    cos, sin = np.cos(theta), np.sin(theta)
    return theta, xa - (cos * xb + sin * zb), za - (-sin * xb + cos * zb)


def rms_from_d(d: np.ndarray, total_weight: float) -> np.ndarray:
    return np.sqrt(np.maximum(d, 0.0) / total_weight)


def segment_ids(feat: Features, s: int) -> np.ndarray:
    """Segment of every window start within its clip (window frame // s), -1 if invalid."""
    return np.where(feat.frame_of >= 0, feat.frame_of // s, -1)
