"""The layer tree of a multi-layered graph as flat arrays, made once: every walk of the hierarchy
(children, depth, descendants, the order children settle before parents) reads these."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mlmg.errors import MlmgError


@dataclass(frozen=True, eq=False)
class LayerTree:
    """``parents[i]`` is layer i's parent (-1 for the root). ``order`` lists the layers by depth,
    root first (ties keep their index order); ``descendants[i]`` follows ``order``."""

    parents: np.ndarray
    depth: np.ndarray
    order: np.ndarray
    root: int
    children: tuple[tuple[int, ...], ...]
    descendants: tuple[tuple[int, ...], ...]

    @classmethod
    def from_parents(cls, parents: Sequence[int]) -> LayerTree:
        """The tree of ``parents``; an error unless it has one root and no cycle."""
        p = np.asarray(parents, dtype=np.int64)
        n = p.size
        if n == 0:
            raise MlmgError("a graph needs at least one layer")
        if ((p < -1) | (p >= n)).any():
            raise MlmgError(f"layer parents out of range: {p.tolist()}")
        roots = np.flatnonzero(p < 0)
        if roots.size != 1:
            raise MlmgError(f"exactly one root layer is needed, found {roots.size}")
        depth = np.full(n, -1, dtype=np.int64)
        depth[roots[0]] = 0
        for _ in range(n):  # each pass settles the next level; n passes settle any tree
            settled = depth >= 0
            unset = ~settled & settled[np.maximum(p, 0)]
            depth[unset] = depth[p[unset]] + 1
        if (depth < 0).any():
            raise MlmgError(f"layer parents form a cycle: {p.tolist()}")
        order = np.argsort(depth, kind="stable")
        children = tuple(tuple(int(c) for c in np.flatnonzero(p == i)) for i in range(n))
        below = [[False] * n for _ in range(n)]
        for c in range(n):
            a = int(p[c])
            while a >= 0:
                below[a][c] = True
                a = int(p[a])
        descendants = tuple(tuple(int(c) for c in order if below[i][c]) for i in range(n))
        return cls(p, depth, order, int(roots[0]), children, descendants)

    def is_below(self, child: int, ancestor: int) -> bool:
        return child in self.descendants[ancestor]

    def __len__(self) -> int:
        return int(self.parents.size)
