"""Shared fixtures: the bundled sample clips and, when present, the full ../shared data set."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

# rich's consoles (mlmg.apps.cli's, made at import) read COLUMNS once, when made: one inherited
# here (pytest-xdist gives its workers COLUMNS=80) would fix them at that width and override the
# COLUMNS each CLI test passes to its invocation.
os.environ.pop("COLUMNS", None)

REPO = Path(__file__).resolve().parents[1]
SAMPLES = REPO / "data" / "bandai-namco-1"
EXAMPLE_CONFIG = REPO / "examples" / "bandai.toml"
SHARED = REPO.parent / "shared" / "data" / "bandai-namco-1" / "data"


def numba_cache_is_cold() -> bool:
    """Whether a module of mlmg with numba kernels has none of them in numba's in-tree cache
    (its __pycache__), as in a fresh clone; kernels inlined into others are never cached alone."""
    for module in (REPO / "src" / "mlmg").rglob("*.py"):
        kernels = re.findall(r"njit\(([^)]*)\)", module.read_text())
        if any('inline="always"' not in args for args in kernels) and not any(
            (module.parent / "__pycache__").glob(module.stem + ".*.nbi")
        ):
            return True
    return False


# The modules that take long for their few tests. Under pytest-xdist they run first, one per worker
# as it comes free, so that no worker is left running one of them alone at the end (the Makefile
# passes --no-loadscope-reorder, which keeps this order instead of putting the most tests first).
LONG_MODULES = (
    "test_scale.py", "test_viewer_browser.py", "test_library_shared.py", "test_plots.py", "test_rate_invariance.py",
    "test_wheel.py",
)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if hasattr(config, "workerinput"):  # an xdist worker: the scheduler takes its order
        rank = {name: i for i, name in enumerate(LONG_MODULES)}
        items.sort(key=lambda item: rank.get(item.path.name, len(rank)))


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_setupnodes(config: pytest.Config, specs: list) -> None:
    """With several pytest-xdist workers and a cold numba cache, compile the kernels once before the
    workers start; each would otherwise compile all of them at once (about 26 s of CPU each).
    `mlmg demo` calls nearly every kernel, and the workers load them from numba's on-disk cache. A
    failing demo is left to the tests that run it to report."""
    if len(specs) > 1 and numba_cache_is_cold():
        with tempfile.TemporaryDirectory() as out:
            subprocess.run([sys.executable, "-m", "mlmg", "demo", "--no-serve", "--out", out], capture_output=True)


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


def break_on_next_step(monkeypatch, controller, message: str = "boom"):
    """Make ``controller``'s next Python step raise RuntimeError(message): a queued request makes
    that step a Python one, and ``playback.step`` raises for this controller only."""
    from mlmg.runtime.controller import playback

    original = playback.step
    state = controller._current()

    def step(s):
        if s is state:
            raise RuntimeError(message)
        original(s)

    monkeypatch.setattr(playback, "step", step)
    controller.request("Upper-Body", "call_normal")
