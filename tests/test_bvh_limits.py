"""Hostile BVH input: deep or wide hierarchies, huge tokens, non-files and large files give a
clean BVHError (or are read), never a RecursionError, a hang or an unbounded read."""

from __future__ import annotations

import contextlib
import os
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from mlmg.errors import BVHError
from mlmg.motion import bvh
from mlmg.motion.bvh import format_bvh, load_bvh, parse_bvh
from mlmg.motion.skeleton import guess_layers


def _chain_bvh(depth: int) -> bytes:
    """A single chain of ``depth`` joints below the root, one frame."""
    lines = ["HIERARCHY", "ROOT J0", "{", "OFFSET 0 0 0", "CHANNELS 3 Xposition Yposition Zposition"]
    for i in range(1, depth + 1):
        lines += [f"JOINT J{i}", "{", "OFFSET 0 1 0", "CHANNELS 1 Zrotation"]
    lines += ["End Site", "{", "OFFSET 0 1 0", "}"] + ["}"] * (depth + 1)
    lines += ["MOTION", "Frames: 1", "Frame Time: 0.033333", " ".join(["0"] * (3 + depth))]
    return ("\n".join(lines) + "\n").encode()


def _fan_bvh(width: int) -> bytes:
    """``width`` sibling end joints below the root, one frame."""
    lines = ["HIERARCHY", "ROOT Hips", "{", "OFFSET 0 0 0", "CHANNELS 3 Xposition Yposition Zposition"]
    for i in range(width):
        lines += [f"JOINT J{i}", "{", f"OFFSET {np.cos(i):.3f} {np.sin(i):.3f} 0", "CHANNELS 0", "}"]
    lines += ["}", "MOTION", "Frames: 1", "Frame Time: 0.033333", "0 0 0"]
    return ("\n".join(lines) + "\n").encode()


def test_a_deep_chain_within_the_limit_is_read_and_written_back():
    data = _chain_bvh(bvh.MAX_DEPTH - 1)
    clip = parse_bvh(data, "deep.bvh")
    assert clip.skeleton.n_joints == bvh.MAX_DEPTH
    assert int(clip.skeleton.depths.max()) == bvh.MAX_DEPTH - 1
    again = parse_bvh(format_bvh(clip).encode(), "again.bvh")
    assert again.skeleton.names == clip.skeleton.names
    np.testing.assert_array_equal(again.skeleton.parents, clip.skeleton.parents)


def test_a_chain_deeper_than_the_limit_is_refused_by_line():
    with pytest.raises(BVHError, match=rf"deep.bvh:\d+: joints nested more than {bvh.MAX_DEPTH} deep"):
        parse_bvh(_chain_bvh(5000), "deep.bvh")


def test_ten_thousand_siblings_are_read_and_their_layers_guessed():
    clip = parse_bvh(_fan_bvh(10_000), "fan.bvh")
    assert clip.skeleton.n_joints == 10_001
    assert len(clip.skeleton.leaves()) == 10_000
    assert guess_layers(clip.skeleton)[0] == ("Full-Body", "Hips")


def test_a_huge_token_is_clipped_in_the_message():
    data = _chain_bvh(2).replace(b"OFFSET 0 1 0", b"OFFSET " + b"x" * 10_000_000 + b" 1 0", 1)
    with pytest.raises(BVHError) as err:
        parse_bvh(data, "big.bvh")
    assert len(str(err.value)) < 200
    assert "'xxxxxxxx" in str(err.value) and "...'" in str(err.value)


@pytest.mark.parametrize("count", ["9" * 5000, "\u00b2"])
def test_a_channel_count_python_cannot_read_as_a_small_number(count):
    """5,000 digits is past int()'s digit limit (a ValueError), a superscript two passes isdigit()."""
    data = _chain_bvh(2).replace(b"CHANNELS 1", f"CHANNELS {count}".encode(), 1)
    with pytest.raises(BVHError, match="expected a channel count from 0 to 6, found") as err:
        parse_bvh(data, "count.bvh")
    assert len(str(err.value)) < 200


def test_a_device_is_not_read(tmp_path: Path):
    with pytest.raises(BVHError, match="not a regular file"):
        load_bvh("/dev/zero")
    with pytest.raises(BVHError, match="not a regular file"):
        load_bvh(tmp_path)


def test_a_file_over_the_size_limit_is_refused_before_reading(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    path = tmp_path / "c.bvh"
    path.write_bytes(_chain_bvh(3))
    monkeypatch.setattr(bvh, "MAX_BYTES", 100)
    with pytest.raises(BVHError, match=r"over the limit of 100 bytes \(raise it with mlmg --max-input-mb N\)"):
        load_bvh(path)
    monkeypatch.setattr(bvh, "MAX_BYTES", os.path.getsize(path))
    assert load_bvh(path).skeleton.n_joints == 4


def test_the_command_line_flag_sets_the_limit(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    from typer.testing import CliRunner

    from mlmg.apps.cli import app

    monkeypatch.setattr(bvh, "MAX_BYTES", bvh.MAX_BYTES)  # restored after the test
    path = tmp_path / "padded.bvh"
    path.write_bytes(_chain_bvh(3) + b"\n" * 2**20)  # trailing blank lines: a valid, 1 MiB+ file
    assert path.stat().st_size > 2**20
    result = CliRunner().invoke(app, ["--max-input-mb", "1", "info", str(path)])
    assert result.exit_code == 2
    assert "over the limit of 1 MiB" in result.output
    result = CliRunner().invoke(app, ["--max-input-mb", "100", "info", str(path)])
    assert result.exit_code == 0, result.output


def _peak_mb(call) -> float:
    """The most memory Python and numpy held at once during ``call`` (tracemalloc), in MB, after a
    small parse has loaded the scanner (what numba allocates then is not the file's)."""
    parse_bvh(_chain_bvh(2), "warm.bvh")
    tracemalloc.start()
    with contextlib.suppress(BVHError):  # the error is the expected end; the memory on the way is measured
        call()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak / 2**20


def test_blank_lines_cost_no_memory_per_line():
    """10 M blank lines after the frame header (a file of 10 MB): the scanner kept 8 bytes a line
    (80 MB, doubled while it grew); now nothing per line."""
    data = _chain_bvh(2) + b"\n" * 10_000_000
    assert _peak_mb(lambda: parse_bvh(data, "blank.bvh")) < 5


def test_a_header_of_junk_is_not_held_as_tokens():
    """5 M junk tokens where the ROOT should be (10 MB): a list of (token, line) pairs took about
    100 bytes each; now the tokens are read one at a time and the first one is the error."""
    data = b"HIERARCHY\n" + b"x " * 5_000_000 + b"\n" + _chain_bvh(2)[_chain_bvh(2).index(b"MOTION"):]
    with pytest.raises(BVHError, match="expected 'ROOT', found 'x'"):
        parse_bvh(data, "junk.bvh")
    assert _peak_mb(lambda: parse_bvh(data, "junk.bvh")) < 40
