"""Shared fixtures: the bundled sample clips and, when present, the full ../shared data set."""

from __future__ import annotations

from pathlib import Path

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
