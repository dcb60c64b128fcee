"""Every shape, dtype, index and parent a graph file's parts hold, checked before the graph is made.

A .mlmg file's checksums are unkeyed: they catch accidents, not a file written to hurt. The run
time indexes clips, nodes and transitions by the numbers in the file and walks its parent
arrays, so one out-of-range index is a traceback and one parent cycle a hang. The checks are
numpy over whole arrays (no Python loop over frames, nodes or transitions), so they cost little
next to reading the file.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from mlmg.errors import MlmgError
from mlmg.graph.layer_tree import LayerTree
from mlmg.graph.plausibility import MEASURES
from mlmg.motion.axes import UP_AXES
from mlmg.motion.bvh import MAX_COORDINATE
from mlmg.motion.feet import find_legs
from mlmg.motion.resample import MAX_FPS, MIN_FPS, same_rate
from mlmg.motion.skeleton import CHANNEL_NAMES, Skeleton
from mlmg.names import shortened

STATS = ("nodes", "playback_edges", "transition_edges", "clips")
FLOAT_COLUMNS = ("rms", "theta", "x0", "z0", "cost")
INDEX_COLUMNS = ("src_clip", "src_frame", "dst_clip", "dst_frame")  # in schema 1 files only
MAX_WEIGHT = 1e6  # of a joint in a layer's distance, as the config allows
UNIT_TOLERANCE = 1e-3  # of a rotation quaternion's length: float32 files and slerp stay far inside it
CONNECTIVITY_MODES = ("auto", "fixed", "quantile")  # how a layer's threshold was chosen (Connectivity.mode)
MAX_SEGMENT = 1 << 20  # frames in an OMS segment: far above any clip, far below an absurd number


class PartsError(ValueError):
    """What is wrong with a graph's parts, in words that say where."""


# --- JSON metadata ----------------------------------------------------------------------------------

def _show(value: object) -> str:
    return shortened(repr(value))


def _is_int(v: object) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v: object) -> bool:
    return (isinstance(v, int | float)) and not isinstance(v, bool)


def _field(d: object, key: str, where: str) -> object:
    if not isinstance(d, dict):
        raise PartsError(f"{where} is {_show(d)}, not a JSON object")
    if key not in d:
        raise PartsError(f"{where} has no {key!r}")
    return d[key]


def _int(d: object, key: str, where: str, lo: int, hi: int) -> int:
    v = _field(d, key, where)
    if not _is_int(v) or not lo <= v <= hi:
        raise PartsError(f"{where}.{key} is {_show(v)}, not a whole number in {lo}..{hi}")
    return v


def _number(d: object, key: str, where: str, *, positive: bool = False) -> float:
    v = _field(d, key, where)
    if not _is_number(v) or not math.isfinite(v) or (positive and v <= 0) or v < 0:
        kind = "a finite number above 0" if positive else "a finite number >= 0"
        raise PartsError(f"{where}.{key} is {_show(v)}, not {kind}")
    return float(v)


def _str(d: object, key: str, where: str) -> str:
    v = _field(d, key, where)
    if not isinstance(v, str):
        raise PartsError(f"{where}.{key} is {_show(v)}, not a string")
    return v


def _list(d: object, key: str, where: str, *, size: int | None = None, nonempty: bool = False) -> list:
    v = _field(d, key, where)
    if not isinstance(v, list):
        raise PartsError(f"{where}.{key} is {_show(v)}, not a list")
    if nonempty and not v:
        raise PartsError(f"{where}.{key} is empty")
    if size is not None and len(v) != size:
        raise PartsError(f"{where}.{key} has {len(v)} items, not {size}")
    return v


def _strings(items: object, where: str) -> None:
    if not isinstance(items, list) or not all(isinstance(s, str) for s in items):
        raise PartsError(f"{where} is {_show(items)}, not a list of strings")


def _end_sites(sites: object, n_joints: int, where: str) -> None:
    """One list of [x, y, z] points per joint, every number finite."""
    if not isinstance(sites, list) or len(sites) != n_joints:
        raise PartsError(f"{where} is not one list of end sites per joint ({n_joints})")
    for j, points in enumerate(sites):
        ok = isinstance(points, list) and all(
            isinstance(p, list) and len(p) == 3 and all(_is_number(x) and abs(x) <= MAX_COORDINATE for x in p)
            for p in points
        )
        if not ok:
            need = f"a list of [x, y, z] points within {MAX_COORDINATE:g}"
            raise PartsError(f"{where}[{j}] is {_show(points)}, not {need}")


