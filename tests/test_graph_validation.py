"""A .mlmg file damaged on purpose, its checksums recomputed so only the loader's own checks stand
between it and the run time: each class of corruption is one GraphFileError naming what is wrong,
and fuzzing the graph's structure, or flipping bits of the real file, never gives another exception."""

from __future__ import annotations

import contextlib
import copy
import io
import json
import shutil
import tempfile
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fuzzing import budget
from graph_files import read_parts, scramble_deflated, write_parts
from hypothesis import given
from hypothesis import strategies as st

from mlmg.errors import GraphFileError
from mlmg.graph import store
from mlmg.graph.store import load_graph


class Parts(tuple):
    """The sample's (meta, arrays), printed short in a failing example."""

    def __repr__(self) -> str:
        return "<the sample graph's parts>"


@pytest.fixture(scope="module")
def parts(sample_graph_path):
    return Parts(read_parts(sample_graph_path))


def damaged(parts, tmp_path: Path, edit=None, **kwargs) -> Path:
    """The sample graph with ``edit(meta, arrays)`` applied to copies, checksums recomputed."""
    meta, arrays = copy.deepcopy(parts[0]), dict(parts[1])
    if edit is not None:
        edit(meta, arrays)
    return write_parts(tmp_path / "bad.mlmg", meta, arrays, **kwargs)


def refused(path: Path, pattern: str) -> None:
    with pytest.raises(GraphFileError) as info:
        load_graph(path)
    assert str(info.value).startswith(f"{path}: "), str(info.value)
    assert pattern in str(info.value), str(info.value)


def set_item(arrays, key: str, index, value) -> None:
    a = arrays[key].copy()
    a[index] = value
    arrays[key] = a


def test_the_repacked_sample_still_loads(parts, tmp_path):
    """The helper's file is a good graph file: what the other tests refuse is their edit alone."""
    graph = load_graph(damaged(parts, tmp_path))
    assert len(graph.layers) == 4 and len(graph.clips) == 21


# --- the layer tree and the skeleton: a parent cycle hung the old loader's callers --------------------

def test_a_layer_that_is_its_own_parent(parts, tmp_path):
    refused(damaged(parts, tmp_path, lambda m, a: m["layers"][2].update(parent=2)), "cycle")


def test_a_cycle_of_layer_parents(parts, tmp_path):
    def edit(meta, arrays):
        meta["layers"][2]["parent"], meta["layers"][3]["parent"] = 3, 2

    refused(damaged(parts, tmp_path, edit), "layer parents form a cycle")


def test_a_layer_parent_out_of_range(parts, tmp_path):
    refused(damaged(parts, tmp_path, lambda m, a: m["layers"][1].update(parent=9)), "layer 1.parent is 9")


def test_a_skeleton_parent_cycle(parts, tmp_path):
    refused(damaged(parts, tmp_path, lambda m, a: set_item(a, "skeleton/parents", 3, 5)),
            "array skeleton/parents[2] is 5, outside the joints before it 0..2")


def test_a_child_layer_with_joints_its_parent_lacks(parts, tmp_path):
    refused(damaged(parts, tmp_path, lambda m, a: set_item(a, "layers/2/joints", 0, 0)),
            "layer 2's joints are not all in its parent layer 1")


# --- indices -----------------------------------------------------------------------------------------

def test_a_transition_to_a_node_that_does_not_exist(parts, tmp_path):
    n = parts[1]["layers/1/node_clip"].size
    refused(damaged(parts, tmp_path, lambda m, a: set_item(a, "layers/1/trans_dst", 7, n)),
            f"array layers/1/trans_dst[7] is {n}, outside the nodes 0..{n - 1}")


def test_a_node_of_a_clip_that_does_not_exist(parts, tmp_path):
    last = parts[1]["layers/0/node_clip"].size - 1
    refused(damaged(parts, tmp_path, lambda m, a: set_item(a, "layers/0/node_clip", -1, 21)),
            f"array layers/0/node_clip[{last}] is 21, outside the clips 0..20")


