"""`mlmg init`: a starting project config from a folder of BVH or glTF files.

Clip names come from the file names (a glTF file's from its animations') less their common
prefix; tags from the words of the name (``dataset-1_walk_happy_001`` gives clip
``walk_happy_001`` with tags WALK and HAPPY), kept to words Motion Script can say; layers are
guessed from the skeleton's topology (full body, upper body, each arm). Clips are grouped by
skeleton, since one graph needs one: a folder of several skeletons gets one config per
skeleton. The axis that is up in the files is detected from the motion and written down
(``up``), so a Z-up library builds like a Y-up one (glTF files are +Y up by the format). The
project rate is the rate of most of the clips' time; thresholds are left to the build, which
picks each layer's for connectivity.
"""

from __future__ import annotations

import itertools
import os
import re
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import tomli_w

from mlmg.errors import ConfigError
from mlmg.fileio import atomic_write_bytes
from mlmg.motion.axes import detect_up, to_y_up
from mlmg.motion.clip import Clip
from mlmg.motion.clipfiles import clip_files, convertible_files, is_gltf, load_clip_files
from mlmg.motion.resample import frames_at
from mlmg.motion.skeleton import Skeleton, guess_layers
from mlmg.names import is_script_word
from mlmg.project.config import DEFAULT_CEILING_FRACTION, BuildParams
from mlmg.project.load import project_rate

HEADER = """\
# mlmg project config, written by `mlmg init`; edit names, tags and layers freely.
# Times are in seconds. With no threshold, each layer takes the smallest one whose largest
# strongly connected part keeps `coverage` of the clips and frames it can play, under a ceiling of
# `ceiling_fraction` of the figure's height, and bridges what still falls out; set
# `threshold = N` (skeleton units) in [build] or in a layer to fix it by hand.
"""


WINDOW_SECONDS = round(1 / 3, 4)  # the window init writes (the build's default, to 4 places)


@dataclass
class SkeletonGroup:
    """Clips of one skeleton, each with its file (a glTF file's animations share one);
    ``differs`` says how it differs from the first group's."""

    skeleton: Skeleton
    files: list[Path]
    clips: list[Clip]
    differs: str | None = None
    too_short: list[Path] = field(default_factory=list)  # left out: shorter than a window and a frame

    def describe(self) -> str:
        sk = self.skeleton
        how = f"; differs from the first: {self.differs}" if self.differs else ""
        unique = list(dict.fromkeys(self.files))
        names = ", ".join(f.name for f in unique[:3]) + (" ..." if len(unique) > 3 else "")
        return f"{len(self.files)} clips of a {sk.n_joints}-joint skeleton rooted at {sk.names[0]!r} ({names}){how}"


def group_by_skeleton(files: list[Path]) -> list[SkeletonGroup]:
    """The files' clips by skeleton, the group with the most clips first."""
    groups: list[SkeletonGroup] = []
    pairs = [(file, clip) for file, clips in zip(files, load_clip_files(files), strict=True) for clip in clips]
    for file, clip in pairs:
        for group in groups:
            if group.skeleton.difference(clip.skeleton) is None:
                group.files.append(file)
                group.clips.append(clip)
                break
        else:
            groups.append(SkeletonGroup(clip.skeleton, [file], [clip]))
    groups.sort(key=lambda g: -len(g.files))
    for group in groups[1:]:
        group.differs = groups[0].skeleton.difference(group.skeleton)
    return groups


def _name_and_tags(stem: str, prefix: str) -> tuple[str, list[str]]:
    rest = stem[len(prefix) :] or stem
    name = re.sub(r"[^A-Za-z0-9_\-.]+", "_", rest).strip("_") or "clip"
    if not re.match(r"[A-Za-z_]", name):
        name = "clip_" + name
    words = [w.upper() for w in re.split(r"[_\s.]+", rest) if w]
    return name, [w for w in dict.fromkeys(words) if is_script_word(w)]


def _common_prefix(stems: list[str]) -> str:
    """The common start of the names up to its last ``_`` (``dataset-1_``), if there are several."""
    prefix = os.path.commonprefix(stems) if len(stems) > 1 else ""
    return prefix[: prefix.rfind("_") + 1] if "_" in prefix else ""


