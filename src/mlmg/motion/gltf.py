"""glTF 2.0 out: a clip as a node hierarchy with its animation, for engines, three.js and DCC tools.

Each joint is a node (BVH order, so parents come first) whose rotation and translation are
animated at the clip's frame times; a skinned stick figure (a thin box per bone, each end bound
to its joint) makes it visible in any viewer without a rig of one's own. ``.glb`` is the binary
container, ``.gltf`` one JSON file with the buffer embedded.

Written by hand rather than with a glTF library: the format's core is a JSON document over one
binary buffer, this needs only its animation and skinning parts, and three.js's GLTFLoader and
Blender's importer check the result in the tests.
"""

from __future__ import annotations

import base64
import json
import math
import os
import struct
from pathlib import Path

import numpy as np

from mlmg.errors import MlmgError
from mlmg.fileio import atomic_write_bytes
from mlmg.motion.clip import Clip
from mlmg.motion.skeleton import Skeleton

FLOAT, UBYTE, USHORT, UINT = 5126, 5121, 5123, 5125
DTYPES = {FLOAT: "<f4", UBYTE: "u1", USHORT: "<u2", UINT: "<u4"}
ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER = 34962, 34963
TYPES = {1: "SCALAR", 3: "VEC3", 4: "VEC4", 16: "MAT4"}
GLB_MAGIC, GLB_JSON, GLB_BIN = 0x46546C67, 0x4E4F534A, 0x004E4942
GLTF_SUFFIXES = (".glb", ".gltf")
BONE_HALF_WIDTH = 0.012  # of the figure's height
# A box from end a (vertices 0-3) to end b (4-7): four sides and two caps, outward faces
BOX_FACES = np.array(
    [[0, 1, 5], [0, 5, 4], [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7],
     [0, 3, 2], [0, 2, 1], [4, 5, 6], [4, 6, 7]]
)


class _Buffer:
    """One binary buffer of 4-byte-aligned views, each read by one accessor."""

    def __init__(self) -> None:
        self.chunks: list[bytes] = []
        self.size = 0
        self.views: list[dict] = []
        self.accessors: list[dict] = []

    def add(self, array: np.ndarray, component: int, *, target: int | None = None, bounds: bool = False) -> int:
        """Append ``array`` (rows of 1, 3, 4 or 16 values) and return its accessor index."""
        rows = np.ascontiguousarray(array, dtype=DTYPES[component]).reshape(len(array), -1)
        data = rows.tobytes()
        view = {"buffer": 0, "byteOffset": self.size, "byteLength": len(data)}
        if target is not None:
            view["target"] = target
        self.views.append(view)
        self.chunks.append(data + b"\0" * (-len(data) % 4))
        self.size += len(data) + (-len(data) % 4)
        accessor = {
            "bufferView": len(self.views) - 1, "componentType": component,
            "count": len(rows), "type": TYPES[rows.shape[1]],
        }
        if bounds:
            accessor["min"] = rows.min(axis=0).tolist()
            accessor["max"] = rows.max(axis=0).tolist()
        self.accessors.append(accessor)
        return len(self.accessors) - 1

    def data(self) -> bytes:
        return b"".join(self.chunks)


def continuous(q: np.ndarray) -> np.ndarray:
    """Unit quaternions (F, J, 4) with each frame's sign picked to be nearest the frame before,
    so a player interpolating key to key never takes the long way round."""
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    flips = np.einsum("fjc,fjc->fj", q[1:], q[:-1]) < 0
    sign = np.ones(q.shape[:2])
    sign[1:] = np.where(np.cumsum(flips, axis=0) % 2 == 1, -1.0, 1.0)
    return q * sign[..., None]


