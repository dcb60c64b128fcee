"""The graph model the run time reads: one MotionGraph per layer, the multi-layered graph, and its
.mlmg file (JSON and .npy in a zip, no pickle)."""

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
