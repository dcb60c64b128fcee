"""The graph the run-time benchmarks play: a given .mlmg file, or the bundled sample built now."""

from __future__ import annotations

import tempfile
from pathlib import Path

from mlmg.construct.layers import build_multilayer
from mlmg.graph.multilayer import MultiLayerGraph
from mlmg.graph.store import load_graph, save_graph
from mlmg.project import load_project

REPO = Path(__file__).resolve().parents[1]


def sample_graph(path: Path | None) -> MultiLayerGraph:
    """Load ``path``, or build examples/bandai.toml into a temporary file and load that (the
    round trip through the file is what a user's run does)."""
    if path is None:
        path = Path(tempfile.mkdtemp(prefix="mlmg-bench-")) / "bandai.mlmg"
        save_graph(build_multilayer(load_project(REPO / "examples" / "bandai.toml")), path)
    return load_graph(path)
