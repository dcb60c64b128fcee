"""Clip files of every kind mlmg reads: a BVH file is one clip, a glTF file one clip per animation."""

from __future__ import annotations

import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from mlmg.errors import BVHError
from mlmg.motion.bvh import load_bvh
from mlmg.motion.clip import Clip
from mlmg.motion.gltf import GLTF_SUFFIXES
from mlmg.motion.gltf_read import load_gltf

CLIP_SUFFIXES = (".bvh", *GLTF_SUFFIXES)
# what Blender imports and `mlmg convert` turns into BVH (a folder of only these needs it first)
CONVERTIBLE_SUFFIXES = (".fbx", ".dae", ".abc", ".usd", ".usda", ".usdc", ".usdz")


def is_gltf(path: str | os.PathLike[str]) -> bool:
    return Path(path).suffix.lower() in GLTF_SUFFIXES


def clip_files(folder: Path) -> list[Path]:
    """The folder's clip files (not its subfolders'), sorted by name."""
    return sorted(f for f in folder.iterdir() if f.suffix.lower() in CLIP_SUFFIXES) if folder.is_dir() else []


def convertible_files(folder: Path) -> list[Path]:
    """The folder's files that Blender reads and mlmg does not (``mlmg convert`` them first)."""
    return sorted(f for f in folder.iterdir() if f.suffix.lower() in CONVERTIBLE_SUFFIXES) if folder.is_dir() else []


def load_clip_file(path: str | os.PathLike[str]) -> list[Clip]:
    """The clips of one file: ``[clip]`` for BVH, each animation for glTF; a file only Blender
    reads (FBX) is sent to ``mlmg convert``."""
    if Path(path).suffix.lower() in CONVERTIBLE_SUFFIXES:
        kind = Path(path).suffix.lower()[1:].upper()
        raise BVHError(f"mlmg reads BVH and glTF clips, not {kind}: turn it into BVH with mlmg convert {path} "
                       "-o FOLDER", os.fspath(path))
    return load_gltf(path) if is_gltf(path) else [load_bvh(path)]


def load_clip_files(paths: Sequence[str | os.PathLike[str]]) -> list[list[Clip]]:
    """Each file's clips, files read side by side (the BVH scanner releases the GIL)."""
    with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
        return list(pool.map(load_clip_file, paths))
