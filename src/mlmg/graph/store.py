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
import math
import mmap
import os
import struct
import zipfile
import zlib
from pathlib import Path

import numpy as np

from mlmg._version import __version__
from mlmg.errors import GraphFileError, MlmgError
from mlmg.fileio import atomic_writer
from mlmg.graph.multilayer import MultiLayerGraph
from mlmg.graph.validate import PartsError

FORMAT = "mlmg-graph"
SCHEMA = 3
MANIFEST = "manifest.json"
META = "meta.json"
ALIGN = 64
_PAD_ID = 0xD935  # the extra-field id zipalign uses for padding
_DATE = (1980, 1, 1, 0, 0, 0)
MAX_JSON_BYTES = 64 << 20  # meta.json of a 10,000-clip library is a few MB
MAX_INFLATED_BYTES = 1 << 30  # compressed (schema 1 and 2) arrays are read into memory, all of them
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


def _data_offset(fh, info: zipfile.ZipInfo, path: Path) -> int:
    """Where an entry's data starts in the file (past its local header, whose extra field may
    differ from the central directory's)."""
    fh.seek(info.header_offset)
    raw = fh.read(_LOCAL_HEADER.size)
    if len(raw) != _LOCAL_HEADER.size or raw[:4] != b"PK\x03\x04":
        raise GraphFileError(f"entry {info.filename} has no local header where the directory says", path)
    header = _LOCAL_HEADER.unpack(raw)
    return info.header_offset + _LOCAL_HEADER.size + header[9] + header[10]


def _read_npy_header(fh, name: str, size: int, path: Path) -> tuple[tuple[int, ...], bool, np.dtype]:
    """An entry's .npy header, read from ``fh`` and checked against the entry's ``size`` before
    anything is allocated: plain numbers only (no objects, records or foreign byte order), and
    exactly the bytes its shape needs (a header claiming 10**12 elements is refused here)."""
    start = fh.tell()
    version = np.lib.format.read_magic(fh)
    if version == (1, 0):
        shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
    elif version == (2, 0):
        shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
    else:
        raise GraphFileError(f"entry {name} is a .npy file of version {version}, which mlmg does not write", path)
    if dtype.kind not in "biuf" or dtype.fields is not None or dtype.subdtype is not None or dtype.byteorder == ">":
        raise GraphFileError(f"entry {name} holds {dtype.str} values, not plain little-endian numbers", path)
    if any(n < 0 for n in shape):
        raise GraphFileError(f"entry {name} has the shape {shape}", path)
    need = fh.tell() - start + math.prod(shape) * dtype.itemsize
    if need != size:
        raise GraphFileError(
            f"entry {name} claims shape {shape} of {dtype} ({need:,} bytes with its header) in {size:,} bytes", path
        )
    return shape, fortran, dtype


def _mapped_array(view: mmap.mmap, fh, offset: int, name: str, size: int, path: Path) -> np.ndarray:
    """The .npy array stored at ``offset``: a read-only view of the map, parsed from its header
    (no pickle can be involved: only plain dtypes are accepted)."""
    if offset + size > len(view):
        raise GraphFileError(f"entry {name} runs past the end of the file", path)
    fh.seek(offset)
    shape, fortran, dtype = _read_npy_header(fh, name, size, path)
    count = math.prod(shape)
    flat = np.frombuffer(view, dtype=dtype, count=count, offset=fh.tell()) if count else np.zeros(0, dtype)
    return flat.reshape(shape, order="F" if fortran else "C")


def _inflated_array(zf: zipfile.ZipFile, name: str, path: Path) -> np.ndarray:
    """A compressed .npy entry (schema 1 and 2 files), its header checked before its data is read."""
    size = zf.getinfo(name).file_size
    with zf.open(name) as entry:
        shape, fortran, dtype = _read_npy_header(entry, name, size, path)
        data = entry.read(math.prod(shape) * dtype.itemsize)
    return np.frombuffer(data, dtype=dtype).reshape(shape, order="F" if fortran else "C")


def _verify(zf: zipfile.ZipFile, name: str, digest: str, path: Path) -> None:
    """Stream an entry through SHA-256 (without holding it, nor mapping it)."""
    h = hashlib.sha256()
    try:
        with zf.open(name) as entry:
            while chunk := entry.read(1 << 24):
                h.update(chunk)
    except (zipfile.BadZipFile, OSError, EOFError, ValueError, zlib.error) as exc:
        raise GraphFileError(f"entry {name} is damaged ({exc})", path) from None
    if h.hexdigest() != digest:
        raise GraphFileError(f"checksum mismatch in {name}: the file is corrupted", path)


