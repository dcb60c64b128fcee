"""One tile of the scan as a self-contained task: the points of two blocks in, the tile's
budgeted candidates, minima histogram and OMS sums out.

A task reads nothing but its arguments, so it runs the same on a local thread or a Dask worker,
and its result (:class:`TileOut`, plain arrays) can be cached by the content of its clips.
Candidates are named by piece (the block's own numbering) and clip frame, never by the scan's
clip numbers, so a cached tile stays valid when other clips come and go.
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, fields

import numpy as np

from mlmg.construct.distance.budget import kept_by_budget
from mlmg.construct.distance.features import Features, Grid, pair_alignment, rms_from_d, segment_ids, window_features
from mlmg.construct.distance.kernel import HIST_BINS, oms_piece_sums, strip_kernel

STRIP_ROWS = 128  # frame rows per GEMM strip: the strip's G stays in L2
RESTART = 128  # the window-sum recurrence restarts every RESTART frames of a clip (see the kernel)
OMS_BITS = 30  # OMS sums are exact integers in units of oms_unit / 2**OMS_BITS
FORWARD, BACKWARD = 1, 2  # direction flags: the row window's transition (a -> b), the column's


@dataclass(frozen=True, eq=False)
class ScanParams:
    """What every tile of one scan shares (all of it goes into the cache key)."""

    k: int
    align: bool
    w: np.ndarray
    ref: np.ndarray
    gap: int
    segment: int | None
    grid: Grid
    per_clip: int | None
    per_span: int | None
    span: int
    oms_unit: float
    key: str = ""  # a digest of all the above: names the features a block has under them


@dataclass(eq=False)
class BlockInput:
    """A block's pieces: frames (halo included) and each piece's clip shift, first clip frame and
    interior windows (layout windows [lo, hi) of the piece that the tile owns). ``key`` names
    the block's content (its features are computed once per process and kept by it)."""

    key: str
    points: list[np.ndarray]
    shifts: np.ndarray
    first_frames: np.ndarray
    interior: np.ndarray  # (P, 2)


@dataclass(eq=False)
class TileOut:
    """A tile's result. Candidates (one row per window pair, row side a, column side b):
    ``piece_a``/``frame_a``, ``piece_b``/``frame_b``, rms, theta, x0, z0 (mapping b onto a) and
    ``flags`` (FORWARD: a -> b is within a's budget, BACKWARD: b -> a within b's). Histogram of
    all minima as (bin, count); OMS as exact sums per (row piece, column piece)."""

    piece_a: np.ndarray
    frame_a: np.ndarray
    piece_b: np.ndarray
    frame_b: np.ndarray
    rms: np.ndarray
    theta: np.ndarray
    x0: np.ndarray
    z0: np.ndarray
    flags: np.ndarray
    hist_bins: np.ndarray
    hist_counts: np.ndarray
    oms_sums: np.ndarray
    stats: np.ndarray  # gemm seconds, kernel seconds, flops, strips: not part of the result

    def arrays(self) -> dict[str, np.ndarray]:
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "stats"}

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> TileOut:
        return cls(**{f.name: np.asarray(arrays[f.name]) for f in fields(cls) if f.name != "stats"},
                   stats=np.zeros(4))


_FEATURE_BYTES = 768 << 20  # features kept per process, most recently used first
_features_kept: OrderedDict[tuple[str, str], Features] = OrderedDict()
_features_lock = threading.Lock()