# --- arrays -------------------------------------------------------------------------------------------

_KINDS = {"i": "whole numbers", "f": "floating point", "b": "booleans"}


def _array(arrays: dict[str, np.ndarray], key: str, kind: str, shape: Sequence[int | None]) -> np.ndarray:
    """``arrays[key]``, refused unless of ``kind`` ('i' signed ints, 'f' floats, 'b' bools or
    uint8) with ``shape`` (None: any length on that axis)."""
    if key not in arrays:
        raise PartsError(f"array {key} is missing")
    a = arrays[key]
    ok_kind = {"i": a.dtype.kind == "i", "f": a.dtype.kind == "f" and a.dtype.itemsize in (4, 8),
               "b": a.dtype.kind == "b" or a.dtype == np.uint8}[kind]
    if not ok_kind:
        raise PartsError(f"array {key} has dtype {a.dtype}, not {_KINDS[kind]}")
    if a.ndim != len(shape) or any(want is not None and got != want for got, want in zip(a.shape, shape, strict=True)):
        want_text = "(" + ", ".join("any" if s is None else str(s) for s in shape) + ")"
        raise PartsError(f"array {key} has shape {a.shape}, not {want_text}")
    return a


def _in_range(a: np.ndarray, lo: int | np.ndarray, hi: int | np.ndarray, key: str, what: str) -> None:
    """Every ``a`` within lo..hi-1 (arrays broadcast: a per-element bound)."""
    if a.size == 0 or (np.isscalar(lo) and np.isscalar(hi) and a.min() >= lo and a.max() < hi):
        return
    bad = (a < lo) | (a >= hi)
    if bad.any():
        i = np.unravel_index(int(np.argmax(bad)), a.shape)
        hi_at = hi if np.isscalar(hi) else np.broadcast_to(hi, a.shape)[i]
        lo_at = lo if np.isscalar(lo) else np.broadcast_to(lo, a.shape)[i]
        raise PartsError(f"array {key}[{_at(i)}] is {a[i]}, outside the {what} {lo_at}..{hi_at - 1}")


def _at(index: tuple) -> object:
    return int(index[0]) if len(index) == 1 else tuple(int(x) for x in index)


def _finite(a: np.ndarray, key: str, *, allow_inf: bool = False, least: float | None = None) -> None:
    if a.size == 0:
        return
    if not allow_inf and np.isfinite(a.sum()) and (least is None or a.min() >= least):
        return  # a finite sum has no inf or NaN in it (the exact check below runs when it overflows)
    bad = np.isnan(a) if allow_inf else ~np.isfinite(a)
    if least is not None:
        bad |= a < least
    if bad.any():
        i = np.unravel_index(int(np.argmax(bad)), a.shape)
        need = "finite" if not allow_inf else "a number"
        raise PartsError(f"array {key}[{_at(i)}] is {a[i]}, not {need}" + (f" >= {least}" if least is not None else ""))


def _coordinates(a: np.ndarray, key: str) -> None:
    """Finite positions no farther out than MAX_COORDINATE: distances square them, and 1e200
    overflowed into warnings and a build that found no transition, naming the wrong cause."""
    if a.size == 0:
        return
    lo, hi = a.min(), a.max()  # NaN and inf show in these two
    if np.isfinite(lo) and np.isfinite(hi) and lo >= -MAX_COORDINATE and hi <= MAX_COORDINATE:
        return
    _finite(a, key)
    i = np.unravel_index(int(np.argmax(np.abs(a) > MAX_COORDINATE)), a.shape)
    raise PartsError(f"array {key}[{_at(i)}] is {a[i]}, beyond the {MAX_COORDINATE:g} a position may reach")


