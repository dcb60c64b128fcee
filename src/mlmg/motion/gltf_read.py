"""glTF 2.0 in: each animation of a ``.glb`` or ``.gltf`` file as a clip, sampled at a fixed rate.

The container (the GLB chunks, the JSON into typed objects, data URIs) is read by pygltflib; this
module turns what it holds into mlmg's skeleton and clips. The joints are the skin's (the first
skin with the most joints, and the nodes between them), or without a skin the node tree that
holds the animated nodes. The rest pose is the nodes' TRS (or matrix); an
animation's translation and rotation channels move them, LINEAR, STEP or CUBICSPLINE (of which
the key values are taken, the tangents dropped), sampled at the rate of its closest keys. Scale
is static only: uniform node scales multiply the lengths below them, scale channels are ignored,
and a non-uniform scale is refused. What lies above the skeleton's root (an armature node, a
scene's unit scale) is folded into the root, so world positions are the file's.

glTF means metres and +Y up, so clips come in Y-up (``up = "y"``). The writer (motion/gltf.py)
stays hand-written: it packs numpy arrays into one buffer, which pygltflib would not shorten.
"""

from __future__ import annotations

import base64
import binascii
import os
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pygltflib
from scipy.spatial.transform import Rotation

from mlmg.errors import GLTFError
from mlmg.fileio import read_input
from mlmg.motion import bvh as bvh_limits
from mlmg.motion import quat
from mlmg.motion.bvh import MAX_COORDINATE
from mlmg.motion.clip import Clip
from mlmg.motion.resample import MAX_FPS, nominal_rate
from mlmg.motion.skeleton import BONE_TOLERANCE, POSITION_CHANNELS, Skeleton

_COMPONENTS = {5120: "i1", 5121: "u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}
_NORMALIZED = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}
ROTATION_CHANNELS = ("Zrotation", "Xrotation", "Yrotation")  # what a BVH written from the clip uses
KEYED_FPS = 30.0  # the rate of an animation keyed sparser than MIN_KEY_FPS (hand-keyed poses)
MIN_KEY_FPS = 10.0
MAX_FRAMES = 1_000_000  # per clip: a day at 12 fps; more is a file's mistake, not a take
MAX_SAMPLES = 10_000_000  # frames x joints of one clip: 560 MB of pose, 10 min at 60 fps of 280 joints
KEY_SNAP = 1e-6  # relative to the time (and at least 1e-6 s): float32 keys are 6e-8 of theirs apart
SCALE_TOLERANCE = 1e-4  # relative: a node scale with axes this close is uniform


@dataclass(frozen=True)
class _Sampler:
    times: np.ndarray  # (K,)
    values: np.ndarray  # (K, 3 or 4)
    step: bool


