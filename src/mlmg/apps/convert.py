"""`mlmg convert`: clips in formats mlmg does not read (FBX above all) turned into BVH by Blender.

FBX is a closed format with no maintained Python reader; Blender reads it (and Collada, Alembic,
USD, glTF), and writes BVH. So an installed Blender runs in the background, one process per
file: it imports the file and writes each action of its largest armature as a BVH into a
temporary folder. mlmg reads every BVH back (a file it could not build from is an error here, not
at `mlmg init`) and writes it into the output folder atomically. Blender's BVH is in its own
world, +Z up, which `mlmg init` detects.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path

from mlmg.errors import MlmgError
from mlmg.fileio import atomic_write_bytes, open_input
from mlmg.motion.bvh import parse_bvh
from mlmg.motion.resample import MAX_FPS, MIN_FPS

IMPORTERS = {  # suffix -> the Blender operator that imports it
    ".fbx": "bpy.ops.import_scene.fbx(filepath=src)",
    # Debian's Blender 3.4 guesses smooth faces with np.bool, gone from its numpy 1.24: say FLAT
    ".glb": "bpy.ops.import_scene.gltf(filepath=src, import_shading='FLAT')",
    ".gltf": "bpy.ops.import_scene.gltf(filepath=src, import_shading='FLAT')",
    ".dae": "bpy.ops.wm.collada_import(filepath=src)",
    ".abc": "bpy.ops.wm.alembic_import(filepath=src)",
    ".usd": "bpy.ops.wm.usd_import(filepath=src)",
    ".usda": "bpy.ops.wm.usd_import(filepath=src)",
    ".usdc": "bpy.ops.wm.usd_import(filepath=src)",
    ".usdz": "bpy.ops.wm.usd_import(filepath=src)",
}
FILE_SECONDS = 600  # one file's Blender run, at most
INSTALL_HINT = ("apt-get install blender (Debian, Ubuntu), or Blender from blender.org with --blender PATH "
                "(or MLMG_BLENDER=PATH)")  # fmt: skip

# Run inside Blender: import one file, write each action of its largest armature as BVH, list them.
BLENDER_SCRIPT = r"""
import json, os, re, sys
sys.path.append("/usr/lib/python3/dist-packages")  # Debian's numpy, which some importers need
import bpy

src, out, manifest, fps = sys.argv[sys.argv.index("--") + 1:]
bpy.ops.wm.read_factory_settings(use_empty=True)
scene = bpy.context.scene
scene.render.fps, scene.render.fps_base = round(float(fps)), round(float(fps)) / float(fps)  # FBX sets its own
try:
    IMPORT
except Exception as exc:  # the importer's own words, last line: 'ERROR: Not a binary FBX file'...
    words = [line for line in str(exc).splitlines() if line.strip()]
    print("MLMG-ERROR: Blender's importer failed:", words[-1].strip() if words else type(exc).__name__)
    sys.exit(3)
arms = [o for o in scene.objects if o.type == "ARMATURE"]
if not arms:
    print("MLMG-ERROR: it holds no armature (a skeleton) to write as BVH")
    sys.exit(3)
arm = max(arms, key=lambda o: len(o.data.bones))
bones = {b.name for b in arm.data.bones}
def moves_bones(action):
    found = (re.match(r'pose\.bones\["(.+?)"\]', c.data_path) for c in action.fcurves)
    return any(m and m.group(1) in bones for m in found)
actions = [a for a in bpy.data.actions if moves_bones(a)]
if arm.animation_data is None:
    arm.animation_data_create()
current = arm.animation_data.action
takes = actions or ([current] if current else [None])
for o in bpy.context.view_layer.objects:
    o.select_set(False)
bpy.context.view_layer.objects.active = arm
arm.select_set(True)
written = []
for i, action in enumerate(takes):
    if action is not None:
        arm.animation_data.action = action
        start, end = (int(round(f)) for f in action.frame_range)
    else:
        start, end = scene.frame_start, scene.frame_start
    name = action.name.split("|")[-1] if action is not None else ""
    path = os.path.join(out, f"{i}.bvh")
    bpy.ops.export_anim.bvh(filepath=path, frame_start=start, frame_end=end, root_transform_only=False)
    written.append({"take": name, "file": path})