def _unit_quaternions(a: np.ndarray, key: str) -> None:
    """Finite rotations of length 1, in chunks of frames (no copy of a large library's array): a
    zero quaternion is no rotation (scipy refuses it), and 1e300 overflows every product."""
    flat = a.reshape(-1, 4)
    for lo in range(0, flat.shape[0], 1 << 20):
        part = np.asarray(flat[lo : lo + (1 << 20)], dtype=np.float64)
        with np.errstate(all="ignore"):
            bad = ~(np.abs(np.einsum("ij,ij->i", part, part) - 1.0) <= 2 * UNIT_TOLERANCE)  # NaN: refused
        if bad.any():
            k = int(np.argmax(bad))
            at = tuple(np.unravel_index(lo + k, a.shape[:-1]))
            q = part[k]
            if not np.isfinite(q).all():
                c = int(np.argmax(~np.isfinite(q)))
                raise PartsError(f"array {key}[{_at((*at, c))}] is {q[c]}, not finite")
            with np.errstate(over="ignore"):
                length = float(np.linalg.norm(q))
            raise PartsError(f"array {key}[{_at(at)}] is {q.tolist()}, not a unit quaternion (length {length:.3g})")


# --- the checks ---------------------------------------------------------------------------------------

def check_meta(meta: object) -> None:
    """Raise PartsError naming the first thing in meta.json, read alone, that the graph could not
    use: what the arrays are then checked against (their sizes before they are read, see
    ``array_limits``, and their values in ``check_parts``)."""
    if not isinstance(meta, dict):
        raise PartsError(f"meta.json holds {_show(meta)}, not a JSON object")
    _str(meta, "name", "meta")
    n_joints = _check_skeleton_meta(meta)
    n_clips = _check_clips_meta(meta, n_joints)
    _int(meta, "window", "meta", 1, 1 << 40)  # and at most the longest clip: check_parts
    _int(meta, "oms_segment", "meta", 1, MAX_SEGMENT)
    _check_build_info(meta)
    layers = _list(meta, "layers", "meta", nonempty=True)
    parents = [_int(lm, "parent", f"layer {i}", -1, len(layers) - 1) for i, lm in enumerate(layers)]
    try:
        LayerTree.from_parents(parents)
    except MlmgError as exc:
        raise PartsError(str(exc)) from None
    for i in range(len(layers)):
        _check_layer_meta(meta, i, n_clips)
    _unique([_str(lm, "name", f"layer {i}") for i, lm in enumerate(layers)], "layer")


def check_parts(meta: object, arrays: dict[str, np.ndarray]) -> None:
    """Raise PartsError naming the first thing in ``meta`` and ``arrays`` that the graph
    (MultiLayerGraph.from_parts) and the run time could not safely use."""
    check_meta(meta)
    assert isinstance(meta, dict)  # check_meta says so; for the type checker
    n_joints, n_channels = _check_skeleton(meta, arrays)
    lengths = _check_clips(meta, arrays, n_joints, n_channels)
    window = _int(meta, "window", "meta", 1, int(lengths.max()))
    _check_feet(arrays, int(lengths.sum()), n_joints, meta)
    tree = LayerTree.from_parents([lm["parent"] for lm in meta["layers"]])
    joints = [_check_layer(meta, arrays, i, lengths, window, n_joints) for i in range(len(meta["layers"]))]
    for child, parent in enumerate(tree.parents.tolist()):
        if parent >= 0 and not np.isin(joints[child], joints[parent]).all():
            raise PartsError(f"layer {child}'s joints are not all in its parent layer {parent}")


def array_limits(meta: dict, frames: int) -> dict[str, int]:
    """The most values each array of a graph file can hold, from its meta.json (passed by
    check_meta) and its clips' frames: what an array's .npy header is checked against before its
    data is read or inflated. Names missing here are no arrays of a graph (the reader skips them)."""
    joints, clips = len(meta["skeleton"]["names"]), len(meta["clips"])
    channels = sum(len(c) for c in meta["skeleton"]["channels"])
    nodes = frames + clips  # a node per frame of each clip, and one past its last
    transitions = nodes * nodes
    square = clips * clips
    limits = {
        "skeleton/parents": joints, "skeleton/offsets": 3 * joints, "clips/lengths": clips,
        "clips/rotations": 4 * frames * joints, "clips/translations": 3 * frames * joints,
        "clips/channel_values": frames * channels, "clips/offsets": 3 * clips * joints,
        "feet/legs": 4 * joints, "feet/contacts": frames * joints, "feet/knee_range": 2 * joints,
    }
    per_layer = {
        "joints": joints, "weights": joints, "members": clips, "node_clip": nodes, "node_frame": nodes,
        "trans_src": transitions, "trans_dst": transitions, "level_cost": square, "level_cost_pairs": 2 * square,
        "level_cost_values": square, "level_dist": square, "level_pred": square, "oms": square,
        "coverage_before": clips, "coverage_after": clips, "connectivity_curve": 3 * (transitions + 1),
        "plausibility_pairs": 2 * square, "plausibility_depths": len(MEASURES) * square,
        **{f"transitions/{c}": transitions for c in (*FLOAT_COLUMNS, *INDEX_COLUMNS)},
    }
    for i in range(len(meta["layers"])):
        limits.update((f"layers/{i}/{k}", v) for k, v in per_layer.items())
    return limits


