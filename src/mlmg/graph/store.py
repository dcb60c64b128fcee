"""The .mlmg file: one zip holding JSON metadata and .npy arrays, safe to open from a stranger.

No pickle anywhere (arrays load with ``allow_pickle=False`` or straight from their header), a
schema version so a newer file is refused with a clear message, SHA-256 checksums of every
entry, and an atomic write.

Schema 2 added each clip's source path and BVH channel table. Schema 3 stores the arrays
uncompressed, each entry padded (an extra field in its local header) so the array's data starts
on a 64-byte boundary: a loaded graph's arrays are read-only views of one memory map of the file,
so opening a large graph reads no more than the checksums need and holds only the pages the run
time touches. The bytes are a function of the graph only (fixed entry dates and order, no
timings), so the same build gives the same file. Schema 1 and 2 files still load (their
compressed arrays are read; schema 1 clips have no source or channel table).
"""

from __future__ import annotations

import hashlib
import io
import json
import mmap
import os
import struct
import zipfile
from pathlib import Path

import numpy as np

from mlmg._version import __version__
from mlmg.errors import GraphFileError
from mlmg.fileio import atomic_writer
from mlmg.graph.multilayer import MultiLayerGraph

FORMAT = "mlmg-graph"
SCHEMA = 3
MANIFEST = "manifest.json"
META = "meta.json"
ALIGN = 64
_PAD_ID = 0xD935  # the extra-field id zipalign uses for padding
_DATE = (1980, 1, 1, 0, 0, 0)
_LOCAL_HEADER = struct.Struct("<4s5H3L2H")  # zip local file header, 30 bytes


def _entry(name: str, compress: int) -> zipfile.ZipInfo:
    info = zipfile.ZipInfo(name, date_time=_DATE)
    info.compress_type = compress
    info.create_system = 3
    info.external_attr = 0o644 << 16
    return info


def _npy_header(shape: tuple[int, ...], dtype: np.dtype) -> bytes:
    """The .npy header numpy would write for a C-ordered array (version 1.0 when it fits)."""
    fields = {"descr": np.lib.format.dtype_to_descr(dtype), "fortran_order": False, "shape": shape}
    buf = io.BytesIO()
    try:
        np.lib.format.write_array_header_1_0(buf, fields)
    except ValueError:
        buf = io.BytesIO()
        np.lib.format.write_array_header_2_0(buf, fields)
    return buf.getvalue()


def _write_aligned(zf: zipfile.ZipFile, name: str, array: np.ndarray | list[np.ndarray]) -> str:
    """An uncompressed .npy entry whose data starts on an ALIGN boundary (npy headers are
    multiples of 64 bytes, so the array data is aligned too), streamed from the array in
    chunks, never held as bytes; a list of arrays is written as their rows one after another,
    never concatenated (the clips' frames of a large library are gigabytes). Returns the
    entry's SHA-256."""
    parts = [np.asarray(a) for a in array] if isinstance(array, list) else [array]
    dtype = np.result_type(*parts)
    if dtype.hasobject:
        raise TypeError(f"array {name} has dtype object, which the file format does not allow")
    shape = (sum(p.shape[0] for p in parts), *parts[0].shape[1:]) if isinstance(array, list) else array.shape
    header = _npy_header(shape, dtype)
    info = _entry(name, zipfile.ZIP_STORED)
    info.file_size = len(header) + int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    zip64 = info.file_size > zipfile.ZIP64_LIMIT
    start = zf.fp.tell() + _LOCAL_HEADER.size + len(name.encode("utf-8")) + 4 + (20 if zip64 else 0)
    pad = -start % ALIGN
    info.extra = struct.pack("<HH", _PAD_ID, pad) + bytes(pad)
    sha = hashlib.sha256(header)
    with zf.open(info, "w", force_zip64=zip64) as entry:
        entry.write(header)
        for part in parts:
            data = memoryview(np.ascontiguousarray(part, dtype=dtype).reshape(-1).view(np.uint8))
            for lo in range(0, len(data), 1 << 24):
                chunk = data[lo : lo + (1 << 24)]
                sha.update(chunk)
                entry.write(chunk)
    return sha.hexdigest()