def _features(block: BlockInput, params: ScanParams) -> Features:
    """The block's features, GEMM operands zero-padded to whole strips (see :func:`run_tile`)."""
    key = (block.key, params.key)
    with _features_lock:
        if key in _features_kept:
            _features_kept.move_to_end(key)
            return _features_kept[key]
    feat = window_features(
        block.points, params.w, params.k, params.align,
        ref=params.ref, grid=params.grid, shifts=block.shifts, first_frames=block.first_frames,
    )
    frames = -(-feat.fa.shape[0] // _step(params.k)) * _step(params.k)
    feat.fa, feat.fa3 = _pad(feat.fa, frames, 0), _pad(feat.fa3, frames, 0) if params.align else feat.fa3
    feat.fbt = _pad(feat.fbt, frames, 1)
    if params.align:
        feat.fbt2, feat.fbt3 = _pad(feat.fbt2, frames, 1), _pad(feat.fbt3, frames, 1)
    with _features_lock:
        _features_kept[key] = feat
        while sum(_nbytes(f) for f in _features_kept.values()) > _FEATURE_BYTES and len(_features_kept) > 2:
            _features_kept.popitem(last=False)
    return feat


def forget_features() -> None:
    """Drop the features this process keeps (a scan calls it when done)."""
    with _features_lock:
        _features_kept.clear()


def _nbytes(feat: Features) -> int:
    return sum(a.nbytes for a in (feat.fa, feat.fbt, feat.fbt2, feat.fa3, feat.fbt3, feat.e, feat.cx))


def _step(k: int) -> int:
    """Frame rows per GEMM strip: STRIP_ROWS, at least k, a multiple of 64."""
    return -(-max(STRIP_ROWS, k) // 64) * 64


def _interior(feat: Features, block: BlockInput) -> tuple[int, int]:
    """The tile's interior windows as one layout range (a halo exists only on one-piece blocks)."""
    lo = feat.frame0[0] + block.interior[0, 0]
    hi = feat.frame0[-1] + block.interior[-1, 1]
    return int(lo), int(hi)


def _segments(feat: Features, lo: int, hi: int, s: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per layout window its row of the tile's OMS table (-1 outside the interior), and per
    table row its piece and segment within the clip."""
    seg = segment_ids(feat, s)
    seg[:lo] = -1
    seg[hi:] = -1
    piece = np.where(seg >= 0, feat.piece_of, -1)
    key = np.where(seg >= 0, piece.astype(np.int64) << 32 | seg, -1)
    uniq, local = np.unique(key, return_inverse=True)
    local = local - int(uniq[0] < 0)
    uniq = uniq[uniq >= 0]
    return np.where(seg >= 0, local, -1).astype(np.int64), (uniq >> 32).astype(np.int64), uniq & 0xFFFFFFFF


def _column_runs(seg_c: np.ndarray) -> np.ndarray:
    """(lo, hi, table column) runs of consecutive columns in one segment."""
    cut = np.flatnonzero(np.diff(seg_c)) + 1
    lo = np.concatenate([[0], cut])
    hi = np.concatenate([cut, [seg_c.size]])
    keep = seg_c[lo] >= 0
    return np.stack([lo[keep], hi[keep], seg_c[lo[keep]]], axis=1).astype(np.int64)


def _oms_sums(mloc, rows, cols, diag, same_clip, tw, unit, n_r, n_c) -> np.ndarray:
    """Exact integer sums of the segment-pair minima (as rms) per (row piece, column piece)
    (:func:`~mlmg.construct.distance.kernel.oms_piece_sums`)."""
    (piece_r, seg_r), (piece_c, seg_c) = rows, cols
    out = np.zeros((n_r, n_c), dtype=np.int64)
    oms_piece_sums(mloc, piece_r, seg_r, piece_c, seg_c, same_clip, diag, tw, 2.0**OMS_BITS / unit, out)
    return out


def _restarts(feat: Features) -> np.ndarray:
    """Windows where the window-sum recurrence restarts: clip frames 0 and -1 modulo RESTART
    (a clip is cut only at multiples of RESTART, so a cut's halo window is one too) and the
    layout's first window."""
    phase = feat.frame_of % RESTART
    marks = (feat.frame_of >= 0) & ((phase == 0) | (phase == RESTART - 1))
    marks[0] = True
    return marks


def _pad(x: np.ndarray, size: int, axis: int) -> np.ndarray:
    """``x`` with zeros appended along ``axis`` up to ``size``."""
    if x.shape[axis] >= size:
        return x
    widths = [(0, 0), (0, 0)]
    widths[axis] = (0, size - x.shape[axis])
    return np.pad(x, widths)


def run_tile(
    params: ScanParams,
    rows: BlockInput,
    cols: BlockInput | None,
    ids_r: np.ndarray,
    ids_c: np.ndarray,
    thr: np.ndarray,
    allowed: np.ndarray,
) -> TileOut:
    """Scan one tile. ``cols`` None: the diagonal tile of ``rows`` (upper triangle only).

    ``ids_r``/``ids_c`` give each piece an ordinal consistent with the scan's clip order (equal
    ordinals = the same clip); ``thr[pa, pb]`` bounds a candidate's rms and ``allowed[pa, pb,
    d]`` says whether direction d (0: a -> b, 1: b -> a) may become a transition.
    """
    diag = cols is None
    k = params.k
    fr = _features(rows, params)
    fc = fr if diag else _features(cols, params)
    cols = rows if diag else cols
    tw = k * fr.w_joint
    fpar = np.array([fr.w_joint, tw])
    nr, nc = fr.n_windows, fc.n_windows
    ri0, ri1 = _interior(fr, rows)
    ci0, ci1 = _interior(fc, cols)
    oms = params.segment is not None
    if oms:
        seg_r, spiece_r, sseg_r = _segments(fr, ri0, ri1, params.segment)
        seg_c, spiece_c, sseg_c = _segments(fc, ci0, ci1, params.segment)
        runs = _column_runs(seg_c)
        mloc = np.full((spiece_r.size, spiece_c.size), np.inf)
    else:
        seg_r, runs, mloc = np.full(nr, -1, dtype=np.int64), np.zeros((0, 3), dtype=np.int64), np.zeros((1, 1))
    win_ids_r = np.stack([np.where(fr.piece_of >= 0, ids_r[fr.piece_of], -1), fr.frame_of, fr.piece_of])
    win_ids_c = np.stack([np.where(fc.piece_of >= 0, ids_c[fc.piece_of], -1), fc.frame_of, fc.piece_of])
    d_thr = np.where(np.isfinite(thr), thr.astype(np.float64) ** 2 * tw, np.inf)

    wcf = nc + k - 1
    n_comp = 3 if params.align else 1
    rings = np.zeros((n_comp, k + 1, wcf))
    h = np.zeros((2, n_comp, nc))
    seg_acc = np.full(nc + 2, np.inf)
    seg_state = np.full(1, -1, dtype=np.int64)
    restart_r = _restarts(fr)
    restart_c = np.flatnonzero(_restarts(fc)).astype(np.int64)
    dr = np.full((3, nc + 2), np.inf)
    ab = np.zeros((3, nc + 2))  # the detector's a and b: the kernel fills a recorded minimum's from H
    flags_buf = np.zeros(-(-(nc + 2) // 8) * 8, dtype=np.uint8)
    hist = np.zeros(HIST_BINS, dtype=np.int64)
    geo = np.array([nr, ri0, ri1, nc, ci0, ci1, int(diag), int(oms)])
    found_i, found_c = [], []
    t_gemm = t_kernel = flops = 0.0
    strips = 0
    # the GEMMs are exact (the operands are on a Grid: see features), so any shape gives the
    # same bits; whole strips of STRIP_ROWS rows and multiples of 64 columns keep BLAS on its
    # fast path
    step = _step(k)
    n_strips = -(-(nr + k - 1) // step)
    a_rows = (fr.fa, fr.fa3) if params.align else (fr.fa,)
    b_cols = (fc.fbt, fc.fbt2, fc.fbt3) if params.align else (fc.fbt,)
    width = -(-wcf // 64) * 64
    g_bufs = [np.empty(step * width, dtype=fr.fa.dtype) for _ in range(n_comp)]
    cap = (step // 2 + 2) * (nc // 2 + 2)
    out_i = np.empty((cap, 2), dtype=np.int64)
    out_c = np.empty((cap, 3))
    sr1 = 0
    for strip in range(n_strips):
        gf0, gf1 = strip * step, (strip + 1) * step
        sr0, sr1 = sr1, min(nr, gf1 - k + 1)
        if sr0 >= sr1:
            continue
        gc0 = max(0, gf0 - k) // 64 * 64 if diag else 0
        shape = (step, -(-(wcf - gc0) // 64) * 64)
        g = [buf[: shape[0] * shape[1]].reshape(shape) for buf in g_bufs]
        t0 = time.thread_time()
        span = slice(gc0, gc0 + shape[1])
        np.matmul(a_rows[0][gf0:gf1], b_cols[0][:, span], out=g[0])
        if params.align:
            np.matmul(a_rows[0][gf0:gf1], b_cols[1][:, span], out=g[1])
            np.matmul(a_rows[1][gf0:gf1], b_cols[2][:, span], out=g[2])
        flops += 2.0 * shape[0] * shape[1] * (2 * fr.fa.shape[1] + fr.fa3.shape[1] if params.align else fr.fa.shape[1])
        t1 = time.thread_time()
        n_out = strip_kernel(
            params.align, g[0], g[min(1, n_comp - 1)], g[n_comp - 1], gf0, gf1, gc0, sr0, sr1, geo, k, fpar,
            fr.cx, fr.cz, fr.e, fr.cbx, fr.cbz, win_ids_r, seg_r, restart_r, fc.cx, fc.cz, fc.e, fc.cbx, fc.cbz,
            win_ids_c, restart_c, d_thr, params.gap, rings, h, dr, ab, flags_buf, hist, out_i, out_c, runs, mloc,
            seg_acc, seg_state,
        )
        t_kernel += time.thread_time() - t1
        t_gemm += t1 - t0
        strips += 1
        if n_out:
            found_i.append(out_i[:n_out].copy())
            found_c.append(out_c[:n_out].copy())
    fi = np.concatenate(found_i) if found_i else np.zeros((0, 2), dtype=np.int64)
    fcv = np.concatenate(found_c) if found_c else np.zeros((0, 3))
    r, c = fi[:, 0], fi[:, 1]
    theta, x0, z0 = pair_alignment(fr, fc, r, c, fcv[:, 1], fcv[:, 2])
    pa, pb = fr.piece_of[r], fc.piece_of[c]
    fa_, fb_ = fr.frame_of[r], fc.frame_of[c]
    rms = rms_from_d(fcv[:, 0], tw)
    flags = _budget_flags(params, ids_r[pa], fa_, ids_c[pb], fb_, rms, allowed[pa, pb, 0], allowed[pa, pb, 1])
    keep = flags > 0
    nz = np.flatnonzero(hist)
    same_clip = ids_r[:, None] == ids_c[None, :]
    oms_sums = (
        _oms_sums(mloc, (spiece_r, sseg_r), (spiece_c, sseg_c), diag, same_clip, tw, params.oms_unit,
                  len(rows.points), len(cols.points))
        if oms else np.zeros((len(rows.points), len(cols.points)), dtype=np.int64)
    )
    return TileOut(
        piece_a=pa[keep].astype(np.int32),
        frame_a=fa_[keep].astype(np.int32),
        piece_b=pb[keep].astype(np.int32),
        frame_b=fb_[keep].astype(np.int32),
        rms=rms[keep],
        theta=theta[keep],
        x0=x0[keep],
        z0=z0[keep],
        flags=flags[keep],
        hist_bins=nz.astype(np.int32),
        hist_counts=hist[nz],
        oms_sums=oms_sums,
        stats=np.array([t_gemm, t_kernel, flops, strips]),
    )


def _budget_flags(params, clip_a, frame_a, clip_b, frame_b, rms, fwd_ok, bwd_ok) -> np.ndarray:
    """Which directions of each candidate are within their source span's budget, this tile's
    candidates only (exact piecewise: see :mod:`mlmg.construct.distance.budget`)."""
    n = rms.size
    src = np.concatenate([clip_a << 32 | frame_a, clip_b << 32 | frame_b])
    dst_clip = np.concatenate([clip_b, clip_a])
    dst_frame = np.concatenate([frame_b, frame_a])
    ok = np.concatenate([fwd_ok, bwd_ok])
    idx = np.flatnonzero(ok)
    kept = idx[kept_by_budget(src[idx], dst_clip[idx], dst_frame[idx], np.concatenate([rms, rms])[idx],
                              params.per_clip, params.per_span, params.span)]
    flags = np.zeros(n, dtype=np.uint8)
    flags[kept[kept < n]] |= FORWARD
    flags[kept[kept >= n] - n] |= BACKWARD
    return flags
