"""Shared fixtures: the bundled sample clips and, when present, the full ../shared data set."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
SAMPLES = REPO / "data" / "bandai-namco-1"
EXAMPLE_CONFIG = REPO / "examples" / "bandai.toml"
SHARED = REPO.parent / "shared" / "data" / "bandai-namco-1" / "data"


def sample_files() -> list[Path]:
    return sorted(SAMPLES.glob("*.bvh"))


def shared_files() -> list[Path]:
    return sorted(SHARED.glob("*.bvh")) if SHARED.is_dir() else []


@pytest.fixture(scope="session")
def sample_project():
    from mlmg.project import load_project

    return load_project(EXAMPLE_CONFIG)


@pytest.fixture(scope="session")
def walk_clip():
    import mlmg

    return mlmg.load_bvh(SAMPLES / "dataset-1_walk_normal_001.bvh")


@pytest.fixture(scope="session")
def sample_graph_path(tmp_path_factory, sample_project):
    """The bundled sample config built once per test session and saved as a .mlmg file."""
    from mlmg.construct.layers import build_multilayer
    from mlmg.graph.store import save_graph

    path = tmp_path_factory.mktemp("graph") / "bandai.mlmg"
    save_graph(build_multilayer(sample_project), path)
    return path


@pytest.fixture(scope="session")
def sample_graph(sample_graph_path):
    from mlmg.graph.store import load_graph

    return load_graph(sample_graph_path)


# --- comparing two builds of one library at different frame rates ---------------------------


def blend_times(graph, lg) -> np.ndarray:  # noqa: ANN001 - MultiLayerGraph, LayerGraph
    """(src clip, src time, dst clip, dst time) of each transition, times at the middle of its
    window: a window of k frames spans (k - 1) / fps seconds, 0.300 s at 30 fps and 0.325 s at
    120, so window starts differ by 0.0125 s for the same moment while middles agree."""
    t = lg.graph.transitions
    mid = (graph.window - 1) / 2
    return np.stack([t.src_clip, (t.src_frame + mid) / graph.fps, t.dst_clip, (t.dst_frame + mid) / graph.fps], 1)


def share_matched(a: np.ndarray, b: np.ndarray, tol: float) -> float:
    """Share of the transitions in ``a`` that ``b`` has too: same clips, both times within ``tol``."""
    n_clips = int(max(a[:, [0, 2]].max(), b[:, [0, 2]].max())) + 1
    key_b = (b[:, 0] * n_clips + b[:, 2]) * 1e6 + b[:, 1]
    order = np.argsort(key_b)
    key_b, dst_b = key_b[order], b[order, 3]
    key_a = (a[:, 0] * n_clips + a[:, 2]) * 1e6 + a[:, 1]
    lo = np.searchsorted(key_b, key_a - tol, side="left")
    hi = np.searchsorted(key_b, key_a + tol, side="right")
    found = [np.any(np.abs(dst_b[i:j] - d) <= tol) for i, j, d in zip(lo, hi, a[:, 3], strict=True)]
    return float(np.mean(found))
