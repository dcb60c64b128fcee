"""The suite's guard against numba kernels cached with code from a kernel module edited since."""

from __future__ import annotations

import os

from conftest import stale_numba_caches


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
