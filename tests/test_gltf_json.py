"""The fast JSON decoding of glTF documents (motion/gltf_json.py): the document pygltflib's own
decoding gives, field for field, on what mlmg writes and on odd JSON (missing fields, nulls, ints
for floats, unknown keys, extensions), and mlmg's reader no longer goes through dataclasses_json."""

from __future__ import annotations

import json

import pygltflib
import pytest
from conftest import SAMPLES

from mlmg.motion.bvh import load_bvh
from mlmg.motion.gltf import format_gltf
from mlmg.motion.gltf_json import FastGLTF2
from mlmg.motion.gltf_read import parse_gltf

SAMPLE = sorted(SAMPLES.glob("*.bvh"))[0]
ODD = {
    "asset": {"version": "2.0", "generator": None, "extras": {"by": "hand"}},
    "scene": 0,
    "scenes": [{"nodes": [0]}],
    "nodes": [{"name": "hip", "translation": [0, 1, 0], "children": [1], "unknown": 3},
              {"name": "knee", "rotation": [0, 0, 0, 1], "scale": None, "extensions": {"X_ext": {"a": [1]}}}],
    "skins": [{"joints": [0, 1]}],
    "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "_CUSTOM": 1}, "targets": [{"POSITION": 0}]}]}],
    "accessors": [{"componentType": 5126, "count": 2, "type": "VEC3", "max": [1, 2, 3], "sparse": None}],
    "animations": [{"channels": [{"sampler": 0, "target": {"node": 1, "path": "rotation"}}],
                    "samplers": [{"input": 0, "output": 0}]}],
    "bufferViews": [{"buffer": 0, "byteLength": 24}],
    "buffers": [{"byteLength": 24}],
}  # fmt: skip


def _same(a: pygltflib.GLTF2, b: pygltflib.GLTF2) -> None:
    assert type(b) is pygltflib.GLTF2
    assert b.to_json() == a.to_json()
    for ma, mb in zip(a.meshes, b.meshes, strict=True):  # Attributes has no __eq__: its fields
        for pa, pb in zip(ma.primitives, mb.primitives, strict=True):
            assert type(pb.attributes) is type(pa.attributes) and vars(pb.attributes) == vars(pa.attributes)


def test_a_glb_mlmg_writes_decodes_as_pygltflib_decodes_it():
    data = format_gltf(load_bvh(SAMPLE), binary=True, scale=0.01)
    fast = FastGLTF2.load_from_bytes(data)
    _same(pygltflib.GLTF2.load_from_bytes(data), fast)
    assert fast.binary_blob() == pygltflib.GLTF2.load_from_bytes(data).binary_blob()


def test_odd_json_decodes_as_pygltflib_decodes_it():
    text = json.dumps(ODD)
    slow, fast = pygltflib.GLTF2.gltf_from_json(text), FastGLTF2.gltf_from_json(text)
    _same(slow, fast)
    assert fast.nodes[0].translation == [0.0, 1.0, 0.0] and isinstance(fast.nodes[0].translation[0], float)
    assert fast.cameras == [] and fast.nodes[1].children == [] and fast.asset.extras == {"by": "hand"}


def test_reading_a_glb_does_not_go_through_dataclasses_json(monkeypatch):
    def slow(*_: object) -> None:
        raise AssertionError("dataclasses_json decoded the document")

    monkeypatch.setattr(pygltflib, "_decode_dataclass", slow)
    (clip,) = parse_gltf(format_gltf(load_bvh(SAMPLE), binary=True, scale=0.01))
    assert clip.n_frames == load_bvh(SAMPLE).n_frames


@pytest.mark.parametrize("bad", ['{"asset": {"version": "2.0"}, "nodes": "x"}', '{"asset": 3}'])
def test_a_field_of_the_wrong_shape_raises_as_pygltflib_would(bad):
    with pytest.raises(Exception):  # noqa: B017, PT011 - pygltflib raises whatever it meets; so does this
        pygltflib.GLTF2.gltf_from_json(bad)
    with pytest.raises((TypeError, ValueError, AttributeError)):
        FastGLTF2.gltf_from_json(bad)
