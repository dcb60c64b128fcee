"""What each layer played when, made from a run's event log alone: the lanes of `mlmg plot
timeline` (from ``NAME.events.json``) and the ones the viewer draws live (``static/timeline.js``
makes the same from the events it is sent, by the same rules).

A layer's lane is the clip it shows over time: its own clip while it plays its own motion, its
parent's while it follows. It changes at ``start``, ``take-over`` and ``fade-in`` (the clip the
event names), at a transition's blend end (the event's ``to``, ``blend`` seconds after it: the
controller shows the source clip until then) and at ``release`` (back to the parent). Blends are
the spans ``blend`` seconds long from the events that start one; ``command`` events are the flags.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field

from mlmg.errors import LocatedError, MlmgError
from mlmg.fileio import read_input
from mlmg.graph.layer_tree import LayerTree
from mlmg.names import shortened

EVENTS_KIND = "mlmg events"
EVENTS_VERSION = 2  # 1: no kind, version, layers, fps or seconds (events and metrics only)
MAX_EVENTS_BYTES = 64 << 20  # a 10-minute run logs a few MB
MAX_SECONDS = 1e7
TAKES_CLIP = ("start", "take-over", "fade-in")  # the layer shows the event's clip from here
BLENDS = ("transition", "fade-in", "forced-blend", "sync-blend", "fade-out")  # start a blend of ``blend`` seconds


class EventsFileError(LocatedError):
    """An events file that cannot be read, is not one mlmg wrote, or is damaged."""


@dataclass(frozen=True)
class Segment:
    """A clip shown from ``start`` to ``end`` (seconds): ``own`` while the layer plays its own motion."""

    start: float
    end: float
    clip: str
    own: bool


@dataclass(frozen=True)
class Blend:
    """A blend shown from ``start`` to ``end``: ``own`` is the layer's, else its parent's (followed)."""

    start: float
    end: float
    own: bool


@dataclass(frozen=True)
class Lane:
    name: str
    segments: list[Segment] = field(default_factory=list)
    blends: list[Blend] = field(default_factory=list)


@dataclass(frozen=True)
class Flag:
    """A command as it started."""

    time: float
    text: str


@dataclass(frozen=True)
class Timeline:
    """One lane per layer in hierarchy order (depth first), the commands, the run's length."""

    lanes: list[Lane]
    commands: list[Flag]
    seconds: float


def timeline(layers: list[tuple[str, int]], events: list[dict], seconds: float) -> Timeline:
    """The lanes of a run of ``seconds`` whose layers are ``(name, parent index)`` and whose log
    is ``events`` (dicts as :meth:`Event.as_dict` makes them, in the order logged)."""
    index = {name: i for i, (name, _) in enumerate(layers)}
    parents = [p for _, p in layers]
    own: list[list[tuple[float, str | None]]] = [[(0.0, None)] for _ in layers]  # (from, own clip or None)
    blends: list[list[tuple[float, float]]] = [[] for _ in layers]
    pending: list[tuple[float, str] | None] = [None] * len(layers)  # a transition's switch, at its blend end
    commands = []
    for e in events:
        li, t, kind = index[e["layer"]], float(e["time"]), e["event"]
        switch = pending[li]
        if switch is not None and switch[0] <= t:
            own[li].append(switch)
            pending[li] = None
        if kind == "command":
            commands.append(Flag(t, e.get("detail", "")))
        if kind in BLENDS and e.get("blend", 0.0) > 0:
            blends[li].append((t, min(t + float(e["blend"]), seconds)))
        if kind in TAKES_CLIP:
            own[li].append((t, e["clip"]))
        elif kind == "transition":
            pending[li] = (t + float(e.get("blend", 0.0)), e["to"])
        elif kind == "release":
            pending[li] = None  # a blend under way ends with it
            own[li].append((t, None))
    for li, switch in enumerate(pending):
        if switch is not None and switch[0] < seconds:
            own[li].append(switch)
    resolved: list[list[Segment]] = [[] for _ in layers]
    shared: list[list[Blend]] = [[] for _ in layers]
    for li in _depth_first(parents):
        p = parents[li]
        for start, end, clip in _pieces(own[li], seconds):
            if clip is not None:
                resolved[li].append(Segment(start, end, clip, True))
            elif p >= 0:
                resolved[li] += [Segment(max(s.start, start), min(s.end, end), s.clip, False)
                                 for s in resolved[p] if s.end > start and s.start < end]  # fmt: skip
                shared[li] += [Blend(max(b.start, start), min(b.end, end), False)
                               for b in shared[p] if b.end > start and b.start < end]  # fmt: skip
        shared[li] = sorted(shared[li] + [Blend(s, e, True) for s, e in blends[li]], key=lambda b: b.start)
    lanes = [Lane(layers[li][0], _merged(resolved[li]), shared[li]) for li in _depth_first(parents)]
    return Timeline(lanes, commands, seconds)


def _depth_first(parents: list[int]) -> list[int]:
    """The layers root first, each followed by its subtree (children in index order)."""
    order, stack = [], [i for i, p in enumerate(parents) if p < 0]
    while stack:
        li = stack.pop()
        order.append(li)
        stack += [c for c in reversed(range(len(parents))) if parents[c] == li]
    return order


def _pieces(changes: list[tuple[float, str | None]], seconds: float) -> list[tuple[float, float, str | None]]:
    """Piecewise-constant spans of what a layer plays itself, the last change at a time winning."""
    out = []
    for (start, clip), (end, _) in zip(changes, [*changes[1:], (seconds, None)], strict=True):
        if end > start:
            out.append((start, min(end, seconds), clip))
    return out


