"""A layer's candidate window pairs with what the config's rules allow of each, and the
transitions they give (the table itself is :mod:`mlmg.graph.transitions`): both directions
(thesis eq. 3.3), the cost t = 1 - exp(-s / sigma) (thesis eq. 3.5), bridges at a penalty. The
threshold they are accepted under is :mod:`mlmg.construct.threshold`'s.

Alignments follow :mod:`mlmg.motion.alignment`: a transition's maps its destination onto its source.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mlmg.construct.distance.pairs import WindowPairs
from mlmg.graph.transitions import TransitionTable
from mlmg.motion.alignment import inverse_alignment

# A bridge (a transition above the layer's threshold that joins a group the threshold leaves
# out) costs this much more than eq. 3.5 says: more than any four ordinary transitions together
# (each costs < 1), so a search takes one only when no ordinary way is near.
BRIDGE_PENALTY = 4.0


@dataclass
class Candidates(WindowPairs):
    """A layer's candidate window pairs, one row per unordered pair as the scan gives them, in
    the project's clip indices, with what the config's rules say about each.

    ``forward`` and ``backward`` say whether the rules allow a -> b and b -> a; ``rule_limit``
    is the RMS bound a ``threshold`` rule sets for the pair (NaN where none does: the layer's
    threshold holds).
    """

    forward: np.ndarray
    backward: np.ndarray
    rule_limit: np.ndarray

    @classmethod
    def from_pairs(
        cls,
        pairs: WindowPairs,
        *,
        allowed: np.ndarray,
        rule_limit: np.ndarray | None = None,
        direction: np.ndarray | None = None,
    ) -> Candidates:
        """``pairs`` in the project's clip indices; ``allowed`` and ``rule_limit`` are clips x clips
        (the config's rules for this layer); ``direction`` (the scan's, FORWARD = 1 | BACKWARD = 2
        per pair) keeps only the directions within the transition budget. Distances and
        alignments are kept to float32 precision (what the scan's GEMM gives, and what the file
        stores), so thresholds chosen among the distances hold for the stored transitions too."""
        p = pairs
        limit = np.full(p.size, np.nan) if rule_limit is None else rule_limit[p.clip_a, p.clip_b]
        forward, backward = allowed[p.clip_a, p.clip_b], allowed[p.clip_b, p.clip_a]
        if direction is not None:
            forward = forward & ((direction & 1) > 0)
            backward = backward & ((direction & 2) > 0)
        return cls(
            p.clip_a, p.frame_a, p.clip_b, p.frame_b, _single(p.rms), _single(p.theta), _single(p.x0), _single(p.z0),
            forward=forward, backward=backward, rule_limit=limit,
        )  # fmt: skip

    @property
    def free(self) -> np.ndarray:
        """Pairs no ``threshold`` rule bounds: the layer's own threshold decides them."""
        return np.isnan(self.rule_limit)

    def accepted(self, threshold: float) -> np.ndarray:
        """Pairs under their bound: a rule's where one applies, else ``threshold``."""
        return self.rms <= np.where(self.free, threshold, self.rule_limit)

    def directed(self, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(src clip, src frame, dst clip, dst frame) of the transitions the pairs in ``mask`` give."""
        f, b = mask & self.forward, mask & self.backward
        return (
            np.concatenate([self.clip_a[f], self.clip_b[b]]),
            np.concatenate([self.frame_a[f], self.frame_b[b]]),
            np.concatenate([self.clip_b[f], self.clip_a[b]]),
            np.concatenate([self.frame_b[f], self.frame_a[b]]),
        )

    def table(self, mask: np.ndarray, sigma: float, penalty: float = 0.0) -> TransitionTable:
        """The pairs in ``mask`` as transitions in both directions (where the rules allow), cost
        ``penalty + 1 - exp(-s / sigma)``. A -> B keeps the pair's alignment, B -> A its inverse."""
        f, b = mask & self.forward, mask & self.backward
        inv = inverse_alignment(self.theta[b], self.x0[b], self.z0[b])
        src_clip, src_frame, dst_clip, dst_frame = self.directed(mask)
        rms = np.concatenate([self.rms[f], self.rms[b]])
        return TransitionTable(
            src_clip=src_clip.astype(np.int32),
            src_frame=src_frame.astype(np.int32),
            dst_clip=dst_clip.astype(np.int32),
            dst_frame=dst_frame.astype(np.int32),
            rms=rms,
            theta=_single(np.concatenate([self.theta[f], inv[0]])),  # an inverse: rounded again
            x0=_single(np.concatenate([self.x0[f], inv[1]])),
            z0=_single(np.concatenate([self.z0[f], inv[2]])),
            cost=penalty + 1.0 - np.exp(-rms / sigma),
        )


def _single(values: np.ndarray) -> np.ndarray:
    """float64 values rounded to float32 precision."""
    return values.astype(np.float32).astype(np.float64)


def layer_transitions(cands: Candidates, kept: np.ndarray, bridged: np.ndarray, sigma: float) -> TransitionTable:
    """A layer's transitions: the pairs ``kept`` at eq. 3.5's cost, the ``bridged`` ones at
    BRIDGE_PENALTY more, ordered by where they leave (clip, then frame) as the graph expects."""
    table = TransitionTable.concat([cands.table(kept, sigma), cands.table(bridged, sigma, BRIDGE_PENALTY)])
    return table.subset(np.lexsort((table.src_frame, table.src_clip)))
