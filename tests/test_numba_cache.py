"""The suite's numba-cache tooling: the guard against kernels cached with code from a kernel module
edited since, and which warm-up step a test module waits for, read off its imports."""

from __future__ import annotations

import os

from numba_cache import ImportGraph, stale_numba_caches


def test_a_kernel_cached_before_an_edit_to_a_kernel_module_it_imports_is_stale(tmp_path):
    package = tmp_path / "mlmg"
    (package / "__pycache__").mkdir(parents=True)
    (package / "leaf.py").write_text("from numba import njit\n\n@njit(cache=True)\ndef f(x):\n    return x\n")
    (package / "kernel.py").write_text("from mlmg.leaf import f\n\n@njit(cache=True)\ndef g(x):\n    return f(x)\n")
    (package / "plain.py").write_text("X = 1\n")  # no kernel: its edits compile into nothing
    (package / "other.py").write_text("from mlmg.plain import X\n\n@njit(cache=True)\ndef h():\n    return 1\n")
    caches = [package / "__pycache__" / n for n in ("kernel.g-4.py311.nbi", "kernel.g-4.py311.1.nbc",
                                                      "other.h-4.py311.nbi", "leaf.f-4.py311.nbi")]  # fmt: skip
    for cache in caches:
        cache.write_bytes(b"")
        os.utime(cache, (1_000, 1_000))
    for module in package.glob("*.py"):
        os.utime(module, (900, 900))
    assert stale_numba_caches(tmp_path) == []  # every file older than the caches
    os.utime(package / "leaf.py", (2_000, 2_000))  # the leaf kernel edited
    os.utime(package / "plain.py", (2_000, 2_000))
    assert sorted(stale_numba_caches(tmp_path)) == sorted(caches[:2])  # kernel's; not leaf's own, not other's


def test_a_test_module_waits_for_the_warm_up_step_its_imports_reach(tmp_path):
    src, tests = tmp_path / "src", tmp_path / "tests"
    package = src / "mlmg"
    files = {
        package / "__init__.py": "import mlmg.run\n",  # named by no test: its imports do not count
        package / "leaf.py": "from numba import njit\n\n@njit(cache=True)\ndef f(x):\n    return x\n",
        package / "build.py": "from mlmg.leaf import f\n",
        package / "run.py": "from numba import njit\n\n@njit(cache=True)\ndef g(x):\n    return x\n",
        package / "plain.py": "X = 1\n",
        tests / "conftest.py": "import pytest\n\n@pytest.fixture\ndef built():\n    from mlmg.build import f\n"
        "\n@pytest.fixture\ndef ran(built):\n    from mlmg import run\n",
        tests / "test_none.py": "from conftest import X\nfrom mlmg.plain import X\n\ndef test(tmp_path):\n    pass\n",
        tests / "test_typing.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import mlmg.run\n",
        tests / "test_fixture.py": "def test(built):\n    pass\n",
        tests / "test_chain.py": "def test(ran):\n    pass\n",
        tests / "test_lazy.py": "def test():\n    from mlmg.run import g\n",
    }
    for path, text in files.items():
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    graph = ImportGraph(src, tests)
    steps = {name: graph.step(name, ("mlmg.build",)) for name in ("test_none", "test_typing", "test_fixture",
                                                                   "test_chain", "test_lazy")}  # fmt: skip
    assert steps == {"test_none": None, "test_typing": None, "test_fixture": "build", "test_chain": "all",
                     "test_lazy": "all"}  # fmt: skip
