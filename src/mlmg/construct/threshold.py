"""A layer's threshold: the one place its rule lives.

- **fixed**: the layer's own ``threshold``, else the build's;
- **quantile**: the build's ``threshold_quantile`` of all the scan's local minima (a layer's own
  threshold wins over it);
- **coverage** (neither given): the smallest candidate RMS whose largest strongly connected
  component keeps ``coverage`` of the layer's clips and of the frames the ceiling's component
  plays; bridges (:mod:`.coverage`) then join what it leaves out;
- **ceiling**: ``build.ceiling``, else ``ceiling_fraction`` of the figure's height; a chosen
  threshold and every ordinary bridge stay under it; a group no bridge under it can join (a
  library's runs and its walks, with no clip between the speeds) may join by a rough bridge, up to
  ``ROUGH`` times the ceiling, which the run time blends for longer;
- **manual marks**: a ``threshold`` rule between two groups of clips bounds their pairs
  whichever of the above holds (the rules win), and the scan keeps minima up to it.

Adding transitions only merges strongly connected components (a new node splits a playback edge
and changes no reachability), so "some component holds this many clips and plays this many of
their frames" is monotone in the threshold: a bisection over the sorted candidate RMS values,
one SCC per probe, finds the smallest covering threshold exactly.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mlmg.construct.coverage import Connector
from mlmg.construct.prune import Components
from mlmg.errors import BuildError
from mlmg.motion.clip import cloud_mask
from mlmg.project import Project

DIAGNOSTIC_REACH = 1.5  # with a threshold given, minima up to this x it are kept to explain lost clips
# Rough bridges stay under this x the ceiling (30 % of the figure's height by default): what joins
# the slow walks (0.6-0.7 m/s) of ../shared to its runs (2.6-3.3 m/s, at 1.2x) and to its dashes
# (3.6-4.3 m/s, at 1.4-1.7x). Measured (benchmarks/speeds.py): at 1.2x the longer blend leaves a
# velocity jump and skating like an ordinary transition's; at 1.4-1.7x, pairs at the dashes' first
# frames whose blend cannot grow, the jump is 1.45x the motion's beside it, flagged in `mlmg info`.
ROUGH = 2.0


def figure_height(project: Project, positions: list[np.ndarray]) -> float:
    """The figure's height: the median over every frame of the root layer's body joints' vertical
    extent (Y up), so raised hands, a crouch, a jump or a bad frame do not set it."""
    root = project.layers[project.root_layer]
    body = np.asarray(root.joints)[cloud_mask(project.skeleton, root)]
    extent = np.concatenate([np.ptp(p[:, body, 1], axis=1) for p in positions])
    return float(np.median(extent))


@dataclass(frozen=True)
class ThresholdRule:
    """How one layer's threshold is set: ``mode`` "fixed" (``given``), "quantile" (``quantile``)
    or "auto" (``coverage`` under ``ceiling``); ``marks`` is the clips x clips RMS bound of the
    manual marks' ``threshold`` rules (NaN where none applies)."""

    mode: str
    given: float | None
    quantile: float | None
    coverage: float
    ceiling: float
    marks: np.ndarray

    @classmethod
    def of_layer(cls, project: Project, layer: int, height: float) -> ThresholdRule:
        params = project.config.build
        own = project.config.layers[layer].threshold
        given = own if own is not None else params.threshold
        quantile = None if own is not None else params.threshold_quantile
        mode = "fixed" if given is not None else "quantile" if quantile is not None else "auto"
        ceiling = params.ceiling if params.ceiling is not None else params.ceiling_fraction * height
        return cls(mode, given, quantile, params.coverage, ceiling, project.pair_thresholds(layer, np.nan))

    @property
    def rough(self) -> float:
        """The bound of every bridge (a rough one is above the ceiling)."""
        return ROUGH * self.ceiling

    @property
    def keep_below(self) -> float | None:
        """The scan's bound: the minima up to every bound in force, the rough bridges' when choosing, else
        the given threshold with room for the diagnostics to say what would keep a lost clip; a
        quantile needs the scan's histogram first, so it keeps them all (None)."""
        marks = float(np.nanmax(self.marks, initial=0.0))
        if self.mode == "auto":
            return max(self.rough, marks)
        if self.mode == "fixed":
            return max(self.given, marks, min(self.ceiling, DIAGNOSTIC_REACH * self.given))
        return None

    def reach(self, conn: Connector, threshold: float) -> float:
        """The largest threshold the build looked at: the scan kept no minimum above it."""
        return float(self.keep_below if self.keep_below is not None else conn.cands.rms.max(initial=threshold))

    def choose(self, conn: Connector, minima_quantile: Callable[[float], float], layer: str) -> tuple[float, int]:
        """The layer's threshold and how many free pairs (no mark bounds them) it accepts; a
        BuildError, with the minima's quantiles as a hint, when it leaves no transition."""
        if self.mode == "auto":
            threshold, accepted = choose_threshold(conn, self.coverage, self.ceiling)
        else:
            threshold = float(self.given) if self.mode == "fixed" else float(minima_quantile(self.quantile))
            accepted = conn.count_below(threshold)
        c = conn.cands
        if not (c.accepted(threshold) & (c.forward | c.backward)).any():
            q = [minima_quantile(x) for x in (0.0, 0.02, 0.05, 0.1)]
            raise BuildError(
                f"layer {layer!r}: threshold {threshold:.3g} leaves no transition; the smallest local minimum "
                f"is {q[0]:.3g}, the 2/5/10 % quantiles are {q[1]:.3g}/{q[2]:.3g}/{q[3]:.3g}: try threshold = "
                f"{q[2]:.3g} (or threshold_quantile = 0.05)"
            )
        return threshold, accepted


def covering(clips: int, frames: float) -> Callable[[Components], bool]:
    """Some component holds at least ``clips`` clips and ``frames`` frames."""
    return lambda comp: bool(np.any((comp.clips >= clips) & (comp.frames >= frames - 1e-9)))


def choose_threshold(conn: Connector, coverage: float, ceiling: float) -> tuple[float, int]:
    """The smallest threshold (a candidate's RMS, at most ``ceiling``) whose largest component
    holds ``coverage`` of the layer's clips and of the frames the ceiling's largest component
    plays (the most any threshold allowed could: the frames before a clip's first landing and
    after its last departure are never played, so a share of all frames would be out of reach
    for short clips); if no threshold under the ceiling holds that many clips, the smallest that
    holds as many as the ceiling does, and ``coverage`` of its frames. Returns it and the free
    pairs it accepts."""
    top = conn.count_below(ceiling)
    if top == 0:
        return float(ceiling), 0
    best = conn.at(top)
    if best.largest < 0:
        return float(ceiling), 0
    clips = min(math.ceil(coverage * conn.layout.members.size - 1e-9), int(best.clips[best.largest]))
    m = conn.smallest(1, top, covering(clips, coverage * float(best.frames[best.largest])))
    return float(conn.sorted_rms[m - 1]), m
