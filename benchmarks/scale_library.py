"""Large motion libraries for the scale benchmark, made from the Bandai-Namco set by copying every
clip mirrored left/right and time-warped (played 0.8x to 1.3x), so no two clips' frames are the
same; and the project config that builds them with the four layers of examples/bandai.toml.

    python benchmarks/scale_library.py 128000 /tmp/lib128k
"""

from __future__ import annotations

import sys
import tomllib
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DEFAULT_DATA = REPO.parent / "shared" / "data" / "bandai-namco-1" / "data"
# playback speeds of the copies, in the order they are added until the library is big enough
SPEEDS = (1.0, 1.15, 0.87, 1.3, 0.8, 1.07, 0.93, 1.22, 0.83, 1.11, 0.9, 1.26, 0.96, 1.04)


def mirrored(clip):  # noqa: ANN001, ANN201 - mlmg Clip in, Clip out
    """The clip mirrored in the x = 0 plane: left and right joints swap, x flips (in the motion and
    in the skeleton's offsets and end sites, so a file whose joints carry no position channels
    mirrors too)."""
    from dataclasses import replace

    from mlmg.motion.clip import Clip

    sk = clip.skeleton
    names = sk.names
    swap = [names.index(n[:-2] + {"_L": "_R", "_R": "_L"}[n[-2:]]) if n[-2:] in ("_L", "_R") else j
            for j, n in enumerate(names)]
    flip = np.array([-1.0, 1.0, 1.0])
    ends = tuple(tuple(tuple((np.asarray(e) * flip).tolist()) for e in sk.end_sites[j]) for j in swap)
    skeleton = replace(sk, offsets=sk.offsets[swap] * flip, end_sites=ends)
    rot = clip.rotations[:, swap] * np.array([1.0, -1.0, -1.0, 1.0])
    trans = clip.translations[:, swap] * flip
    return Clip(skeleton=skeleton, rotations=rot, translations=trans, fps=clip.fps, name=clip.name + "_m")


def warped(clip, speed: float):  # noqa: ANN001, ANN201
    """The clip played ``speed`` times as fast (slerp between frames), same frame rate."""
    from mlmg.motion import quat
    from mlmg.motion.clip import Clip

    n = clip.n_frames
    t = np.arange(0.0, n - 1 + 1e-9, speed)
    lo = np.minimum(np.floor(t).astype(int), n - 2)
    frac = t - lo
    rot = quat.slerp(clip.rotations[lo], clip.rotations[lo + 1], np.repeat(frac[:, None], clip.rotations.shape[1], 1))
    trans = clip.translations[lo] * (1 - frac[:, None, None]) + clip.translations[lo + 1] * frac[:, None, None]
    return Clip(skeleton=clip.skeleton, rotations=rot, translations=trans, fps=clip.fps,
                name=f"{clip.name}_s{round(speed * 100)}")


def _write(clip, path: Path) -> None:  # noqa: ANN001
    """BVH with channel values rounded to 1e-4 (a compact file; the copy is what the file says)."""
    from mlmg.motion.bvh import pose_to_channels, save_bvh

    clip.channel_values = np.round(pose_to_channels(clip.skeleton, clip.rotations, clip.translations), 4)
    save_bvh(clip, path)


def make_library(target_frames: int, folder: Path, data: Path = DEFAULT_DATA) -> Path:
    """Write about ``target_frames`` frames of clips and ``project.toml`` into ``folder``; reuse a
    folder already made for the same target. Returns the config's path."""
    import tomli_w

    from mlmg.motion.bvh import load_bvh

    config_path = folder / "project.toml"
    if config_path.is_file() and tomllib.loads(config_path.read_text()).get("name") == f"scale-{target_frames}":
        return config_path
    folder.mkdir(parents=True, exist_ok=True)
    sources = [load_bvh(f) for f in sorted(data.glob("*.bvh"))]
    for clip in sources:
        clip.name = clip.name.removeprefix("dataset-1_")
    clips, total = [], 0
    for speed in SPEEDS:
        for mirror in (False, True):
            for src in sources:
                if total >= target_frames:
                    break
                base = mirrored(src) if mirror else src
                copy = base if speed == 1.0 else warped(base, speed)
                _write(copy, folder / f"{copy.name}.bvh")
                clips.append(copy.name)
                total += copy.n_frames
    template = tomllib.loads((REPO / "examples" / "bandai.toml").read_text())
    config = {
        "name": f"scale-{target_frames}",
        "clip_dir": ".",
        "build": template["build"],
        "layers": template["layers"],
        "clips": [{"file": f"{n}.bvh", "name": n, "tags": [n.split("_")[0].upper().replace("-", "_")]} for n in clips],
    }
    config_path.write_bytes(tomli_w.dumps(config).encode("utf-8"))
    return config_path


if __name__ == "__main__":
    print(make_library(int(sys.argv[1]), Path(sys.argv[2])))
