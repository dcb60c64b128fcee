"""pygltflib's document from a glTF's JSON, decoded some fifty times faster than pygltflib does.

pygltflib turns the JSON into its dataclasses through dataclasses_json, which looks up every
field's type hints again for every object and every list item: the documents of the sample's 21
clips as GLB (written by mlmg) took 2.01 s that way, 0.04 s this way, and reading the clips 0.25 s
against 0.12 s as BVH (`python benchmarks/gltf_read.py`, load 8.7 on 2 cores). ``FastGLTF2`` keeps
pygltflib's container (GLB chunks, binary blob) and object model, and decodes with one plan per class made
once: the same result, field for field, as dataclasses_json's (missing fields take their
default, else None; unknown keys are dropped; int/float/str/bool values are cast the way it
casts them, lists item by item; anything else is kept as the JSON has it; a primitive's
attributes become pygltflib's Attributes).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import typing

import pygltflib

_PRIMITIVES = (int, float, str, bool)


@dataclasses.dataclass(frozen=True)
class _Field:
    name: str
    missing: typing.Callable[[], object]  # the value when the key is absent
    decode: typing.Callable[[object], object]


def _cast(kind: type) -> typing.Callable[[object], object]:
    return lambda v: v if isinstance(v, kind) else kind(v)


def _keep(v: object) -> object:
    return v


def _decoder(hint: object) -> typing.Callable[[object], object]:
    """How a field of type ``hint`` turns its JSON value into what dataclasses_json would give."""
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    if typing.get_origin(hint) is typing.Union and len(args) == 1:  # Optional[X]
        hint = args[0]
    if dataclasses.is_dataclass(hint):
        return functools.partial(decode, hint)
    if typing.get_origin(hint) is list:
        (item,) = typing.get_args(hint) or (object,)
        each = _decoder(item)
        return lambda v: [each(x) for x in v]
    if hint in _PRIMITIVES:
        return _cast(hint)
    return _keep


@functools.cache
def _plan(cls: type) -> tuple[_Field, ...]:
    hints = typing.get_type_hints(cls)
    plan = []
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        if f.default is not dataclasses.MISSING:
            missing = functools.partial(_keep, f.default)
        elif f.default_factory is not dataclasses.MISSING:
            missing = f.default_factory
        else:
            missing = functools.partial(_keep, None)
        plan.append(_Field(f.name, missing, _decoder(hints[f.name])))
    return tuple(plan)


def decode(cls: type, kvs: object) -> object:
    """An instance of the dataclass ``cls`` from its JSON object (None for null values)."""
    if kvs is None:
        kvs = {}
    if not isinstance(kvs, dict):
        raise TypeError(f"{cls.__name__} is a {type(kvs).__name__}, not an object")
    kwargs = {}
    for field in _plan(cls):
        if field.name not in kvs:
            kwargs[field.name] = field.missing()
        else:
            value = kvs[field.name]
            kwargs[field.name] = None if value is None else field.decode(value)
    return cls(**kwargs)


class FastGLTF2(pygltflib.GLTF2):
    """pygltflib's GLTF2 whose JSON is decoded by ``decode`` (``load_from_bytes`` and
    ``gltf_from_json`` call ``from_json``); what they return is a plain ``pygltflib.GLTF2``."""

    @classmethod
    def from_json(cls, s: str, **_: object) -> pygltflib.GLTF2:  # type: ignore[override]
        doc = decode(pygltflib.GLTF2, json.loads(s))
        for mesh in doc.meshes:  # as pygltflib's from_json does after decoding
            for primitive in mesh.primitives:
                if primitive.attributes:
                    primitive.attributes = pygltflib.Attributes(**primitive.attributes)
        return doc
