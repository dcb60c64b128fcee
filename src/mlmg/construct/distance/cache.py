"""The tile cache: finished tiles as .npz files (plain arrays, no pickle) named by a hash of
everything that went into them, so a stopped build resumes and an edited clip recomputes only
the tiles that cover it.

A file is written whole or not at all (atomic rename); one that does not read back (a disk
error, a foreign file) is treated as missing and computed again.
"""

from __future__ import annotations

import io
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from mlmg.construct.distance.tile import TileOut
from mlmg.errors import BuildError
from mlmg.fileio import atomic_write_bytes


class TileCache:
    """Tiles under ``folder``/``key[:2]``/``key``.npz."""

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        try:  # a folder made and a file written in it, before any work: /proc/self is a folder too
            self.folder.mkdir(parents=True, exist_ok=True)
            os.rmdir(tempfile.mkdtemp(dir=self.folder))
        except OSError as exc:
            raise BuildError(f"cannot use the tile cache folder {self.folder}: {exc.strerror or exc}") from None
        self.hits = self.writes = 0

    def _path(self, key: str) -> Path:
        return self.folder / key[:2] / f"{key}.npz"

    def get(self, key: str) -> TileOut | None:
        path = self._path(key)
        try:
            with np.load(path, allow_pickle=False) as npz:
                out = TileOut.from_arrays({name: npz[name] for name in npz.files})
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
            return None
        self.hits += 1
        return out

    def put(self, key: str, out: TileOut) -> None:
        path = self._path(key)
        path.parent.mkdir(exist_ok=True)
        buf = io.BytesIO()
        np.savez(buf, **out.arrays())
        atomic_write_bytes(path, buf.getvalue(), sync=False)
        self.writes += 1