def _bone_segments(skeleton: Skeleton) -> list[tuple[np.ndarray, np.ndarray, int, int]]:
    """(start, end, start joint, end joint) of every bone of the figure (the pelvis' subtree) in the
    rest pose, end sites included.

    Joints above the pelvis (a root that stays at the origin while the pelvis carries the motion)
    get no bone: it would stretch from the origin to wherever the character has walked. Nor do a
    game rig's helpers beside the figure (ik_foot_root -> ik_foot_l: the origin to a foot).
    """
    rest = skeleton.rest_positions()
    segments = []
    for j in sorted(skeleton.figure):
        p = int(skeleton.parents[j])
        if p in skeleton.figure:
            segments.append((rest[p], rest[j], p, j))
        segments += [(rest[j], rest[j] + np.asarray(site), j, j) for site in skeleton.end_sites[j]]
    return [s for s in segments if np.linalg.norm(s[1] - s[0]) > 1e-9]


def stick_figure(skeleton: Skeleton) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertices (V, 3) in the rest pose, triangle indices (T, 3) and each vertex's joint (V,)."""
    rest = skeleton.rest_positions()
    half = BONE_HALF_WIDTH * max(float(np.ptp(rest, axis=0).max()), 1e-9)
    vertices, faces, joints = [], [], []
    for a, b, ja, jb in _bone_segments(skeleton):
        axis = (b - a) / np.linalg.norm(b - a)
        helper = np.eye(3)[int(np.argmin(np.abs(axis)))]
        u = np.cross(axis, helper)
        u *= half / np.linalg.norm(u)
        v = np.cross(axis, u)
        ring = np.array([u + v, -u + v, -u - v, u - v])
        faces.append(BOX_FACES + 8 * len(faces))
        vertices += [a + ring, b + ring]
        joints += [ja] * 4 + [jb] * 4
    return np.concatenate(vertices), np.concatenate(faces), np.array(joints)


def check_scale(scale: float) -> float:
    """``scale`` if it is a length factor glTF can take: finite and above 0 (JSON has no NaN or Infinity)."""
    if not (math.isfinite(scale) and scale > 0):
        raise MlmgError(f"the glTF scale must be a finite number above 0, not {scale}")
    return scale


def _scaled(lengths: np.ndarray, scale: float) -> np.ndarray:
    """``lengths * scale`` (a scale check_scale passed), or an error if a length leaves glTF's 32-bit floats."""
    with np.errstate(over="ignore"):  # an overflow is what is checked next
        out = lengths * scale
    if out.size and not np.abs(out).max() < np.finfo(np.float32).max:
        largest = float(np.abs(lengths).max())
        raise MlmgError(f"a glTF scale of {scale:g} makes lengths up to {largest:.3g} too large for 32-bit floats")
    return out


def gltf_document(clip: Clip, *, scale: float = 1.0, figure: bool = True) -> tuple[dict, bytes]:
    """The glTF JSON and its binary buffer for ``clip`` (lengths multiplied by ``scale``)."""
    sk = clip.skeleton
    if clip.n_frames == 0:
        raise MlmgError(f"{clip.name}: a clip with no frames cannot be exported")
    check_scale(scale)
    buf = _Buffer()
    rotations = continuous(clip.rotations)
    translations = _scaled(clip.translations, scale)
    nodes: list[dict] = []
    for j, name in enumerate(sk.names):
        node = {"name": name, "rotation": rotations[0, j].tolist(), "translation": translations[0, j].tolist()}
        children = sk.children(j)
        if children:
            node["children"] = children
        nodes.append(node)
    times = buf.add(np.arange(clip.n_frames) / clip.fps, FLOAT, bounds=True)
    samplers, channels = [], []
    for j in range(sk.n_joints):
        tracks = [("rotation", rotations[:, j])]
        if np.ptp(translations[:, j], axis=0).max() > 0:  # a still joint keeps its node translation
            tracks.append(("translation", translations[:, j]))
        for path, values in tracks:
            channels.append({"sampler": len(samplers), "target": {"node": j, "path": path}})
            samplers.append({"input": times, "output": buf.add(values, FLOAT), "interpolation": "LINEAR"})
    roots = [int(j) for j in np.flatnonzero(sk.parents < 0)]
    doc: dict = {
        "asset": {"version": "2.0", "generator": "mlmg"},
        "scene": 0,
        "scenes": [{"name": clip.name, "nodes": roots}],
        "nodes": nodes,
        "animations": [{"name": clip.name, "samplers": samplers, "channels": channels}],
    }
    if figure and _bone_segments(sk):
        doc.update(_skinned_figure(buf, sk, scale))
        nodes.append({"name": f"{clip.name} stick figure", "mesh": 0, "skin": 0})
        doc["scenes"][0]["nodes"].append(len(nodes) - 1)
    doc.update(accessors=buf.accessors, bufferViews=buf.views, buffers=[{"byteLength": buf.size}])
    return doc, buf.data()