def test_a_node_past_the_end_of_its_clip(parts, tmp_path):
    refused(damaged(parts, tmp_path, lambda m, a: set_item(a, "layers/0/node_frame", 0, 10**6)),
            "array layers/0/node_frame[0] is 1000000, outside the frames of its clip")


def test_a_member_clip_that_does_not_exist(parts, tmp_path):
    refused(damaged(parts, tmp_path, lambda m, a: set_item(a, "layers/3/members", 0, -1)),
            "array layers/3/members[0] is -1, outside the clips 0..20")


def test_a_predecessor_cycle_in_the_motion_level(parts, tmp_path):
    """``MotionLevel.path`` follows ``pred`` back to the start: a cycle there spun forever."""
    def edit(meta, arrays):
        pred = arrays["layers/0/level_pred"]
        a, b = map(int, np.argwhere(np.isfinite(arrays["layers/0/level_dist"]) & (pred >= 0) & (pred != 0))[0])
        set_item(arrays, "layers/0/level_pred", (a, pred[a, b]), b)  # b's predecessor's predecessor is b

    refused(damaged(parts, tmp_path, edit), "layers/0/level_pred")


# --- shapes, dtypes and numbers ----------------------------------------------------------------------

def test_a_transition_column_one_short(parts, tmp_path):
    cost = parts[1]["layers/2/transitions/cost"]
    refused(damaged(parts, tmp_path, lambda m, a: a.update({"layers/2/transitions/cost": cost[:-1]})),
            f"array layers/2/transitions/cost has shape ({cost.size - 1},), not ({cost.size})")


def test_rotations_of_the_wrong_shape(parts, tmp_path):
    refused(damaged(parts, tmp_path, lambda m, a: a.update({"clips/rotations": a["clips/rotations"][..., :3]})),
            "array clips/rotations has shape (3579, 22, 3), not (3579, 22, 4)")


def test_node_indices_stored_as_floats(parts, tmp_path):
    clips = parts[1]["layers/0/node_clip"]
    refused(damaged(parts, tmp_path, lambda m, a: a.update({"layers/0/node_clip": clips + 0.5})),
            "array layers/0/node_clip has dtype float64, not whole numbers")


def test_a_nan_rotation(parts, tmp_path):
    refused(damaged(parts, tmp_path, lambda m, a: set_item(a, "clips/rotations", (100, 3, 0), np.nan)),
            "array clips/rotations[(100, 3, 0)] is nan, not finite")


def test_a_negative_transition_cost(parts, tmp_path):
    refused(damaged(parts, tmp_path, lambda m, a: set_item(a, "layers/0/transitions/cost", 5, -1.0)),
            "array layers/0/transitions/cost[5] is -1.0, not finite >= 0.0")


@pytest.mark.parametrize("fps", [0, -30, float("nan"), float("inf"), "x", True, None])
def test_a_clip_rate_that_is_no_rate(parts, tmp_path, fps):
    refused(damaged(parts, tmp_path, lambda m, a: m["clips"][4].update(fps=fps)),
            "clip 4.fps is")


@pytest.mark.parametrize("key", ["clips", "layers"])
def test_no_clips_or_no_layers(parts, tmp_path, key):
    refused(damaged(parts, tmp_path, lambda m, a: m.update({key: []})), f"meta.{key} is empty")


def test_an_unknown_channel_name(parts, tmp_path):
    refused(damaged(parts, tmp_path, lambda m, a: m["skeleton"]["channels"][3].__setitem__(0, "Wrotation")),
            "channels ['Wrotation'")


def test_a_window_longer_than_every_clip(parts, tmp_path):
    """``source_weights(window)`` is an array of the window's length: 10**9 was a memory blow-up."""
    refused(damaged(parts, tmp_path, lambda m, a: m.update(window=10**9)), "meta.window is 1000000000, not a whole")


def test_a_missing_array(parts, tmp_path):
    def edit(meta, arrays):
        del arrays["layers/1/oms"]

    refused(damaged(parts, tmp_path, edit), "array layers/1/oms is missing")


