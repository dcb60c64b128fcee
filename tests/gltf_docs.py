"""Small glTF documents made in code, for the reader's tests and the bad-input files: a chain of
three joints (hip -> knee -> foot, 0.5 m apart) under an optional node above, with animations
whose samplers are given as arrays. ``nodes_world`` is an independent forward kinematics of a
document's node tree (4x4 matrices), what the reader's clips must agree with."""

from __future__ import annotations

import base64
import json

import numpy as np
from scipy.spatial.transform import Rotation

from mlmg.motion.gltf import FLOAT, _Buffer


def chain(*, above: dict | None = None, skin: bool = True, mesh_leaf: bool = False) -> tuple[dict, _Buffer]:
    """The document (no animations yet) and its buffer. ``above``: a node's fields to put over the hip."""
    nodes = [
        {"name": "hip", "translation": [0.0, 1.0, 0.0], "children": [1]},
        {"name": "knee", "translation": [0.0, -0.5, 0.0], "rotation": [0.0, 0.0, 0.0, 1.0], "children": [2]},
        {"name": "foot", "translation": [0.0, -0.5, 0.0]},
    ]
    roots = [0]
    if mesh_leaf:
        nodes[2]["children"] = [len(nodes)]
        nodes.append({"name": "shoe", "mesh": 0})
    if above is not None:
        nodes.append({"name": "Armature", **above, "children": [0]})
        roots = [len(nodes) - 1]
    doc = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": roots}], "nodes": nodes, "animations": []}
    if skin:
        doc["skins"] = [{"joints": [0, 1, 2]}]
    if mesh_leaf:
        doc["meshes"] = [{"primitives": [{"attributes": {}}]}]
    return doc, _Buffer()


Track = tuple[int, str, np.ndarray, np.ndarray, str]


def animate(doc: dict, buf: _Buffer, name: str | None, tracks: list[Track]) -> None:
    """Add an animation of (node, path, times, values, interpolation) tracks."""
    samplers, channels = [], []
    for node, path, times, values, interpolation in tracks:
        channels.append({"sampler": len(samplers), "target": {"node": node, "path": path}})
        samplers.append({"input": buf.add(np.asarray(times, float).reshape(-1, 1), FLOAT, bounds=True),
                         "output": buf.add(np.asarray(values, float), FLOAT), "interpolation": interpolation})
    animation = {"samplers": samplers, "channels": channels}
    if name is not None:
        animation["name"] = name
    doc["animations"].append(animation)


def gltf_bytes(doc: dict, buf: _Buffer) -> bytes:
    """The .gltf file: JSON with the buffer as a data URI."""
    data = buf.data()
    doc = {**doc, "accessors": buf.accessors, "bufferViews": buf.views,
           "buffers": [{"byteLength": len(data), "uri": "data:application/octet-stream;base64," +
                        base64.b64encode(data).decode("ascii")}]}
    return json.dumps(doc).encode()


def swing(n: int, fps: float = 30.0) -> tuple[np.ndarray, np.ndarray]:
    """Key times and a knee rotation swinging about X by up to 60 degrees over ``n`` keys."""
    times = np.arange(n) / fps
    return times, Rotation.from_euler("x", np.linspace(0, 60, n)[:, None], degrees=True).as_quat()


def _matrix(node: dict, overrides: dict) -> np.ndarray:
    m = np.eye(4)
    if "matrix" in node:
        return np.asarray(node["matrix"], float).reshape(4, 4).T
    t = overrides.get("translation", node.get("translation", [0, 0, 0]))
    r = overrides.get("rotation", node.get("rotation", [0, 0, 0, 1]))
    s = node.get("scale", [1, 1, 1])
    m[:3, :3] = Rotation.from_quat(r).as_matrix() * np.asarray(s, float)
    m[:3, 3] = t
    return m


def nodes_world(doc: dict, overrides: dict[int, dict] | None = None) -> dict[int, np.ndarray]:
    """Each node's world position, for one pose (``overrides``: node -> translation/rotation)."""
    overrides = overrides or {}
    world: dict[int, np.ndarray] = {}

    def visit(i: int, parent: np.ndarray) -> None:
        m = parent @ _matrix(doc["nodes"][i], overrides.get(i, {}))
        world[i] = m[:3, 3]
        for c in doc["nodes"][i].get("children", []):
            visit(c, m)

    for root in doc["scenes"][0]["nodes"]:
        visit(root, np.eye(4))
    return world