def _verify_all(zf: zipfile.ZipFile, sums: dict[str, str], path: Path) -> None:
    """Every entry's SHA-256: a stored one hashed where the file maps it (no read through the
    zip module, whose copies and CRC took half the time of a large graph's load), a
    compressed one streamed."""
    stored = {n for n in sums if zf.getinfo(n).compress_type == zipfile.ZIP_STORED}
    for name in sums.keys() - stored:
        _verify(zf, name, sums[name], path)
    if not stored:
        return
    with open(path, "rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as view:
        data = memoryview(view)
        try:
            for name in sorted(stored):
                info = zf.getinfo(name)
                start = _data_offset(fh, info, path)
                if start + info.file_size > len(view):
                    raise GraphFileError(f"entry {name} runs past the end of the file", path)
                if hashlib.sha256(data[start : start + info.file_size]).hexdigest() != sums[name]:
                    raise GraphFileError(f"checksum mismatch in {name}: the file is corrupted", path)
        finally:
            data.release()


def _check_entries(zf: zipfile.ZipFile, path: Path) -> None:
    """Refuse, from the zip directory alone, an entry that would cost more than the file is
    worth: a method mlmg does not write, a stored entry larger than the file, a JSON entry over
    MAX_JSON_BYTES, or compressed entries inflating past MAX_INFLATED_BYTES in all."""
    file_size = path.stat().st_size
    inflated = 0
    for info in zf.infolist():
        name, size = info.filename, info.file_size
        if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED) or info.flag_bits & 1:
            how = "encryption" if info.flag_bits & 1 else f"compression method {info.compress_type}"
            raise GraphFileError(f"entry {name} uses {how}, which mlmg does not write", path)
        if info.compress_type == zipfile.ZIP_STORED and (size != info.compress_size or size > file_size):
            raise GraphFileError(f"entry {name} claims {size:,} bytes stored in a file of {file_size:,}", path)
        if name in (MANIFEST, META) and size > MAX_JSON_BYTES:
            raise GraphFileError(f"entry {name} claims {size:,} bytes, above the {MAX_JSON_BYTES:,} allowed", path)
        if info.compress_type == zipfile.ZIP_DEFLATED:
            inflated += size
            if inflated > MAX_INFLATED_BYTES:
                raise GraphFileError(
                    f"entry {name} brings the compressed entries to {inflated:,} bytes unpacked, above the "
                    f"{MAX_INFLATED_BYTES:,} allowed",
                    path,
                )


def _manifest(zf: zipfile.ZipFile, names: set[str], path: Path) -> dict:
    """The manifest, its format, schema and checksum table checked for type."""
    if MANIFEST not in names:
        raise GraphFileError("not a .mlmg graph file (no manifest): written by another program?", path)
    manifest = json.loads(zf.read(MANIFEST))
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise GraphFileError("not a .mlmg graph file (foreign manifest)", path)
    schema = manifest.get("schema")
    if not isinstance(schema, int) or isinstance(schema, bool) or schema < 1:
        raise GraphFileError(f"the manifest's schema is {_clip(repr(schema))}, not a schema number", path)
    if schema > SCHEMA:
        version = manifest.get("mlmg_version", "?")
        raise GraphFileError(
            f"written by a newer mlmg ({_clip(version)}, schema {_clip(schema)}); this is "
            f"mlmg {__version__} reading schema {SCHEMA}: upgrade mlmg or rebuild the graph",
            path,
        )
    sums = manifest.get("sha256", {})
    if not isinstance(sums, dict) or not all(
        isinstance(k, str) and (k == META or (k.startswith("arrays/") and k.endswith(".npy")))
        and isinstance(v, str) and len(v) == 64
        for k, v in sums.items()
    ):
        raise GraphFileError("the manifest's checksum table is not one SHA-256 per meta.json or arrays/*.npy", path)
    missing = sorted(set(sums) - names)
    if missing or META not in sums:
        raise GraphFileError(f"the file is incomplete: {', '.join(missing[:3]) or META} missing", path)
    return manifest


def _clip(value: object, limit: int = 40) -> str:
    text = str(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


# what a damaged or hostile file can make the zip, zlib, json and numpy readers raise
DAMAGE = (
    zipfile.BadZipFile, zlib.error, NotImplementedError, RecursionError, MemoryError, OverflowError,
    ValueError, KeyError, TypeError, IndexError, OSError, EOFError, struct.error,
)


def load_graph(path: str | os.PathLike[str], *, verify: bool = True) -> MultiLayerGraph:
    """Open a .mlmg file, checking format, schema version, entry sizes, (``verify``) every
    checksum and then every part (mlmg.graph.validate): anything wrong is a GraphFileError.

    Uncompressed arrays are memory-mapped; compressed ones (schema 1 files) are read."""
    path = Path(path)
    try:
        zf = zipfile.ZipFile(path)
    except FileNotFoundError:
        raise GraphFileError("no such graph file", path) from None
    except IsADirectoryError:
        raise GraphFileError("a directory, not a graph file", path) from None
    except DAMAGE:
        raise GraphFileError(
            "not a .mlmg graph file (not a zip archive, or truncated); rebuild it with `mlmg build`", path
        ) from None
    try:
        with zf:
            _check_entries(zf, path)
            manifest = _manifest(zf, set(zf.namelist()), path)
            sums = manifest["sha256"]
            if verify:
                _verify_all(zf, sums, path)
            meta = json.loads(zf.read(META))
            arrays = _read_arrays(zf, [n for n in sums if n != META], path)
            return MultiLayerGraph.from_parts(meta, arrays)
    except GraphFileError:
        raise
    except PartsError as exc:
        raise GraphFileError(str(exc), path) from None
    except (MlmgError, *DAMAGE) as exc:
        damage = f"{type(exc).__name__}: {_clip(exc, 200)}"
        raise GraphFileError(f"the file's contents are damaged ({damage})", path) from None


def _read_arrays(zf: zipfile.ZipFile, names: list[str], path: Path) -> dict[str, np.ndarray]:
    arrays: dict[str, np.ndarray] = {}
    stored = [n for n in names if zf.getinfo(n).compress_type == zipfile.ZIP_STORED]
    if stored:
        with open(path, "rb") as fh:
            view = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
            for name in stored:
                info = zf.getinfo(name)
                arrays[name] = _mapped_array(view, fh, _data_offset(fh, info, path), name, info.file_size, path)
    for name in names:
        if name not in arrays:
            arrays[name] = _inflated_array(zf, name, path)
    return {n.removeprefix("arrays/").removesuffix(".npy"): a for n, a in arrays.items()}
