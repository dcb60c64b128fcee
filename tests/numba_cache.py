"""The test session's numba cache, read off the import graph (conftest.py imports its hooks).

numba compiles a kernel on its first call and keeps it in the in-tree cache (``__pycache__``).
Two things follow that the suite takes care of here:

- a cached kernel that compiled in a kernel from another module goes stale when that module is
  edited (numba checks only the kernel's own file): :func:`stale_numba_caches` finds them and
  the session deletes them before any worker starts;
- on a fresh clone every pytest-xdist worker would compile the same kernels at once (about 20 s
  of CPU each): one process (numba_warmup.py) compiles them beside the workers, and each test
  module waits only for the warm-up step its kernels come from (:func:`warmup_step`).

What a module needs is what it reaches by imports: its own (anywhere in it: a test's imports run
with the test), those of the mlmg modules they name, of theirs in turn, and of the conftest
fixtures it takes by name. A package's ``__init__`` counts where the package itself is named,
not where a module inside it is: a module that names ``mlmg.script.parser`` calls none of the
kernels ``mlmg``'s own imports define, and numba compiles only what is called. A kernel reached
only through a lazy name (``mlmg.Controller``) is missed: the module then compiles it itself.
"""

from __future__ import annotations

import ast
import re
import shutil
import subprocess
import sys
import tempfile
import time
from functools import cache, cached_property
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent
SRC = TESTS.parent / "src"
# The modules numba_warmup.py's "build" step runs (project loading and the graph build): kernels
# they reach are ready at "build", all others at "all".
BUILD_ROOTS = ("mlmg.project.load", "mlmg.construct.layers", "mlmg.graph.store")


class ImportGraph:
    """The modules of mlmg (under ``src``) and of the test folder, and what each imports."""

    def __init__(self, src: Path = SRC, tests: Path = TESTS):
        self.src, self.tests = src, tests
        self.files = {self._name(p): p for p in (src / "mlmg").rglob("*.py")}

    def _name(self, path: Path) -> str:
        parts = path.relative_to(self.src).with_suffix("").parts
        return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)

    def path(self, module: str) -> Path | None:
        """The file of an mlmg module or of a module in the test folder, else None."""
        return self.files.get(module) or (p if (p := self.tests / f"{module}.py").is_file() else None)

    @cache  # noqa: B019 - one graph per session, a few hundred modules
    def tree(self, module: str) -> ast.Module:
        return ast.parse(self.path(module).read_text())

    def _targets(self, node: ast.AST) -> set[str]:
        """The known modules an import statement loads (``from a import b``: a, and a.b if a module)."""
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        return {n for n in names if self.path(n) is not None}

    def statements(self, nodes: list[ast.AST]) -> set[str]:
        """What the statements ``nodes`` import, anywhere in them but under ``if TYPE_CHECKING``."""
        out, todo = set(), list(nodes)
        while todo:
            node = todo.pop()
            if isinstance(node, ast.If) and ast.unparse(node.test) == "TYPE_CHECKING":
                todo += node.orelse
                continue
            out |= self._targets(node)
            todo += ast.iter_child_nodes(node)
        return out

    @cache  # noqa: B019
    def imports(self, module: str) -> frozenset[str]:
        """What ``module`` imports, directly."""
        return frozenset(self.statements([self.tree(module)]) - {module})

    def reach(self, modules: set[str], within: set[str] | None = None) -> set[str]:
        """``modules`` and every module they import, in turn (only through ``within`` if given)."""
        seen, todo = set(modules), list(modules)
        while todo:
            for dep in self.imports(todo.pop()) - {"conftest"}:  # its fixtures count where taken
                if dep not in seen and (within is None or dep in within):
                    seen.add(dep)
                    todo.append(dep)
        return seen

    @cached_property
    def kernel_modules(self) -> set[str]:
        """The mlmg modules that define numba kernels numba caches (an inlined one never is)."""
        out = set()
        for module, path in self.files.items():
            kernels = re.findall(r"njit\(([^)]*)\)", path.read_text())
            if any('inline="always"' not in args for args in kernels):
                out.add(module)
        return out

    @cached_property
    def fixtures(self) -> dict[str, ast.FunctionDef]:
        """conftest.py's fixtures by name."""
        return {
            f.name: f
            for f in self.tree("conftest").body
            if isinstance(f, ast.FunctionDef) and any("fixture" in ast.unparse(d) for d in f.decorator_list)
        }

    def needs(self, test_module: str) -> set[str]:
        """The kernel modules a test module reaches: its imports, and those of the conftest
        fixtures it takes (by argument name), whatever conftest imports for other fixtures."""
        fixtures = self.fixtures
        tree = self.tree(test_module)
        wanted = {a.arg for f in ast.walk(tree) if isinstance(f, ast.FunctionDef) for a in f.args.args}
        taken: set[str] = set()
        while wanted - taken:
            taken |= wanted
            wanted |= {a.arg for name in wanted & set(fixtures) for a in fixtures[name].args.args}
        direct = self.imports(test_module) - {"conftest"}
        direct |= self.statements([fixtures[n] for n in taken & set(fixtures)])
        return self.reach(direct) & self.kernel_modules


    def step(self, test_module: str, build_roots: tuple[str, ...] = BUILD_ROOTS) -> str | None:
        """Which step of the warm-up a test module waits for: none (it reaches no kernel),
        "build" (only kernels that ``build_roots`` reach) or "all"."""
        needs = self.needs(test_module)
        if not needs:
            return None
        return "build" if needs <= self.reach(set(build_roots)) else "all"