# --- field ranges: each of these loaded, then failed or misled at run time (issue 23) ---------------

@pytest.mark.parametrize(
    ("edit", "pattern"),
    [
        (lambda m, a: m["build_info"].update(resampled=[30]), "meta.build_info.resampled is [30], not an object"),
        (lambda m, a: m["build_info"].update(up_detected="yes"), "meta.build_info.up_detected is 'yes'"),
        (lambda m, a: a.update({"layers/2/members": np.zeros(0, np.int64)}), "layers/2/members is empty"),
        (lambda m, a: set_item(a, "clips/rotations", (7, 2), [0.0, 0.0, 0.0, 1e300]),
         "array clips/rotations[(7, 2)] is [0.0, 0.0, 0.0, 1e+300], not a unit quaternion"),
        (lambda m, a: set_item(a, "clips/rotations", (7, 2), 0.0), "is [0.0, 0.0, 0.0, 0.0], not a unit quaternion"),
        (lambda m, a: set_item(a, "clips/rotations", (7, 2), 0.6), "(length 1.2)"),
        (lambda m, a: m["clips"][3].update(fps=1e300), "clip 3.fps is 1e+300, outside 1 to 10000 frames a second"),
        (lambda m, a: m["clips"][3].update(fps=1e-300), "clip 3.fps is 1e-300, outside 1 to 10000"),
        (lambda m, a: m["clips"][3].update(fps=30.1), "clip 3.fps is 30.1, but clip 0 plays at 30"),
        (lambda m, a: set_item(a, "layers/1/connectivity_curve", (2, 0), np.inf), "connectivity_curve[(2, 0)] is inf"),
        (lambda m, a: m["layers"][0]["connectivity"].update(mode="guess"), "connectivity.mode is 'guess', not one of"),
        (lambda m, a: m["clips"][5].update(name=m["clips"][2]["name"]), "clip 5 is named"),
        (lambda m, a: m["layers"][3].update(name=m["layers"][1]["name"].lower()), "layer 3 is named 'upper-body'"),
        (lambda m, a: set_item(a, "clips/translations", (9, 0, 1), -2e7), "is -20000000.0, beyond the 1e+07"),
        (lambda m, a: set_item(a, "skeleton/offsets", (4, 0), 1e200), "skeleton/offsets[(4, 0)] is 1e+200, beyond"),
        (lambda m, a: set_item(a, "clips/offsets", (0, 4, 0), np.nan), "clips/offsets[(0, 4, 0)] is nan, not finite"),
        (lambda m, a: set_item(a, "layers/3/weights", slice(None), 0.0), "layers/3/weights is [0.0, 0.0, 0.0, 0.0]"),
        (lambda m, a: set_item(a, "layers/3/weights", 1, 1e300), "each 0 to 1e+06, not all 0"),
        (lambda m, a: set_item(a, "layers/0/transitions/x0", 3, 2e7), "transitions/x0[3] is 20000000.0, beyond"),
        (lambda m, a: m["skeleton"]["end_sites"][5].__setitem__(0, [0.0, 1e300, 0.0]),
         "meta.skeleton.end_sites[5] is [[0.0, 1e+300, 0.0]], not a list of [x, y, z] points within 1e+07"),
        (lambda m, a: set_item(a, "layers/1/coverage_after", 2, -0.5), "coverage_after[2] is -0.5, not finite >= 0"),
    ],
    ids=["resampled", "up-detected", "members", "rotation-1e300", "rotation-zero", "rotation-long", "fps-1e300",
         "fps-1e-300", "fps-mixed", "curve-inf", "mode", "clip-name", "layer-name", "translation", "offset",
         "offset-nan", "weights-zero", "weight-1e300", "x0", "end-site", "coverage"],
)
def test_a_field_out_of_its_range(parts, tmp_path, edit, pattern):
    refused(damaged(parts, tmp_path, edit), pattern)


def test_rotations_stored_as_float32_are_unit_quaternions_still(parts, tmp_path):
    """The length is checked within UNIT_TOLERANCE: float32 rounding is far inside it."""
    graph = load_graph(damaged(parts, tmp_path, lambda m, a: a.update(
        {"clips/rotations": a["clips/rotations"].astype(np.float32)})))
    assert graph.clips[0].rotations.dtype == np.float32