def _unique(names: list[str], what: str) -> None:
    """Names are looked up without case (mlmg.names): two that differ only in case are one name."""
    first: dict[str, int] = {}
    for i, name in enumerate(names):
        j = first.setdefault(name.lower(), i)
        if j != i:
            raise PartsError(f"{what} {i} is named {_show(name)} like {what} {j}: every {what} needs its own name")


def _rate(v: object) -> bool:
    return _is_number(v) and MIN_FPS <= v <= MAX_FPS


def _check_build_info(meta: dict) -> None:
    """The build's notes that the reports read: where the up axis came from, the clips resampled."""
    info = meta.get("build_info", {})
    if not isinstance(info, dict):
        raise PartsError("meta.build_info is not a JSON object")
    if not isinstance(info.get("up_detected", False), bool):
        raise PartsError(f"meta.build_info.up_detected is {_show(info['up_detected'])}, not true or false")
    resampled = info.get("resampled", {})
    if not isinstance(resampled, dict) or not all(isinstance(k, str) and _rate(v) for k, v in resampled.items()):
        raise PartsError(f"meta.build_info.resampled is {_show(resampled)}, not an object of clip names and "
                         f"the rates they were captured at ({MIN_FPS:g} to {MAX_FPS:g} fps)")


def _check_skeleton_meta(meta: dict) -> int:
    """The skeleton's names, channels, end sites and up axis; returns the number of joints."""
    sm = _field(meta, "skeleton", "meta")
    names = _list(sm, "names", "meta.skeleton", nonempty=True)
    _strings(names, "meta.skeleton.names")
    n = len(names)
    channels = _list(sm, "channels", "meta.skeleton", size=n)
    for j, chans in enumerate(channels):
        _strings(chans, f"meta.skeleton.channels[{j}]")
        unknown = [c for c in chans if c not in CHANNEL_NAMES]
        if unknown or len(set(chans)) != len(chans):
            raise PartsError(f"joint {_show(names[j])} has channels {_show(chans)}: "
                             f"each of {', '.join(CHANNEL_NAMES)} at most once")
    _end_sites(_field(sm, "end_sites", "meta.skeleton"), n, "meta.skeleton.end_sites")
    if sm.get("up", "y") not in UP_AXES:  # files before it was kept were Y-up
        raise PartsError(f"meta.skeleton.up is {_show(sm['up'])}, not one of {', '.join(UP_AXES)}")
    return n


def _check_skeleton(meta: dict, arrays: dict[str, np.ndarray]) -> tuple[int, int]:
    sm = meta["skeleton"]
    n = len(sm["names"])
    parents = _array(arrays, "skeleton/parents", "i", (n,))
    # depth-first order (each parent before its child) is what rules out a cycle
    _in_range(parents[1:], -1 if n == 1 else 0, np.arange(1, n), "skeleton/parents", "joints before it")
    if parents[0] != -1:
        raise PartsError(f"array skeleton/parents[0] is {parents[0]}, not -1 (the root)")
    _coordinates(_array(arrays, "skeleton/offsets", "f", (n, 3)), "skeleton/offsets")
    return n, sum(len(c) for c in sm["channels"])


