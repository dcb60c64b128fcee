"""The transition budget: of the candidates leaving one span of a clip (``span`` frames: the
config gives it in seconds, so the budget is the same at every frame rate), keep at most
``per_clip`` best into each target clip and ``per_span`` best over all targets (best = lowest rms,
ties by target clip, target frame, then source frame: a total order, so the choice is unique).

The selection S is exact when applied piecewise: S(A | B) = S(S(A) | B) (a candidate the whole
set keeps has fewer better rivals in any part, so each part keeps it too). So every tile applies
it to its own candidates and a running store applies it again whenever it grows, and the full
candidate list never exists.

A span whose ``per_span`` places are all taken also bounds what can still join it: a candidate
worse than the worst it holds has ``per_span`` better rivals whatever comes later (a rival a later
per-clip cut drops is replaced by a better one into the same clip), so the store drops it on
arrival (:class:`BudgetStore`). The result is the same; only the sorting is saved.
"""

from __future__ import annotations

import numpy as np


def select(
    src: np.ndarray, dst_clip: np.ndarray, dst_frame: np.ndarray, rms: np.ndarray,
    per_clip: int | None, per_span: int | None, span: int = 1,
) -> np.ndarray:
    """Indices of the kept entries (sorted by source span, then rank); ``src`` is
    clip << 32 | frame."""
    if src.size == 0:
        return np.zeros(0, dtype=np.int64)
    group = _span_groups(src, span)
    keep = None
    if per_clip is not None:
        order = np.lexsort((src, dst_frame, rms, dst_clip, group))
        new = np.ones(order.size, dtype=bool)
        new[1:] = (group[order][1:] != group[order][:-1]) | (dst_clip[order][1:] != dst_clip[order][:-1])
        keep = order[_rank(new) < per_clip]
        src, dst_clip, dst_frame, rms, group = (x[keep] for x in (src, dst_clip, dst_frame, rms, group))
    order = _span_order(group, rms, dst_clip, dst_frame, src)
    if per_span is not None:
        g = group[order]
        new = np.ones(order.size, dtype=bool)
        new[1:] = g[1:] != g[:-1]
        order = order[_rank(new) < per_span]
    return order if keep is None else keep[order]


def kept_by_budget(
    src: np.ndarray, dst_clip: np.ndarray, dst_frame: np.ndarray, rms: np.ndarray,
    per_clip: int | None, per_span: int | None, span: int = 1,
) -> np.ndarray:
    """Which entries :func:`select` keeps (a mask: the set, not its order). The budget ranks
    within a source span only, and a span with no more entries than the smaller limit keeps them
    all, so only the crowded spans are sorted: in a tile, nearly none."""
    limits = [n for n in (per_clip, per_span) if n is not None]
    keep = np.ones(src.size, dtype=bool)
    if not limits or src.size <= min(limits):
        return keep
    _, inverse, counts = np.unique(_span_groups(src, span), return_inverse=True, return_counts=True)
    crowded = np.flatnonzero(counts[inverse] > min(limits))
    if crowded.size:
        keep[crowded] = False
        keep[crowded[select(src[crowded], dst_clip[crowded], dst_frame[crowded], rms[crowded],
                            per_clip, per_span, span)]] = True
    return keep


