"""Shared fixtures: the bundled sample clips and, when present, the full ../shared data set."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from numba_cache import (  # noqa: F401 - the session's numba-cache hooks, found here by pytest
    pytest_collection_modifyitems,
    pytest_configure,
    pytest_configure_node,
    pytest_runtest_setup,
    pytest_unconfigure,
    pytest_xdist_setupnodes,
)

# rich's consoles (mlmg.apps.cli's, made at import) read COLUMNS once, when made: one inherited
# here (pytest-xdist gives its workers COLUMNS=80) would fix them at that width and override the
# COLUMNS each CLI test passes to its invocation.
os.environ.pop("COLUMNS", None)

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
def built_graph(sample_project):
    """The bundled sample config built once per test session, as the build returns it (the
    reference the store's round trip is checked against; do not change it)."""
    from mlmg.construct.layers import build_multilayer

    return build_multilayer(sample_project)


@pytest.fixture(scope="session")
def sample_graph_path(tmp_path_factory, built_graph):
    """The session's sample graph saved as a .mlmg file."""
    from mlmg.graph.store import save_graph

    path = tmp_path_factory.mktemp("graph") / "bandai.mlmg"
    save_graph(built_graph, path)
    return path


@pytest.fixture(scope="session")
def sample_graph(sample_graph_path):
    """The sample graph as the run time meets it: loaded from its file."""
    from mlmg.graph.store import load_graph

    return load_graph(sample_graph_path)


@pytest.fixture
def drawn(monkeypatch) -> list:
    """The figures the plot functions draw, kept as they are saved (each is still written)."""
    from mlmg.apps.viz import plots

    figures = []
    save = plots.save_figure

    def keep(fig, out):  # noqa: ANN001 - a matplotlib Figure and a path
        figures.append(fig)
        return save(fig, out)

    monkeypatch.setattr(plots, "save_figure", keep)
    return figures


def break_on_next_step(monkeypatch, controller, message: str = "boom"):
    """Make ``controller``'s next Python step raise RuntimeError(message): a queued request makes
    that step a Python one, and ``playback.step`` raises for this controller only."""
    from mlmg.runtime.controller import playback

    original = playback.step
    state = controller.state

    def step(s):
        if s is state:
            raise RuntimeError(message)
        original(s)

    monkeypatch.setattr(playback, "step", step)
    controller.request("Upper-Body", "call_normal")
