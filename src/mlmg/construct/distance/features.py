"""Per-frame and per-window features of clips laid end to end: what the GEMMs and the kernel read.

Cancellation is kept out of the GEMM: x and z are taken relative to each frame's weighted
horizontal centroid (the centroid part is an exact float64 rank-2 term added later), and the
other coordinates relative to a reference point per joint. Every value here is a function of one
frame (or one window) and of per-clip or per-scan constants only, summed in a fixed order, so a
window's features are the same bits whichever other clips share its layout: that is what lets a
tile's result be cached by its clips' content and be the same for any tiling.
"""

from __future__ import annotations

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

    Coordinates are taken relative to it so the GEMM's float32 sums stay small. Rounding makes
    it stable: one clip more or less almost never moves it, so cached tiles stay valid.
    """
    total = sum(p.sum(axis=0) for p in clips)
    mean = total / sum(p.shape[0] for p in clips)
    spread = max(float(np.abs(mean).max()), 1e-300)
    grid = 2.0 ** (np.floor(np.log2(spread)) - 3)
    return np.round(mean / grid) * grid


def clip_shift(p: np.ndarray, w: np.ndarray) -> np.ndarray:
    """A clip's mean weighted horizontal centroid (x, z): taken off its centroids, added back to
    the alignment's translation."""
    cx, cz, _, _ = _frame_sums(p, w, np.zeros((w.size, 3)), True)
    return np.array([_mean(cx), _mean(cz)])


@njit(cache=True)
def _mean(v):
    s = 0.0
    for x in v:
        s += x
    return s / v.size


@njit(cache=True)
def _frame_sums(p, w, ref, align):
    """Per frame, in a fixed order: weighted centroid x, z (align) and the weighted squared
    norms of the GEMM's coordinates: qh = sum w (xh^2 + zh^2), qy = sum w y^2 (align) or q =
    sum w |p - ref|^2 in qh (plain)."""
    n, nj = p.shape[0], p.shape[1]
    wj = 0.0
    for j in range(nj):
        wj += w[j]
    cx = np.zeros(n)
    cz = np.zeros(n)
    qh = np.zeros(n)
    qy = np.zeros(n)
    for f in range(n):
        if align:
            sx = 0.0
            sz = 0.0
            for j in range(nj):
                sx += w[j] * p[f, j, 0]
                sz += w[j] * p[f, j, 2]
            cx[f] = sx / wj
            cz[f] = sz / wj
            a = 0.0
            b = 0.0
            for j in range(nj):
                xh = p[f, j, 0] - cx[f]
                zh = p[f, j, 2] - cz[f]
                yh = p[f, j, 1] - ref[j, 1]
                a += w[j] * (xh * xh + zh * zh)
                b += w[j] * (yh * yh)
            qh[f] = a
            qy[f] = b
        else:
            a = 0.0
            for j in range(nj):
                for d in range(3):
                    v = p[f, j, d] - ref[j, d]
                    a += w[j] * (v * v)
            qh[f] = a
    return cx, cz, qh, qy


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
    dtype,
    *,
    ref: np.ndarray | None = None,
    shifts: np.ndarray | None = None,
    clips: Sequence[int] | None = None,
    first_frames: Sequence[int] | None = None,
) -> Features:
    """Features of ``pieces`` (each (n, J, 3), frames of one clip) laid end to end.

    ``ref`` is the per-joint reference point (default :func:`reference_point` of the pieces),
    ``shifts`` each piece's clip shift (default its own :func:`clip_shift`), ``clips`` and
    ``first_frames`` each piece's clip and the clip frame of its first frame (default: piece
    index, 0). Between pieces at least one window is invalid, so minima never span two pieces.
    """
    n = np.array([p.shape[0] for p in pieces], dtype=np.int64)
    pad = 1 if k == 1 else 0  # with k >= 2 the straddling windows already separate the pieces
    frame0 = np.concatenate([[0], np.cumsum(n + pad)[:-1]]).astype(np.int64)
    n_f = int((n + pad).sum())
    n_joints = w.size
    ref = reference_point(pieces) if ref is None else np.asarray(ref, dtype=np.float64)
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
        pcx, pcz, qh, qy = _frame_sums(p, w, ref, align)
        if align:
            xh = p[:, :, 0] - pcx[:, None]
            zh = p[:, :, 2] - pcz[:, None]
            yh = p[:, :, 1] - ref[:, 1]
            pcx = pcx - shifts[i, 0]
            pcz = pcz - shifts[i, 1]
            fa[lo:hi] = np.concatenate([xh * w, zh * w], axis=1)
            fbt[:, lo:hi] = np.concatenate([xh.T, zh.T], axis=0)
            fbt2[:, lo:hi] = np.concatenate([zh.T, -xh.T], axis=0)
            fa3[lo:hi] = yh * w
            fbt3[:, lo:hi] = yh.T
            cx[lo:hi], cz[lo:hi] = pcx, pcz
            q = qh + qy
        else:
            ph = p - ref
            fa[lo:hi] = np.concatenate([ph[:, :, d] * w for d in range(3)], axis=1)
            fbt[:, lo:hi] = np.concatenate([ph[:, :, d].T for d in range(3)], axis=0)
            q = qh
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
        fa=np.ascontiguousarray(fa, dtype=dtype),
        fbt=np.ascontiguousarray(fbt, dtype=dtype),
        fbt2=np.ascontiguousarray(fbt2, dtype=dtype),
        fa3=np.ascontiguousarray(fa3, dtype=dtype),
        fbt3=np.ascontiguousarray(fbt3, dtype=dtype),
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