def _span_groups(src: np.ndarray, span: int) -> np.ndarray:
    """Each entry's source span, clip << 32 | (frame // span), from ``src`` = clip << 32 | frame."""
    return src if span == 1 else (src >> 32 << 32) | ((src & 0xFFFFFFFF) // span)


def _span_order(
    group: np.ndarray, rms: np.ndarray, dst_clip: np.ndarray, dst_frame: np.ndarray, src: np.ndarray
) -> np.ndarray:
    """``np.lexsort((src, dst_frame, dst_clip, rms, group))`` in a fraction of its time: one sort
    of 64-bit keys, each entry's group (clip << 32 | span, packed densely) in the high bits and the
    high bits of its rms below (the bits of a float >= 0 sort as the float does), then the rare
    runs of equal keys (same group, rms equal in those bits) put in the full order."""
    packed, n_groups = _packed_groups(group)
    group_bits = max((n_groups - 1).bit_length(), 1)
    rms_bits = np.abs(np.asarray(rms, dtype=np.float64)).view(np.uint64)  # abs: -0.0 is 0.0
    key = packed << np.uint64(64 - group_bits) | rms_bits >> np.uint64(group_bits)
    order = np.argsort(key)
    sorted_key = key[order]
    same = sorted_key[1:] == sorted_key[:-1]
    tied = np.flatnonzero(same)
    if tied.size:
        at = np.union1d(tied, tied + 1)  # sorted positions in a run of equal keys
        run = np.cumsum(np.concatenate([[True], ~same[at[1:] - 1]]))  # each position's run
        members = order[at]
        keys = (members, src[members], dst_frame[members], dst_clip[members], rms[members], run)  # members: stable
        order[at] = members[np.lexsort(keys)]
    return order


def _packed_groups(group: np.ndarray) -> tuple[np.ndarray, int]:
    """Groups (clip << 32 | span) as order-keeping integers from 0, and a bound on their count:
    clip x span width when that is small enough, else their dense rank."""
    clip, spot = group >> 32, group & 0xFFFFFFFF
    lo = int(clip.min())
    width = int(spot.max()) + 1
    bound = (int(clip.max()) - lo + 1) * width
    if bound.bit_length() <= 40:
        return ((clip - lo) * width + spot).astype(np.uint64), bound
    groups, dense = np.unique(group, return_inverse=True)
    return dense.astype(np.uint64), int(groups.size)


def _rank(starts: np.ndarray) -> np.ndarray:
    """Position of each entry within its run (runs begin where ``starts`` is True)."""
    idx = np.arange(starts.size)
    return idx - np.maximum.accumulate(np.where(starts, idx, 0))


class BudgetStore:
    """Directed candidates from many tiles, kept within the budget as they arrive.

    Each entry is a row of columns: ``src``/``dst`` (clip << 32 | frame), ``rms``, then any
    columns of the caller's (the alignment, ...). Whenever the held entries exceed ``limit``
    the budget is applied to all of them, so memory stays within about twice the budget's total.
    With ``spans`` (each source clip's number of spans), an entry worse than the worst of a full
    span is dropped on arrival (see the module docstring): on a large library nearly all of them
    once the spans fill, so the store rarely sorts.
    """

    def __init__(self, per_clip: int | None, per_span: int | None, span: int, limit: int,
                 spans: np.ndarray | None = None):
        self.per_clip, self.per_span, self.span, self.limit = per_clip, per_span, int(span), max(int(limit), 1)
        self.parts: list[tuple[np.ndarray, ...]] = []
        self.held = 0
        early = spans is not None and per_span is not None
        self.first = np.concatenate([[0], np.cumsum(spans)]).astype(np.int64) if early else None
        self.cut = np.full(int(self.first[-1]), np.inf) if early else None
        self.dropped = 0  # entries the early cut dropped on arrival

    def _slot(self, src: np.ndarray) -> np.ndarray:
        """Each entry's source span as an index into ``cut``."""
        return self.first[src >> 32] + (src & 0xFFFFFFFF) // self.span

    def add(self, *columns: np.ndarray) -> None:
        if self.cut is not None and columns[0].size:
            keep = columns[2] <= self.cut[self._slot(columns[0])]
            if not keep.all():
                self.dropped += int(keep.size - keep.sum())
                columns = tuple(c[keep] for c in columns)
        if columns[0].size:
            self.parts.append(columns)
            self.held += columns[0].size
        if self.held > self.limit:
            self.compact()

    def compact(self) -> tuple[np.ndarray, ...] | None:
        """Apply the budget to everything held; returns the kept columns, sorted by source
        (None if nothing was ever added)."""
        if not self.parts:
            return None
        columns = [np.concatenate(c) for c in zip(*self.parts, strict=True)]
        src, dst, rms = columns[:3]
        keep = select(src, dst >> 32, dst & 0xFFFFFFFF, rms, self.per_clip, self.per_span, self.span)
        out = tuple(c[keep] for c in columns)
        self.parts, self.held = [out], int(keep.size)
        if self.cut is not None:  # a full span's worst kept rms bounds what may still join it
            slot = self._slot(out[0])
            worst = np.full(self.cut.size, -np.inf)
            np.maximum.at(worst, slot, out[2])
            self.cut = np.where(np.bincount(slot, minlength=self.cut.size) >= self.per_span, worst, np.inf)
        if self.held > self.limit // 2:  # the budget itself is large: let the store grow
            self.limit = 2 * self.held
        return out
