"""What a build asks of each layer's scan beyond the distance itself: the transition budget and
rules, how blocks are named, where tiles run and are cached; and how many tiles the whole build
has, so its progress can say how long is left."""

from __future__ import annotations

import numpy as np

from mlmg.construct.distance.blocks import count_tiles
from mlmg.construct.distance.cache import TileCache
from mlmg.construct.distance.tile import RESTART
from mlmg.project import Project


def budget(project: Project) -> dict:
    """The scan's budget arguments from the config (0 means no limit), its span in frames."""
    params = project.config.build
    return {
        "per_clip": params.transitions_per_clip or None,
        "per_span": params.transitions_per_span or None,
        "span": project.frames.budget_span,
    }


def scan_options(
    project: Project, layer: int, members: np.ndarray, executor=None, cache: TileCache | None = None
) -> dict:
    """The keyword arguments of :func:`mlmg.construct.distance.scan` for one layer's members."""
    return {
        "allowed": project.allowed_pairs(layer)[np.ix_(members, members)],
        **budget(project),
        "clip_ids": [project.clips[c].name for c in members],
        "executor": executor,
        "cache": cache,
    }


def tile_counts(project: Project) -> dict[str, int]:
    """Tiles per layer, in build order (the same plan the scans will make)."""
    params = project.config.build
    k = project.frames.window
    out = {}
    for li, layer in enumerate(project.layers):
        members = project.members(li)
        names = [project.clips[c].name for c in members]
        n_w = [project.clips[c].n_frames - k + 1 for c in members]
        out[layer.name] = count_tiles(names, n_w, params.tile, project.frames.oms_segment, RESTART)
    return out