# --- the container: sizes from the zip directory, .npy headers, codecs -------------------------------

def test_an_array_larger_than_meta_json_allows_is_refused_before_it_is_inflated(parts, tmp_path, monkeypatch):
    """A deflated oms.npy of 200 MB of zeros (right header, right checksum) packs into 200 kB: its
    header is checked against the 21 x 21 values meta.json's clips give the table before any of it
    is inflated (the checksum pass after it is never reached)."""
    header = _header((5000, 5000))
    path = damaged(parts, tmp_path, lambda m, a: a.pop("layers/0/oms"),
                   zeros={"arrays/layers/0/oms.npy": (header, 8 * 5000 * 5000)})
    monkeypatch.setattr(store, "_inflated_array", lambda *args: pytest.fail("an array was inflated"))
    monkeypatch.setattr(store, "_verify_all", lambda *args: pytest.fail("the arrays were hashed"))
    refused(path, "entry arrays/layers/0/oms.npy claims shape (5000, 5000): more than the 441 values")


def test_compressed_arrays_inflate_to_the_stored_arrays(parts, tmp_path):
    stored = load_graph(damaged(parts, tmp_path))
    (tmp_path / "bad.mlmg").rename(tmp_path / "stored.mlmg")
    deflated = load_graph(damaged(parts, tmp_path, compress=zipfile.ZIP_DEFLATED))
    for a, b in zip(stored.clips, deflated.clips, strict=True):
        np.testing.assert_array_equal(a.rotations, b.rotations)
    np.testing.assert_array_equal(stored.layers[2].oms, deflated.layers[2].oms)


def test_an_array_mlmg_does_not_know_is_not_read(parts, tmp_path, monkeypatch):
    path = damaged(parts, tmp_path, zeros={"arrays/extra.npy": (_header((1000,)), 8000)})
    read = []
    real = store._mapped_array
    monkeypatch.setattr(store, "_mapped_array", lambda view, header: read.append(header.shape) or real(view, header))
    assert len(load_graph(path).clips) == 21
    assert (1000,) not in read and (21,) in read


def test_meta_json_of_millions_of_empty_lists_is_refused_before_it_is_parsed(parts, tmp_path, monkeypatch):
    """3 MB of ``[],`` deflate to a few kB and parse into 64 bytes each: counted as they inflate."""
    text = json.dumps({**parts[0], "build_info": {"notes": "LISTS"}}).encode()
    path = write_parts(tmp_path / "lists.mlmg", text.replace(b'"LISTS"', b"[" + b"[]," * (1 << 20) + b"[]]"), parts[1])
    monkeypatch.setattr(store, "MAX_JSON_CONTAINERS", 1 << 20)
    loads = json.loads  # the manifest is parsed as before
    monkeypatch.setattr(store.json, "loads", lambda data: pytest.fail("meta.json was parsed") if len(data) > 1 << 20
                        else loads(data))
    refused(path, "entry meta.json holds over 1,048,576 lists and objects, more than mlmg reads")


def _header(shape: tuple[int, ...]) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": "<f8", "fortran_order": False, "shape": shape})
    return buf.getvalue()


def test_an_npy_header_claiming_a_trillion_elements(parts, tmp_path):
    """The header's shape is checked against the entry's size before anything is allocated."""
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": "<f8", "fortran_order": False, "shape": (10**12,)})
    header = buf.getvalue()

    def edit(meta, arrays):
        del arrays["layers/0/oms"]

    path = damaged(parts, tmp_path, edit, raw={"arrays/layers/0/oms.npy": header + bytes(64)})
    refused(path, f"entry arrays/layers/0/oms.npy claims shape (1000000000000,) of float64 "
                  f"(8,000,000,000,{len(header):03d} bytes with its header) in {len(header) + 64} bytes")


