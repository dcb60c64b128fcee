"""What mlmg reads is a regular file of a bounded size, checked before it is opened (a FIFO blocked
the open forever, /dev/zero never ended), and every rate it reads is bounded before anything is
sized by it (issue 23)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from blocking import raised_within
from conftest import SAMPLES

from mlmg.errors import BVHError, ConfigError, GraphFileError
from mlmg.fileio import open_input, read_input
from mlmg.graph.store import load_graph
from mlmg.motion.bvh import load_bvh, parse_bvh
from mlmg.project.config import load_config
from mlmg.project.load import load_project

WALK = SAMPLES / "dataset-1_walk_normal_001.bvh"


@pytest.mark.parametrize(
    ("reader", "kind"),
    [(load_bvh, BVHError), (load_config, ConfigError), (load_graph, GraphFileError)],
    ids=["bvh", "config", "graph"],
)
def test_a_fifo_is_refused_without_blocking(tmp_path, reader, kind):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    error = raised_within(lambda: reader(fifo))
    assert isinstance(error, kind), repr(error)
    assert str(error).startswith(f"{fifo}: a FIFO (named pipe), not a regular file ("), str(error)


@pytest.mark.parametrize("device", ["/dev/zero", "/dev/urandom"])
def test_a_link_to_a_device_is_refused_before_it_is_read(tmp_path, device):
    link = tmp_path / "g.mlmg"
    link.symlink_to(device)
    with pytest.raises(GraphFileError, match="a character device, not a regular file"):
        load_graph(link)
    with pytest.raises(ConfigError, match="a character device, not a regular file"):
        load_config(device)


def test_a_file_swapped_for_a_fifo_after_its_check_is_refused_on_the_open_descriptor(tmp_path, monkeypatch):
    """The kind is checked on the path, then again on what was opened (without blocking): a FIFO put
    in the file's place between the two is refused, not waited on."""
    regular, fifo = tmp_path / "file", tmp_path / "pipe"
    regular.write_bytes(b"x")
    os.mkfifo(fifo)
    real_stat = os.stat
    monkeypatch.setattr(os, "stat", lambda p, *a, **k: real_stat(regular) if str(p) == str(fifo) else real_stat(p))
    error = raised_within(lambda: open_input(fifo, error=ConfigError, what="a config"))
    assert isinstance(error, ConfigError) and "a FIFO (named pipe), not a regular file" in str(error), repr(error)


def test_a_regular_file_is_read_whole_up_to_its_limit(tmp_path):
    path = tmp_path / "f"
    path.write_bytes(b"x" * 100)
    assert read_input(path, limit=100, error=ConfigError, what="a config") == b"x" * 100
    with pytest.raises(ConfigError, match="the file is over the limit of 99 bytes"):
        read_input(path, limit=99, error=ConfigError, what="a config")


# --- rates: bounded where they are read, before anything is sized by them ------------------------

def _with_frame_time(text: str) -> bytes:
    data = WALK.read_bytes()
    start = data.index(b"Frame Time:")
    return data[:start] + f"Frame Time: {text}".encode() + data[data.index(b"\n", start) :]


@pytest.mark.parametrize("frame_time", ["0.0001", "1"])
def test_frame_times_at_the_bounds_are_read(frame_time):
    assert parse_bvh(_with_frame_time(frame_time), "t.bvh").fps == pytest.approx(1 / float(frame_time))


@pytest.mark.parametrize("frame_time", ["0.00009", "1.01", "100", "1e6", "5e-324"])
def test_frame_times_past_the_bounds_are_refused_on_their_line(frame_time):
    with pytest.raises(BVHError, match=rf"^t\.bvh:134: 'Frame Time:' is '{frame_time}', not 0\.0001 to 1 s"):
        parse_bvh(_with_frame_time(frame_time), "t.bvh")


def _project(tmp_path: Path, fps: float) -> Path:
    path = tmp_path / "p.toml"
    path.write_text(f'clip_dir = "{SAMPLES}"\n[build]\nfps = {fps}\n[[layers]]\nname = "Full-Body"\n'
                    'root = "joint_Root"\n[[clips]]\nfile = "dataset-1_walk_normal_001.bvh"\n')
    return path


def test_a_project_rate_up_to_eight_times_a_clips_is_resampled(tmp_path):
    project = load_project(_project(tmp_path, 240))
    assert project.clips[0].fps == 240 and project.clips[0].n_frames == 8 * 195


def test_a_project_rate_past_eight_times_a_clips_is_refused_before_resampling(tmp_path):
    with pytest.raises(ConfigError, match=r"plays at 241 fps, 8\.03 times the 30 fps of clip 'dataset-1_walk_n"):
        load_project(_project(tmp_path, 241))