def _check_clips_meta(meta: dict, n_joints: int) -> int:
    """Each clip's name, rate, tags, source and end sites; returns the number of clips. A graph
    plays at one rate (the build resampled every clip to it)."""
    clips = _list(meta, "clips", "meta", nonempty=True)
    for i, cm in enumerate(clips):
        where = f"clip {i}"
        _str(cm, "name", where)
        fps = _number(cm, "fps", where, positive=True)
        if not MIN_FPS <= fps <= MAX_FPS:
            raise PartsError(f"{where}.fps is {_show(cm['fps'])}, outside {MIN_FPS:g} to {MAX_FPS:g} frames a second")
        if not same_rate(fps, clips[0]["fps"]):
            raise PartsError(f"{where}.fps is {fps:g}, but clip 0 plays at {clips[0]['fps']:g}: "
                             "a graph's clips share one rate")
        _strings(_field(cm, "tags", where), f"{where}.tags")
        if cm.get("source") is not None:
            _str(cm, "source", where)
        if not isinstance(cm.get("channel_values", False), bool):
            raise PartsError(f"{where}.channel_values is {_show(cm['channel_values'])}, not true or false")
        if cm.get("end_sites") is not None:
            _end_sites(cm["end_sites"], n_joints, f"{where}.end_sites")
    _unique([cm["name"] for cm in clips], "clip")
    return len(clips)


def _check_clips(meta: dict, arrays: dict[str, np.ndarray], n_joints: int, n_channels: int) -> np.ndarray:
    n_clips = len(meta["clips"])
    lengths = _array(arrays, "clips/lengths", "i", (n_clips,))
    _in_range(lengths, 1, 1 << 40, "clips/lengths", "frame counts")
    frames = int(lengths.sum())
    _unit_quaternions(_array(arrays, "clips/rotations", "f", (frames, n_joints, 4)), "clips/rotations")
    _coordinates(_array(arrays, "clips/translations", "f", (frames, n_joints, 3)), "clips/translations")
    if "clips/channel_values" in arrays:  # rows: the clips that keep a table (checked by from_parts)
        # not read for finiteness: only writing an unchanged clip back reads it, and its pages stay
        # unmapped until then (rotations and translations the run time reads whole at its start)
        _array(arrays, "clips/channel_values", "f", (None, n_channels))
    if "clips/offsets" in arrays:
        _coordinates(_array(arrays, "clips/offsets", "f", (n_clips, n_joints, 3)), "clips/offsets")
    return lengths


def _check_feet(arrays: dict[str, np.ndarray], frames: int, n_joints: int, meta: dict) -> None:
    present = [k for k in ("feet/legs", "feet/contacts", "feet/knee_range") if k in arrays]
    if not present:
        return
    if len(present) != 3:
        raise PartsError(f"the foot arrays are incomplete: only {', '.join(present)}")
    legs = _array(arrays, "feet/legs", "i", (None, 4))
    _in_range(legs, 0, n_joints, "feet/legs", "joints")
    _array(arrays, "feet/contacts", "b", (frames, legs.shape[0]))
    _finite(_array(arrays, "feet/knee_range", "f", (legs.shape[0], 2)), "feet/knee_range")
    sm = meta["skeleton"]
    skeleton = Skeleton(tuple(sm["names"]), arrays["skeleton/parents"], arrays["skeleton/offsets"],
                        tuple(tuple(c) for c in sm["channels"]))
    if len(find_legs(skeleton)) != legs.shape[0]:
        raise PartsError(f"the file has {legs.shape[0]} legs, its skeleton {len(find_legs(skeleton))}")


def _check_layer_meta(meta: dict, i: int, n_clips: int) -> None:
    """One layer's metadata: root, exclusions, threshold, per-clip tags, statistics, connectivity."""
    lm = meta["layers"][i]
    where = f"layer {i}"
    if _str(lm, "root", where) not in meta["skeleton"]["names"]:
        raise PartsError(f"{where}.root {_show(lm['root'])} is not a joint of the skeleton")
    _strings(_field(lm, "exclude", where), f"{where}.exclude")
    _number(lm, "threshold", where)
    tags = _list(lm, "tags", where, size=n_clips)
    for c, t in enumerate(tags):
        _strings(t, f"{where}.tags[{c}]")
    for stats in ("before", "after"):
        block = _field(lm, stats, where)
        if not isinstance(block, dict) or set(block) != set(STATS):
            raise PartsError(f"{where}.{stats} is not an object of {', '.join(STATS)}")
        for key in STATS:
            _int(block, key, f"{where}.{stats}", 0, 1 << 62)
    if "connectivity" in lm:
        _check_connectivity(lm["connectivity"], where, n_clips)
    if "plausibility" in lm:
        _check_plausibility_meta(lm["plausibility"], where)