def test_an_object_array(parts, tmp_path):
    buf = io.BytesIO()
    np.save(buf, np.array([None, 1], dtype=object), allow_pickle=True)

    def edit(meta, arrays):
        del arrays["clips/lengths"]

    refused(damaged(parts, tmp_path, edit, raw={"arrays/clips/lengths.npy": buf.getvalue()}),
            "entry arrays/clips/lengths.npy holds |O values, not plain little-endian numbers")


def test_an_oversize_json_entry_is_refused_before_it_is_read(parts, tmp_path):
    """70 MB of manifest packs into 70 kB: refused from the zip directory, not after inflating it."""
    big = json.dumps(parts[0]).encode() + b" " * (70 << 20)
    refused(write_parts(tmp_path / "big.mlmg", big, parts[1]),
            f"entry meta.json claims {len(big):,} bytes, above the {store.MAX_JSON_BYTES:,} allowed")


@pytest.mark.parametrize(
    ("limit", "pattern"),
    [(1 << 20, "unpacks to 2,519,744 bytes, above the 1,048,576 allowed"),  # clips/rotations alone
     (3 << 20, "bytes unpacked, above the 3,145,728 allowed")],  # no entry alone: the sum
    ids=["entry", "sum"],
)
def test_compressed_entries_past_the_inflate_limit(parts, tmp_path, monkeypatch, limit, pattern):
    monkeypatch.setattr(store, "MAX_INFLATED_BYTES", limit)
    path = damaged(parts, tmp_path, compress=zipfile.ZIP_DEFLATED)
    refused(path, pattern)


@pytest.mark.parametrize("method", [zipfile.ZIP_BZIP2, zipfile.ZIP_LZMA])
def test_a_compression_method_mlmg_does_not_write(parts, tmp_path, method):
    """One entry so compressed is enough (and the cheap case to write: LZMA of every array takes seconds)."""
    path = damaged(parts, tmp_path, compress=method, compressed=("clips/lengths",))
    refused(path, f"entry arrays/clips/lengths.npy uses compression method {method}, which mlmg does not write")


def test_a_damaged_deflate_stream(parts, tmp_path):
    """Bytes changed inside a compressed entry: zlib's error, named, not raised."""
    path = scramble_deflated(damaged(parts, tmp_path, compress=zipfile.ZIP_DEFLATED), "arrays/clips/rotations.npy")
    refused(path, "entry arrays/clips/rotations.npy is damaged")


def test_meta_nested_too_deep(parts, tmp_path):
    refused(write_parts(tmp_path / "deep.mlmg", b"[" * 100_000 + b"]" * 100_000, parts[1]), "RecursionError")


def test_meta_that_is_not_utf8(parts, tmp_path):
    refused(write_parts(tmp_path / "latin.mlmg", b'{"name": "\xff"}', parts[1]), "UnicodeDecodeError")


@pytest.mark.parametrize(
    ("manifest", "pattern"),
    [({"sha256": ["x"]}, "checksum table"), ({"schema": "3"}, "schema is '3'"), ({"schema": True}, "schema is True")],
)
def test_manifest_fields_of_the_wrong_type(parts, tmp_path, manifest, pattern):
    refused(damaged(parts, tmp_path, manifest=manifest), pattern)


# --- fuzzing -------------------------------------------------------------------------------------------

DTYPES = [np.int8, np.int16, np.int32, np.int64, np.uint16, np.float32, np.float64, np.bool_]
VALUES = [-(2**40), -2, -1, 0, 1, 2, 3, 20, 21, 22, 1734, 1735, 10**6, 2**31 - 1]


def load_or_graph_error(path: Path) -> None:
    """The only allowed outcomes: a graph, or a GraphFileError naming the file."""
    try:
        graph = load_graph(path)
    except GraphFileError as exc:
        assert str(exc).startswith(str(path)), str(exc)
    else:
        assert graph.layers and graph.clips


