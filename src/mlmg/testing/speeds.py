"""A library of short pure takes, walks and runs only: what a user with no transitional clips
(a walk that speeds up into a run) brings. The runs of ../shared's Bandai set chosen here are
fast (2.6-3.3 m/s) and its walks slow (0.6-0.7 m/s): no transition under the build's ceiling joins
the two speeds, so only a rough bridge (docs/architecture.md, Connectivity) keeps the runs."""

from __future__ import annotations

from pathlib import Path

from mlmg.motion.bvh import load_bvh, save_bvh

WALKS = ("walk_old_001", "walk_sad_001", "walk_proud_001")
RUNS = ("run_masculinity_001", "run_chimpira_001", "run_active_001")
FRAMES = 60  # each take cut to its first 2 s (every one moves from its first frame)


def write_speed_library(
    data: Path, folder: Path, frames: int = FRAMES, names: tuple[str, ...] = WALKS + RUNS
) -> list[Path]:
    """The takes ``names`` of ``data`` (../shared's Bandai folder) cut to ``frames``, written into
    ``folder`` as ``walk_*.bvh`` and ``run_*.bvh`` (the names `mlmg init` reads the WALK and RUN
    tags from)."""
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for name in names:
        clip = load_bvh(data / f"dataset-1_{name}.bvh")
        path = folder / f"{name}.bvh"
        save_bvh(clip.frames(0, min(frames, clip.n_frames)), path)
        written.append(path)
    return written