class _Reader:
    """One file's document and buffers, with errors that name the file."""

    def __init__(self, data: bytes, path: str):
        self.path = path
        try:  # pygltflib raises whatever its parsing meets (struct, JSON, key, type errors)
            with warnings.catch_warnings():  # and warns of what it skips (a chunk of unknown type): an error here
                warnings.simplefilter("error")
                if data[:4] == b"glTF":
                    self.doc = pygltflib.GLTF2.load_from_bytes(data)
                else:
                    self.doc = pygltflib.GLTF2.gltf_from_json(data.decode("utf-8"))
        except Exception as exc:  # noqa: BLE001 - the library's error types are not documented
            message = f"not a glTF 2.0 file pygltflib can read ({type(exc).__name__}: {exc})"
            raise GLTFError(message[:200], path) from None
        if not str(getattr(self.doc.asset, "version", "") or "").startswith("2"):
            raise GLTFError("not a glTF 2.0 file (its asset.version is not 2.x)", path)
        self._buffers: dict[int, bytes] = {}

    def error(self, message: str) -> GLTFError:
        return GLTFError(message, self.path)

    def item(self, kind: str, index: object, where: str = "") -> object:
        items = getattr(self.doc, kind) or []
        if not isinstance(index, int) or not 0 <= index < len(items):
            raise self.error(f"{where}{kind[:-1]} {index!r} does not exist (the file has {len(items)} {kind})")
        return items[index]

    def buffer(self, index: int) -> bytes:
        if index not in self._buffers:
            buf = self.item("buffers", index)
            uri = buf.uri
            if uri is None:
                data = self.doc.binary_blob() if index == 0 else None
                if data is None:
                    raise self.error(f"buffer {index} has no data (no uri, and no GLB binary chunk)")
            elif uri.startswith("data:"):
                if ";base64," not in uri:
                    raise self.error(f"buffer {index}'s data URI is not base64")
                try:
                    data = base64.b64decode(uri.split(",", 1)[1], validate=True)
                except binascii.Error:
                    raise self.error(f"buffer {index}'s data URI is not valid base64") from None
            else:
                data = self._external(index, uri)
            if len(data) < (buf.byteLength or 0):
                raise self.error(f"buffer {index} holds {len(data):,} bytes, less than its byteLength "
                                 f"{buf.byteLength:,}")
            self._buffers[index] = data
        return self._buffers[index]

    def _external(self, index: int, uri: str) -> bytes:
        if re.match(r"[A-Za-z][A-Za-z0-9+.-]*:", uri) or Path(uri).is_absolute():
            raise self.error(f"buffer {index} points outside the file's folder ({uri[:60]!r}); only relative "
                             "files are read")
        target = Path(self.path).parent / uri
        try:
            return read_input(target, limit=bvh_limits.MAX_BYTES, error=GLTFError, what="a glTF buffer")
        except OSError as exc:
            raise self.error(f"buffer {index}'s file {uri!r} cannot be read: {exc.strerror}") from None

    def accessor(self, index: object, what: str) -> np.ndarray:
        """An accessor's values as float64 rows (count, width), normalized integers scaled to [-1, 1]."""
        acc = self.item("accessors", index)
        width = _WIDTH.get(acc.type)
        dtype = _COMPONENTS.get(acc.componentType)
        count = acc.count if isinstance(acc.count, int) and acc.count >= 0 else None
        if width is None or dtype is None or count is None:
            raise self.error(f"{what}: accessor {index} has type {acc.type!r}, component {acc.componentType!r} "
                             f"and count {acc.count!r}, not a list of numbers")
        if acc.sparse is not None:
            raise self.error(f"{what}: accessor {index} is sparse, which mlmg does not read")
        if acc.bufferView is None:
            return np.zeros((count, width))
        view = self.item("bufferViews", acc.bufferView)
        data = self.buffer(view.buffer)
        item = np.dtype(dtype).itemsize * width
        stride = view.byteStride or item
        start = (view.byteOffset or 0) + (acc.byteOffset or 0)
        end_view = (view.byteOffset or 0) + (view.byteLength or 0)
        end = start + (stride * (count - 1) + item if count else 0)
        if end > end_view or end_view > len(data) or stride < item:
            raise self.error(f"{what}: accessor {index} reads bytes {start:,} to {end:,}, past its buffer view "
                             f"(ends at {end_view:,}) or its buffer ({len(data):,} bytes)")
        strides = (stride, np.dtype(dtype).itemsize)
        raw = np.ndarray((count, width), dtype=dtype, buffer=data, offset=start, strides=strides)
        values = raw.astype(np.float64)
        if acc.normalized and acc.componentType in _NORMALIZED:
            values = np.maximum(values / _NORMALIZED[acc.componentType], -1.0)
        if not np.isfinite(values).all():
            raise self.error(f"{what}: accessor {index} holds a value that is not a finite number")
        return values


