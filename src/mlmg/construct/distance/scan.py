"""The tiled scan of Kovar's windowed point-cloud distance: it keeps only what the graph build
needs (local minima under a bound, OMS block minima), never the N x N matrix.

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
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import dataclass, field

import numba
import numpy as np
from numpy.typing import ArrayLike

from mlmg.construct.distance.features import (
    Features,
    check_inputs,
    pair_alignment,
    rms_from_d,
    segment_ids,
    window_features,
)
from mlmg.construct.distance.kernel import HIST_BINS, HIST_LO, HIST_PER_DECADE, strip_kernel
from mlmg.errors import BuildError

_STRIP_ROWS = 128  # window rows per GEMM strip: the strip's G stays in L2
_DIAG_TILE = 256  # diagonal tiles are split down to this size so threads stay balanced
_MAX_OMS_CELLS = 1 << 26  # segments x segments table: 512 MiB of float64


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
        b = np.searchsorted(cum, target, side="right").clip(0, HIST_BINS - 1)
        before = np.where(b > 0, cum[b - 1], 0)
        frac = (target - before) / np.maximum(self.hist_counts[b], 1)
        lo, hi = self.hist_edges[b], self.hist_edges[b + 1]
        value = np.where(b == 0, hi * frac, lo * (hi / np.maximum(lo, 1e-300)) ** frac)
        return float(value) if value.ndim == 0 else value


def _hist_edges() -> np.ndarray:
    return np.concatenate([[0.0], HIST_LO * 10.0 ** (np.arange(HIST_BINS) / HIST_PER_DECADE)])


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

    def __init__(self, feat: Features, *, thr: float, gap: int, seg: np.ndarray | None):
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
        hist = np.zeros(HIST_BINS, dtype=np.int64)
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
            n_out = strip_kernel(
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
    clips, w = check_inputs(points, w, k)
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
    feat = window_features(clips, w, k, align, dtype)
    tw = k * feat.w_joint
    seg = seg0 = None
    n_seg = 0
    if oms_segment is not None:
        seg, seg0 = segment_ids(feat, int(oms_segment))
        n_seg = int(seg0[-1])
        if n_seg * n_seg > _MAX_OMS_CELLS:
            raise BuildError(
                f"oms_segment = {oms_segment} gives {n_seg} segments, too many for the OMS table: "
                "use longer segments"
            )
    thr = np.inf if keep_below is None else float(keep_below) ** 2 * tw
    scanner = _Scanner(feat, thr=thr, gap=gap, seg=seg)
    table = np.full((n_seg, n_seg), np.inf) if seg is not None else None
    hist = np.zeros(HIST_BINS, dtype=np.int64)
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
    theta, x0, z0 = pair_alignment(feat, r, c, found_c[:, 1], found_c[:, 2])
    oms = None
    if table is not None:
        mins = rms_from_d(np.minimum(table, table.T), tw)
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
        rms=rms_from_d(found_c[order, 0], tw),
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