def _merged(segments: list[Segment]) -> list[Segment]:
    """Neighbours showing the same clip the same way as one segment (a loop is one bar)."""
    out: list[Segment] = []
    for s in sorted(segments, key=lambda s: s.start):
        if s.end <= s.start:
            continue
        if out and out[-1].clip == s.clip and out[-1].own == s.own and math.isclose(out[-1].end, s.start):
            out[-1] = Segment(out[-1].start, s.end, s.clip, s.own)
        else:
            out.append(s)
    return out


# --- the events file ---------------------------------------------------------------------------


def events_document(
    layers: list[tuple[str, int]], fps: float, seconds: float, events: list[dict], **extra: object
) -> dict:
    """An events file's content: what the timeline needs (the layers, the run's length, the
    events) and ``extra`` (a run's metrics and problems)."""
    return {
        "kind": EVENTS_KIND,
        "version": EVENTS_VERSION,
        "fps": fps,
        "seconds": round(seconds, 4),
        "layers": [{"name": name, "parent": parent} for name, parent in layers],
        **extra,
        "events": events,
    }


def read_timeline(path: str | os.PathLike[str]) -> Timeline:
    """The timeline of an events file, every field it uses checked first (EventsFileError)."""
    shown = os.fspath(path)
    try:
        data = read_input(path, limit=MAX_EVENTS_BYTES, error=EventsFileError, what="an events file")
    except OSError as exc:
        raise EventsFileError(f"cannot read the file: {exc.strerror}", shown) from None
    try:
        doc = json.loads(data.decode("utf-8"))
    except UnicodeDecodeError:
        raise EventsFileError("not UTF-8 text, so not an events file mlmg wrote", shown) from None
    except json.JSONDecodeError as exc:
        raise EventsFileError(f"not JSON: line {exc.lineno} column {exc.colno}: {exc.msg}", shown) from None
    except RecursionError:
        raise EventsFileError("JSON nested too deeply for an events file", shown) from None
    return _checked(doc, shown)


def _checked(doc: object, shown: str) -> Timeline:
    def fail(message: str) -> EventsFileError:
        return EventsFileError(message, shown)

    if not isinstance(doc, dict) or not isinstance(doc.get("events"), list):
        raise fail("not an mlmg events file (`mlmg run` writes one beside its motion: NAME.events.json)")
    version = doc.get("version")
    if "kind" not in doc and version is None:
        raise fail("an events file of an older mlmg (no layers or run length in it): run the script again to plot it")
    if doc.get("kind") != EVENTS_KIND or not _is_int(version):
        kind = _short(doc.get("kind"))
        raise fail(f"not an mlmg events file: 'kind' is {kind}, expected {EVENTS_KIND!r} and a version")
    if version > EVENTS_VERSION:
        raise fail(f"written by a newer mlmg (events version {version}; this one reads up to {EVENTS_VERSION})")
    seconds = doc.get("seconds")
    if not _is_number(seconds) or not 0 <= seconds <= MAX_SECONDS:
        raise fail(f"'seconds' is {_short(seconds)}, expected the run's length: a number from 0 to {MAX_SECONDS:g}")
    layers = _layers(doc.get("layers"), fail)
    names = {name for name, _ in layers}
    events = doc["events"]
    last = 0.0
    for i, e in enumerate(events):
        where = f"events[{i}]"
        if not isinstance(e, dict):
            raise fail(f"{where} is {_short(e)}, expected an object")
        t = e.get("time")
        if not _is_number(t) or not last <= t <= seconds:
            raise fail(f"{where}.time is {_short(t)}, expected a number from the event before's ({last:g}) "
                       f"to the run's length ({seconds:g})")  # fmt: skip
        last = t
        if e.get("layer") not in names:
            raise fail(f"{where}.layer is {_short(e.get('layer'))}, not one of the file's layers")
        for key in ("clip", "event") + (("to",) if e.get("event") == "transition" else ()):
            if not isinstance(e.get(key), str):
                raise fail(f"{where}.{key} is {_short(e.get(key))}, expected a string")
        blend = e.get("blend", 0.0)
        if not _is_number(blend) or blend < 0:
            raise fail(f"{where}.blend is {_short(blend)}, expected seconds (a number >= 0)")
        if not isinstance(e.get("detail", ""), str):
            raise fail(f"{where}.detail is {_short(e.get('detail'))}, expected a string")
    return timeline(layers, events, float(seconds))


def _layers(value: object, fail) -> list[tuple[str, int]]:  # noqa: ANN001 - the caller's error maker
    if not isinstance(value, list) or not value:
        raise fail(f"'layers' is {_short(value)}, expected a list of the run's layers")
    out = []
    for i, layer in enumerate(value):
        name = layer.get("name") if isinstance(layer, dict) else None
        parent = layer.get("parent") if isinstance(layer, dict) else None
        if not isinstance(name, str) or not _is_int(parent):
            raise fail(f"layers[{i}] is {_short(layer)}, expected {{\"name\": ..., \"parent\": index or -1}}")
        out.append((name, int(parent)))
    if len({name for name, _ in out}) < len(out):
        raise fail("'layers' names a layer twice")
    try:
        LayerTree.from_parents([p for _, p in out])
    except MlmgError as exc:
        raise fail(f"'layers': {exc}") from None
    return out


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _short(value: object) -> str:
    """A value as a message shows it: JSON, one short line."""
    return shortened(json.dumps(value))
