"""Damaged BVH files of every kind give a BVHError, never another exception or a hang:
random truncations, byte flips, deleted and repeated lines, and inserted junk tokens."""

from __future__ import annotations

import pytest
from conftest import SAMPLES
from fuzzing import budget, flipped, truncated
from hypothesis import given
from hypothesis import strategies as st

from mlmg.errors import BVHError
from mlmg.motion.bvh import parse_bvh

SOURCE = (SAMPLES / "dataset-1_guide_tired_001.bvh").read_bytes()
LINES = SOURCE.split(b"\n")
JUNK = [b"nan", b"-", b"1e", b"}", b"{", b"JOINT", b"CHANNELS 7", b"End Site", b"\xff\xfe", b"\t", b"MOTION"]


def parse_or_bvh_error(data: bytes) -> None:
    try:
        clip = parse_bvh(data, "fuzz.bvh")
    except BVHError as exc:
        assert str(exc).startswith("fuzz.bvh"), str(exc)
    else:
        assert clip.n_frames > 0 and clip.rotations.shape[1] == clip.skeleton.n_joints


fuzz = budget(25)
pytestmark = pytest.mark.fuzz


@fuzz
@given(truncated(SOURCE))
def test_truncated_anywhere(data):
    parse_or_bvh_error(data)


@fuzz
@given(flipped(SOURCE))
def test_flipped_bytes(data):
    parse_or_bvh_error(data)


@fuzz
@given(
    st.lists(
        st.tuples(st.integers(0, len(LINES) - 1), st.sampled_from(["drop", "repeat", "junk"]), st.sampled_from(JUNK)),
        min_size=1,
        max_size=5,
    )
)
def test_edited_lines(edits):
    lines = list(LINES)
    for at, how, junk in edits:
        at %= len(lines)
        if how == "drop":
            del lines[at]
        elif how == "repeat":
            lines.insert(at, lines[at])
        else:
            lines[at] = lines[at] + b" " + junk
        if not lines:
            lines = [b""]
    parse_or_bvh_error(b"\n".join(lines))
