"""The layered run-time controller: one playback track per layer, the thesis' switching rules,
synchronization, and composition of the pose.

A track is either *following* its parent (it shows the parent's motion) or *active* on its own
graph. Requests name a layer and candidate clips. Rule 1: a child may take over only when the
parent's current clip is in the child's graph. Rule 2: before a layer changes motion, its active
children first return to its clip and synchronize to its frame (time-warp within a bounded
rate, then a forced blend), deepest first. Everything is deterministic for a seed.

This class only wires the parts: ``requests`` (rules 1 and 2), ``playback`` (one frame of a
track), ``sync`` (the way back), ``compose`` (the pose), over the shared ``State``, and steps
through a ``Batch`` (the flat kernel).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

import numpy as np

from mlmg.errors import RequestError
from mlmg.graph.multilayer import MultiLayerGraph
from mlmg.runtime.controller import modes, requests
from mlmg.runtime.controller.batch import Batch
from mlmg.runtime.controller.events import EventLog
from mlmg.runtime.controller.outcome import RequestOutcome
from mlmg.runtime.controller.settings import Settings
from mlmg.runtime.controller.state import State
from mlmg.runtime.controller.status import LayerStatus
from mlmg.runtime.controller.track import Mode, Track
from mlmg.runtime.steering.goal import Goal, Stick
from mlmg.runtime.steering.planner import SteerGraph
from mlmg.runtime.steering.root import world_root
from mlmg.runtime.steering.steerer import Steerer


class Controller:
    """Plays a multi-layered graph frame by frame; ``step()`` returns the composed pose.

    Its steps run in the flat kernel of ``kernels`` whenever they only play on, and in the Python
    code of ``playback`` when something is decided; ``ReferenceController`` runs the Python code
    (and the numpy composition) every frame. Given a ``batch``, it is one row of many (a Crowd)."""

    def __init__(
        self,
        graph: MultiLayerGraph,
        start: str | int | None = None,
        *,
        frame: int | None = None,
        seed: int = 0,
        settings: Settings | None = None,
        event_limit: int | None = None,
        batch: Batch | None = None,
    ):
        self.graph = graph
        self.settings = settings or (batch.settings if batch is not None else Settings())
        if batch is not None and (batch.settings != self.settings or batch.graph is not graph):
            raise ValueError("a controller in a batch plays the batch's graph with the batch's settings")
        self._batch = batch if batch is not None else Batch(graph, self.settings)
        self.rng = np.random.default_rng(seed)
        self._state = State(graph, self.settings, event_limit, self.rng, self._batch.frames)
        self.fps, self.window, self.root = self._state.fps, self._state.window, self._state.root
        self.events: EventLog = self._state.events
        self.taken = self._state.taken  # (output frame of the blend's start, layer, edge)
        self.taken_frames = self._state.taken_frames  # how many frames each of those blended
        self.fades = self._state.fades  # (output frame of a part's fade's first, layer, frames): in or out
        root_graph = graph.layers[self.root].graph
        present = root_graph.clips_present()
        clip = int(present[self.rng.integers(present.size)]) if start is None else self._state.clip_index(start)
        if clip not in present:
            names = ", ".join(graph.clip_names[c] for c in present)
            raise RequestError(f"clip {graph.clip_names[clip]!r} is not in the root graph; it has: {names}")
        nodes = root_graph.node_frame[root_graph.node_clip == clip]
        first = int(nodes[0]) if frame is None else int(frame)
        if not nodes[0] <= first <= nodes[-1]:
            raise RequestError(f"start frame {first} is outside the graph's frames {nodes[0]}..{nodes[-1]}")
        modes.start(self._state, self._state.tracks[self.root], clip, float(first))
        self._slot = self._batch.add(self._state)
        self._state.steering = Steerer()  # where the root goes (runtime/steering), off until a goal is set

    @property
    def state(self) -> State:
        """The shared state: its tracks are views of the character's row, so what a caller
        changes there is what the next step plays (and reading changes nothing)."""
        return self._state

    @property
    def tracks(self) -> list[Track]:
        return self._state.tracks

    @property
    def frames_played(self) -> np.ndarray:
        """Whole-body frames shown per clip so far (a view of the character's row)."""
        return self._state.row.played[0]

    @property
    def time(self) -> float:
        return self.n_steps / self.fps

    @property
    def n_steps(self) -> int:
        return self._state.n_steps

    # --- requests ---------------------------------------------------------------------------

    def request(self, layer: str | int, clips: str | int | Sequence[str | int]) -> RequestOutcome:
        """Ask ``layer`` to play one of ``clips`` (names or indices). The outcome is QUEUED or
        REFUSED with the reason; a queued one is updated in place when it is settled."""
        state = self.state
        return requests.request(state, state.layer_index(layer), _clip_indices(state, clips))

    def request_together(
        self, asks: Mapping[str | int, str | int | Sequence[str | int]]
    ) -> dict[int, RequestOutcome]:
        """Ask parts side by side (``{"Left-Arm": "WAVE clips", "Right-Arm": ...}``, names or
        indices) in this one frame, their clips chosen together (``siblings``): each outcome as
        :meth:`request` gives it, by layer index. A RequestError if two of them nest or share joints."""
        state = self.state
        indices = {state.layer_index(layer): _clip_indices(state, clips) for layer, clips in asks.items()}
        if len(indices) < len(asks):
            raise RequestError("layers asked together must be different layers")
        return requests.request_together(state, indices)

    def early_fits(self, layer: str | int, clips: str | int | Sequence[str | int]) -> bool:
        """Would a request of part ``layer`` for ``clips`` (as for :meth:`request`), sent now while
        its parent is still on its way, take a way no rougher than once the parent arrives
        (requests.early_fits)?"""
        state = self._state
        return requests.early_fits(state, state.layer_index(layer), _clip_indices(state, clips))

    def release(self, layer: str | int) -> RequestOutcome:
        """Hand ``layer`` back to its parent: return to the parent's clip and synchronize."""
        state = self.state
        return requests.release(state, state.layer_index(layer))

    # --- state ------------------------------------------------------------------------------

    def effective(self, li: int) -> tuple[int, float]:
        """The clip and frame a layer shows: its own if active, else its parent's."""
        return self._state.effective(li)

    def active(self, li: int) -> bool:
        return self._state.tracks[li].mode is not Mode.FOLLOW

    def arrived(self, li: int) -> bool:
        """True once a layer's last request is answered: it plays the clip it was asked for (a
        loop's blend within what it was asked for counts)."""
        track = self._state.tracks[li]
        if track.pending is not None:
            return False
        return track.mode is Mode.FOLLOW or (track.mode is Mode.PLAY and track.arrived)

    def status(self) -> dict[str, LayerStatus]:
        """Each layer's status, by layer name."""
        state = self._state
        names = state.clip_names
        out = {}
        for li, track in enumerate(state.tracks):
            clip, frame = self.effective(li)
            pending = None if track.pending is None else tuple(names[c] for c in track.pending.targets)
            out[self.graph.layers[li].name] = LayerStatus(
                track.mode, names[clip], int(frame), track.blend is not None, pending, len(track.plan)
            )
        return out

    def transition_rms(self) -> list[float]:
        """The RMS point error of every transition taken so far, in skeleton units."""
        return list(self._state.taken_rms)

    def _blends(self) -> list[tuple[int, int]]:
        """(output frame where it started, frames) of each blend: a transition's, or a part's fade
        into or out of its parent's motion."""
        transitions = [(start, n) for (start, _, _), n in zip(self.taken, self.taken_frames, strict=True)]
        return transitions + [(s, n) for s, _, n in self.fades]

    def blend_mask(self, frames: int) -> np.ndarray:
        """(frames,) True on the output frames shown inside a blend of any layer."""
        mask = np.zeros(frames, dtype=bool)
        for start, length in self._blends():
            mask[start : start + length] = True
        return mask

    def blend_boundaries(self) -> list[int]:
        """Output frames where a blend started or ended."""
        return sorted({f for start, length in self._blends() for f in (start, start + length)})

    # --- steering (runtime/steering: only the root layer's choices and its heading) ----------

    @property
    def steering(self) -> Steerer:
        """This character's steering (its goal, its heading warp), held on its state."""
        steering = self._state.steering
        assert steering is not None  # made with the controller
        return steering

    def set_goal(self, goal: Goal | None) -> None:
        """Steer the root toward ``goal`` (a PointGoal, PathGoal, HeadingGoal or Stick) from the
        next step on, choosing among the Full-Body clips asked; None stops steering."""
        self.steering.set_goal(self.state, goal)

    def steer(self, direction: tuple[float, float], speed: float) -> None:
        """A live stick: go along ``direction`` (x, z in the world) at ``speed`` (0 stands)."""
        dx, dz = direction
        norm = float(np.hypot(dx, dz))
        self.set_goal(Stick((dx / norm, dz / norm) if norm > 0 else (0.0, 0.0), speed if norm > 0 else 0.0))

    def goal_reached(self) -> bool:
        """True once the last goal is reached (stopped in a standing clip, for a stop)."""
        return self.steering.reached

    def root_position(self) -> tuple[float, float]:
        """The root's ground point (x, z) in the world, in the graph's units."""
        return self._root()[:2]

    def root_heading(self) -> float:
        """Which way the root faces, radians about +Y (0 faces +Z)."""
        return self._root()[2]

    def _root(self) -> tuple[float, float, float]:
        sg = SteerGraph.of(self.graph)
        return world_root(sg.traj, self._state.tracks[self.root], sg.table, self.settings.blending == "inertialize")

    def _steer(self) -> None:
        """The steering's decisions for the step about to be made."""
        if self.steering.active:
            self.steering.before_step(self.state)

    # --- stepping ---------------------------------------------------------------------------

    def step(self) -> tuple[np.ndarray, np.ndarray]:
        """Advance one frame; the composed local rotations (J, 4) and translations (J, 3)."""
        self._steer()
        self._batch.step_one(self._slot.row)
        return self.pose()

    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The pose shown now (the last ``step()``'s, feet locked; before any step, the start pose):
        each joint from the deepest active layer that owns it."""
        return self._state.row.out_rot[0].copy(), self._state.row.out_trans[0].copy()


def _clip_indices(state: State, clips: str | int | Sequence[str | int]) -> list[int]:
    """One clip or several, by name or index, as indices (a RequestError for an unknown one)."""
    items = [clips] if isinstance(clips, str) or not isinstance(clips, Iterable) else list(clips)
    return [state.clip_index(c) for c in items]
