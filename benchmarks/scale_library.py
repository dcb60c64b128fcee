"""Large motion libraries for the scale benchmark, shaped like real ones: many short takes (0.5 to
15 s, median about 4 s) cut from the Bandai-Namco set's clips copied mirrored left/right and
time-warped (played 0.8x to 1.3x), so no two clips' frames are the same. Only the BVH files: the
benchmark writes the config with `mlmg init`, as a user would. Seeded, so the same arguments
give the same files.

    python benchmarks/scale_library.py 385000 /tmp/lib385k [SEED]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DEFAULT_DATA = REPO.parent / "shared" / "data" / "bandai-namco-1" / "data"
# playback speeds of the copies, in the order they are added until the library is big enough
SPEEDS = (1.0, 1.15, 0.87, 1.3, 0.8, 1.07, 0.93, 1.22, 0.83, 1.11, 0.9, 1.26, 0.96, 1.04)

# the takes' lengths: drawn log-normal (median MEDIAN_S, spread SPREAD) within SHORTEST_S..LONGEST_S;
# the source's many short clips bring the takes' median to about 4 s (116 frames at 385k)
SHORTEST_S, MEDIAN_S, LONGEST_S, SPREAD = 0.5, 6.0, 15.0, 0.75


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


def make_library(target_frames: int, folder: Path, data: Path = DEFAULT_DATA, seed: int = 0) -> Path:
    """Write about ``target_frames`` frames of short clips into ``folder`` as BVH files (no config:
    `mlmg init` writes that, as for a user's folder); reuse a folder already made for the same
    target and seed. Returns the folder.

    Each pass over the source takes copies of every clip, mirrored on every second pass and
    time-warped (the pass's speed, jittered per clip by up to 4 %), and cuts each copy into
    takes of 0.5 to 15 s, so a library of 385k frames has about 2,900 clips of a median near 4 s."""
    from mlmg.fileio import atomic_write_bytes
    from mlmg.motion.bvh import load_bvh
    from mlmg.motion.clip import Clip

    stamp = folder / "library.json"
    key = {"target_frames": target_frames, "seed": seed, "version": 2}
    if stamp.is_file() and json.loads(stamp.read_text()).get("key") == key:
        return folder
    folder.mkdir(parents=True, exist_ok=True)
    for old in folder.glob("*.bvh"):
        old.unlink()
    sources = [load_bvh(f) for f in sorted(data.glob("*.bvh"))]
    rng = np.random.default_rng(seed)
    lengths, total, passes = [], 0, 0
    while total < target_frames:
        speed, mirror = SPEEDS[(passes // 2) % len(SPEEDS)], passes % 2 == 1
        for src in sources:
            if total >= target_frames:
                break
            base = mirrored(src) if mirror else src
            rate = speed * (1.0 if passes == 0 else float(rng.uniform(0.96, 1.04)))
            copy = base if rate == 1.0 else warped(base, rate)
            tag = f"{'m' if mirror else 'o'}{round(rate * 100)}-p{passes}"
            for k, (a, b) in enumerate(_cuts(copy.n_frames, copy.fps, rng)):
                take = Clip(skeleton=copy.skeleton, rotations=copy.rotations[a:b], translations=copy.translations[a:b],
                            fps=copy.fps, name=f"{src.name}-{tag}-{k:02d}")
                _write(take, folder / f"{take.name}.bvh")
                lengths.append(b - a)
                total += b - a
        passes += 1
    summary = {"clips": len(lengths), "frames": total, "median_frames": float(np.median(lengths)),
               "min_frames": min(lengths), "max_frames": max(lengths), "passes": passes}
    atomic_write_bytes(stamp, json.dumps({"key": key, **summary}, indent=1).encode())
    return folder


def _cuts(n: int, fps: float, rng: np.random.Generator) -> list[tuple[int, int]]:
    """Frame ranges [a, b) of the takes cut from ``n`` frames: each SHORTEST_S to LONGEST_S long
    (log-normal, median MEDIAN_S); a rest shorter than half a length more joins the last take
    where that stays under LONGEST_S, and a rest under SHORTEST_S is dropped."""
    shortest, longest = round(SHORTEST_S * fps), round(LONGEST_S * fps)
    if n < shortest:
        return []
    cuts, a = [], 0
    while n - a >= shortest:
        length = int(np.clip(rng.lognormal(np.log(MEDIAN_S * fps), SPREAD), shortest, longest))
        b = n if n - a <= min(1.5 * length, longest) else min(a + length, n)
        cuts.append((a, b))
        a = b
    return cuts


if __name__ == "__main__":
    made = make_library(int(sys.argv[1]), Path(sys.argv[2]), seed=int(sys.argv[3]) if len(sys.argv) > 3 else 0)
    print(made, (made / "library.json").read_text())