json.dump(written, open(manifest, "w"))
"""


def find_blender(explicit: str | None = None) -> str:
    """The Blender to run: ``explicit``, else $MLMG_BLENDER, else ``blender`` on the PATH."""
    wanted = explicit or os.environ.get("MLMG_BLENDER") or "blender"
    found = shutil.which(wanted)
    if found is None:
        where = f"{wanted!r} is not an executable" if (explicit or os.environ.get("MLMG_BLENDER")) else (
            "Blender is not installed (no blender on the PATH)")
        raise MlmgError(f"{where}; mlmg convert runs Blender to read these files: {INSTALL_HINT}")
    return found


def check_inputs(files: Sequence[Path]) -> None:
    """Every input a regular file Blender can import, before Blender starts."""
    if not files:
        raise MlmgError("give the files to convert (FBX, Collada, glTF, Alembic, USD)")
    for f in files:
        if f.suffix.lower() not in IMPORTERS:
            kind = f.suffix or "a file without a suffix"
            raise MlmgError(f"{f}: mlmg convert reads {', '.join(IMPORTERS)}, not {kind}")
        try:
            open_input(f, error=MlmgError, what="a file to convert").close()
        except FileNotFoundError:
            raise MlmgError(f"{f}: no such file") from None


def output_names(files: Sequence[Path], takes: dict[Path, list[str]]) -> dict[tuple[Path, int], str]:
    """Each take's BVH name: the file's stem, with the take's name when a file holds several."""
    names: dict[tuple[Path, int], str] = {}
    for f in files:
        for i, take in enumerate(takes[f]):
            suffix = "" if len(takes[f]) == 1 else "_" + ("".join(c if c.isalnum() or c in "-_." else "_" for c in take)
                                                          or str(i + 1))
            names[(f, i)] = f"{f.stem}{suffix}.bvh"
    return names


def _blender_error(proc: subprocess.CompletedProcess, file: Path) -> MlmgError:
    lines = (proc.stdout + proc.stderr).splitlines()
    ours = [line.removeprefix("MLMG-ERROR: ") for line in lines if line.startswith("MLMG-ERROR: ")]
    theirs = [line.strip() for line in lines if "Error" in line and "Traceback" not in line]
    why = (ours or theirs[-1:] or [f"Blender exited with status {proc.returncode}"])[0]
    return MlmgError(f"{file}: Blender could not convert it: {why[:300]}")


def run_blender(blender: str, file: Path, work: Path, fps: float) -> list[tuple[str, bytes]]:
    """(take name, BVH bytes) of each take Blender writes from ``file``."""
    script = work / "convert.py"
    script.write_text(BLENDER_SCRIPT.replace("IMPORT", IMPORTERS[file.suffix.lower()]))
    manifest = work / "takes.json"
    manifest.unlink(missing_ok=True)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV"))}
    try:
        proc = subprocess.run(
            [blender, "--background", "--factory-startup", "--python-exit-code", "3", "--python", str(script), "--",
             str(file.resolve()), str(work), str(manifest), repr(fps)],
            capture_output=True, text=True, env=env, timeout=FILE_SECONDS, stdin=subprocess.DEVNULL,
        )
    except subprocess.TimeoutExpired:
        raise MlmgError(f"{file}: Blender took more than {FILE_SECONDS} s to convert it") from None
    if proc.returncode != 0 or not manifest.is_file():
        raise _blender_error(proc, file)
    takes = json.loads(manifest.read_text())
    return [(t["take"], Path(t["file"]).read_bytes()) for t in takes]


def convert(files: Sequence[Path], out: Path, *, blender: str | None = None, force: bool = False, fps: float = 30.0,
            done: Callable[[Path], None] | None = None) -> list[Path]:
    """Turn ``files`` into BVH files in the folder ``out``; returns what was written. ``fps`` is the
    rate Blender samples at for files that carry none (glTF, Collada); FBX says its own."""
    check_inputs(files)
    if not MIN_FPS <= fps <= MAX_FPS:
        raise MlmgError(f"--fps must be from {MIN_FPS:g} to {MAX_FPS:g}, not {fps:g}")
    exe = find_blender(blender)
    if out.exists() and not out.is_dir():
        raise MlmgError(f"{out}: not a folder (mlmg convert -o names the folder the BVH files go to)")
    if not out.parent.is_dir():
        raise MlmgError(f"{out}: the folder {out.parent} does not exist")
    read: dict[Path, list[tuple[str, bytes]]] = {}
    with tempfile.TemporaryDirectory(prefix="mlmg-convert-") as tmp:
        for i, f in enumerate(files):
            work = Path(tmp) / str(i)
            work.mkdir()
            read[f] = run_blender(exe, f, work, fps)
            for take, data in read[f]:
                parse_bvh(data, f"{f} ({take or 'its animation'}, as Blender wrote it)")
            if done is not None:
                done(f)
    names = output_names(files, {f: [t for t, _ in takes] for f, takes in read.items()})
    seen: dict[str, Path] = {}
    for (f, _), name in names.items():
        if name in seen and seen[name] != f:
            raise MlmgError(f"{seen[name]} and {f} would both be written as {out / name}: rename one")
        seen[name] = f
        target = out / name
        if target.exists() and not force:
            raise MlmgError(f"{target} already exists; pass --force to replace it")
    out.mkdir(exist_ok=True)
    written = []
    for (f, i), name in names.items():
        atomic_write_bytes(out / name, read[f][i][1])
        written.append(out / name)
    return written
