"""Shared fixtures: the bundled sample clips and, when present, the full ../shared data set."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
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


def stale_numba_caches(src: Path = REPO / "src") -> list[Path]:
    """The in-tree cache files of numba kernels that compiled in code from another kernel module
    changed since: numba checks only a kernel's own file, so after an edit to footlock.py the
    kernels that inline its lock_step would keep running the old one (a fresh clone or install
    has no cache)."""
    kernels = {m for m in (src / "mlmg").rglob("*.py") if "@njit" in m.read_text()}
    imports: dict[Path, set[Path]] = {}  # the kernel modules each kernel module imports
    for module in kernels:
        names = re.findall(r"^\s*(?:from|import) (mlmg(?:\.\w+)+)", module.read_text(), re.MULTILINE)
        imports[module] = {p for p in (src / (n.replace(".", "/") + ".py") for n in names) if p in kernels}

    def depends_on(module: Path) -> set[Path]:
        seen, todo = set(), [module]
        while todo:
            for dep in imports.get(todo.pop(), ()):
                if dep not in seen:
                    seen.add(dep)
                    todo.append(dep)
        return seen

    stale = []
    for module in imports:
        changed = max((d.stat().st_mtime for d in depends_on(module)), default=0.0)
        caches = (module.parent / "__pycache__").glob(module.stem + ".*.nb[ic]")
        stale += [c for c in caches if c.stat().st_mtime < changed]  # (and files of kernels since moved)
    return stale


def pytest_configure(config: pytest.Config) -> None:
    if not hasattr(config, "workerinput"):  # once, before any worker imports a kernel
        for cache in stale_numba_caches():
            cache.unlink(missing_ok=True)


# The modules that take long for their few tests. Under pytest-xdist they run first, one per worker
# as it comes free, so that no worker is left running one of them alone at the end (the Makefile
# passes --no-loadscope-reorder, which keeps this order instead of putting the most tests first).
LONG_MODULES = (
    "test_scale.py", "test_viewer_browser.py", "test_viewer_zup.py", "test_library_shared.py", "test_plots.py",
    "test_rate_invariance.py", "test_wheel.py",
)
# With a cold numba cache, which step of the warm-up (numba_warmup.py) a module waits for: none
# (no kernel at all), "build" (only the BVH scanner's and the graph build's kernels, also in its
# subprocesses) or, for every module not named here, "all". Measured per module with an empty
# NUMBA_CACHE_DIR (the kernels whose cache files a run of the module leaves there); a module named
# here that needs more only compiles it itself, as every worker did before the warm-up existed.
KERNEL_FREE = (
    "test_script_parser.py", "test_config_fuzz.py", "test_graph.py", "test_outputs.py", "test_numba_cache.py",
)
BUILD_KERNELS_ONLY = (
    "test_bad_inputs.py", "test_blend.py", "test_bvh.py", "test_bvh_fuzz.py", "test_bvh_limits.py", "test_config.py",
    "test_connectivity.py", "test_distance.py", "test_graph_validation.py", "test_init.py", "test_layer_tree.py",
    "test_layered.py", "test_plain_text.py", "test_rate_invariance.py", "test_resample.py", "test_tags.py",
)


def warmup_step(module: str) -> str | None:
    return None if module in KERNEL_FREE else "build" if module in BUILD_KERNELS_ONLY else "all"


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """An xdist worker's order is the scheduler's: the long modules first; with the warm-up running,
    first the modules that need no kernel, then those that need only the build's."""
    if hasattr(config, "workerinput"):
        rank = {name: i for i, name in enumerate(LONG_MODULES)}
        step = {None: 0, "build": 1, "all": 2} if config.workerinput.get("mlmg_warmup") else {}

        def key(item: pytest.Item) -> tuple[int, int]:
            return step.get(warmup_step(item.path.name), 0), rank.get(item.path.name, len(rank))

        items.sort(key=key)


WARMUP = pytest.StashKey[tuple[str, subprocess.Popen]]()  # the warm-up's folder and process


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_setupnodes(config: pytest.Config, specs: list) -> None:
    """With several pytest-xdist workers and a cold numba cache, compile the kernels once, in one
    process beside the workers (numba_warmup.py); each worker would otherwise compile all of them
    at once (about 20 s of CPU each). The workers start, import and collect meanwhile, and each
    module waits only for the kernels it needs (warmup_step)."""
    if len(specs) > 1 and numba_cache_is_cold():
        folder = tempfile.mkdtemp(prefix="mlmg-warmup-")
        proc = subprocess.Popen(
            [sys.executable, str(Path(__file__).with_name("numba_warmup.py")), folder],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )
        config.stash[WARMUP] = (folder, proc)


@pytest.hookimpl(optionalhook=True)
def pytest_configure_node(node) -> None:  # noqa: ANN001 - xdist's WorkerController
    if WARMUP in node.config.stash:
        node.workerinput["mlmg_warmup"] = node.config.stash[WARMUP][0]


def pytest_unconfigure(config: pytest.Config) -> None:
    if WARMUP in config.stash:
        folder, proc = config.stash[WARMUP]
        if proc.poll() is None:  # the session ended before the warm-up did (an error, ^C)
            proc.kill()
        proc.wait()
        shutil.rmtree(folder, ignore_errors=True)


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item: pytest.Item) -> None:
    """On a worker during the warm-up: wait until the kernels the test's module needs are cached."""
    folder = getattr(item.config, "workerinput", {}).get("mlmg_warmup")
    step = warmup_step(item.path.name)
    if folder and step:
        done = Path(folder) / step
        deadline = time.monotonic() + 600
        while not done.exists() and time.monotonic() < deadline:
            time.sleep(0.05)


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
    state = controller.state

    def step(s):
        if s is state:
            raise RuntimeError(message)
        original(s)

    monkeypatch.setattr(playback, "step", step)
    controller.request("Upper-Body", "call_normal")
