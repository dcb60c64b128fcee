"""The package as a user gets it: the built wheel installed into a fresh venv runs the main job
(`mlmg demo --no-serve`) in an empty folder outside the repository.

To stay cheap the fresh venv borrows the test venv's dependencies (a .pth line to its
site-packages, which holds mlmg only as an editable path that is not followed); mlmg itself comes
from the wheel alone, which the test checks before running it. The installed copy also gets the
session's numba cache for its files that are byte for byte the repository's (`seed_numba_cache`),
so the demo runs instead of compiling every kernel again (20-30 s of CPU); a kernel not in that
cache compiles there as on a user's machine.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest
from conftest import REPO

import mlmg

pytestmark = pytest.mark.long  # runs first under pytest-xdist (tests/numba_cache.py)


def clean_env() -> dict[str, str]:
    """The environment without anything that could point Python back at the repository."""
    return {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV"))}


def seed_numba_cache(installed: Path) -> None:
    """Copy the repository's in-tree numba cache (src/mlmg/**/__pycache__/*.nbi, *.nbc) beside each
    installed module whose bytes are the repository's, and give that module the repository file's
    mtime: numba's index takes a file's (mtime, size) as its stamp and keys each kernel by its
    bytecode, so the copies are used only for the very same code."""
    source = REPO / "src" / "mlmg"
    for index in source.glob("**/__pycache__/*.nbi"):
        module = index.parent.parent / (index.name.split(".", 1)[0] + ".py")
        twin = installed / module.relative_to(source)
        if not twin.is_file() or twin.read_bytes() != module.read_bytes():
            continue
        (twin.parent / "__pycache__").mkdir(exist_ok=True)
        for cached in index.parent.glob(module.stem + ".*.nb[ic]"):
            shutil.copy2(cached, twin.parent / "__pycache__" / cached.name)
        stat = module.stat()
        os.utime(twin, ns=(stat.st_atime_ns, stat.st_mtime_ns))


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel built from a clean copy of the build inputs (no stale build/ or egg-info)."""
    root = tmp_path_factory.mktemp("wheel-src")
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy2(REPO / name, root / name)
    shutil.copytree(REPO / "src", root / "src", ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    dist = root / "dist"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w", dist, root],
        check=True, capture_output=True, text=True,
    )
    (found,) = dist.glob("mlmg-*.whl")
    return found


def test_the_wheel_holds_the_sample_and_both_licenses(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    sample = "mlmg/data/"
    assert sum(n.startswith(sample + "bandai-namco-1/") and n.endswith(".bvh") for n in names) == 21
    for name in ("bandai.toml", "demo.ms", "bandai-namco-1/LICENSE", "bandai-namco-1/README.md"):
        assert sample + name in names
    licenses = {Path(n).parent.name + "/" + Path(n).name for n in names if "/licenses/" in n}
    assert licenses == {"licenses/LICENSE", "bandai-namco-1/LICENSE"}
    metadata = zipfile.ZipFile(wheel).read(f"mlmg-{mlmg.__version__}.dist-info/METADATA").decode()
    assert "License-Expression: MIT AND CC-BY-NC-4.0" in metadata


def test_demo_runs_from_an_empty_folder_after_pip_install(wheel, tmp_path):
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", venv], check=True)
    python = venv / "bin" / "python"
    site = subprocess.run(
        [python, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
        check=True, capture_output=True, text=True,
    ).stdout.strip()
    (Path(site) / "_test_dependencies.pth").write_text(sysconfig.get_path("purelib") + "\n")
    subprocess.run(
        [sys.executable, "-m", "pip", "--python", python, "install", "-q", "--no-deps", "--no-index", wheel],
        check=True, capture_output=True, text=True,
    )
    where = subprocess.run(
        [python, "-c", "import mlmg.project.sample as s; print(s.__file__); print(s.sample_config())"],
        check=True, capture_output=True, text=True, env=clean_env(), cwd=tmp_path,
    ).stdout.split()
    assert all(Path(p).is_relative_to(site) for p in where), where
    seed_numba_cache(Path(site) / "mlmg")

    work = tmp_path / "empty"
    work.mkdir()
    proc = subprocess.run(
        [venv / "bin" / "mlmg", "demo", "--no-serve"],
        capture_output=True, text=True, env={**clean_env(), "COLUMNS": "200"}, cwd=work,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert sorted(p.name for p in (work / "out").iterdir()) == ["bandai.mlmg", "demo.bvh", "demo.events.json"]
    assert mlmg.load_bvh(work / "out" / "demo.bvh").n_frames > 30 * 20
