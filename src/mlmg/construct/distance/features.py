"""Per-frame and per-window features of all clips laid end to end: what the GEMMs and the kernel
read. Cancellation is kept out of the GEMM: x and z are taken relative to each frame's weighted
horizontal centroid (the centroid part is an exact float64 rank-2 term added later) and y
relative to each joint's mean height."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mlmg.errors import BuildError


def check_inputs(points: Sequence[np.ndarray], w: np.ndarray, k: int) -> tuple[list, np.ndarray]:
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
class Features:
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


def window_sum(v: np.ndarray, k: int) -> np.ndarray:
    return np.lib.stride_tricks.sliding_window_view(v, k, axis=0).sum(axis=-1)


def fixed_point_scale(bound: float, k: int) -> float:
    """A power of two so that k+1 terms of magnitude <= 2 * bound fit in int64 with room."""
    bound = max(bound, 1e-300)
    return 2.0 ** math.floor(math.log2(2.0**61 / (2.0 * (k + 1) * bound)))


def window_features(clips: list[np.ndarray], w: np.ndarray, k: int, align: bool, dtype) -> Features:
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
        e = window_sum(qh + qy, k) + spread
        fa = np.concatenate([xh * w, zh * w], axis=1)
        fbt = np.concatenate([xh.T, zh.T], axis=0)
        fa3, fbt3 = yh * w, yh.T
        scale12 = fixed_point_scale(float((qh + wj * (cx**2 + cz**2)).max()), k)
        scale3 = fixed_point_scale(float(qy.max()), k)
    else:
        ph = pts - pts[real].mean(axis=0)
        q = np.einsum("fjd,j->f", ph**2, w)
        e = window_sum(q, k)
        fa = np.concatenate([ph[:, :, d] * w for d in range(3)], axis=1)
        fbt = np.concatenate([ph[:, :, d].T for d in range(3)], axis=0)
        fa3 = fbt3 = np.zeros((1, 1))
        cx = cz = np.zeros(n_f)
        cbx = cbz = np.zeros(n_w)
        shift = np.zeros((len(clips), 2))
        scale12 = fixed_point_scale(float(q.max()), k)
        scale3 = 1.0
    e = np.where(valid, e, np.inf)
    return Features(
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


def pair_alignment(feat: Features, r: np.ndarray, c: np.ndarray, a: np.ndarray, b: np.ndarray):
    """(theta, x0, z0) for window pairs (r, c) from the centred cross sums a and b."""
    if not feat.align:
        return np.zeros(r.shape), np.zeros(r.shape), np.zeros(r.shape)
    theta = np.arctan2(b, a)
    ca, cb = feat.clip_of[r], feat.clip_of[c]
    xa, za = feat.cbx[r] + feat.shift[ca, 0], feat.cbz[r] + feat.shift[ca, 1]
    xb, zb = feat.cbx[c] + feat.shift[cb, 0], feat.cbz[c] + feat.shift[cb, 1]
    cos, sin = np.cos(theta), np.sin(theta)
    return theta, xa - (cos * xb + sin * zb), za - (-sin * xb + cos * zb)


def rms_from_d(d: np.ndarray, total_weight: float) -> np.ndarray:
    return np.sqrt(np.maximum(d, 0.0) / total_weight)


def segment_ids(feat: Features, s: int) -> tuple[np.ndarray, np.ndarray]:
    """Global segment id of every window start (-1 if invalid) and each clip's first segment."""
    n_w = feat.n_frames - feat.k + 1
    n_seg = -(-n_w // s)
    seg0 = np.concatenate([[0], np.cumsum(n_seg)]).astype(np.int64)
    seg = np.full(feat.n_windows, -1, dtype=np.int64)
    for c in range(n_w.size):
        seg[feat.frame0[c] : feat.frame0[c] + n_w[c]] = seg0[c] + np.arange(n_w[c]) // s
    return seg, seg0
