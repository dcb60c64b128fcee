"""Damaged glTF files give a GLTFError naming the file, never another exception: GLB bytes
truncated or flipped anywhere (the JSON chunk, the binary chunk, the header), and JSON documents
whose fields are swapped for values of other types or out-of-range indices."""

from __future__ import annotations

import json

import numpy as np
import pytest
from fuzzing import budget, flipped, truncated
from gltf_docs import animate, chain, gltf_bytes, swing
from hypothesis import given
from hypothesis import strategies as st

from mlmg.errors import GLTFError
from mlmg.motion.gltf import format_gltf
from mlmg.motion.gltf_read import parse_gltf


def _sources() -> tuple[bytes, dict]:
    from test_bvh import classic_text, classic_values

    from mlmg.motion.bvh import parse_bvh

    glb = format_gltf(parse_bvh(classic_text(classic_values()).encode(), "classic.bvh"), scale=0.01)
    doc, buf = chain(above={"scale": [0.5, 0.5, 0.5]})
    times, knee = swing(6)
    animate(doc, buf, "kick", [(1, "rotation", times, knee, "LINEAR"),
                               (0, "translation", times[:2], np.zeros((2, 3)), "STEP")])
    return glb, json.loads(gltf_bytes(doc, buf))


GLB, DOC = _sources()
VALUES = [None, -1, 0, 1, 2, 99, 2**40, 0.5, float("inf"), "x", "", [], [1], [0, 0, 0], {}, {"a": 1}, True]
fuzz = budget(25)
pytestmark = pytest.mark.fuzz


def parse_or_gltf_error(data: bytes) -> None:
    try:
        clips = parse_gltf(data, "fuzz.glb")
    except GLTFError as exc:
        assert str(exc).startswith("fuzz.glb: "), str(exc)
    else:
        assert clips and all(c.n_frames > 0 and np.isfinite(c.positions()).all() for c in clips)


def _places(node, path=()):
    """Every (path) to a value in a JSON document."""
    yield path
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for key, value in items:
        yield from _places(value, (*path, key))


def _replace(doc: dict, path: tuple, value: object) -> None:
    """Set the value at ``path``, if an earlier edit left it there."""
    node = doc
    try:
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value
    except (KeyError, IndexError, TypeError):  # a list, a string or a number where the path went on
        return


PLACES = [p for p in _places(DOC) if p and p[0] != "buffers"]


@fuzz
@given(truncated(GLB))
def test_a_glb_truncated_anywhere(data):
    parse_or_gltf_error(data)


@fuzz
@given(flipped(GLB))
def test_a_glb_with_flipped_bytes(data):
    parse_or_gltf_error(data)


@fuzz
@given(st.lists(st.tuples(st.sampled_from(PLACES), st.sampled_from(VALUES)), min_size=1, max_size=4))
def test_a_document_with_fields_of_other_types(edits):
    doc = json.loads(json.dumps(DOC))
    for path, value in edits:
        _replace(doc, path, value)
    parse_or_gltf_error(json.dumps(doc, allow_nan=True).encode())