def _check_layer(
    meta: dict, arrays: dict[str, np.ndarray], i: int, lengths: np.ndarray, window: int, n_joints: int
) -> np.ndarray:
    """One layer's arrays; returns its joints."""
    p = f"layers/{i}/"
    n_clips = lengths.size
    for stats in ("before", "after"):
        _finite(_array(arrays, p + f"coverage_{stats}", "f", (n_clips,)), p + f"coverage_{stats}", least=0.0)
    joints = _array(arrays, p + "joints", "i", (None,))
    _in_range(joints, 0, n_joints, p + "joints", "joints")
    if joints.size == 0 or np.unique(joints).size != joints.size:
        raise PartsError(f"array {p}joints is empty or repeats a joint")
    weights = _array(arrays, p + "weights", "f", joints.shape)
    _finite(weights, p + "weights", least=0.0)
    if not (weights.sum() > 0 and weights.max() <= MAX_WEIGHT):  # distances divide by the sum
        raise PartsError(f"array {p}weights is {_show(weights.tolist())}: each 0 to {MAX_WEIGHT:g}, not all 0")
    members = _array(arrays, p + "members", "i", (None,))
    if members.size == 0:
        raise PartsError(f"array {p}members is empty: the layer has no clips")
    _in_range(members, 0, n_clips, p + "members", "clips")
    _check_nodes(arrays, p, lengths, window)
    _check_level(arrays, p, n_clips)
    _finite(_array(arrays, p + "oms", "f", (n_clips, n_clips)), p + "oms", allow_inf=True)
    if "connectivity" in meta["layers"][i]:
        _finite(_array(arrays, p + "connectivity_curve", "f", (None, 3)), p + "connectivity_curve", least=0.0)
    if "plausibility" in meta["layers"][i]:
        pairs = _array(arrays, p + "plausibility_pairs", "i", (2, None))
        _in_range(pairs, 0, n_clips, p + "plausibility_pairs", "clips")
        depths = _array(arrays, p + "plausibility_depths", "f", (pairs.shape[1], len(MEASURES)))
        _finite(depths, p + "plausibility_depths", least=0.0)
    return joints


def _check_nodes(arrays: dict[str, np.ndarray], p: str, lengths: np.ndarray, window: int) -> None:
    """Nodes sorted by (clip, frame) inside their clips; transitions between nodes, whose blend
    windows fit in their clips."""
    node_clip = _array(arrays, p + "node_clip", "i", (None,))
    node_frame = _array(arrays, p + "node_frame", "i", node_clip.shape)
    n_nodes = node_clip.size
    _in_range(node_clip, 0, lengths.size, p + "node_clip", "clips")
    _in_range(node_frame, 0, lengths[node_clip] + 1, p + "node_frame", "frames of its clip")
    key = node_clip.astype(np.int64) * (1 << 41) + node_frame
    if n_nodes > 1 and not (key[1:] > key[:-1]).all():
        raise PartsError(f"array {p}node_clip/node_frame is not sorted by clip then frame without repeats")
    src = _array(arrays, p + "trans_src", "i", (None,))
    dst = _array(arrays, p + "trans_dst", "i", src.shape)
    _in_range(src, 0, n_nodes, p + "trans_src", "nodes")
    _in_range(dst, 0, n_nodes, p + "trans_dst", "nodes")
    t = p + "transitions/"
    for name in FLOAT_COLUMNS:
        column = _array(arrays, t + name, "f", src.shape)
        if name in ("x0", "z0"):  # where the blend puts the figure: a position
            _coordinates(column, t + name)
        else:
            _finite(column, t + name, least=0.0 if name in ("rms", "cost") else None)
    for name in INDEX_COLUMNS:
        if t + name in arrays:
            _array(arrays, t + name, "i", src.shape)
    src_clip = arrays.get(t + "src_clip", node_clip[src])
    dst_clip = arrays.get(t + "dst_clip", node_clip[dst])
    src_frame = arrays.get(t + "src_frame", node_frame[src])
    dst_frame = arrays.get(t + "dst_frame", node_frame[dst] - window)
    _in_range(src_clip, 0, lengths.size, t + "src_clip", "clips")
    _in_range(dst_clip, 0, lengths.size, t + "dst_clip", "clips")
    _in_range(src_frame, 0, lengths[src_clip] - window + 1, t + "src_frame", "blend starts in its clip")
    _in_range(dst_frame, 0, lengths[dst_clip] - window + 1, t + "dst_frame", "blend starts in its clip")


