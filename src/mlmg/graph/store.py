"""The .mlmg file: one zip holding JSON metadata and .npy arrays, safe to open from a stranger.

No pickle anywhere (arrays load with ``allow_pickle=False`` or straight from their header), a
schema version so a newer file is refused with a clear message, SHA-256 checksums of every
entry, and an atomic write.

Schema 2 added each clip's source path and BVH channel table. Schema 3 stores the arrays
uncompressed, each entry padded (an extra field in its local header) so the array's data starts
on a 64-byte boundary: a loaded graph's arrays are read-only views of one memory map of the file,
so opening a large graph reads no more than the checksums need and holds only the pages the run
time touches. The bytes are a function of the graph only (fixed entry dates and order, no
timings), so the same build gives the same file. `mlmg build` adds its profile (each phase's
seconds and peak memory) to the manifest, outside the checksummed entries: two builds of one graph
differ there only, and :func:`content_digest` is the same for both. Schema 4 adds each child
layer's plausibility table (``graph/plausibility.py``). Schema 1 to 3 files still load (their
compressed arrays are read; schema 1 clips have no source or channel table; before schema 4 no
pair is flagged).
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import math
import mmap
import os
import struct
import tokenize
import zipfile
import zlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, BinaryIO, NamedTuple

import numpy as np

from mlmg._version import __version__
from mlmg.errors import GraphFileError, MlmgError
from mlmg.fileio import atomic_writer, open_input
from mlmg.graph.multilayer import MultiLayerGraph
from mlmg.graph.validate import PartsError, array_limits, check_meta
from mlmg.names import shortened

FORMAT = "mlmg-graph"
SCHEMA = 4
MANIFEST = "manifest.json"
META = "meta.json"
ALIGN = 64
_PAD_ID = 0xD935  # the extra-field id zipalign uses for padding
_DATE = (1980, 1, 1, 0, 0, 0)
MAX_JSON_BYTES = 64 << 20  # meta.json of a 10,000-clip library is a few MB
# JSON's lists and objects, and its values, counted before it is parsed: Python holds an empty list
# in 64 bytes, so 60 KB of zip inflating to 21 M of them took 1.7 GB. A 10,000-clip library's
# meta.json holds about 300,000 lists and 1.5 M values.
MAX_JSON_CONTAINERS = 2_000_000
MAX_JSON_VALUES = 6_000_000
MAX_INFLATED_BYTES = 256 << 20  # compressed (schema 1 and 2) arrays are read into memory, all of them
_LOCAL_HEADER = struct.Struct("<4s5H3L2H")  # zip local file header, 30 bytes
_HASH_CHUNK = 8 << 20  # bytes read at a time to check a stored entry's checksum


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


def save_graph(
    graph: MultiLayerGraph, path: str | os.PathLike[str], profile: Callable[[], dict] | None = None
) -> int:
    """Write the graph to ``path`` atomically; returns the file size in bytes. ``profile`` (the
    build's, as JSON) is called once the arrays are written, so it can time the save too, and
    kept in the manifest as ``build_profile``."""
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
            if profile is not None:
                manifest["build_profile"] = profile()
            zf.writestr(_entry(MANIFEST, zipfile.ZIP_DEFLATED), json.dumps(manifest, indent=1))
        size = fh.tell()
    return size


def _data_offset(fh: BinaryIO, info: zipfile.ZipInfo, path: Path) -> int:
    """Where an entry's data starts in the file (past its local header, whose extra field may
    differ from the central directory's)."""
    fh.seek(info.header_offset)
    raw = fh.read(_LOCAL_HEADER.size)
    if len(raw) != _LOCAL_HEADER.size or raw[:4] != b"PK\x03\x04":
        raise GraphFileError(f"entry {info.filename} has no local header where the directory says", path)
    header = _LOCAL_HEADER.unpack(raw)
    return info.header_offset + _LOCAL_HEADER.size + header[9] + header[10]


class _Header(NamedTuple):
    """An array entry's .npy header, read before any of its data: shape, order, dtype, where the
    data starts in the entry and (a stored entry) in the file."""

    shape: tuple[int, ...]
    fortran: bool
    dtype: np.dtype
    data_start: int
    file_offset: int | None


def _read_npy_header(fh: IO[bytes], name: str, size: int, path: Path) -> tuple[tuple[int, ...], bool, np.dtype]:
    """An entry's .npy header, read from ``fh`` and checked against the entry's ``size`` before
    anything is allocated: plain numbers only (no objects, records or foreign byte order), and
    exactly the bytes its shape needs (a header claiming 10**12 elements is refused here)."""
    start = fh.tell()
    version = np.lib.format.read_magic(fh)
    if version not in ((1, 0), (2, 0)):
        raise GraphFileError(f"entry {name} is a .npy file of version {version}, which mlmg does not write", path)
    read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
    try:
        shape, fortran, dtype = read(fh)
    except (ValueError, SyntaxError, tokenize.TokenError):  # numpy parses the header dict as Python
        raise GraphFileError(f"entry {name} has a damaged .npy header", path) from None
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


def _header(zf: zipfile.ZipFile, fh: BinaryIO, file_size: int, name: str, path: Path) -> _Header:
    """An entry's .npy header: read where the file (of ``file_size`` bytes) stores it, or from the
    first bytes inflated."""
    info = zf.getinfo(name)
    if info.compress_type == zipfile.ZIP_STORED:
        offset = _data_offset(fh, info, path)
        if offset + info.file_size > file_size:
            raise GraphFileError(f"entry {name} runs past the end of the file", path)
        fh.seek(offset)
        shape, fortran, dtype = _read_npy_header(fh, name, info.file_size, path)
        return _Header(shape, fortran, dtype, fh.tell() - offset, fh.tell())
    with _entry_reader(zf, name, path) as entry:
        shape, fortran, dtype = _read_npy_header(entry, name, info.file_size, path)
        return _Header(shape, fortran, dtype, entry.tell(), None)


def _mapped_array(view: mmap.mmap, header: _Header) -> np.ndarray:
    """A stored entry's array: a read-only view of the file's map (no pickle can be involved:
    only plain dtypes are accepted)."""
    count = math.prod(header.shape)
    if not count:
        return np.zeros(header.shape, header.dtype)
    flat = np.frombuffer(view, dtype=header.dtype, count=count, offset=header.file_offset)
    return flat.reshape(header.shape, order="F" if header.fortran else "C")


def _inflated_array(zf: zipfile.ZipFile, name: str, header: _Header, path: Path) -> np.ndarray:
    """A compressed .npy entry (schema 1 and 2 files), inflated in steps straight into an array of
    the size its checked header gives (the zip module stops at the entry's declared size)."""
    out = np.empty(math.prod(header.shape), dtype=header.dtype)
    with _entry_reader(zf, name, path) as entry:
        entry.read(header.data_start)
        view, filled = memoryview(out).cast("B"), 0
        while filled < len(view):
            got = entry.readinto(view[filled : filled + (1 << 24)])
            if not got:
                raise GraphFileError(f"entry {name} ends before its data does", path)
            filled += got
        view.release()
    return out.reshape(header.shape, order="F" if header.fortran else "C")


@contextlib.contextmanager
def _entry_reader(zf: zipfile.ZipFile, name: str, path: Path) -> Iterator[IO[bytes]]:
    """A compressed entry opened for reading, whatever zlib or the zip module say of damage
    raised as the GraphFileError that names the entry."""
    try:
        with zf.open(name) as entry:
            yield entry
    except (zipfile.BadZipFile, OSError, EOFError, ValueError, zlib.error) as exc:
        raise GraphFileError(f"entry {name} is damaged ({exc})", path) from None


def _verify(zf: zipfile.ZipFile, name: str, digest: str, path: Path) -> None:
    """Stream an entry through SHA-256 (without holding it, nor mapping it)."""
    h = hashlib.sha256()
    with _entry_reader(zf, name, path) as entry:
        while chunk := entry.read(1 << 24):
            h.update(chunk)
    _check_digest(h.hexdigest(), digest, name, path)


def _check_digest(found: str, digest: str, name: str, path: Path) -> None:
    if found != digest:
        raise GraphFileError(f"checksum mismatch in {name}: the file is corrupted", path)


def _verify_all(zf: zipfile.ZipFile, fh: BinaryIO, sums: dict[str, str], headers: dict[str, _Header],
                path: Path) -> None:
    """Every entry's SHA-256: a stored one read straight from the file into one reused buffer
    (not through the zip module, whose copies and CRC took half the time of a large graph's
    load, nor through a map, whose pages would all count in the process's resident memory: a
    1.7 GB graph's), a compressed one streamed. ``headers`` (``_header``) place the stored ones,
    checked to be inside the file already."""
    stored = {n: h.file_offset - h.data_start for n, h in headers.items() if n in sums and h.file_offset is not None}
    for name in sums.keys() - stored:
        _verify(zf, name, sums[name], path)
    buffer = memoryview(bytearray(_HASH_CHUNK))
    for name, begin in sorted(stored.items()):
        h, left = hashlib.sha256(), zf.getinfo(name).file_size
        fh.seek(begin)
        while left > 0:
            got = fh.readinto(buffer[: min(left, _HASH_CHUNK)])
            if not got:
                raise GraphFileError(f"entry {name} ends before its data does", path)
            h.update(buffer[:got])
            left -= got
        _check_digest(h.hexdigest(), sums[name], name, path)


def _check_entries(zf: zipfile.ZipFile, file_size: int, path: Path) -> None:
    """Refuse, from the zip directory alone, an entry that would cost more than the file is
    worth: a method mlmg does not write, a stored entry larger than the file, a JSON entry over
    MAX_JSON_BYTES, or compressed entries inflating past MAX_INFLATED_BYTES in all."""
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
                # the entry's own size when it alone is too large: the sum also counts the others
                what = f"unpacks to {size:,} bytes" if size > MAX_INFLATED_BYTES else (
                    f"brings the compressed entries to {inflated:,} bytes unpacked")
                raise GraphFileError(
                    f"entry {name} {what}, above the {MAX_INFLATED_BYTES:,} allowed (`mlmg build` writes them "
                    "uncompressed: rebuild the graph)",
                    path,
                )


def _json(zf: zipfile.ZipFile, name: str, path: Path, digest: str | None = None) -> object:
    """A JSON entry (its size already bounded by the directory), inflated in steps with its lists,
    objects and values counted as it comes, so one of too many is refused before it is held or
    parsed (an over-count: brackets and commas inside strings count too). With ``digest`` the
    same pass checks its SHA-256 first (the entry is inflated once, not once more to verify it)."""
    parts: list[bytes] = []
    containers, values = 0, 1
    h, over = hashlib.sha256(), ""
    with _entry_reader(zf, name, path) as entry:
        while chunk := entry.read(1 << 20):
            h.update(chunk)
            if over:
                continue  # read on only for the checksum, which is reported first
            containers += chunk.count(b"[") + chunk.count(b"{")
            values += chunk.count(b",")
            if containers > MAX_JSON_CONTAINERS or values > MAX_JSON_VALUES:
                over = (f"{MAX_JSON_CONTAINERS:,} lists and objects" if containers > MAX_JSON_CONTAINERS
                        else f"{MAX_JSON_VALUES:,} values")
                parts.clear()
                if digest is None:
                    break
            else:
                parts.append(chunk)
    if digest is not None:
        _check_digest(h.hexdigest(), digest, name, path)
    if over:
        raise GraphFileError(f"entry {name} holds over {over}, more than mlmg reads", path)
    return json.loads(b"".join(parts))


def _manifest(zf: zipfile.ZipFile, names: set[str], path: Path) -> dict:
    """The manifest, its format, schema and checksum table checked for type."""
    if MANIFEST not in names:
        raise GraphFileError("not a .mlmg graph file (no manifest): written by another program?", path)
    manifest = _json(zf, MANIFEST, path)
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise GraphFileError("not a .mlmg graph file (foreign manifest)", path)
    schema = manifest.get("schema")
    if not isinstance(schema, int) or isinstance(schema, bool) or schema < 1:
        raise GraphFileError(f"the manifest's schema is {shortened(repr(schema))}, not a schema number", path)
    if schema > SCHEMA:
        version = manifest.get("mlmg_version", "?")
        raise GraphFileError(
            f"written by a newer mlmg ({shortened(str(version))}, schema {shortened(str(schema))}); this is "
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


# what a damaged or hostile file can make the zip, zlib, json and numpy readers raise
DAMAGE = (
    zipfile.BadZipFile, zlib.error, NotImplementedError, RecursionError, MemoryError, OverflowError,
    ValueError, KeyError, TypeError, IndexError, OSError, EOFError, struct.error,
)


def load_graph(path: str | os.PathLike[str], *, verify: bool = True) -> MultiLayerGraph:
    """Open a .mlmg file, checking that it is a regular file, then format, schema version, entry
    sizes, meta.json, every array's header against what meta.json needs, (``verify``) every
    checksum and then every part (mlmg.graph.validate): anything wrong is a GraphFileError.

    Uncompressed arrays are memory-mapped; compressed ones (schema 1 and 2 files) are read."""
    path = Path(path)
    try:
        fh = open_input(path, error=GraphFileError, what="a graph")
    except FileNotFoundError:
        raise GraphFileError("no such graph file", path) from None
    except OSError as exc:
        raise GraphFileError(f"cannot read the file: {exc.strerror}", path) from None
    with fh:
        try:
            zf = zipfile.ZipFile(fh)
        except DAMAGE:
            raise GraphFileError(
                "not a .mlmg graph file (not a zip archive, or truncated); rebuild it with `mlmg build`", path
            ) from None
        try:
            with zf:
                return _load(zf, fh, path, verify)
        except GraphFileError:
            raise
        except PartsError as exc:
            raise GraphFileError(str(exc), path) from None
        except (MlmgError, *DAMAGE) as exc:
            damage = f"{type(exc).__name__}: {shortened(str(exc), 200)}"
            raise GraphFileError(f"the file's contents are damaged ({damage})", path) from None


def _load(zf: zipfile.ZipFile, fh: BinaryIO, path: Path, verify: bool) -> MultiLayerGraph:
    file_size = os.fstat(fh.fileno()).st_size
    _check_entries(zf, file_size, path)
    manifest = _manifest(zf, set(zf.namelist()), path)
    sums = manifest["sha256"]
    meta = _json(zf, META, path, sums[META] if verify else None)
    check_meta(meta)  # what the arrays' sizes are checked against, before any of them is read
    headers = {n: _header(zf, fh, file_size, n, path) for n in sums if n != META}
    limits = array_limits(meta, _frames(zf, fh, headers, len(meta["clips"]), path))
    for name, header in headers.items():
        key = _key(name)
        if key in limits and math.prod(header.shape) > limits[key]:
            raise GraphFileError(
                f"entry {name} claims shape {header.shape}: more than the {limits[key]:,} values "
                "a graph of meta.json's clips, joints and frames holds there",
                path,
            )
    if verify:
        _verify_all(zf, fh, {n: d for n, d in sums.items() if n != META}, headers, path)
    # an entry mlmg does not know is checked (above) but not read: it could be any size
    arrays = _read_arrays(zf, fh, {n: h for n, h in headers.items() if _key(n) in limits}, path)
    graph = MultiLayerGraph.from_parts(meta, arrays)
    if "build_profile" in manifest:  # as the file says: mlmg.construct.profile reads it, or skips it
        graph.build_info["profile"] = manifest["build_profile"]
    return graph


def content_digest(path: str | os.PathLike[str]) -> str:
    """A SHA-256 of the graph a file holds (of its entries' checksums, which the manifest lists):
    the same for two builds of one graph, whose files differ in their build profiles."""
    path = Path(path)
    with open_input(path, error=GraphFileError, what="a graph") as fh, zipfile.ZipFile(fh) as zf:
        sums = _manifest(zf, set(zf.namelist()), path)["sha256"]
    return hashlib.sha256(json.dumps(sums, sort_keys=True).encode("utf-8")).hexdigest()


def _key(name: str) -> str:
    return name.removeprefix("arrays/").removesuffix(".npy")


def _frames(zf: zipfile.ZipFile, fh: BinaryIO, headers: dict[str, _Header], n_clips: int, path: Path) -> int:
    """The frames of all clips, from clips/lengths (read first, if it holds one whole number per
    clip), for the sizes of the per-frame arrays; 0 if it does not (validate then says why)."""
    name = "arrays/clips/lengths.npy"
    header = headers.get(name)
    if header is None or header.dtype.kind not in "iu" or header.shape != (n_clips,):
        return 0
    lengths = _read_arrays(zf, fh, {name: header}, path)["clips/lengths"]
    return int(np.clip(lengths, 0, 1 << 40).astype(np.int64).sum())


def _read_arrays(
    zf: zipfile.ZipFile, fh: BinaryIO, headers: dict[str, _Header], path: Path
) -> dict[str, np.ndarray]:
    """Each entry's array, by the key from_parts uses: stored ones mapped, compressed ones inflated."""
    arrays: dict[str, np.ndarray] = {}
    stored = {n: h for n, h in headers.items() if h.file_offset is not None}
    if stored:
        view = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
        arrays.update((n, _mapped_array(view, h)) for n, h in stored.items())
    for name, header in headers.items():
        if name not in arrays:
            arrays[name] = _inflated_array(zf, name, header, path)
    return {_key(n): a for n, a in arrays.items()}