def config_for(group: SkeletonGroup, name: str, folder: Path, relative_to: str | Path) -> dict:
    """The config dict of one skeleton's clips (paths relative to the config file); clips too
    short for a transition window and a frame (a T-pose file) are left out, in ``too_short``."""
    fps = project_rate([c.fps for c in group.clips], [c.n_frames for c in group.clips])
    window = BuildParams(window_seconds=WINDOW_SECONDS).in_frames(fps).window
    fits = [frames_at(c.n_frames, c.fps, fps) > window for c in group.clips]
    group.too_short = [f for f, ok in zip(group.files, fits, strict=True) if not ok]
    if not any(fits):
        raise ConfigError(f"every clip of {group.describe()} is shorter than the {window}-frame window and a frame")
    group.files = [f for f, ok in zip(group.files, fits, strict=True) if ok]
    group.clips = [c for c, ok in zip(group.clips, fits, strict=True) if ok]
    prefix = _common_prefix([c.name for c in group.clips])  # a BVH clip's name is its file's stem
    up = "y" if all(is_gltf(f) for f in group.files) else detect_up(group.clips)  # glTF is +Y up
    first = to_y_up(group.clips[0], up)
    layers = guess_layers(first.skeleton, first.positions()[0])
    clips, taken = [], set()
    for f, c in zip(group.files, group.clips, strict=True):
        clip_name, tags = _name_and_tags(c.name, prefix)
        base, n = clip_name, 1
        while clip_name.lower() in taken:  # two file names that clean up alike ("walk 1", "walk_1")
            n += 1
            clip_name = f"{base}_{n}"
        taken.add(clip_name.lower())
        entry = {"file": f.name, "name": clip_name, "tags": tags}
        if is_gltf(f):
            entry = {"file": f.name, "animation": c.name, "name": clip_name, "tags": tags}
        clips.append(entry)
    clip_dir = os.path.relpath(folder.resolve(), Path(relative_to).resolve().parent)
    return {
        "name": name,
        "clip_dir": clip_dir,
        "up": up,
        "build": {
            "fps": fps,
            "window_seconds": WINDOW_SECONDS,
            "oms_segment_seconds": round(1 / 3, 4),
            "coverage": 0.95,
            "ceiling_fraction": DEFAULT_CEILING_FRACTION,
        },
        "layers": [{"name": n, "root": r} for n, r in layers],
        "clips": clips,
    }


SUBFOLDERS_NAMED = 3  # subfolders holding BVH files that a folder without any names
SUBFOLDER_FILES_SEEN = 10_000  # BVH files counted below such a folder (the hint needs no more)


def _in_subfolders(folder: Path) -> str:
    """For a folder with no BVH files of its own: the subfolders below it that hold some (only the
    folder itself is read, so that one config names the clips of one folder), as a hint."""
    found = Counter(p.parent for p in itertools.islice(folder.rglob("*.bvh"), SUBFOLDER_FILES_SEEN))
    if not found:
        return ""
    named = ", ".join(f"{sub}: {n}" for sub, n in sorted(found.items())[:SUBFOLDERS_NAMED])
    more = f" and {len(found) - SUBFOLDERS_NAMED} more" if len(found) > SUBFOLDERS_NAMED else ""
    return (f" (subfolders are not searched; .bvh files below it: {named}{more}): run `mlmg init {min(found)}`, "
            "or put one project's clips in one folder")


def write_default_config(
    folder: str | Path, out: str | Path, overwrite: bool = False
) -> list[tuple[Path, dict, SkeletonGroup]]:
    """Write one config per skeleton found in ``folder``: ``out`` itself when there is one,
    else ``out`` numbered (``project-1.toml``, ...), the most clips first. Returns what was written."""
    folder, out = Path(folder), Path(out)
    files = clip_files(folder)
    if not files:
        others = [f.name for f in convertible_files(folder)]
        if others:
            listed = ", ".join(others[:3]) + (" ..." if len(others) > 3 else "")
            raise ConfigError(f"no .bvh, .glb or .gltf files in {folder}, but {len(others)} that Blender reads "
                              f"({listed}): turn them into BVH with mlmg convert {folder}/*{Path(others[0]).suffix} "
                              "-o FOLDER, then run mlmg init on FOLDER")
        raise ConfigError(f"no .bvh, .glb or .gltf files in {folder}{_in_subfolders(folder)}")
    groups = group_by_skeleton(files)
    single = len(groups) == 1
    outs = [out] if single else [out.with_name(f"{out.stem}-{i + 1}{out.suffix}") for i in range(len(groups))]
    for path in outs:
        if path.exists() and not overwrite:
            raise ConfigError(f"{path} already exists; pass --force to replace it")
    written = []
    base = folder.resolve().name
    for i, (group, path) in enumerate(zip(groups, outs, strict=True)):
        config = config_for(group, base if single else f"{base}-{i + 1}", folder, path)
        atomic_write_bytes(path, (HEADER + tomli_w.dumps(config)).encode("utf-8"))
        written.append((path, config, group))
    return written