def mutate_array(a: np.ndarray, how: str, data) -> np.ndarray:
    if how == "value" and a.size:
        a = a.copy()
        choices = VALUES + [np.nan, np.inf] if a.dtype.kind == "f" else VALUES
        with np.errstate(all="ignore"):  # wraps around in a narrow dtype, as a damaged file would
            value = np.asarray(data.draw(st.sampled_from(choices))).astype(a.dtype)
        a.flat[data.draw(st.integers(0, a.size - 1))] = value
        return a
    if how == "dtype":
        with np.errstate(all="ignore"):
            return a.astype(data.draw(st.sampled_from(DTYPES)))
    if how == "shorter":
        return a[: max(0, a.shape[0] - data.draw(st.integers(1, 3)))] if a.ndim else a
    if how == "longer":
        return np.concatenate([a, a[:1]]) if a.ndim and a.size else a
    if how == "flat":
        return a.reshape(-1)
    return a.T.copy() if how == "transpose" else a[None]


def mutate_meta(meta: dict, data) -> None:
    layer = data.draw(st.integers(0, len(meta["layers"]) - 1))
    clip = data.draw(st.integers(0, len(meta["clips"]) - 1))
    value = data.draw(st.sampled_from(VALUES + [None, "x", [], {}, True, 0.5, float("nan")]))
    target = data.draw(st.sampled_from(["parent", "fps", "window", "oms_segment", "root", "tags", "drop-layer",
                                        "drop-clip", "channels", "threshold", "before"]))
    if target == "parent":
        meta["layers"][layer]["parent"] = value
    elif target in ("fps", "tags"):
        meta["clips"][clip][target] = value
    elif target in ("window", "oms_segment"):
        meta[target] = value
    elif target in ("root", "threshold", "before"):
        meta["layers"][layer][target] = value
    elif target == "drop-layer":
        del meta["layers"][layer]
    elif target == "drop-clip":
        del meta["clips"][clip]
    else:
        meta["skeleton"]["channels"][clip % len(meta["skeleton"]["channels"])] = value


@pytest.mark.fuzz
@budget(12)
@given(data=st.data())
def test_fuzzed_structure_loads_or_is_refused(parts, data):
    """Indices, shapes, dtypes and parents changed (1 to 3 edits), checksums recomputed: the loader
    gives a graph or a GraphFileError, never another exception and never a hang."""
    meta, arrays = copy.deepcopy(parts[0]), dict(parts[1])
    keys = sorted(arrays)
    for _ in range(data.draw(st.integers(1, 3))):
        if data.draw(st.booleans()):
            mutate_meta(meta, data)
        else:
            key = data.draw(st.sampled_from(keys))
            how = data.draw(st.sampled_from(["value", "value", "value", "dtype", "shorter", "longer", "flat",
                                             "transpose", "add-axis"]))
            arrays[key] = mutate_array(arrays[key], how, data)
    with tempfile.TemporaryDirectory() as tmp:
        load_or_graph_error(write_parts(Path(tmp) / "fuzz.mlmg", meta, arrays))


@pytest.fixture(scope="module")
def flip_target(sample_graph_path, tmp_path_factory):
    path = tmp_path_factory.mktemp("flips") / "flip.mlmg"
    shutil.copy(sample_graph_path, path)
    return path


@pytest.mark.fuzz
@budget(40)
@given(flips=st.lists(st.tuples(st.integers(0, 2**40), st.integers(0, 7)), min_size=1, max_size=4))
def test_bit_flips_in_the_real_file(flip_target, flips):
    """Single bits of the real file flipped anywhere (directory, headers, JSON, array data): a graph
    or a GraphFileError; the file is restored after each example."""
    size = flip_target.stat().st_size
    spots = sorted({(at % size, bit) for at, bit in flips})
    with open(flip_target, "r+b") as fh:
        original = {}
        for at, bit in spots:
            fh.seek(at)
            byte = fh.read(1)[0]
            original.setdefault(at, byte)
            fh.seek(at)
            fh.write(bytes([byte ^ (1 << bit)]))
    try:
        load_or_graph_error(flip_target)
    finally:
        with open(flip_target, "r+b") as fh:
            for at, byte in original.items():
                fh.seek(at)
                fh.write(bytes([byte]))