@cache
def graph() -> ImportGraph:
    return ImportGraph()


@cache
def warmup_step(test_file: str) -> str | None:
    return graph().step(Path(test_file).stem)


def stale_numba_caches(src: Path = SRC) -> list[Path]:
    """The in-tree cache files of numba kernels that compiled in code from another kernel module
    changed since: numba checks only a kernel's own file, so after an edit to footlock.py the
    kernels that inline its lock_step would keep running the old one (a fresh clone or install
    has no cache)."""
    g = ImportGraph(src)
    kernels = g.kernel_modules
    stale = []
    for module in kernels:
        path = g.files[module]
        deps = g.reach({module}, within=kernels) - {module}
        changed = max((g.files[d].stat().st_mtime for d in deps), default=0.0)
        caches = (path.parent / "__pycache__").glob(path.stem + ".*.nb[ic]")
        stale += [c for c in caches if c.stat().st_mtime < changed]  # (and files of kernels since moved)
    return stale


def numba_cache_is_cold() -> bool:
    """Whether a module of mlmg with numba kernels has none of them in numba's in-tree cache
    (its __pycache__), as in a fresh clone."""
    g = graph()
    return any(
        not any((g.files[m].parent / "__pycache__").glob(g.files[m].stem + ".*.nbi")) for m in g.kernel_modules
    )


# ------------------------------------------------------------------------------------------
# pytest hooks (conftest.py imports them by name)
# ------------------------------------------------------------------------------------------

WARMUP = pytest.StashKey[tuple[str, subprocess.Popen]]()  # the warm-up's folder and process


def pytest_configure(config: pytest.Config) -> None:
    if not hasattr(config, "workerinput"):  # once, before any worker imports a kernel
        for stale in stale_numba_caches():
            stale.unlink(missing_ok=True)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """An xdist worker's order is the scheduler's: the modules marked ``long`` first; with the
    warm-up running, first the modules that need no kernel, then those that need only the build's."""
    if hasattr(config, "workerinput"):
        step = {None: 0, "build": 1, "all": 2} if config.workerinput.get("mlmg_warmup") else {}

        def key(item: pytest.Item) -> tuple[int, int]:
            waits = step.get(warmup_step(item.path.name), 0) if step else 0  # the import graph only when used
            return waits, 0 if item.get_closest_marker("long") else 1

        items.sort(key=key)


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_setupnodes(config: pytest.Config, specs: list) -> None:
    """With several pytest-xdist workers and a cold numba cache, compile the kernels once, in one
    process beside the workers (numba_warmup.py). The workers start, import and collect meanwhile,
    and each module waits only for the kernels it needs (warmup_step)."""
    if len(specs) > 1 and numba_cache_is_cold():
        folder = tempfile.mkdtemp(prefix="mlmg-warmup-")
        proc = subprocess.Popen(
            [sys.executable, str(TESTS / "numba_warmup.py"), folder],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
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
    step = warmup_step(item.path.name) if folder else None
    if step:
        done = Path(folder) / step
        deadline = time.monotonic() + 600
        while not done.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
