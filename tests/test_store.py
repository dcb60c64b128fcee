"""The .mlmg file: a faithful round trip, and a clear error for every kind of damaged file."""

from __future__ import annotations

import json
import shutil
import zipfile

import numpy as np
import pytest

from mlmg.errors import GraphFileError, OutputError
from mlmg.graph.store import load_graph, save_graph


def test_round_trip_is_equal(sample_graph, sample_graph_path, tmp_path):
    again = load_graph(sample_graph_path)
    meta_a, arrays_a = sample_graph.to_parts()
    meta_b, arrays_b = again.to_parts()
    assert meta_a == meta_b
    assert arrays_a.keys() == arrays_b.keys()
    for key in arrays_a:
        assert arrays_a[key].dtype == arrays_b[key].dtype, key
        np.testing.assert_array_equal(arrays_a[key], arrays_b[key], err_msg=key)
    # saving the loaded graph gives the same content again
    second = tmp_path / "again.mlmg"
    save_graph(again, second)
    assert load_graph(second).to_parts()[0] == meta_a


def test_no_pickle_inside(sample_graph_path):
    with zipfile.ZipFile(sample_graph_path) as zf:
        for name in zf.namelist():
            if name.endswith(".npy"):
                header = zf.read(name)[:200]
                assert b"'descr': '|O'" not in header and b"'descr': 'O'" not in header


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
