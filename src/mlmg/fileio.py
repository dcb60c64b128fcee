"""Atomic file writes: a user's file is either the old one or the whole new one, never half."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO


@contextmanager
def atomic_writer(path: str | os.PathLike[str], *, sync: bool = True) -> Iterator[BinaryIO]:
    """A binary file (readable and seekable too) that replaces ``path`` only when the block ends
    without an error, for files written in steps.

    ``sync=False`` skips the fsync: still whole or absent if the process dies, not if the
    machine does (for caches, where a lost file is only recomputed)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent or ".")
    try:
        os.fchmod(fd, _default_mode())  # mkstemp makes 0600; a written file should look like any other
        with os.fdopen(fd, "w+b") as fh:
            yield fh
            if sync:
                fh.flush()
                os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes, *, sync: bool = True) -> None:
    """Write a file so that it is either the old one or the whole new one, never half."""
    with atomic_writer(path, sync=sync) as fh:
        fh.write(data)


def _default_mode() -> int:
    """0666 less the process umask: the mode ``open()`` would have given a new file."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask
