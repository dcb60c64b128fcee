"""How long a transition's cross-fade lasts: the shortest blend whose motion is about as smooth
as the two motions it joins.

A cross-fade over T seconds between poses a gap d apart adds an acceleration of the order of
d / T**2. A walk hides a 10-frame blend of a 2 cm gap; a figure that stands nearly still shows
the same blend of an 8 cm gap as a pop. So each transition's blend is tried, on the layer's
point cloud, at every length from one window to ``MAX_WINDOWS`` windows: the first whose mean
velocity jump (the run metrics' statistic) stays within ``SMOOTH`` times the two motions' own
over the same frames is taken, or else the smoothest. A whole-body blend grows only over frames
where both motions have the same feet planted: one that mixes a swinging foot with a planted
one for longer slides the foot (docs/benchmarks.md, "The controller's choices"). A blend grows
backwards: it starts earlier and ends where the window ends, so a plan's arrival times hold and
no clip is read past the window; a destination without frames before its window holds its first
(blend_cache).

A rough bridge (a bridge above the layer's ceiling, :attr:`Connectivity.rough`: a run joined to
a walk) has no frames where both motions plant the same feet, so that rule would leave it the
shortest blend, where its speed change shows most. It grows by the smoothness test alone, and
the foot lock holds the planted feet through it (docs/benchmarks.md, "The controller's choices").
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from mlmg.graph.feet import FootData
from mlmg.graph.transitions import TransitionTable
from mlmg.motion.alignment import apply_alignment
from mlmg.runtime.blend import source_weights

SMOOTH = 1.1  # a blend's velocity jump may exceed its motions' own by this factor
MAX_WINDOWS = 3  # the longest blend, in windows


class BlendLengths:
    """How early each of a graph's transitions starts its blend, found on first use; ``clouds(li, clip)`` gives a
    layer's point cloud (F, P, 3) over a clip (GraphFeatures.cloud), ``weights[li]`` its points'
    weights, ``root`` the whole-body layer (its destination clouds take the transition's alignment,
    ``feet`` its contacts); ``rough[li]`` marks the layer's rough bridges (none if not given)."""

    def __init__(self, clouds: Callable[[int, int], np.ndarray], weights: list[np.ndarray],  # fmt: skip
                 tables: list[TransitionTable], feet: FootData, fps: float, window: int, root: int,
                 rough: list[np.ndarray] | None = None):
        self.clouds = clouds
        self.rough = rough or [np.zeros(t.size, dtype=bool) for t in tables]
        self.feet = feet
        self.weights = [w / w.sum() for w in weights]
        self.tables = tables
        self.fps = fps
        self.window = window
        self.root = root
        self.longest = MAX_WINDOWS * window
        self._leads: dict[tuple[int, int], int] = {}

    def lead(self, li: int, e: int) -> int:
        """Frames (>= 0) the blend of transition ``e`` of layer ``li`` starts before its stored
        window (at most as many as the source clip has before it)."""
        key = (li, e)
        found = self._leads.get(key)
        if found is None:
            found = self._leads[key] = self._choose(li, e)
        return found

    def _choose(self, li: int, e: int) -> int:
        t, k = self.tables[li], self.window
        i, j = int(t.src_frame[e]), int(t.dst_frame[e])
        most = min(self.longest - k, i - 1)  # a frame before the blend, to measure its first jump
        if li == self.root and not self.rough[li][e]:
            most = min(most, self._same_feet(int(t.src_clip[e]), i, int(t.dst_clip[e]), j, most))
        if most <= 0:
            return 0
        src = self.clouds(li, int(t.src_clip[e]))
        dst = self.clouds(li, int(t.dst_clip[e]))
        span = np.arange(-most - 1, k + 1)  # the frames around every blend tried, from the window's start
        a = src[np.clip(i + span, 0, src.shape[0] - 1)]
        b = dst[np.clip(j + span, 0, dst.shape[0] - 1)]
        if li == self.root:
            b = apply_alignment(b, float(t.theta[e]), float(t.x0[e]), float(t.z0[e]))
        w = self.weights[li]

        def jumps(p: np.ndarray) -> np.ndarray:  # per frame of p[1:-1]
            return np.linalg.norm(p[2:] - 2.0 * p[1:-1] + p[:-2], axis=-1) @ w * self.fps

        own = 0.5 * (jumps(a) + jumps(b))
        best, best_ratio = 0, np.inf
        for lead in range(most + 1):
            n = k + lead
            share = np.zeros(span.size)  # the destination's weight over span
            share[most + 1 - lead : most + 1 + k] = 1.0 - source_weights(n)
            share[most + 1 + k :] = 1.0
            blended = a + (b - a) * share[:, None, None]
            inside = slice(most - lead, most + k)  # jumps() index of the blend's frames
            ratio = float(jumps(blended)[inside].mean() / max(own[inside].mean(), 1e-12))
            if ratio <= SMOOTH:
                return lead
            if ratio < best_ratio:
                best, best_ratio = lead, ratio
        return best

    def _same_feet(self, src: int, i: int, dst: int, j: int, most: int) -> int:
        """How many frames (up to ``most``) right before frames i of clip ``src`` and j of ``dst``
        both clips have the same legs planted."""
        feet = self.feet
        before = np.arange(1, most + 1)
        a = feet.contacts[feet.starts[src] + i - before]
        b = feet.contacts[feet.starts[dst] + np.maximum(j - before, 0)]
        differ = np.flatnonzero((a != b).any(axis=1))
        return int(differ[0]) if differ.size else most
