"""How often choosing siblings' clips together changes the choice (runtime/controller/siblings.py).

For every clip the parent of two sibling layers may play (the default: Left-Arm and Right-Arm
under Upper-Body, as on the bundled sample) and every pair of their tags that leaves a choice,
the clips chosen together (``siblings.choose``) are compared with each part's own choice (the same
function on one part: its best fit to the parent, as a request alone). Prints JSON: the cases, how
many are chosen differently, and the mean cost of the pairs either way (siblings.py's cost).

    .venv/bin/python benchmarks/siblings.py [--graph out/sample.mlmg] [--left Left-Arm --right Right-Arm]
"""

from __future__ import annotations

import argparse
import itertools
import json
from pathlib import Path

import numpy as np
from sample import sample_graph

from mlmg.graph.multilayer import MultiLayerGraph
from mlmg.runtime.controller import Controller, siblings
from mlmg.script.resolver import Resolver


def cost(graph: MultiLayerGraph, parent: int, layers: tuple[int, int], clips: tuple[int, int]) -> float:
    (a, b), (ca, cb) = layers, clips
    oa, ob = graph.layers[a].oms, graph.layers[b].oms
    return float(oa[parent, ca] + ob[parent, cb] + 0.5 * (oa[ca, cb] + ob[ca, cb]))


def compare(graph: MultiLayerGraph, left: int, right: int) -> dict:
    resolver = Resolver(graph)
    tags = {li: sorted({t for c in graph.layers[li].graph.clips_present() for t in graph.layers[li].tags[c]})
            for li in (left, right)}  # fmt: skip
    parent = graph.layers[left].parent
    root = graph.layers[graph.root_layer].graph.clips_present()
    cases = differ = 0
    together_cost, apart_cost = [], []
    for clip in graph.layers[parent].graph.clips_present():
        if clip not in root:  # the character starts in it: a root clip
            continue
        state = Controller(graph, start=int(clip)).state
        p = state.destination(parent)
        for tl, tr in itertools.product(tags[left], tags[right]):
            usable = {left: np.array(resolver.matching(left, tl)), right: np.array(resolver.matching(right, tr))}
            if usable[left].size * usable[right].size < 2:
                continue
            together = siblings.choose(state, usable)
            apart = {li: siblings.choose(state, {li: clips})[li] for li, clips in usable.items()}
            pair = (int(together[left][0]), int(together[right][0]))
            alone = (int(apart[left][0]), int(apart[right][0]))
            cases += 1
            differ += pair != alone
            together_cost.append(cost(graph, p, (left, right), pair))
            apart_cost.append(cost(graph, p, (left, right), alone))
    return {
        "layers": [graph.layers[left].name, graph.layers[right].name],
        "cases": cases,
        "chosen_differently": differ,
        "mean_cost_together": float(np.mean(together_cost)),
        "mean_cost_apart": float(np.mean(apart_cost)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--graph", type=Path)
    parser.add_argument("--left", default="Left-Arm")
    parser.add_argument("--right", default="Right-Arm")
    args = parser.parse_args()
    graph = sample_graph(args.graph)
    result = compare(graph, graph.layer_index(args.left), graph.layer_index(args.right))
    print(json.dumps(result, indent=1))
    share = result["chosen_differently"] / max(result["cases"], 1)
    print(f"{result['chosen_differently']} of {result['cases']} cases chosen differently ({share:.0%}); mean cost "
          f"{result['mean_cost_together']:.2f} together, {result['mean_cost_apart']:.2f} apart")


if __name__ == "__main__":
    main()
