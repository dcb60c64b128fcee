"""How a scan is cut into tiles: clips grouped into blocks, tiles = pairs of blocks.

A tile's result depends on the clips it covers and nothing else, so it can be cached by their
content and computed anywhere. Block boundaries follow the clips (a clip is whole in one block,
or a long clip is cut at fixed offsets of its own into blocks of its own), and whether a block
ends after a clip is decided by that clip's identity alone (a hash of its name, with odds in
proportion to its length): changing, adding or removing one clip moves the boundaries of its own
block only (rarely the next), so only the tiles that involve it are computed again.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Piece:
    """Windows [w0, w1) of clip ``clip`` (the scan's index); a cut clip's pieces carry a
    one-window halo on each cut side so minima at the cut see their neighbours."""

    clip: int
    w0: int
    w1: int
    halo_lo: int
    halo_hi: int


@dataclass(frozen=True)
class Block:
    pieces: tuple[Piece, ...]

    @property
    def n_windows(self) -> int:
        return sum(p.w1 - p.w0 for p in self.pieces)


def _ends_block(clip_id: str, n_windows: int, tile: int) -> bool:
    """Does a block end after this clip? Odds n_windows / tile, from the clip's id alone."""
    digest = hashlib.blake2b(clip_id.encode("utf-8"), digest_size=8, person=b"mlmg-blk").digest()
    return int.from_bytes(digest, "little") < (n_windows / tile) * 2.0**64


def plan_blocks(
    clip_ids: Sequence[str], n_windows: Sequence[int], tile: int, segment: int | None, unit: int = 1
) -> list[Block]:
    """Blocks of about ``tile`` windows (at most 2 x tile) in clip order.

    A clip of more than ``tile`` windows gets blocks of its own, cut every ``tile`` windows
    rounded down to a multiple of ``unit`` and of whole OMS segments (no segment straddles two
    tiles), at least one such multiple.
    """
    unit = math.lcm(int(unit), int(segment or 1))
    step = max(unit, tile // unit * unit)
    blocks: list[Block] = []
    current: list[Piece] = []
    size = 0

    def flush() -> None:
        nonlocal current, size
        if current:
            blocks.append(Block(tuple(current)))
        current, size = [], 0

    for c, (cid, nw) in enumerate(zip(clip_ids, n_windows, strict=True)):
        nw = int(nw)
        if nw > tile:
            flush()
            for w0 in range(0, nw, step):
                w1 = min(w0 + step, nw)
                blocks.append(Block((Piece(c, w0, w1, int(w0 > 0), int(w1 < nw)),)))
            continue
        if size + nw > 2 * tile:
            flush()
        current.append(Piece(c, 0, nw, 0, 0))
        size += nw
        if _ends_block(cid, nw, tile):
            flush()
    flush()
    return blocks


def plan_tiles(blocks: Sequence[Block]) -> list[tuple[int, int]]:
    """Every block pair (i, j), i <= j: the upper triangle of the scan, largest work first."""
    sizes = np.array([b.n_windows for b in blocks], dtype=np.float64)
    pairs = [(i, j) for i in range(len(blocks)) for j in range(i, len(blocks))]
    work = [sizes[i] * sizes[j] / (2.0 if i == j else 1.0) for i, j in pairs]
    order = sorted(range(len(pairs)), key=lambda n: (-work[n], pairs[n]))
    return [pairs[n] for n in order]


def count_tiles(clip_ids: Sequence[str], n_windows: Sequence[int], tile: int, segment: int | None,
                unit: int = 1) -> int:
    """How many tiles a scan of these clips makes (for whole-build progress)."""
    n = len(plan_blocks(clip_ids, n_windows, tile, segment, unit))
    return n * (n + 1) // 2
