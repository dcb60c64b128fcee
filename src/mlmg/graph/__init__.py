"""The graph model the run time reads: one MotionGraph per layer (its ``TransitionTable``, its
``MotionLevel`` paths), the layer tree, the build's connectivity record and the clips' foot
contacts, the multi-layered graph over them, and its .mlmg file (``store``: JSON and memory-mapped
.npy in a zip, no pickle; every part checked by ``validate``); ``compare`` says whether two builds
at different frame rates are the same graph."""

from mlmg.graph.motion_graph import GraphStats, MotionGraph
from mlmg.graph.motion_level import MotionLevel
from mlmg.graph.multilayer import LayerGraph, MultiLayerGraph
from mlmg.graph.store import load_graph, save_graph
from mlmg.graph.transitions import TransitionTable

__all__ = [
    "GraphStats",
    "LayerGraph",
    "MotionGraph",
    "MotionLevel",
    "MultiLayerGraph",
    "TransitionTable",
    "load_graph",
    "save_graph",
]
