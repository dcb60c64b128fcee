"""Every reader, given a file that is not a regular file (a FIFO, a device, a socket, a directory, a
link loop, a dangling link, a link to any of these), gives its one clean error at once: never a
block on the open, a read without end, or a traceback (issue 23)."""

from __future__ import annotations

import os
import socket
import tempfile
from pathlib import Path

import pytest
from blocking import raised_within
from fuzzing import budget
from hypothesis import given
from hypothesis import strategies as st

from mlmg.apps.cli import read_script
from mlmg.errors import MlmgError
from mlmg.graph.store import load_graph
from mlmg.motion.bvh import load_bvh
from mlmg.project.config import load_config

pytestmark = pytest.mark.fuzz

READERS = {"bvh": load_bvh, "config": load_config, "graph": load_graph, "script": lambda p: read_script(Path(p))}
KINDS = ["fifo", "/dev/zero", "/dev/urandom", "/dev/null", "socket", "directory", "loop", "dangling"]


def make(kind: str, path: Path) -> None:
    """A file of ``kind`` at ``path``."""
    if kind == "fifo":
        os.mkfifo(path)
    elif kind.startswith("/dev/"):
        path.symlink_to(kind)
    elif kind == "socket":
        with socket.socket(socket.AF_UNIX) as sock:
            sock.bind(str(path))
    elif kind == "directory":
        path.mkdir()
    elif kind == "loop":
        path.symlink_to(path.with_name("other"))
        path.with_name("other").symlink_to(path)
    else:
        path.symlink_to(path.with_name("nowhere"))


@budget(16)
@given(st.sampled_from(sorted(READERS)), st.sampled_from(KINDS), st.integers(0, 2))
def test_a_special_file_is_one_clean_error(reader, kind, links):
    """Behind up to two links, with a name of the reader's own suffix."""
    with tempfile.TemporaryDirectory() as tmp:
        target = Path(tmp) / f"target.{reader}"
        make(kind, target)
        path = target
        for n in range(links):
            path = Path(tmp) / f"link{n}.{reader}"
            path.symlink_to(target if n == 0 else Path(tmp) / f"link{n - 1}.{reader}")
        error = raised_within(lambda: READERS[reader](path))
        assert isinstance(error, MlmgError), repr(error)
        assert str(error).startswith(f"{path}: "), str(error)
        assert "\n" not in str(error) and len(str(error)) < 200, str(error)