def test_a_npy_header_whose_dict_does_not_close_is_a_graph_file_error(sample_graph_path, tmp_path):
    """A flipped bit can leave an array's header dict unclosed ('}' to '|'), which numpy's header
    parser meets as a tokenizer error, not a ValueError: the fuzz above found it."""
    data = bytearray(sample_graph_path.read_bytes())
    at = data.index(b"), }") + 3
    data[at] ^= 1  # '}' -> '|'
    broken = tmp_path / "broken.mlmg"
    broken.write_bytes(bytes(data))
    with pytest.raises(GraphFileError, match=r"\.npy header"):
        load_graph(broken)


EXTREMES = [0.0, -0.0, 5e-324, 1e-300, 1e-9, 0.5, 1.0, 29.99, 60.0, 1e6, 1e200, 1e300, -1e300, np.inf, -np.inf,
            np.nan]
FIELD_VALUES = [*EXTREMES, None, "x", "", "\u001b[2J", [], {}, [[]], True, 0, -1, 2**63, {"clip": 1e300}, "auto"]


def field_paths(meta: dict) -> list[tuple]:
    """The JSON fields a reader of the graph uses, by path (list items by index)."""
    paths: list[tuple] = [("window",), ("oms_segment",), ("name",), ("skeleton", "up"), ("build_info", "resampled"),
                          ("build_info", "up_detected")]
    for i, _ in enumerate(meta["clips"]):
        paths += [("clips", i, key) for key in ("fps", "name", "tags", "source")]
    for i, lm in enumerate(meta["layers"]):
        paths += [("layers", i, key) for key in ("name", "threshold", "root", "parent")]
        paths += [("layers", i, "connectivity", key) for key in lm.get("connectivity", {})]
    return paths


def set_field(meta: dict, path: tuple, value: object) -> None:
    node = meta
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value


@pytest.mark.fuzz
@budget(12)
@given(data=st.data())
def test_fuzzed_field_values_load_and_play_or_are_refused(parts, data):
    """Random values in the fields and arrays the run time reads (rates, thresholds, names,
    positions, quaternions, curves), checksums recomputed: a GraphFileError, or a graph that
    `info` describes and that plays a second of WALK (a RequestError there is an answer too),
    never another exception."""
    from rich.console import Console

    from mlmg.apps.report import print_graph_info
    from mlmg.apps.synthesis import run_script
    from mlmg.errors import MlmgError
    from mlmg.script import parse_script

    meta, arrays = copy.deepcopy(parts[0]), dict(parts[1])
    floats = sorted(k for k, a in arrays.items() if a.dtype.kind == "f" and a.size)
    for _ in range(data.draw(st.integers(1, 3))):
        if data.draw(st.booleans()):
            path = data.draw(st.sampled_from(field_paths(meta)))
            value = data.draw(st.sampled_from([*FIELD_VALUES, meta["clips"][0]["name"], meta["layers"][0]["name"]]))
            set_field(meta, path, value)
        else:
            key = data.draw(st.sampled_from(floats))
            a = arrays[key].copy()
            at = data.draw(st.integers(0, a.size - 1))
            value = data.draw(st.sampled_from(EXTREMES))
            with np.errstate(over="ignore"):  # 1e300 in a float32 array is inf, as a damaged file would hold
                if data.draw(st.booleans()) and a.shape[-1] in (3, 4):
                    a.reshape(-1, a.shape[-1])[at // a.shape[-1]] = value  # a whole quaternion or point
                else:
                    a.flat[at] = value
            arrays[key] = a
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # an overflow or 0/0 is a value let through
        with tempfile.TemporaryDirectory() as tmp:
            path = write_parts(Path(tmp) / "fuzz.mlmg", meta, arrays)
            try:
                graph = load_graph(path)
            except GraphFileError as exc:
                assert str(exc).startswith(str(path)), str(exc)
                return
        print_graph_info(graph, Console(file=io.StringIO(), width=100))
        with contextlib.suppress(MlmgError):  # an answer about the request (no WALK in a renamed library)
            run_script(graph, parse_script("WALK"), seconds=1.0)
