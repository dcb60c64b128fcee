"""`mlmg tags suggest`: groups of a layer's clips that move alike, by OMS, each with a tag to paste
into the config (the thesis' future work: tags found rather than written by hand).

The clips are clustered by average linkage on the layer's OMS table (scipy.cluster.hierarchy),
cut where clips differ by more than ``CUT`` times the median OMS of a clip with itself (how much
a motion varies over its own length), unless a number of groups is given. A group's tag is the
word of its clips' names and tags that most sets them apart (share inside minus share outside,
at least one half), else GROUP_n. Clips left on their own are listed, not tagged.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass

import numpy as np
from scipy.cluster.hierarchy import fcluster, linkage
from scipy.spatial.distance import squareform

from mlmg.errors import MlmgError
from mlmg.graph.multilayer import MultiLayerGraph
from mlmg.names import is_script_word

CUT = 3.0  # x the median self-OMS: clips closer than this on average move alike
SETS_APART = 0.5  # a word names a group if its share inside beats its share outside by this


@dataclass(frozen=True)
class SuggestedGroup:
    tag: str
    clips: tuple[int, ...]
    within: float  # mean OMS between the group's clips (0 for one clip)
    to_others: float  # mean OMS from the group's clips to the layer's other clips


def _words(text: str) -> set[str]:
    return {w.upper() for w in re.split(r"[_\s.\-]+", text) if w and is_script_word(w.upper())}


def _tag(inside: list[set[str]], outside: list[set[str]], taken: set[str], number: int) -> str:
    """The word that most sets a group apart, else GROUP_n; never one another group took."""
    scores: dict[str, float] = {}
    for word in set().union(*inside):
        share_in = sum(word in w for w in inside) / len(inside)
        share_out = sum(word in w for w in outside) / max(len(outside), 1)
        if share_in - share_out >= SETS_APART:
            scores[word] = share_in - share_out
    tag = max(sorted(scores), key=lambda w: scores[w]) if scores else f"GROUP_{number}"
    base, n = tag, 2
    while tag in taken:
        tag, n = f"{base}_{n}", n + 1
    return tag


def suggest_groups(graph: MultiLayerGraph, layer: str, n_groups: int | None = None) -> list[SuggestedGroup]:
    """Groups of the layer's clips by OMS, best-fitting number of groups unless ``n_groups``."""
    lg = graph.layers[graph.layer_index(layer)]
    clips = [int(c) for c in lg.members]
    if len(clips) < 3:
        raise MlmgError(f"layer {lg.name!r} has {len(clips)} clips: too few to group")
    d = np.array(lg.oms[np.ix_(clips, clips)], dtype=np.float64)
    d = np.minimum(d, d.T)  # one value per pair
    finite = d[np.isfinite(d)]
    d[~np.isfinite(d)] = 2.0 * (finite.max() if finite.size else 1.0)  # no shared candidate: far apart
    own = np.diag(d).copy()
    np.fill_diagonal(d, 0.0)
    tree = linkage(squareform(d, checks=False), method="average")
    if n_groups is not None:
        if not 1 <= n_groups <= len(clips):
            raise MlmgError(f"--groups must be between 1 and {len(clips)}, the clips of {lg.name!r}")
        labels = fcluster(tree, n_groups, criterion="maxclust")
    else:
        labels = fcluster(tree, CUT * float(np.median(own[np.isfinite(own)])), criterion="distance")
    words = [_words(graph.clip_names[c]) | {t.upper() for t in lg.tags[c] if is_script_word(t.upper())} for c in clips]
    groups: list[SuggestedGroup] = []
    taken: set[str] = set()
    order = sorted(np.unique(labels), key=lambda g: (-int((labels == g).sum()), int(np.flatnonzero(labels == g)[0])))
    for number, g in enumerate(order, 1):
        inside = np.flatnonzero(labels == g)
        outside = np.flatnonzero(labels != g)
        tag = _tag([words[i] for i in inside], [words[i] for i in outside], taken, number)
        taken.add(tag)
        block = d[np.ix_(inside, inside)]
        within = float(block.sum() / (inside.size * (inside.size - 1))) if inside.size > 1 else 0.0
        to_others = float(d[np.ix_(inside, outside)].mean()) if outside.size else 0.0
        groups.append(SuggestedGroup(tag, tuple(clips[i] for i in inside), within, to_others))
    return groups


def as_toml(graph: MultiLayerGraph, layer: str, groups: list[SuggestedGroup]) -> str:
    """The groups as ``[[tag_groups]]`` tables for the project config, with their OMS as comments."""
    name = graph.layers[graph.layer_index(layer)].name
    n = sum(len(g.clips) for g in groups)
    alone = [graph.clip_names[g.clips[0]] for g in groups if len(g.clips) == 1]
    groups = [g for g in groups if len(g.clips) > 1]
    lines = [f"# {name}: {len(groups)} groups of {n} clips by Overall Motion Similarity (mlmg tags suggest)"]
    if alone:
        lines.append(f"# on their own: {', '.join(alone)}")
    for g in groups:
        lines += [
            "",
            f"# mean OMS {g.within:.2f} within, {g.to_others:.2f} to the other clips",
            "[[tag_groups]]",
            f"tag = {json.dumps(g.tag)}",
            f"layers = [{json.dumps(name)}]",
            "clips = [" + ", ".join(json.dumps(graph.clip_names[c]) for c in g.clips) + "]",
        ]
    return "\n".join(lines) + "\n"
