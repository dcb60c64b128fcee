"""`mlmg init`: a starting project config from a folder of BVH files.

Clip names come from the file names less their common prefix; tags from the words of the name
(``dataset-1_walk_happy_001`` gives clip ``walk_happy_001`` with tags WALK and HAPPY); layers are
guessed from the skeleton's topology (full body, upper body, each arm).
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import tomli_w

from mlmg.errors import ConfigError
from mlmg.fileio import atomic_write_bytes
from mlmg.motion.bvh import load_bvh
from mlmg.motion.skeleton import guess_layers


def _name_and_tags(stem: str, prefix: str) -> tuple[str, list[str]]:
    rest = stem[len(prefix) :] or stem
    name = re.sub(r"[^A-Za-z0-9_\-.]+", "_", rest).strip("_") or "clip"
    if not re.match(r"[A-Za-z_]", name):
        name = "clip_" + name
    words = [w for w in re.split(r"[_\s.]+", rest) if w and not w.isdigit()]
    return name, [w.upper() for w in words]


def default_config(folder: str | Path, relative_to: str | Path) -> dict:
    """The config dict for every ``*.bvh`` in ``folder`` (paths relative to the config file)."""
    folder = Path(folder)
    files = sorted(folder.glob("*.bvh"))
    if not files:
        raise ConfigError(f"no .bvh files in {folder}")
    stems = [f.stem for f in files]
    prefix = os.path.commonprefix(stems) if len(stems) > 1 else ""
    prefix = prefix[: prefix.rfind("_") + 1] if "_" in prefix else ""
    first = load_bvh(files[0])
    layers = guess_layers(first.skeleton, first.positions()[0])
    clips = []
    for f in files:
        name, tags = _name_and_tags(f.stem, prefix)
        clips.append({"file": f.name, "name": name, "tags": tags})
    clip_dir = os.path.relpath(folder.resolve(), Path(relative_to).resolve().parent)
    return {
        "name": folder.resolve().name,
        "clip_dir": clip_dir,
        "build": {"window": 10, "threshold_quantile": 0.02, "oms_segment": 10},
        "layers": [{"name": n, "root": r} for n, r in layers],
        "clips": clips,
    }


def write_default_config(folder: str | Path, out: str | Path, overwrite: bool = False) -> dict:
    """Write the default config to ``out`` (never over an existing file unless asked)."""
    out = Path(out)
    if out.exists() and not overwrite:
        raise ConfigError(f"{out} already exists; pass --force to replace it")
    config = default_config(folder, out)
    header = "# mlmg project config, written by `mlmg init`; edit names, tags and layers freely.\n"
    atomic_write_bytes(out, (header + tomli_w.dumps(config)).encode("utf-8"))
    return config