def _check_level(arrays: dict[str, np.ndarray], p: str, n_clips: int) -> None:
    """Clip-level costs, distances and predecessors: every finite distance's path, followed back
    through ``pred``, reaches its start (no predecessor cycle: ``MotionLevel.path`` would spin)."""
    if p + "level_cost" in arrays:
        _finite(_array(arrays, p + "level_cost", "f", (n_clips, n_clips)), p + "level_cost", allow_inf=True)
    else:
        pairs = _array(arrays, p + "level_cost_pairs", "i", (2, None))
        _in_range(pairs, 0, n_clips, p + "level_cost_pairs", "clips")
        _finite(_array(arrays, p + "level_cost_values", "f", (pairs.shape[1],)), p + "level_cost_values", least=0.0)
    dist = _array(arrays, p + "level_dist", "f", (n_clips, n_clips))
    _finite(dist, p + "level_dist", allow_inf=True, least=0.0)
    pred = _array(arrays, p + "level_pred", "i", (n_clips, n_clips))
    reach = np.isfinite(dist)
    np.fill_diagonal(reach, False)
    _in_range(np.where(reach, pred, 0), 0, n_clips, p + "level_pred", "clips")
    rows = np.arange(n_clips)[:, None]
    step = np.where(reach, pred, rows).astype(np.intp)  # the start is a fixed point
    offsets = rows * n_clips
    for _ in range(max(1, n_clips).bit_length()):  # 2**k steps after k squarings: past any path
        if (step == rows).all():
            break  # every path is back at its start (real paths take a few steps)
        step = step.reshape(-1)[step + offsets]
    if (step != rows).any():
        a, b = np.argwhere(step != rows)[0]
        raise PartsError(f"array {p}level_pred: the path from clip {a} to clip {b} never gets back to clip {a}")


def _check_plausibility_meta(block: object, where: str) -> None:
    """A child layer's plausibility bounds (one per measure, each above 0) and its samples per clip."""
    where += ".plausibility"
    bounds = _list(block, "bounds", where, size=len(MEASURES))
    if not all(_is_number(b) and math.isfinite(b) and b > 0 for b in bounds):
        raise PartsError(f"{where}.bounds is {_show(bounds)}, not {len(MEASURES)} finite numbers above 0 "
                         f"({', '.join(MEASURES)})")
    _int(block, "samples", where, 1, MAX_SEGMENT)


def _check_connectivity(conn: object, where: str, n_clips: int) -> None:
    where += ".connectivity"
    if _str(conn, "mode", where) not in CONNECTIVITY_MODES:
        raise PartsError(f"{where}.mode is {_show(conn['mode'])}, not one of {', '.join(CONNECTIVITY_MODES)}")
    for key in ("threshold", "ceiling", "height", "target", "reach"):
        _number(conn, key, where)
    for b in _list(conn, "bridges", where):
        if not isinstance(b, dict) or set(b) != {"clip_a", "frame_a", "clip_b", "frame_b", "rms"}:
            raise PartsError(f"{where}.bridges holds {_show(b)}, not a bridge")
        for key in ("clip_a", "clip_b"):
            _int(b, key, f"{where}.bridges", 0, n_clips - 1)
        for key in ("frame_a", "frame_b"):
            _int(b, key, f"{where}.bridges", 0, 1 << 40)
        _number(b, "rms", f"{where}.bridges")
    for x in _list(conn, "lost", where):
        if not isinstance(x, dict) or set(x) != {"clip", "component", "keep_at"}:
            raise PartsError(f"{where}.lost holds {_show(x)}, not a lost clip")
        _int(x, "clip", f"{where}.lost", 0, n_clips - 1)
        comp = _list(x, "component", f"{where}.lost")
        try:  # one array, not a Python check per clip: a large library's components are long
            clips = np.array(comp)
        except (ValueError, OverflowError):
            clips = np.array([None])
        if comp and (clips.dtype.kind != "i" or clips.ndim != 1 or clips.min() < 0 or clips.max() >= n_clips):
            raise PartsError(f"{where}.lost.component is {_show(comp)}, not a list of clips")
        if x["keep_at"] is not None:
            _number(x, "keep_at", f"{where}.lost")
