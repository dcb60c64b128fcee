"""What the controller's parts share: the graph and its features, the settings, one track per
layer, the motion clock and the run log. The tracks and the clock are views of the character's
row (``rows``): its own until a batch takes it in (``bind``)."""

from __future__ import annotations

import numbers
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from mlmg.errors import RequestError
from mlmg.graph.multilayer import MultiLayerGraph
from mlmg.runtime.controller import rows
from mlmg.runtime.controller.blend_cache import TransitionFrames
from mlmg.runtime.controller.events import Event, EventLog
from mlmg.runtime.controller.features import GraphFeatures
from mlmg.runtime.controller.kernels import Rows
from mlmg.runtime.controller.settings import Settings
from mlmg.runtime.controller.track import Blend, Mode, Track

if TYPE_CHECKING:
    from mlmg.runtime.steering.steerer import Steerer


class State:
    """The shared state of one controller; the functions of ``requests``, ``playback``,
    ``sync`` and ``compose`` act on it."""

    def __init__(
        self,
        graph: MultiLayerGraph,
        settings: Settings,
        event_limit: int | None,
        rng: np.random.Generator,
        transition_frames: TransitionFrames | None = None,
    ):
        self.graph = graph
        self.settings = settings
        self.rng = rng  # the controller's seeded draws (start clip, loop variety)
        self.features = GraphFeatures.of(graph)
        self.searches = self.features.searches
        self.fps = graph.fps
        self.window = graph.window
        self.root = graph.root_layer
        self.order = [int(i) for i in graph.tree.order]
        self.parents = [int(p) for p in graph.tree.parents]
        self.clip_names = graph.clip_names
        self.tables = self.features.tables(graph)
        self.row = rows.allocate(self.tables, 1)  # this character's row of every array of Rows
        self.tracks = [Track(self, li, self.row.tracks[0, li]) for li in range(len(graph.layers))]
        self.events = EventLog(event_limit)
        if transition_frames is None:  # a batch's characters share theirs
            transition_frames = TransitionFrames(graph, settings.blending, settings.inertia_halflife)
        self.transition_frames = transition_frames
        self.kept: frozenset[int] = frozenset()  # children that keep their motion (keep_compatible)
        self.taken: list[tuple[int, int, int]] = []  # (output frame of the blend's start, layer, edge)
        self.fades: list[tuple[int, int, int]] = []  # (output frame of a fade's first, layer, frames): in or out
        self.taken_rms: list[float] = []  # the RMS of each, as taken (a transition started early has its own)
        self.taken_frames: list[int] = []  # how many frames each blended (blend_length)
        self.steering: Steerer | None = None  # where the root goes (runtime/steering; the controller's)

    def bind(self, row: Rows) -> None:
        """Make ``row`` (views of one row, rows.view), holding this character's values, its row."""
        self.row = row
        for li, track in enumerate(self.tracks):
            track.fields = row.tracks[0, li]

    @property
    def n_steps(self) -> int:
        return int(self.row.steps[0])

    @n_steps.setter
    def n_steps(self, n: int) -> None:
        self.row.steps[0] = n

    @property
    def time(self) -> float:
        return self.n_steps / self.fps

    def show_blend(self, li: int, blend: Blend) -> None:
        """Layer ``li``'s new blend's frames into the row's slot, where the kernels read them (only
        the joints the layer's composition reads: tables.slot_joints), and its clips' rhythms."""
        joints = self.tables.slot_joints[li]
        at = slice(int(self.tables.slot_offset[li]), int(self.tables.slot_offset[li]) + joints.size)
        self.row.slot_rot[0, : blend.frames, at] = blend.rotations[:, joints]
        self.row.slot_trans[0, : blend.frames, at] = blend.translations[:, joints]
        edges = self.graph.layers[li].graph.transitions
        self.tables.fill((int(edges.src_clip[blend.edge]), int(edges.dst_clip[blend.edge])))

    def owner(self, li: int) -> Track:
        """The track that actually plays for layer ``li`` (itself, or the ancestor it follows)."""
        track = self.tracks[li]
        while track.mode is Mode.FOLLOW:
            track = self.tracks[self.parents[track.layer]]
        return track

    def effective(self, li: int) -> tuple[int, float]:
        """The clip and frame a layer shows: its own if active, else its parent's."""
        track = self.owner(li)
        return track.clip, track.frame

    def head_shift(self, track: Track) -> int:
        """Frames (<= 0) before its stored frame at which the next transition of ``track`` starts:
        early (:meth:`early_shift`), or else with the lead of a cross-fade longer than a window
        (``adaptive_blends``, blend_length; inertialization's pace is its half-life). A returning
        part takes none: until its transition's window it may still blend into its parent at
        once (sync_blend), which a lead would forgo (slower returns: docs/benchmarks.md)."""
        if not track.plan:
            return 0
        early = self.early_shift(track)
        if early < 0 or not self.settings.adaptive_blends or self.settings.blending != "crossfade":
            return early
        if track.mode is not Mode.PLAY:
            return 0
        return -self.features.blend_lengths.lead(track.layer, track.plan[0])

    def early_shift(self, track: Track) -> int:
        """Frames (<= 0) before its stored frame at which the next transition of ``track`` may
        start with its window slid back: only the last transition of a request's path (``early_start``)."""
        if not self.settings.early_start or track.mode is not Mode.PLAY or track.arrived or len(track.plan) != 1:
            return 0
        return self.features.basins.earliest(track.layer, track.plan[0])

    def destination(self, li: int) -> int:
        """The clip layer ``li`` is heading for: the target of the plan its owner follows (its
        home), or the clip it shows when it has none."""
        track = self.owner(li)
        return track.home if track.mode is Mode.PLAY and track.home >= 0 else track.clip

    def log(self, li: int, event: str, detail: str = "", *, to: int = -1, blend_frames: int = 0) -> None:
        """Log ``event`` of layer ``li`` now; a blend's start gives its length from this frame on
        (``blend_frames``) and a transition the clip it goes to (``to``)."""
        clip, frame = self.effective(li)
        name, blend = self.clip_names[to] if to >= 0 else "", round(blend_frames / self.fps, 4)
        self.events.append(Event(round(self.time, 4), self.graph.layers[li].name, self.clip_names[clip], int(frame),
                                 event, detail, name, blend))  # fmt: skip

    def layer_index(self, layer: str | int) -> int:
        """A layer by name (any case) or index; a RequestError for an index out of range."""
        return _index(layer, len(self.graph.layers), "layer", self.graph.layer_index)

    def clip_index(self, clip: str | int) -> int:
        """A clip by name (any case) or index (a numpy integer too); a RequestError if out of range."""
        return _index(clip, len(self.clip_names), "clip", self.graph.clip_index)


def _index(value: object, n: int, what: str, by_name: Callable[[str], int]) -> int:
    if isinstance(value, str):
        return by_name(value)
    if isinstance(value, numbers.Integral) and not isinstance(value, bool):
        if 0 <= int(value) < n:
            return int(value)
        raise RequestError(f"{what} index {int(value)} is out of range: the graph has {n} {what}s (0..{n - 1})")
    raise RequestError(f"a {what} is a name or an index, not {value!r}")
