"""`mlmg info` on a large library: a line names a few clips and counts the rest (a lost clip's part
on a 2,921-clip library held hundreds, once per lost clip)."""

from __future__ import annotations

import copy
import dataclasses

from mlmg.apps.report import NAMED_CLIPS, connectivity_notes
from mlmg.graph.connectivity import LostClip


def test_a_lost_clip_line_names_a_few_clips_of_its_part_and_counts_the_rest(sample_graph):
    graph = copy.copy(sample_graph)  # the session's graph stays as it is
    lg = graph.layers[0]
    n = len(graph.clips)
    lost = LostClip(clip=0, component=tuple(range(n)), keep_at=None)
    graph.layers = [dataclasses.replace(lg, connectivity=dataclasses.replace(lg.connectivity, lost=[lost])),
                    *graph.layers[1:]]  # fmt: skip
    (line,) = [t.plain for t in connectivity_notes(graph, 0) if "lost" in t.plain]
    listed = line.split("in a strong part with ", 1)[1].split(" and ", 1)[0].split(", ")
    assert listed == list(graph.clip_names[1 : 1 + NAMED_CLIPS]) and n - 1 > NAMED_CLIPS
    assert f" and {n - 1 - NAMED_CLIPS} more;" in line
