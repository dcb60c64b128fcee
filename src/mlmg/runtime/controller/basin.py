"""How early a transition may start: its pair of windows slid back together along the diagonal
of the distance matrix, with the transition's own alignment, while the windowed point-cloud
distance stays within a bound (the layer's threshold, and at most ``SLACK`` times the
transition's own RMS). The graph keeps only the local minimum; frames around it that are almost
as good let a request's last transition begin as soon as its path is known, instead of waiting
for the minimum's frame."""

from __future__ import annotations

import numpy as np

from mlmg.graph.transitions import TransitionTable
from mlmg.motion.alignment import apply_alignment

SLACK = 1.1  # a slid transition's RMS stays within this factor of the stored one's
REACH = 15  # frames a transition may slide back (half a second at 30 fps)


class Basins:
    """Per (layer, transition): the RMS of the transition slid back by 0..REACH frames, made on
    first use; ``clouds(li, clip)`` gives a layer's point cloud over a clip (GraphFeatures.cloud)."""

    def __init__(self, clouds, weights: list[np.ndarray], tables: list[TransitionTable], thresholds: list[float],
                 window: int, root: int):  # fmt: skip  # noqa: ANN001 - (layer, clip) -> (F, P, 3)
        self.clouds = clouds
        self.weights = weights
        self.tables = tables
        self.thresholds = thresholds
        self.window = window
        self.root = root
        self._profiles: dict[tuple[int, int], np.ndarray] = {}
        self._earliest: dict[tuple[int, int], int] = {}

    def profile(self, li: int, e: int) -> np.ndarray:
        """RMS (REACH + 1,) of transition ``e`` slid back by 0, 1, ... frames (inf past a clip's start)."""
        key = (li, e)
        found = self._profiles.get(key)
        if found is not None:
            return found
        t, k, w = self.tables[li], self.window, self.weights[li]
        a, b = self.clouds(li, int(t.src_clip[e])), self.clouds(li, int(t.dst_clip[e]))
        i, j = int(t.src_frame[e]), int(t.dst_frame[e])
        reach = min(REACH, i, j)
        back = np.arange(reach + 1)
        frames = np.arange(k)
        src = a[i - back[:, None] + frames]  # (reach + 1, k, P, 3)
        dst = b[j - back[:, None] + frames]
        if li == self.root:
            dst = apply_alignment(dst, float(t.theta[e]), float(t.x0[e]), float(t.z0[e]))
        sq = np.einsum("dfp,p->d", np.square(src - dst).sum(axis=-1), w)
        found = np.full(REACH + 1, np.inf)
        found[: reach + 1] = np.sqrt(sq / (k * w.sum()))
        self._profiles[key] = found
        return found

    def earliest(self, li: int, e: int) -> int:
        """The most frames (as a negative offset, or 0) transition ``e`` may start early."""
        key = (li, e)
        found = self._earliest.get(key)
        if found is None:
            rms = self.profile(li, e)
            bound = min(self.thresholds[li], SLACK * float(self.tables[li].rms[e]))
            over = np.flatnonzero(rms[1:] > bound)
            found = self._earliest[key] = -(int(over[0]) if over.size else REACH)
        return found

    def rms(self, li: int, e: int, offset: int) -> float:
        """The RMS of transition ``e`` started ``offset`` (<= 0) frames from its stored frame."""
        return float(self.tables[li].rms[e]) if offset == 0 else float(self.profile(li, e)[-offset])
