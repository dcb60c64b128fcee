"""The layered run-time controller: one playback track per layer, the thesis' switching rules,
synchronization, and composition of the pose.

A track is either *following* its parent (it shows the parent's motion) or *active* on its own
graph. Requests name a layer and candidate clips. Rule 1: a child may take over only when the
parent's current clip is in the child's graph. Rule 2: before a layer changes motion, its active
children first return to its clip and synchronize to its frame (time-warp within a bounded
rate, then a forced blend), deepest first. Everything is deterministic for a seed.

This class only wires the parts: ``requests`` (rules 1 and 2), ``playback`` (one frame of a
track), ``sync`` (the way back), ``compose`` (the pose), over the shared ``State``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from mlmg.errors import RequestError
from mlmg.graph.multilayer import MultiLayerGraph
from mlmg.runtime.controller import compose, modes, playback, requests
from mlmg.runtime.controller.events import EventLog
from mlmg.runtime.controller.outcome import RequestOutcome
from mlmg.runtime.controller.settings import Settings
from mlmg.runtime.controller.state import State
from mlmg.runtime.controller.status import LayerStatus
from mlmg.runtime.controller.track import Mode, Track
from mlmg.runtime.footlock import FootLock


class Controller:
    """Plays a multi-layered graph frame by frame; ``step()`` returns the composed pose."""

    def __init__(
        self,
        graph: MultiLayerGraph,
        start: str | int | None = None,
        *,
        frame: int | None = None,
        seed: int = 0,
        settings: Settings | None = None,
        event_limit: int | None = None,
    ):
        self.graph = graph
        self.settings = settings or Settings()
        self.rng = np.random.default_rng(seed)
        self.state = State(graph, self.settings, event_limit, self.rng)
        self.fps, self.window, self.root = self.state.fps, self.state.window, self.state.root
        self.tracks: list[Track] = self.state.tracks
        self.events: EventLog = self.state.events
        self.taken = self.state.taken  # (output frame of the blend's start, layer, edge)
        root_graph = graph.layers[self.root].graph
        present = root_graph.clips_present()
        clip = int(present[self.rng.integers(present.size)]) if start is None else self.state.clip_index(start)
        if clip not in present:
            names = ", ".join(graph.clip_names[c] for c in present)
            raise RequestError(f"clip {graph.clip_names[clip]!r} is not in the root graph; it has: {names}")
        nodes = root_graph.node_frame[root_graph.node_clip == clip]
        first = int(nodes[0]) if frame is None else int(frame)
        if not nodes[0] <= first <= nodes[-1]:
            raise RequestError(f"start frame {first} is outside the graph's frames {nodes[0]}..{nodes[-1]}")
        modes.start(self.state, self.tracks[self.root], clip, float(first))
        feet = graph.feet
        self.foot_lock = FootLock(graph.skeleton, feet.knee_range, self.fps) if self.settings.foot_lock else None
        self._shown: tuple[np.ndarray, np.ndarray] | None = None  # the last pose step() returned

    @property
    def time(self) -> float:
        return self.state.time

    @property
    def n_steps(self) -> int:
        return self.state.n_steps

    # --- requests ---------------------------------------------------------------------------

    def request(self, layer: str | int, clips: str | int | Sequence[str | int]) -> RequestOutcome:
        """Ask ``layer`` to play one of ``clips`` (names or indices). The outcome is QUEUED or
        REFUSED with the reason; a queued one is updated in place when it is settled."""
        li = self.state.layer_index(layer)
        items = [clips] if isinstance(clips, str) or not isinstance(clips, Iterable) else list(clips)
        return requests.request(self.state, li, [self.state.clip_index(c) for c in items])

    def release(self, layer: str | int) -> RequestOutcome:
        """Hand ``layer`` back to its parent: return to the parent's clip and synchronize."""
        return requests.release(self.state, self.state.layer_index(layer))

    # --- state ------------------------------------------------------------------------------

    def effective(self, li: int) -> tuple[int, float]:
        """The clip and frame a layer shows: its own if active, else its parent's."""
        return self.state.effective(li)

    def active(self, li: int) -> bool:
        return self.tracks[li].mode is not Mode.FOLLOW

    def arrived(self, li: int) -> bool:
        """True once a layer's last request is answered: it plays the clip it was asked for."""
        track = self.tracks[li]
        if track.pending is not None or track.blend is not None:
            return False
        return track.mode is Mode.FOLLOW or (track.mode is Mode.PLAY and track.arrived)

    def status(self) -> dict[str, LayerStatus]:
        """Each layer's status, by layer name."""
        names = self.state.clip_names
        out = {}
        for li, track in enumerate(self.tracks):
            clip, frame = self.effective(li)
            pending = None if track.pending is None else tuple(names[c] for c in track.pending.targets)
            out[self.graph.layers[li].name] = LayerStatus(
                track.mode, names[clip], int(frame), track.blend is not None, pending, len(track.plan)
            )
        return out

    def transition_rms(self) -> list[float]:
        """The RMS point error of every transition taken so far, in skeleton units."""
        return [float(self.graph.layers[li].graph.transitions.rms[e]) for _, li, e in self.taken]

    def blend_boundaries(self) -> list[int]:
        """Output frames where a blend started or ended."""
        return sorted({f for start, _, _ in self.taken for f in (start, start + self.window)})

    # --- stepping ---------------------------------------------------------------------------

    def step(self) -> tuple[np.ndarray, np.ndarray]:
        """Advance one frame; the composed local rotations (J, 4) and translations (J, 3)."""
        state = self.state
        for li in reversed(state.order):  # children settle before their parents decide
            requests.handle_pending(state, li)
        for li in state.order:
            track = self.tracks[li]
            if track.mode is not Mode.FOLLOW:
                playback.advance(state, track)
        state.n_steps += 1
        rot, trans = compose.pose(state)
        if self.foot_lock is not None:
            self.foot_lock.apply(rot, trans, compose.foot_contact(state))
        self._shown = (rot, trans)
        return rot, trans

    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The pose shown now (the last ``step()``'s, feet locked; before any step, the start pose):
        each joint from the deepest active layer that owns it."""
        if self._shown is None:
            return compose.pose(self.state)
        return self._shown[0].copy(), self._shown[1].copy()
