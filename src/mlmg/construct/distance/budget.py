"""The transition budget: of the candidates leaving one span of a clip (``span`` frames: the
config gives it in seconds, so the budget is the same at every frame rate), keep at most
``per_clip`` best into each target clip and ``per_span`` best over all targets (best = lowest rms,
ties by target clip, target frame, then source frame: a total order, so the choice is unique).

The selection S is exact when applied piecewise: S(A | B) = S(S(A) | B) (a candidate the whole
set keeps has fewer better rivals in any part, so each part keeps it too). So every tile applies
it to its own candidates and a running store applies it again whenever it grows, and the full
candidate list never exists.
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
    group = src if span == 1 else (src >> 32 << 32) | ((src & 0xFFFFFFFF) // span)
    keep = np.arange(src.size)
    if per_clip is not None:
        order = np.lexsort((src, dst_frame, rms, dst_clip, group))
        new = np.ones(order.size, dtype=bool)
        new[1:] = (group[order][1:] != group[order][:-1]) | (dst_clip[order][1:] != dst_clip[order][:-1])
        keep = order[_rank(new) < per_clip]
    order = keep[np.lexsort((src[keep], dst_frame[keep], dst_clip[keep], rms[keep], group[keep]))]
    if per_span is None:
        return order
    g = group[order]
    new = np.ones(order.size, dtype=bool)
    new[1:] = g[1:] != g[:-1]
    return order[_rank(new) < per_span]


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
    group = src if span == 1 else (src >> 32 << 32) | ((src & 0xFFFFFFFF) // span)
    groups, inverse, counts = np.unique(group, return_inverse=True, return_counts=True)
    crowded = np.flatnonzero(counts[inverse] > min(limits))
    if crowded.size:
        keep[crowded] = False
        keep[crowded[select(src[crowded], dst_clip[crowded], dst_frame[crowded], rms[crowded],
                            per_clip, per_span, span)]] = True
    return keep


def _rank(starts: np.ndarray) -> np.ndarray:
    """Position of each entry within its run (runs begin where ``starts`` is True)."""
    idx = np.arange(starts.size)
    return idx - np.maximum.accumulate(np.where(starts, idx, 0))


class BudgetStore:
    """Directed candidates from many tiles, kept within the budget as they arrive.

    Each entry is a row of columns: ``src``/``dst`` (clip << 32 | frame), ``rms``, then any
    columns of the caller's (the alignment, ...). Whenever the held entries exceed ``limit``
    the budget is applied to all of them, so memory stays within about twice the budget's total.
    """

    def __init__(self, per_clip: int | None, per_span: int | None, span: int, limit: int):
        self.per_clip, self.per_span, self.span, self.limit = per_clip, per_span, int(span), max(int(limit), 1)
        self.parts: list[tuple[np.ndarray, ...]] = []
        self.held = 0

    def add(self, *columns: np.ndarray) -> None:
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
        if self.held > self.limit // 2:  # the budget itself is large: let the store grow
            self.limit = 2 * self.held
        return out
