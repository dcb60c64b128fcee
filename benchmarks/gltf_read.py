"""Reading clips as glTF against BVH: the bundled sample's 21 clips, each written as GLB by mlmg,
read back with mlmg.motion.clipfiles (threads, as `mlmg init` and the build read them), the
share of the glTF time spent decoding the JSON into pygltflib's objects (mlmg.motion.gltf_json), and
what pygltflib's own decoding (dataclasses_json) takes for the same documents.

Times are medians of ``--runs`` runs after a warm-up, on one machine under one load.

    .venv/bin/python benchmarks/gltf_read.py [--runs 3]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import pygltflib
from bvh_io import median_time

from mlmg.motion.bvh import load_bvh
from mlmg.motion.clipfiles import load_clip_files
from mlmg.motion.gltf import save_gltf
from mlmg.motion.gltf_json import FastGLTF2
from mlmg.project.sample import sample_config


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    args = parser.parse_args()
    bvhs = sorted(Path(sample_config()).parent.glob("*/*.bvh"))
    with tempfile.TemporaryDirectory() as tmp:
        glbs = [Path(tmp) / f"{b.stem}.glb" for b in bvhs]
        for bvh, glb in zip(bvhs, glbs, strict=True):
            save_gltf(load_bvh(bvh), glb, scale=0.01)
        datas = [g.read_bytes() for g in glbs]
        bvh_s = median_time(lambda: load_clip_files(bvhs), args.runs)
        glb_s = median_time(lambda: load_clip_files(glbs), args.runs)
        json_s = median_time(lambda: [FastGLTF2.load_from_bytes(d) for d in datas], args.runs)
        own_s = median_time(lambda: [pygltflib.GLTF2.load_from_bytes(d) for d in datas], args.runs)
    frames = sum(load_bvh(b).n_frames for b in bvhs)
    print(f"{len(bvhs)} clips, {frames:,} frames: BVH {bvh_s:.2f} s, GLB {glb_s:.2f} s "
          f"({glb_s / bvh_s:.0f}x), of which decoding the JSON {json_s:.2f} s ({json_s / glb_s:.0%}; "
          f"pygltflib's own decoding takes {own_s:.2f} s)")


if __name__ == "__main__":
    main()