def _node_trs(reader: _Reader, index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A node's rest translation, rotation (x, y, z, w) and scale, from TRS or its matrix."""
    node = reader.item("nodes", index)
    name = f"node {index} ({node.name!r})" if node.name else f"node {index}"
    if node.matrix is not None:
        m = np.asarray(node.matrix, dtype=float)
        if m.shape != (16,) or not np.isfinite(m).all():
            raise reader.error(f"{name}: its matrix is not 16 finite numbers")
        m = m.reshape(4, 4).T  # column-major in the file
        scale = np.linalg.norm(m[:3, :3], axis=0)
        if scale.min() <= 0 or np.linalg.det(m[:3, :3]) <= 0:
            raise reader.error(f"{name}: its matrix is not a rotation, translation and scale")
        return m[:3, 3], Rotation.from_matrix(m[:3, :3] / scale).as_quat(), scale
    t = np.asarray(node.translation if node.translation is not None else [0, 0, 0], dtype=float)
    r = np.asarray(node.rotation if node.rotation is not None else [0, 0, 0, 1], dtype=float)
    s = np.asarray(node.scale if node.scale is not None else [1, 1, 1], dtype=float)
    if t.shape != (3,) or r.shape != (4,) or s.shape != (3,) or not np.isfinite(np.concatenate([t, r, s])).all():
        raise reader.error(f"{name}: translation, rotation and scale must be 3, 4 and 3 finite numbers")
    if np.linalg.norm(r) < 1e-6:
        raise reader.error(f"{name}: its rotation is not a unit quaternion")
    return t, r / np.linalg.norm(r), s


def _parents(reader: _Reader) -> np.ndarray:
    """Each node's parent (-1 for none); a node with two parents or a cycle is refused."""
    nodes = reader.doc.nodes or []
    parents = np.full(len(nodes), -1)
    for i, node in enumerate(nodes):
        for c in node.children or []:
            reader.item("nodes", c, f"node {i}'s children: ")
            if c == i:
                raise reader.error(f"node {i} is its own child: nodes form a tree")
            if parents[c] >= 0:
                raise reader.error(f"node {c} has two parents (nodes {parents[c]} and {i}): nodes form a tree")
            parents[c] = i
    for i in range(len(nodes)):  # a cycle has no root: climbing from it never ends
        seen, j = 0, i
        while j >= 0:
            j, seen = int(parents[j]), seen + 1
            if seen > len(nodes):
                raise reader.error(f"node {i}'s parents form a cycle")
    return parents


def _chain(parents: np.ndarray, node: int) -> list[int]:
    """From the top of ``node``'s tree down to ``node``."""
    chain = [node]
    while parents[chain[-1]] >= 0:
        chain.append(int(parents[chain[-1]]))
    return chain[::-1]


def _common_root(reader: _Reader, parents: np.ndarray, nodes: list[int], what: str) -> int:
    chains = [_chain(parents, n) for n in nodes]
    if len({c[0] for c in chains}) > 1:
        raise reader.error(f"the {what} lie in {len({c[0] for c in chains})} separate node trees, not one skeleton")
    root = chains[0][0]
    for level in zip(*chains, strict=False):
        if len(set(level)) > 1:
            break
        root = level[0]
    return root


def _joint_nodes(reader: _Reader, parents: np.ndarray) -> list[int]:
    """The skeleton's nodes, depth first: the skin's joints and the nodes between them, or the
    node tree that holds the animated nodes (less childless meshes and cameras nothing moves)."""
    doc = reader.doc
    skins = doc.skins or []
    if skins:
        skin = max(skins, key=lambda s: len(s.joints or []))
        wanted = list(skin.joints or [])
        for j in wanted:
            reader.item("nodes", j)
        if not wanted:
            raise reader.error("its skin has no joints")
        root = _common_root(reader, parents, wanted, "skin's joints")
        keep = {root}
        for j in wanted:
            chain = _chain(parents, j)
            keep.update(chain[chain.index(root) :])
    else:
        animated = sorted({ch.target.node for a in doc.animations or [] for ch in a.channels or []
                           if ch.target is not None and isinstance(ch.target.node, int)})
        for n in animated:
            reader.item("nodes", n)
        if not animated:
            raise reader.error("no skin, and no animation moves a node: nothing says which nodes are the skeleton")
        root = _chain(parents, _common_root(reader, parents, animated, "animated nodes"))[0]
        keep = set(_subtree(doc, root))
        moved = set(animated)
        for n in sorted(keep, reverse=True):  # drop childless meshes and cameras nothing moves
            node = doc.nodes[n]
            if n != root and n not in moved and (node.mesh is not None or node.camera is not None) and not any(
                    c in keep for c in node.children or []):
                keep.discard(n)
    return [n for n in _subtree(doc, root) if n in keep]


def _subtree(doc: pygltflib.GLTF2, root: int) -> list[int]:
    order, stack = [], [root]
    while stack:
        n = stack.pop()
        order.append(n)
        stack.extend(reversed(doc.nodes[n].children or []))
    return order


def _samplers(reader: _Reader, anim: pygltflib.Animation, label: str) -> dict[tuple[int, str], _Sampler]:
    """The animation's translation and rotation channels by (node, path); scale and weights are skipped."""
    out = {}
    for c, channel in enumerate(anim.channels or []):
        target = channel.target
        if target is None or target.path not in ("translation", "rotation"):
            continue
        what = f"{label}, channel {c} ({target.path})"
        reader.item("nodes", target.node, f"{what}: ")
        sampler = anim.samplers[channel.sampler] if isinstance(channel.sampler, int) and 0 <= channel.sampler < len(
            anim.samplers or []) else None
        if sampler is None:
            raise reader.error(f"{what}: sampler {channel.sampler!r} does not exist")
        times = reader.accessor(sampler.input, what + " times")[:, 0]
        values = reader.accessor(sampler.output, what + " values")
        width = 4 if target.path == "rotation" else 3
        interpolation = sampler.interpolation or "LINEAR"
        if interpolation not in ("LINEAR", "STEP", "CUBICSPLINE"):
            raise reader.error(f"{what}: unknown interpolation {interpolation!r}; expected LINEAR, STEP or CUBICSPLINE")
        keys = 3 * len(times) if interpolation == "CUBICSPLINE" else len(times)
        if values.shape != (keys, width) or not len(times):
            raise reader.error(f"{what}: {len(times)} key times but {values.shape[0]} values of {values.shape[1]} "
                               f"numbers (expected {keys} of {width})")
        if interpolation == "CUBICSPLINE":  # in-tangent, value, out-tangent per key: the values
            values = values[1::3]
        if np.any(np.diff(times) <= 0):
            raise reader.error(f"{what}: its key times do not increase")
        if width == 4:
            norms = np.linalg.norm(values, axis=1, keepdims=True)
            if norms.min() < 1e-6:
                raise reader.error(f"{what}: a rotation key is not a unit quaternion")
            values = values / norms
        out[(int(target.node), target.path)] = _Sampler(times, values, interpolation == "STEP")
    return out


def _frame_times(samplers: list[_Sampler], label: str, reader: _Reader) -> tuple[np.ndarray, float]:
    """Frame times from the first key to the last at the rate of the closest keys (their median
    spacing in the channel with the most keys), or KEYED_FPS for an animation keyed sparsely."""
    start = min(s.times[0] for s in samplers)
    end = max(s.times[-1] for s in samplers)
    densest = max(samplers, key=lambda s: len(s.times))
    fps = KEYED_FPS
    if len(densest.times) > 1:
        fps = nominal_rate(1.0 / float(np.median(np.diff(densest.times))))
        fps = KEYED_FPS if fps < MIN_KEY_FPS else fps
    if fps > MAX_FPS:
        raise reader.error(f"{label}: its keys are {1 / fps:.3g} s apart, a rate above {MAX_FPS:g} fps")
    n = int(round((end - start) * fps)) + 1
    if n > MAX_FRAMES:
        raise reader.error(f"{label}: {end - start:.4g} s at {fps:g} fps is {n:,} frames, over {MAX_FRAMES:,}")
    return start + np.arange(n) / fps, fps


def _sample(s: _Sampler, times: np.ndarray) -> np.ndarray:
    """The channel's values at ``times``: held before its first key and after its last. A frame
    within KEY_SNAP of a key is on it (keys are float32: 0.2 s is 0.2000000029)."""
    if len(s.times) == 1:
        return np.broadcast_to(s.values[0], (len(times), s.values.shape[1]))
    snap = KEY_SNAP * np.maximum(np.abs(times), 1.0)
    hi = np.clip(np.searchsorted(s.times, times + snap, side="right"), 1, len(s.times) - 1)
    lo = hi - 1
    if s.step:
        return s.values[np.where(times + snap >= s.times[hi], hi, lo)]
    t = np.clip((times - s.times[lo]) / (s.times[hi] - s.times[lo]), 0.0, 1.0)[:, None]
    if s.values.shape[1] == 4:
        return quat.slerp(s.values[lo], s.values[hi], t)
    return s.values[lo] + t * (s.values[hi] - s.values[lo])


def _folded(fold: list, times: np.ndarray, rot: np.ndarray, trans: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The root's rotations and translations in the world: under each node above it (their rest
    TRS, or their channels ``(rotation, translation, rest, scale)``), innermost first."""
    for r, t, (t0, r0, _), scale in reversed(fold):
        q = np.broadcast_to(r0, (len(times), 4)) if r is None else _sample(r, times)
        shift = np.broadcast_to(t0, (len(times), 3)) if t is None else _sample(t, times)
        trans = np.einsum("fab,fb->fa", quat.to_matrix(q), trans * scale) + shift
        rot = quat.multiply(q, rot)
    return rot, trans


def _uniform(reader: _Reader, node: int, scale: np.ndarray) -> float:
    if np.ptp(scale) > SCALE_TOLERANCE * np.abs(scale).max() or scale.min() <= 0:
        name = reader.doc.nodes[node].name
        raise reader.error(f"node {node} ({name!r}) has the non-uniform scale {scale.tolist()}, which a skeleton "
                           "cannot hold")
    return float(scale.mean())


def _moved(offsets: np.ndarray, translations: list[np.ndarray]) -> np.ndarray:
    """Which joints' translations move (BVH position channels), by as much as two takes of one
    skeleton may differ (a float32 key's noise is no motion): the same rule across files."""
    hair = 1e-4 * max(float(np.linalg.norm(offsets, axis=1).max()), np.finfo(float).tiny)
    tolerance = BONE_TOLERANCE * np.linalg.norm(offsets, axis=1) + hair
    return np.any([np.ptp(t, axis=0).max(axis=1) > tolerance for t in translations], axis=0)


def _lengths(reader: _Reader, nodes: list[int], parents: np.ndarray, scales: list[np.ndarray], outer: float
             ) -> np.ndarray:
    """What each joint's translation is multiplied by: every uniform scale above it (the nodes
    above the skeleton's as ``outer``; the root's own translation is scaled by the fold)."""
    world = np.ones(len(nodes))
    lengths = np.ones(len(nodes))
    for j, n in enumerate(nodes):
        inherited = outer if parents[j] < 0 else world[parents[j]]
        lengths[j] = 1.0 if parents[j] < 0 else inherited
        world[j] = inherited * _uniform(reader, n, scales[j])
    return lengths


def _unique(names: list[str]) -> tuple[str, ...]:
    """The names made unique, case-insensitively: a second 'Bone' becomes 'Bone_2'."""
    out, taken = [], set()
    for base in names:
        name, k = base, 1
        while name.lower() in taken:
            k += 1
            name = f"{base}_{k}"
        taken.add(name.lower())
        out.append(name)
    return tuple(out)


def _names(reader: _Reader, nodes: list[int]) -> tuple[str, ...]:
    """Joint names: the nodes' (spaces as _), unnamed ones node_N, made unique."""
    return _unique([re.sub(r"\s+", "_", (reader.doc.nodes[n].name or "").strip()) or f"node_{n}" for n in nodes])


def _animation_names(doc: pygltflib.GLTF2, stem: str) -> tuple[str, ...]:
    """Clip names: the animations', unnamed ones the file's stem (numbered if there are several), made unique."""
    several = len(doc.animations) > 1
    return _unique([a.name or (f"{stem}_{i + 1}" if several else stem) for i, a in enumerate(doc.animations)])


def parse_gltf(data: bytes, path: str = "<gltf>") -> list[Clip]:
    """Every animation of a glTF file as a clip on the file's skeleton, in file order."""
    reader = _Reader(data, path)
    try:
        return _clips(reader)
    except (TypeError, ValueError, AttributeError, KeyError, IndexError) as exc:
        # pygltflib checks no field's type: a "children": "x" meets the code that reads it
        raise GLTFError(f"a field of the wrong type or shape ({type(exc).__name__}: {exc})"[:200], path) from None


def _clips(reader: _Reader) -> list[Clip]:
    path = reader.path
    doc = reader.doc
    if not doc.animations:
        raise reader.error("it holds no animation (mlmg reads each animation as a clip)")
    parents = _parents(reader)
    nodes = _joint_nodes(reader, parents)
    index = {n: j for j, n in enumerate(nodes)}
    rest = [_node_trs(reader, n) for n in nodes]
    above = _chain(parents, nodes[0])[:-1]  # folded into the root
    above_rest = [_node_trs(reader, n) for n in above]
    above_scales = [_uniform(reader, n, trs[2]) for n, trs in zip(above, above_rest, strict=True)]
    joint_parents = np.array([index.get(int(parents[n]), -1) for n in nodes])
    names = _names(reader, nodes)
    lengths = _lengths(reader, nodes, joint_parents, [trs[2] for trs in rest], float(np.prod(above_scales)))
    clips = []
    for a, (anim, name) in enumerate(zip(doc.animations, _animation_names(doc, Path(path).stem), strict=True)):
        label = f"animation {a} ({anim.name!r})" if anim.name else f"animation {a}"
        samplers = _samplers(reader, anim, label)
        if not any(n in index or n in above for n, _ in samplers):
            raise reader.error(f"{label}: none of its channels moves a joint of the skeleton")
        times, fps = _frame_times(list(samplers.values()), label, reader)
        if len(times) * len(nodes) > MAX_SAMPLES:
            raise reader.error(f"{label}: {len(times):,} frames of {len(nodes)} joints is over {MAX_SAMPLES:,} poses")
        rot = np.empty((len(times), len(nodes), 4))
        trans = np.empty((len(times), len(nodes), 3))
        for j, n in enumerate(nodes):
            r, t = samplers.get((n, "rotation")), samplers.get((n, "translation"))
            rot[:, j] = rest[j][1] if r is None else _sample(r, times)
            trans[:, j] = (rest[j][0] if t is None else _sample(t, times)) * lengths[j]
        fold = [(samplers.get((n, "rotation")), samplers.get((n, "translation")), trs, scale)
                for n, trs, scale in zip(above, above_rest, above_scales, strict=True)]
        rot[:, 0], trans[:, 0] = _folded(fold, times, rot[:, 0], trans[:, 0])
        far = np.abs(trans) > MAX_COORDINATE
        if far.any():
            frame, joint, _ = np.unravel_index(int(np.argmax(far)), far.shape)
            raise reader.error(f"{label}: frame {frame} puts joint {names[joint]!r} {np.abs(trans).max():g} from its "
                               f"parent, beyond the {MAX_COORDINATE:g} a position may reach")
        clips.append((name, rot, trans, fps))
    offsets = np.array([trs[0] for trs in rest]) * lengths[:, None]
    fold = [(None, None, trs, scale) for trs, scale in zip(above_rest, above_scales, strict=True)]
    offsets[0] = _folded(fold, np.zeros(1), rest[0][1][None], offsets[:1])[1][0]
    moved = _moved(offsets, [c[2] for c in clips])
    channels = tuple(POSITION_CHANNELS + ROTATION_CHANNELS if j == 0 or moved[j] else ROTATION_CHANNELS
                     for j in range(len(nodes)))
    skeleton = Skeleton(names=names, parents=joint_parents, offsets=offsets, channels=channels)
    return [Clip(skeleton, rot, trans, fps=fps, name=name, source=path) for name, rot, trans, fps in clips]


def load_gltf(path: str | os.PathLike[str]) -> list[Clip]:
    """Read a ``.glb`` or ``.gltf`` file (GLTF_SUFFIXES): one clip per animation, named after it."""
    path = os.fspath(path)
    try:
        data = read_input(path, limit=bvh_limits.MAX_BYTES, error=GLTFError, what="a glTF clip",
                          hint=" (raise it with mlmg --max-input-mb N)")
    except OSError as exc:
        raise GLTFError(f"cannot read the file: {exc.strerror}", path) from None
    return parse_gltf(data, path)
