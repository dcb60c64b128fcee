"""The tiled scan of Kovar's windowed point-cloud distance: it keeps only what the graph build
needs (budgeted local minima under a bound, the OMS table, a histogram of all minima), never the
N x N matrix nor the full candidate list.

How the fast path works. Clips are grouped into blocks (:mod:`.blocks`) and every pair of
blocks is one tile task (:mod:`.tile`); the upper triangle of the (window x window) matrix is
the set of tiles. Per tile and strip of rows, exact float64 GEMMs (operands on a power-of-two
grid, see :mod:`.features`) give per-frame-pair sums G1 = sum w(xA xB + zA zB),
G2 = sum w(xA zB - zA xB), G3 = sum w yA yB, the same bits on any CPU and BLAS. Cancellation is kept out of the
GEMM: x and z are taken relative to each frame's weighted horizontal centroid (the centroid part
is an exact float64 rank-2 term added afterwards) and y relative to a reference height per
joint. A numba kernel adds the window sums H along diagonals from a ring of the last k G rows
in a fixed order, forms D, detects strict local minima in the 8-neighbourhood (a clip cut in
pieces carries a one-window halo) and folds OMS segment minima. Every value depends on its own
window pair only, so the result does not depend on the tiling, the executor or the number of
workers: tiles run on local threads or on a Dask cluster (:mod:`mlmg.construct.executors`),
and finished tiles can be cached by the content of their clips (:mod:`.cache`).

Each tile keeps, per source frame, only its best candidates within the transition budget
(:mod:`.budget`), and a running store applies the budget again as tiles arrive, so memory is
bounded by the tiles in flight plus the kept candidates.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from mlmg.construct.distance.blocks import Block, plan_blocks, plan_tiles
from mlmg.construct.distance.budget import BudgetStore
from mlmg.construct.distance.cache import TileCache
from mlmg.construct.distance.features import check_inputs, clip_shift, exact_grid, reference_point
from mlmg.construct.distance.kernel import HIST_BINS, HIST_LO, HIST_PER_DECADE
from mlmg.construct.distance.pairs import WindowPairs
from mlmg.construct.distance.tile import (
    BACKWARD,
    FORWARD,
    OMS_BITS,
    RESTART,
    BlockInput,
    ScanParams,
    TileOut,
    forget_features,
    run_tile,
)
from mlmg.construct.executors import LocalExecutor, Shared
from mlmg.errors import BuildError

KERNEL_VERSION = "scan-3"  # part of every cache key: bump when a tile's result changes


@dataclass
class ScanResult:
    """Output of :func:`scan`.

    ``pairs``, the candidates: strict local minima of every (clip A, clip B) block with rms <=
    keep_below and within the transition budget, one row per unordered window pair, ``clip_a <
    clip_b`` or ``clip_a == clip_b`` and ``frame_a < frame_b``, sorted by (clip_a, frame_a,
    clip_b, frame_b). ``(theta, x0, z0)`` maps window (clip_b, frame_b) onto (clip_a, frame_a); the
    reverse edge (b, j) -> (a, i) has the same rms and the alignment :func:`inverse_alignment`
    gives. ``direction`` says which of the two are kept (FORWARD = 1: a -> b, BACKWARD = 2:
    b -> a, 3: both).

    ``hist_counts`` counts *all* strict minima (before keep_below and the budget) by rms in the
    bins ``hist_edges`` (log-spaced, 0.46 % wide), for picking a threshold as a quantile.
    ``oms`` is the clips x clips Overall Motion Similarity (rms units) or None.
    ``timings``: wall seconds of "prepare", "tiles", "finish", "total", and thread-seconds
    (summed over the workers) of "gemm" and "kernel". ``stats``: "pairs" (window pairs covered,
    a <= b, diagonal included), "gemm_flops", "tiles", "cached" (tiles read from the cache),
    "strips", "threads", "dropped" (directed candidates the budget store dropped on arrival).
    """

    pairs: WindowPairs
    oms: np.ndarray | None
    hist_edges: np.ndarray
    hist_counts: np.ndarray
    direction: np.ndarray | None = None
    timings: dict[str, float] = field(default_factory=dict)
    stats: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.direction is None:
            self.direction = np.full(self.pairs.size, FORWARD | BACKWARD, dtype=np.uint8)

    @property
    def size(self) -> int:
        return self.pairs.size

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


def _digest(*parts: bytes | str) -> str:
    h = hashlib.blake2b(digest_size=20, person=b"mlmg-scan")
    for p in parts:
        h.update(p.encode("utf-8") if isinstance(p, str) else p)
        h.update(b"\x00")
    return h.hexdigest()


def _array_key(a: np.ndarray) -> bytes:
    a = np.ascontiguousarray(a)
    return f"{a.dtype.str}{a.shape}".encode() + a.tobytes()


def _block_input(block: Block, key: str, clips: list[np.ndarray], shifts: np.ndarray, k: int) -> BlockInput:
    points, first, interior = [], [], []
    for p in block.pieces:
        f0, f1 = p.w0 - p.halo_lo, p.w1 + p.halo_hi + k - 1
        points.append(clips[p.clip][f0:f1])
        first.append(f0)
        interior.append((p.halo_lo, p.halo_lo + p.w1 - p.w0))
    return BlockInput(
        key=key,
        points=points,
        shifts=shifts[[p.clip for p in block.pieces]],
        first_frames=np.array(first, dtype=np.int64),
        interior=np.array(interior, dtype=np.int64),
    )


def _check(k, gap, tile, oms_segment, keep_below, per_clip, per_span, span, n_clips) -> None:
    if gap < 1:
        raise BuildError(f"same_clip_gap must be at least 1, got {gap}")
    if int(tile) != tile or tile < 2:
        raise BuildError(f"tile must be an integer >= 2, got {tile!r}")
    if oms_segment is not None and (int(oms_segment) != oms_segment or oms_segment < 1):
        raise BuildError(f"oms_segment must be a positive integer, got {oms_segment!r}")
    if keep_below is not None:
        kb = np.asarray(keep_below, dtype=np.float64)
        if kb.ndim not in (0, 2) or (kb.ndim == 2 and kb.shape != (n_clips, n_clips)):
            raise BuildError(f"keep_below must be one rms or a clips x clips matrix, got shape {kb.shape}")
        if not (kb >= 0).all():
            raise BuildError(f"keep_below must be a non-negative rms, got {keep_below!r}")
    for name, v in (("transitions_per_clip", per_clip), ("transitions_per_span", per_span)):
        if v is not None and (int(v) != v or v < 1):
            raise BuildError(f"{name} must be a positive integer or None, got {v!r}")
    if int(span) != span or span < 1:
        raise BuildError(f"the budget span must be a positive number of frames, got {span!r}")


def scan(
    points: Sequence[np.ndarray],
    w: np.ndarray,
    k: int = 10,
    *,
    align: bool = True,
    keep_below: float | np.ndarray | None = None,
    oms_segment: int | None = None,
    same_clip_gap: int | None = None,
    tile: int = 2048,
    progress: Callable[[int, int], None] | None = None,
    allowed: np.ndarray | None = None,
    per_clip: int | None = None,
    per_span: int | None = None,
    span: int = 1,
    clip_ids: Sequence[str] | None = None,
    executor=None,
    cache: TileCache | None = None,
) -> ScanResult:
    """Compare every window of every clip with every other, keeping only what the build needs.

    ``points[c]`` is clip c's joint positions (n_c, J, 3), ``w`` the joint weights (J,), ``k``
    the window length. ``align=True`` minimises over rotation about Y and horizontal
    translation (full body, world space); ``align=False`` compares points as given (a child
    layer in its attachment's frame). Candidates are the strict local minima (8-neighbourhood)
    of each (clip A, clip B) block with rms <= ``keep_below`` (one bound, or a clips x clips
    matrix; None: all), minus same-clip pairs with |i - j| < ``same_clip_gap`` (default k).

    The transition budget: of the transitions leaving each ``span`` frames of a clip (each
    candidate is one in each direction), keep at most ``per_clip`` best into each target clip and
    ``per_span`` best in all (None: no limit); ``allowed[a, b]`` (clips x clips, default all) says whether a -> b may
    be a transition at all, so forbidden ones take no place in the budget.

    With ``oms_segment = s`` each clip's window starts are cut into runs of s and OMS(A, B) =
    mean over segment pairs (u, v) of the min rms over u x v (OMS(A, A) included, no gap rule).
    ``tile`` is the target block size in windows. ``progress(done, total)`` is called after each tile. ``clip_ids``
    (e.g. clip names; default content hashes) decide where blocks end; ``executor`` runs the
    tiles (default: threads here, see :mod:`mlmg.construct.executors`) and ``cache`` keeps
    finished ones. Raises BuildError for bad input (a clip shorter than k names its index and
    length).
    """
    t_start = time.perf_counter()
    clips, w = check_inputs(points, w, k)
    k = int(k)
    n_clips = len(clips)
    gap = k if same_clip_gap is None else int(same_clip_gap)
    _check(k, gap, tile, oms_segment, keep_below, per_clip, per_span, span, n_clips)
    seg = None if oms_segment is None else int(oms_segment)
    ref = reference_point(clips)
    shifts = np.array([clip_shift(p, w) for p in clips]) if align else np.zeros((n_clips, 2))
    params = ScanParams(
        k=k, align=bool(align), w=w, ref=ref, gap=gap, segment=seg, grid=exact_grid(clips, w, ref, align),
        per_clip=None if per_clip is None else int(per_clip), per_span=None if per_span is None else int(per_span),
        span=int(span),
        oms_unit=2.0 ** np.floor(np.log2(max(float(np.abs(ref).max()), 1e-30))),
    )
    params = dataclasses.replace(params, key=_digest(
        KERNEL_VERSION, json.dumps([k, bool(align), gap, seg, dataclasses.astuple(params.grid), params.per_clip,
                                    params.per_span, params.span, params.oms_unit]), _array_key(w), _array_key(ref)))
    limit = np.full((n_clips, n_clips), np.inf) if keep_below is None else np.broadcast_to(
        np.asarray(keep_below, dtype=np.float64), (n_clips, n_clips))
    allow = np.ones((n_clips, n_clips), dtype=bool) if allowed is None else np.asarray(allowed, dtype=bool)
    if allow.shape != (n_clips, n_clips):
        raise BuildError(f"allowed must be a clips x clips matrix, got shape {allow.shape}")
    clip_keys = [_digest(_array_key(p)) for p in clips]
    n_w = np.array([p.shape[0] - k + 1 for p in clips], dtype=np.int64)
    blocks = plan_blocks(list(clip_ids) if clip_ids is not None else clip_keys, n_w, int(tile), seg, RESTART)
    block_clips = [np.array([p.clip for p in b.pieces], dtype=np.int64) for b in blocks]
    block_keys = [
        _digest(*(f"{clip_keys[p.clip]}:{p.w0}:{p.w1}:{p.halo_lo}:{p.halo_hi}:{shifts[p.clip].tobytes().hex()}"
                  for p in b.pieces))
        for b in blocks
    ]
    tiles = plan_tiles(blocks)
    executor = executor or LocalExecutor()
    shared = {"params": params}
    tasks, task_tiles, keys = [], [], []
    per_frame = -(-params.per_span // params.span) if params.per_span else 8
    held = max(1 << 20, int(n_w.sum()) * per_frame)  # compact past the budget's most
    store = BudgetStore(params.per_clip, params.per_span, params.span, limit=held, spans=-(-n_w // params.span))
    acc = _Accumulator(n_clips, store)
    done = 0
    t_prep = time.perf_counter()
    for i, j in tiles:
        ci, cj = block_clips[i], block_clips[j]
        pair = np.ix_(ci, cj)
        thr, ok = limit[pair], np.stack([allow[pair], allow.T[pair]], axis=2)
        key = _digest(params.key, block_keys[i], block_keys[j], _array_key(thr), _array_key(ok))
        cached = cache.get(key) if cache is not None else None
        if cached is not None:
            acc.add(cached, ci, cj)
            done += 1
            if progress is not None:
                progress(done, len(tiles))
            continue
        for b in (i, j):
            if f"b{b}" not in shared:
                shared[f"b{b}"] = _block_input(blocks[b], block_keys[b], clips, shifts, k)
        tasks.append((Shared("params"), Shared(f"b{i}"), None if i == j else Shared(f"b{j}"), ci, cj, thr, ok))
        task_tiles.append((ci, cj))
        keys.append(key)
    try:
        for n, out in executor.run(run_tile, shared, tasks):
            if cache is not None:
                cache.put(keys[n], out)
            acc.add(out, *task_tiles[n])
            done += 1
            if progress is not None:
                progress(done, len(tiles))
    finally:
        forget_features()
    t_tiles = time.perf_counter()
    result = acc.result(clips, k, seg, params, n_w)
    t_end = time.perf_counter()
    result.timings = {
        "prepare": t_prep - t_start,
        "gemm": acc.stats[0],
        "kernel": acc.stats[1],
        "tiles": t_tiles - t_prep,
        "finish": t_end - t_tiles,
        "total": t_end - t_start,
    }
    result.stats = {
        "pairs": float((n_w.sum() ** 2 + n_w.sum()) / 2),
        "gemm_flops": acc.stats[2],
        "tiles": float(len(tiles)),
        "cached": float(len(tiles) - len(tasks)),
        "strips": acc.stats[3],
        "threads": float(getattr(executor, "threads", 1)),
        "dropped": float(store.dropped),
    }
    return result


class _Accumulator:
    """Folds tile results, in any order, into the same histogram, OMS sums and budget store."""

    def __init__(self, n_clips: int, store: BudgetStore):
        self.hist = np.zeros(HIST_BINS, dtype=np.int64)
        self.oms = np.zeros((n_clips, n_clips), dtype=np.int64)
        self.store = store
        self.stats = np.zeros(4)

    def add(self, out: TileOut, clips_r: np.ndarray, clips_c: np.ndarray) -> None:
        self.hist[out.hist_bins] += out.hist_counts
        self.oms[np.ix_(clips_r, clips_c)] += out.oms_sums
        self.stats += out.stats
        a = clips_r[out.piece_a] << 32 | out.frame_a.astype(np.int64)
        b = clips_c[out.piece_b] << 32 | out.frame_b.astype(np.int64)
        fwd, bwd = (out.flags & FORWARD) > 0, (out.flags & BACKWARD) > 0
        n_f = int(fwd.sum())
        self.store.add(
            np.concatenate([a[fwd], b[bwd]]),
            np.concatenate([b[fwd], a[bwd]]),
            np.concatenate([out.rms[fwd], out.rms[bwd]]),
            np.concatenate([out.theta[fwd], out.theta[bwd]]),
            np.concatenate([out.x0[fwd], out.x0[bwd]]),
            np.concatenate([out.z0[fwd], out.z0[bwd]]),
            np.arange(n_f + int(bwd.sum())) >= n_f,
        )

    def result(self, clips, k: int, seg: int | None, params: ScanParams, n_w: np.ndarray) -> ScanResult:
        kept = self.store.compact()
        if kept is None:
            empty_i, empty_f = np.zeros(0, dtype=np.int64), np.zeros(0)
            kept = (empty_i, empty_i, empty_f, empty_f, empty_f, empty_f, np.zeros(0, dtype=bool))
        src, dst, rms, theta, x0, z0, back = kept
        a = np.where(back, dst, src)
        b = np.where(back, src, dst)
        order = np.lexsort((b, a))
        a, b, back = a[order], b[order], back[order]
        first = np.ones(a.size, dtype=bool)
        first[1:] = (a[1:] != a[:-1]) | (b[1:] != b[:-1])
        group = np.cumsum(first) - 1
        direction = np.zeros(int(first.sum()), dtype=np.uint8)
        np.bitwise_or.at(direction, group, np.where(back, BACKWARD, FORWARD).astype(np.uint8))
        pick = order[first]
        oms = None
        if seg is not None:
            n_seg = -(-n_w // seg)
            sums = self.oms + self.oms.T - np.diag(np.diag(self.oms))
            oms = sums * (params.oms_unit / 2.0**OMS_BITS) / np.outer(n_seg, n_seg)
        return ScanResult(
            pairs=WindowPairs(
                clip_a=(a[first] >> 32).astype(np.int32),
                frame_a=(a[first] & 0xFFFFFFFF).astype(np.int32),
                clip_b=(b[first] >> 32).astype(np.int32),
                frame_b=(b[first] & 0xFFFFFFFF).astype(np.int32),
                rms=rms[pick],
                theta=theta[pick],
                x0=x0[pick],
                z0=z0[pick],
            ),
            oms=oms,
            hist_edges=_hist_edges(),
            hist_counts=self.hist.copy(),
            direction=direction,
        )
