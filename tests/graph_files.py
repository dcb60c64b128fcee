"""A .mlmg file taken apart into its metadata and arrays, and put back together with checksums
that fit: how the tests make a graph file that is damaged on purpose but not by accident."""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from pathlib import Path

import numpy as np

from mlmg.graph import store


def read_parts(path: Path) -> tuple[dict, dict[str, np.ndarray]]:
    """The file's meta.json and every array (writable copies), by the names from_parts uses."""
    with zipfile.ZipFile(path) as zf:
        meta = json.loads(zf.read(store.META))
        arrays = {
            n.removeprefix("arrays/").removesuffix(".npy"): np.load(io.BytesIO(zf.read(n)), allow_pickle=False)
            for n in zf.namelist()
            if n.endswith(".npy")
        }
    return meta, arrays


def write_parts(
    path: Path,
    meta: dict | bytes,
    arrays: dict[str, np.ndarray],
    raw: dict[str, bytes] | None = None,
    *,
    compress: int = zipfile.ZIP_STORED,
    compressed: tuple[str, ...] | None = None,
    manifest: dict | None = None,
    zeros: dict[str, tuple[bytes, int]] | None = None,
) -> Path:
    """A file of these parts at the current schema (``raw``: entries written as given bytes, e.g. a hand-made
    .npy header), its manifest's checksums recomputed; ``manifest`` entries override the manifest's.
    The arrays named in ``compressed`` (default: all) are written with ``compress``, the rest stored.
    ``zeros``: entries of a header and that many zero bytes, deflated as they are written (a
    900 MB array that packs into 1 MB, never held whole)."""
    sums: dict[str, str] = {}
    with zipfile.ZipFile(path, "w") as zf:
        meta_bytes = meta if isinstance(meta, bytes) else json.dumps(meta).encode()
        sums[store.META] = hashlib.sha256(meta_bytes).hexdigest()
        zf.writestr(store.META, meta_bytes, compress_type=zipfile.ZIP_DEFLATED)
        for key, array in arrays.items():
            name = f"arrays/{key}.npy"
            if compress == zipfile.ZIP_STORED or (compressed is not None and key not in compressed):
                sums[name] = store._write_aligned(zf, name, array)
            else:
                buf = io.BytesIO()
                np.save(buf, array)
                sums[name] = hashlib.sha256(buf.getvalue()).hexdigest()
                zf.writestr(name, buf.getvalue(), compress_type=compress)
        for name, data in (raw or {}).items():
            sums[name] = hashlib.sha256(data).hexdigest()
            zf.writestr(name, data)
        for name, (header, count) in (zeros or {}).items():
            sha = hashlib.sha256(header)
            info = zipfile.ZipInfo(name)
            info.compress_type = zipfile.ZIP_DEFLATED
            with zf.open(info, "w") as entry:
                entry.write(header)
                block = bytes(1 << 24)
                for lo in range(0, count, len(block)):
                    chunk = block[: min(len(block), count - lo)]
                    sha.update(chunk)
                    entry.write(chunk)
            sums[name] = sha.hexdigest()
        head = {"format": store.FORMAT, "schema": store.SCHEMA, "mlmg_version": "0.1.0", "sha256": sums}
        zf.writestr(store.MANIFEST, json.dumps(head | (manifest or {})), compress_type=zipfile.ZIP_DEFLATED)
    return path


def scramble_deflated(path: Path, entry: str) -> Path:
    """Overwrite the first 64 bytes of a compressed entry's data in place (its checksum stays)."""
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo(entry)
    data = bytearray(path.read_bytes())
    start = info.header_offset + 30 + len(info.filename) + len(info.extra)
    data[start : start + 64] = b"\xff" * 64
    path.write_bytes(bytes(data))
    return path