def _skinned_figure(buf: _Buffer, sk: Skeleton, scale: float) -> dict:
    """Mesh, skin and material of the stick figure; bound in the rest pose (offsets, no rotation)."""
    vertices, faces, joints = stick_figure(sk)
    bind = np.tile(np.eye(4), (sk.n_joints, 1, 1))
    bind[:, :3, 3] = -_scaled(sk.rest_positions(), scale)
    joint_index = np.zeros((len(joints), 4), dtype=int)
    joint_index[:, 0] = joints
    weights = np.zeros((len(joints), 4))
    weights[:, 0] = 1.0
    attributes = {
        "POSITION": buf.add(_scaled(vertices, scale), FLOAT, target=ARRAY_BUFFER, bounds=True),
        "JOINTS_0": buf.add(joint_index, UBYTE if sk.n_joints < 256 else USHORT, target=ARRAY_BUFFER),
        "WEIGHTS_0": buf.add(weights, FLOAT, target=ARRAY_BUFFER),
    }
    indices = buf.add(faces.reshape(-1, 1), USHORT if len(vertices) < 65536 else UINT, target=ELEMENT_ARRAY_BUFFER)
    # MAT4 accessors are column-major: transpose each matrix before flattening
    ibm = buf.add(bind.transpose(0, 2, 1).reshape(sk.n_joints, 16), FLOAT)
    material = {"name": "stick figure", "pbrMetallicRoughness": {
        "baseColorFactor": [0.85, 0.55, 0.25, 1.0], "metallicFactor": 0.0, "roughnessFactor": 0.8}}
    primitive = {"attributes": attributes, "indices": indices, "material": 0}
    return {
        "meshes": [{"name": "stick figure", "primitives": [primitive]}],
        "skins": [{"name": "skeleton", "joints": list(range(sk.n_joints)), "inverseBindMatrices": ibm,
                   "skeleton": int(np.flatnonzero(sk.parents < 0)[0])}],
        "materials": [material],
    }


def format_glb(doc: dict, data: bytes) -> bytes:
    """The binary container: a 12-byte header, the JSON chunk (space-padded), the BIN chunk."""
    text = json.dumps(doc, separators=(",", ":")).encode("utf-8")
    text += b" " * (-len(text) % 4)
    data += b"\0" * (-len(data) % 4)
    total = 12 + 8 + len(text) + 8 + len(data)
    return (
        struct.pack("<III", GLB_MAGIC, 2, total)
        + struct.pack("<II", len(text), GLB_JSON) + text
        + struct.pack("<II", len(data), GLB_BIN) + data
    )


def format_gltf(clip: Clip, *, binary: bool = True, scale: float = 1.0, figure: bool = True) -> bytes:
    """The file's bytes: ``.glb`` if ``binary``, else ``.gltf`` JSON with the buffer embedded."""
    doc, data = gltf_document(clip, scale=scale, figure=figure)
    if binary:
        return format_glb(doc, data)
    doc["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(data).decode("ascii")
    return json.dumps(doc, indent=1).encode("utf-8")


def save_gltf(clip: Clip, path: str | os.PathLike[str], *, scale: float = 1.0, figure: bool = True) -> None:
    """Write ``clip`` as ``.glb`` or ``.gltf`` (buffer embedded), atomically.

    ``scale`` multiplies every length (glTF means metres: 0.01 for a skeleton in centimetres);
    ``figure`` adds the skinned stick figure.
    """
    path = Path(path)
    if path.suffix.lower() not in GLTF_SUFFIXES:
        raise MlmgError(f"{path}: a glTF file ends in .glb or .gltf")
    binary = path.suffix.lower() == ".glb"
    atomic_write_bytes(path, format_gltf(clip, binary=binary, scale=scale, figure=figure))
