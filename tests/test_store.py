"""The .mlmg file: a faithful round trip, and a clear error for every kind of damaged file."""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

from mlmg.errors import GraphFileError, OutputError
from mlmg.graph.multilayer import TIMINGS, MultiLayerGraph
from mlmg.graph.store import load_graph, save_graph
from mlmg.motion.bvh import format_bvh


def assert_same(a: object, b: object, where: str) -> None:
    """Field by field, down to every array's dtype and values: ``b`` (loaded) is ``a`` (built)."""
    assert type(a) is type(b), f"{where}: {type(a).__name__} != {type(b).__name__}"
    if isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape, f"{where}: {a.dtype}{a.shape} != {b.dtype}{b.shape}"
        np.testing.assert_array_equal(a, b, err_msg=where)
    elif dataclasses.is_dataclass(a):
        for f in dataclasses.fields(a):
            if not f.name.startswith("_"):  # caches made on first use
                assert_same(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif isinstance(a, list | tuple):
        assert len(a) == len(b), f"{where}: {len(a)} items != {len(b)}"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for key in a:
            assert_same(a[key], b[key], f"{where}[{key!r}]")
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


def _without_timings(graph: MultiLayerGraph) -> MultiLayerGraph:
    """The graph as its file keeps it: wall-clock timings stay out, so a build's bytes repeat."""
    assert TIMINGS & graph.build_info.keys()  # the build did record some
    return dataclasses.replace(graph, build_info={k: v for k, v in graph.build_info.items() if k not in TIMINGS})


def test_round_trip_gives_back_the_built_graph(built_graph, sample_graph):
    """Loaded from its file, the graph is the one the build made: every clip (name, tags, fps,
    source, rotations, translations, BVH channel table, its own skeleton), the graph's skeleton,
    every layer's arrays and statistics."""
    assert all(c.source and c.channel_values is not None for c in built_graph.clips)  # the check has teeth
    assert_same(_without_timings(built_graph), sample_graph, "graph")


def test_a_loaded_clip_is_written_back_token_for_token(sample_graph):
    """The channel table survives the file, so an unchanged clip writes back as it was read."""
    for clip in sample_graph.clips:
        assert format_bvh(clip).encode().split() == Path(clip.source).read_bytes().split(), clip.name


def test_saving_a_loaded_graph_gives_the_same_file_content(sample_graph, tmp_path):
    again = tmp_path / "again.mlmg"
    save_graph(sample_graph, again)
    assert_same(sample_graph, load_graph(again), "graph")


def _entries(path) -> dict[str, bytes]:
    """Every entry of a .mlmg file but its manifest."""
    with zipfile.ZipFile(path) as zf:
        return {n: zf.read(n) for n in zf.namelist() if n != "manifest.json"}


def _write_archive(path, entries: dict[str, bytes], schema: int) -> None:
    """A .mlmg file of these entries with a manifest whose checksums fit them."""
    sums = {n: hashlib.sha256(d).hexdigest() for n, d in entries.items()}
    manifest = {"format": "mlmg-graph", "schema": schema, "mlmg_version": "0.1.0", "sha256": sums}
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("manifest.json", json.dumps(manifest))
        for name, data in entries.items():
            zf.writestr(name, data)


def test_schema_1_files_still_load(built_graph, sample_graph_path, tmp_path):
    """A file from before clips kept their source, channel table and own skeleton: the rest is all there."""
    entries = _entries(sample_graph_path)
    del entries["arrays/clips/channel_values.npy"], entries["arrays/clips/offsets.npy"]
    meta = json.loads(entries["meta.json"])
    for clip in meta["clips"]:
        del clip["source"], clip["channel_values"], clip["end_sites"]
    entries["meta.json"] = json.dumps(meta).encode()
    _write_archive(tmp_path / "schema1.mlmg", entries, schema=1)
    graph = load_graph(tmp_path / "schema1.mlmg")
    assert all(c.source is None and c.channel_values is None for c in graph.clips)
    sk = built_graph.skeleton
    stripped = dataclasses.replace(
        _without_timings(built_graph),
        clips=[dataclasses.replace(c, skeleton=sk, source=None, channel_values=None) for c in built_graph.clips],
    )
    assert_same(stripped, graph, "graph")


def test_a_channel_table_that_does_not_fit_its_clips(sample_graph_path, tmp_path):
    """Checksums that fit but a table one frame short: a clear GraphFileError, not a bad clip."""
    entries = _entries(sample_graph_path)
    table = np.load(io.BytesIO(entries["arrays/clips/channel_values.npy"]))
    buf = io.BytesIO()
    np.save(buf, table[:-1])
    entries["arrays/clips/channel_values.npy"] = buf.getvalue()
    _write_archive(tmp_path / "short.mlmg", entries, schema=2)
    with pytest.raises(GraphFileError, match="short.mlmg: .*the channel table does not hold its"):
        load_graph(tmp_path / "short.mlmg")


def test_no_pickle_inside(sample_graph_path):
    """JSON and .npy only, and every array loads without pickle (an object array would not)."""
    with zipfile.ZipFile(sample_graph_path) as zf:
        names = zf.namelist()
        arrays = [n for n in names if n.endswith(".npy")]
        assert set(names) - set(arrays) == {"manifest.json", "meta.json"} and len(arrays) > 20
        for name in arrays:
            data = zf.read(name)
            assert b"'descr': '|O'" not in data[:200] and b"'descr': 'O'" not in data[:200], name
            np.load(io.BytesIO(data), allow_pickle=False)


def _rewrite(src, dst, change):
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = change(item.filename, zin.read(item.filename))
            if data is not None:
                zout.writestr(item.filename, data)


def test_truncated_file(sample_graph_path, tmp_path):
    bad = tmp_path / "cut.mlmg"
    bad.write_bytes(sample_graph_path.read_bytes()[:5000])
    with pytest.raises(GraphFileError, match="cut.mlmg: not a .mlmg graph file .*truncated"):
        load_graph(bad)


def test_corrupted_entry(sample_graph_path, tmp_path):
    bad = tmp_path / "flip.mlmg"

    def flip(name, data):
        if name.endswith("layers/0/node_frame.npy"):
            data = bytearray(data)
            data[-1] ^= 0xFF
            return bytes(data)
        return data

    _rewrite(sample_graph_path, bad, flip)
    with pytest.raises(GraphFileError, match="checksum mismatch in arrays/layers/0/node_frame.npy"):
        load_graph(bad)


def test_foreign_and_newer_files(sample_graph_path, tmp_path):
    foreign = tmp_path / "foreign.mlmg"
    with zipfile.ZipFile(foreign, "w") as zf:
        zf.writestr("hello.txt", "not a graph")
    with pytest.raises(GraphFileError, match="no manifest"):
        load_graph(foreign)

    plain = tmp_path / "plain.mlmg"
    plain.write_text("HIERARCHY\nROOT x\n")
    with pytest.raises(GraphFileError, match="not a zip archive"):
        load_graph(plain)

    newer = tmp_path / "newer.mlmg"

    def bump(name, data):
        if name == "manifest.json":
            manifest = json.loads(data)
            manifest["schema"] = 99
            manifest["mlmg_version"] = "9.0"
            return json.dumps(manifest).encode()
        return data

    _rewrite(sample_graph_path, newer, bump)
    with pytest.raises(GraphFileError, match="newer mlmg \\(9.0, schema 99\\)"):
        load_graph(newer)

    missing = tmp_path / "missing.mlmg"
    _rewrite(sample_graph_path, missing, lambda n, d: None if n.endswith("oms.npy") else d)
    with pytest.raises(GraphFileError, match="incomplete"):
        load_graph(missing)

    with pytest.raises(GraphFileError, match="no such graph file"):
        load_graph(tmp_path / "nothing.mlmg")


def test_atomic_write_keeps_the_old_file_on_failure(sample_graph, sample_graph_path, tmp_path, monkeypatch):
    target = tmp_path / "keep.mlmg"
    shutil.copy(sample_graph_path, target)
    before = target.read_bytes()

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr("mlmg.fileio.os.replace", broken)
    with pytest.raises(OutputError, match="cannot write: disk full"):
        save_graph(sample_graph, target)
    assert target.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["keep.mlmg"]


def test_saving_streams_the_clips_without_stacking_them(sample_graph, tmp_path):
    """The clips' frames go to the file clip by clip: a copy of all of them (gigabytes for a
    large library) is never made while saving."""
    import tracemalloc

    frames = sum(c.rotations.nbytes + c.translations.nbytes for c in sample_graph.clips)
    tracemalloc.start()
    try:
        save_graph(sample_graph, tmp_path / "g.mlmg")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < frames / 2, (peak, frames)
