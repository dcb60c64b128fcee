"""What the build did about a layer's connectivity (docs/architecture.md, Connectivity), kept with the graph
so that `mlmg info`, the build report and `mlmg plot connectivity` can say it plainly."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from mlmg.graph.transitions import TransitionTable


@dataclass(frozen=True)
class Bridge:
    """A window pair above the layer's threshold added to join a group the threshold left out;
    it gives a transition each way (where the rules allow), costed so searches avoid it. One above
    the layer's ceiling is *rough* (:attr:`Connectivity.rough`): the run time blends it longer."""

    clip_a: int
    frame_a: int
    clip_b: int
    frame_b: int
    rms: float


@dataclass(frozen=True)
class LostClip:
    """A member clip the pruned graph does not hold, and why.

    ``component``: the clips of the strongly connected part it fell into at the threshold (empty:
    none, every way through it is one-way); ``keep_at``: the smallest layer threshold at which it
    would share the main component (None: not even at the largest candidate the scan kept).
    """

    clip: int
    component: tuple[int, ...]
    keep_at: float | None


@dataclass
class Connectivity:
    """``mode``: "auto" (chosen for ``target`` coverage under ``ceiling``), "fixed" (the config's
    threshold) or "quantile". ``curve`` rows: threshold, clip share and frame share of the largest
    component at that threshold (before bridges). ``height``: the figure's height the default
    ceiling is a share of. ``reach``: the largest threshold the build looked at (the scan kept no
    minimum above it), so a lost clip's ``keep_at`` of None means "above this"."""

    mode: str
    threshold: float
    ceiling: float
    height: float
    target: float
    reach: float
    curve: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    bridges: list[Bridge] = field(default_factory=list)
    lost: list[LostClip] = field(default_factory=list)

    @property
    def rough(self) -> list[Bridge]:
        """The bridges above the ceiling: only they join a group no bridge under it could (a
        library's runs to its walks, with no clip between the two speeds)."""
        return [b for b in self.bridges if b.rms > self.ceiling]

    def rough_mask(self, t: TransitionTable) -> np.ndarray:
        """Which of the layer's transitions ``t`` a rough bridge gives (either way)."""
        out = np.zeros(t.size, dtype=bool)
        ends = (t.src_clip, t.src_frame, t.dst_clip, t.dst_frame)
        for b in self.rough:
            for way in ((b.clip_a, b.frame_a, b.clip_b, b.frame_b), (b.clip_b, b.frame_b, b.clip_a, b.frame_a)):
                out |= np.logical_and.reduce([e == v for e, v in zip(ends, way, strict=True)])
        return out

    def to_meta(self) -> dict:
        """JSON-ready metadata; the curve travels as an array."""
        return {
            "mode": self.mode,
            "threshold": self.threshold,
            "ceiling": self.ceiling,
            "height": self.height,
            "target": self.target,
            "reach": self.reach,
            "bridges": [asdict(b) for b in self.bridges],
            "lost": [{**asdict(x), "component": list(x.component)} for x in self.lost],
        }

    @classmethod
    def from_meta(cls, meta: dict, curve: np.ndarray) -> Connectivity:
        return cls(
            mode=meta["mode"],
            threshold=float(meta["threshold"]),
            ceiling=float(meta["ceiling"]),
            height=float(meta["height"]),
            target=float(meta["target"]),
            reach=float(meta["reach"]),
            curve=np.asarray(curve, dtype=np.float64).reshape(-1, 3),
            bridges=[Bridge(**b) for b in meta["bridges"]],
            lost=[LostClip(x["clip"], tuple(x["component"]), x["keep_at"]) for x in meta["lost"]],
        )