def save_graph(graph: MultiLayerGraph, path: str | os.PathLike[str]) -> int:
    """Write the graph to ``path`` atomically; returns the file size in bytes."""
    meta, arrays = graph.to_parts()
    sums: dict[str, str] = {}
    with atomic_writer(path) as fh:
        with zipfile.ZipFile(fh, "w") as zf:
            meta_bytes = json.dumps(meta, indent=1).encode("utf-8")
            sums[META] = hashlib.sha256(meta_bytes).hexdigest()
            zf.writestr(_entry(META, zipfile.ZIP_DEFLATED), meta_bytes)
            for key, array in arrays.items():
                name = f"arrays/{key}.npy"
                sums[name] = _write_aligned(zf, name, array)
            manifest = {"format": FORMAT, "schema": SCHEMA, "mlmg_version": __version__, "sha256": sums}
            zf.writestr(_entry(MANIFEST, zipfile.ZIP_DEFLATED), json.dumps(manifest, indent=1))
        size = fh.tell()
    return size


def _data_offset(fh, info: zipfile.ZipInfo) -> int:
    """Where an entry's data starts in the file (past its local header, whose extra field may
    differ from the central directory's)."""
    fh.seek(info.header_offset)
    header = _LOCAL_HEADER.unpack(fh.read(_LOCAL_HEADER.size))
    return info.header_offset + _LOCAL_HEADER.size + header[9] + header[10]


def _mapped_array(view: mmap.mmap, fh, offset: int) -> np.ndarray:
    """The .npy array stored at ``offset``: a read-only view of the map, parsed from its header
    (no pickle can be involved: only plain dtypes are accepted)."""
    fh.seek(offset)
    version = np.lib.format.read_magic(fh)
    if version == (1, 0):
        shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
    else:
        shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
    if dtype.hasobject:
        raise ValueError("an array of Python objects")
    count = int(np.prod(shape, dtype=np.int64))
    if count == 0:
        return np.zeros(shape, dtype=dtype)
    flat = np.frombuffer(view, dtype=dtype, count=count, offset=fh.tell())
    return flat.reshape(shape, order="F" if fortran else "C")


def _verify(zf: zipfile.ZipFile, name: str, digest: str, path: Path) -> None:
    """Stream an entry through SHA-256 (without holding it, nor mapping it)."""
    h = hashlib.sha256()
    try:
        with zf.open(name) as entry:
            while chunk := entry.read(1 << 24):
                h.update(chunk)
    except (zipfile.BadZipFile, OSError, EOFError, ValueError) as exc:
        raise GraphFileError(f"entry {name} is damaged ({exc})", path) from None
    if h.hexdigest() != digest:
        raise GraphFileError(f"checksum mismatch in {name}: the file is corrupted", path)


def load_graph(path: str | os.PathLike[str], *, verify: bool = True) -> MultiLayerGraph:
    """Open a .mlmg file, checking format, schema version and (``verify``) every checksum.

    Uncompressed arrays are memory-mapped; compressed ones (schema 1 files) are read."""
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
        if verify:
            for name, digest in sums.items():
                _verify(zf, name, digest, path)
        try:
            meta = json.loads(zf.read(META))
            arrays = _read_arrays(zf, [n for n in sums if n != META], path)
            return MultiLayerGraph.from_parts(meta, arrays)
        except (KeyError, ValueError, TypeError, IndexError, OSError, EOFError, zipfile.BadZipFile) as exc:
            raise GraphFileError(f"the file's contents do not fit schema {schema} ({exc!r})", path) from None


def _read_arrays(zf: zipfile.ZipFile, names: list[str], path: Path) -> dict[str, np.ndarray]:
    arrays: dict[str, np.ndarray] = {}
    stored = [n for n in names if zf.getinfo(n).compress_type == zipfile.ZIP_STORED]
    if stored:
        with open(path, "rb") as fh:
            view = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
            for name in stored:
                arrays[name] = _mapped_array(view, fh, _data_offset(fh, zf.getinfo(name)))
    for name in names:
        if name not in arrays:
            arrays[name] = np.load(io.BytesIO(zf.read(name)), allow_pickle=False)
    return {n.removeprefix("arrays/").removesuffix(".npy"): a for n, a in arrays.items()}
