"""The .mlmg file: one zip holding JSON metadata and .npy arrays, safe to open from a stranger.

No pickle anywhere (arrays load with ``allow_pickle=False``), a schema version so a newer file
is refused with a clear message, SHA-256 checksums of every entry, and an atomic write.

Schema 2 adds each clip's source path and BVH channel table; schema 1 files still load (their
clips have neither, so they are written as BVH from their rotations).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import zipfile
from pathlib import Path

import numpy as np

from mlmg._version import __version__
from mlmg.errors import GraphFileError
from mlmg.fileio import atomic_write_bytes
from mlmg.graph.multilayer import MultiLayerGraph

FORMAT = "mlmg-graph"
SCHEMA = 2
MANIFEST = "manifest.json"
META = "meta.json"


def _npy_bytes(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(array), allow_pickle=False)
    return buf.getvalue()


def save_graph(graph: MultiLayerGraph, path: str | os.PathLike[str]) -> int:
    """Write the graph to ``path`` atomically; returns the file size in bytes."""
    meta, arrays = graph.to_parts()
    entries: dict[str, bytes] = {META: json.dumps(meta, indent=1).encode("utf-8")}
    for name, array in arrays.items():
        if array.dtype == object:
            raise TypeError(f"array {name} has dtype object, which the file format does not allow")
        entries[f"arrays/{name}.npy"] = _npy_bytes(array)
    manifest = {
        "format": FORMAT,
        "schema": SCHEMA,
        "mlmg_version": __version__,
        "sha256": {name: hashlib.sha256(data).hexdigest() for name, data in entries.items()},
    }
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
        zf.writestr(MANIFEST, json.dumps(manifest, indent=1))
        for name, data in entries.items():
            zf.writestr(name, data)
    data = buf.getvalue()
    atomic_write_bytes(path, data)
    return len(data)


def load_graph(path: str | os.PathLike[str]) -> MultiLayerGraph:
    """Open a .mlmg file, checking format, schema version and every checksum."""
    path = Path(path)
    try:
        zf = zipfile.ZipFile(path)
    except FileNotFoundError:
        raise GraphFileError("no such graph file", path) from None
    except (zipfile.BadZipFile, OSError):
        raise GraphFileError(
            "not a .mlmg graph file (not a zip archive, or truncated); rebuild it with `mlmg build`", path
        ) from None
    with zf:
        names = set(zf.namelist())
        if MANIFEST not in names:
            raise GraphFileError("not a .mlmg graph file (no manifest): written by another program?", path)
        try:
            manifest = json.loads(zf.read(MANIFEST))
        except (zipfile.BadZipFile, ValueError, OSError, EOFError) as exc:
            raise GraphFileError(f"the manifest is damaged ({exc})", path) from None
        if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
            raise GraphFileError("not a .mlmg graph file (foreign manifest)", path)
        schema = manifest.get("schema")
        if not isinstance(schema, int) or schema > SCHEMA:
            raise GraphFileError(
                f"written by a newer mlmg ({manifest.get('mlmg_version', '?')}, schema {schema}); this is "
                f"mlmg {__version__} reading schema {SCHEMA}: upgrade mlmg or rebuild the graph",
                path,
            )
        sums = manifest.get("sha256", {})
        missing = sorted(set(sums) - names)
        if missing or META not in sums:
            raise GraphFileError(f"the file is incomplete: {', '.join(missing[:3]) or META} missing", path)
        contents: dict[str, bytes] = {}
        for name, digest in sums.items():
            try:
                data = zf.read(name)
            except (zipfile.BadZipFile, OSError, EOFError, ValueError) as exc:
                raise GraphFileError(f"entry {name} is damaged ({exc})", path) from None
            if hashlib.sha256(data).hexdigest() != digest:
                raise GraphFileError(f"checksum mismatch in {name}: the file is corrupted", path)
            contents[name] = data
    try:
        meta = json.loads(contents.pop(META))
        arrays = {
            name.removeprefix("arrays/").removesuffix(".npy"): np.load(io.BytesIO(data), allow_pickle=False)
            for name, data in contents.items()
        }
        return MultiLayerGraph.from_parts(meta, arrays)
    except (KeyError, ValueError, TypeError, IndexError) as exc:
        raise GraphFileError(f"the file's contents do not fit schema {SCHEMA} ({exc!r})", path) from None
