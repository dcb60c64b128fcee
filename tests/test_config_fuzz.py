"""Damaged and hostile project configs give a ConfigError, never another exception: byte flips and
line edits of the bundled example, its values replaced by extreme numbers and wrong types, and
arrays nested past the parser's recursion."""

from __future__ import annotations

import tomllib

import pytest
import tomli_w
from conftest import EXAMPLE_CONFIG
from fuzzing import budget
from hypothesis import given
from hypothesis import strategies as st

from mlmg.errors import ConfigError
from mlmg.project.config import parse_config

pytestmark = pytest.mark.fuzz

SOURCE = EXAMPLE_CONFIG.read_text()
TREE = tomllib.loads(SOURCE)
VALUES = st.one_of(
    st.integers(-(2**80), 2**80),
    st.sampled_from([0, 1, -1, 2**63, 2**64, 10**9]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
    st.booleans(),
    st.lists(st.integers(-5, 5), max_size=3),
    st.just({"x": 1}),
)


def leaves(tree: object, path: tuple = ()) -> list[tuple]:
    """Every key path to a value in the parsed config (list items by index)."""
    if isinstance(tree, dict):
        return [p for k, v in tree.items() for p in leaves(v, (*path, k))] or [path]
    if isinstance(tree, list) and tree and isinstance(tree[0], dict):
        return [p for i, v in enumerate(tree) for p in leaves(v, (*path, i))]
    return [path]


PATHS = leaves(TREE) + [("build", "window"), ("build", "oms_segment"), ("build", "same_clip_gap"), ("build", "fps"),
                        ("build", "tile"), ("build", "ceiling"), ("build", "threshold_quantile")]


def parse_or_config_error(text: str) -> None:
    try:
        config = parse_config(text, "fuzz.toml")
    except ConfigError as exc:
        assert str(exc).startswith("fuzz.toml:"), str(exc)
        return
    try:
        config.build.in_frames(config.build.fps or 30.0)
    except ConfigError as exc:
        assert "frames" in str(exc), str(exc)


@budget(25)
@given(st.lists(st.tuples(st.integers(0, len(SOURCE) - 1), st.characters()), min_size=1, max_size=6))
def test_characters_changed(edits):
    text = list(SOURCE)
    for at, char in edits:
        text[at] = char
    parse_or_config_error("".join(text))


@budget(25)
@given(st.lists(st.tuples(st.sampled_from(PATHS), st.sampled_from(["set", "drop"]), VALUES), min_size=1, max_size=4))
def test_values_replaced(edits):
    """Any key of the example (or a build number it leaves out) set to an extreme or ill-typed value."""
    tree = tomllib.loads(SOURCE)
    for path, how, value in edits:
        node = tree
        for key in path[:-1]:
            node = node.setdefault(key, {}) if isinstance(node, dict) else node[key]
        if how == "drop" and isinstance(node, dict):
            node.pop(path[-1], None)
        else:
            node[path[-1]] = value
    parse_or_config_error(tomli_w.dumps(tree))


@budget(10)
@given(st.integers(1, 5000), st.sampled_from(["[", "{a = "]))
def test_nested_deep(depth, opener):
    closer = "]" if opener == "[" else "}"
    parse_or_config_error(SOURCE + "\nx = " + opener * depth + closer * depth + "\n")
