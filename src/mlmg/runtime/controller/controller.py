"""The layered run-time controller: one playback track per layer, the thesis' switching rules,
synchronization, and composition of the pose.

A track is either *following* its parent (it shows the parent's motion) or *active* on its own
graph. Requests name a layer and candidate clips. Rule 1: a child may take over only when the
parent's current clip is in the child's graph. Rule 2: before a layer changes motion, its active
children first return to its clip and synchronize to its frame (time-warp within a bounded
rate, then a forced blend), deepest first. Everything is deterministic for a seed.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from mlmg.errors import RequestError
from mlmg.graph.multilayer import MultiLayerGraph
from mlmg.motion import quat
from mlmg.motion.alignment import compose
from mlmg.motion.clip import cloud_mask, layer_points
from mlmg.runtime.blend import align_root, blend_poses, inertialize_poses, source_weights
from mlmg.runtime.search import LayerSearch, Plan
from mlmg.runtime.splice import ClipRhythm, posture_rotation, timing_rate

FOLLOW, PLAY, RETURN, SYNC, FADE = "follow", "play", "return", "sync", "fade"
LOOP_LOOKAHEAD = 1.0  # seconds before a clip's last graph node at which its loop is planned
BLEND_CACHE_SIZE = 512  # transitions whose blended frames are kept
MISSED_SYNC_SECONDS = 5.0  # what a return landing costs when the parent will have left by then


@dataclass
class Event:
    """One line of the run log: motion time, layer, clip, frame and what happened."""

    time: float
    layer: str
    clip: str
    frame: int
    event: str
    detail: str = ""

    def as_dict(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if v != "" or k != "detail"}


class EventLog:
    """The run log. Readers keep an absolute position (``end``) and ask for what came
    ``since`` it, so a long-lived log (a browser session) can drop its oldest entries
    (``limit``) without moving anyone's place."""

    def __init__(self, limit: int | None = None):
        self.limit = limit
        self._items: list[Event] = []
        self._dropped = 0

    def append(self, event: Event) -> None:
        self._items.append(event)
        if self.limit is not None and len(self._items) > self.limit:
            cut = len(self._items) - self.limit // 2
            del self._items[:cut]
            self._dropped += cut

    @property
    def end(self) -> int:
        """How many events were ever logged: the position after the newest."""
        return self._dropped + len(self._items)

    def since(self, position: int) -> list[Event]:
        return self._items[max(0, position - self._dropped) :]

    def __iter__(self):  # noqa: ANN204 - an iterator of Event
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)

    def __getitem__(self, index):  # noqa: ANN001, ANN204 - list indexing over the kept events
        return self._items[index]


@dataclass
class RequestResult:
    accepted: bool
    reason: str = ""


@dataclass
class Settings:
    """Tunable behaviour: the thesis' rules with bounded synchronization, plus options beyond it.

    Each option beyond the thesis is on by default because it measured better (benchmarks/):
    ``keep_compatible`` shortens a parent change under an active child and lowers hand and head
    jitter; ``sync_blend`` lets a returning part blend into its parent's motion the moment the two
    are as close as a transition of the graph must be, rather than only after time-warping to the
    parent's exact frame (the part is synchronized before the parent moves on either way, in half
    the time); the splice corrections cut hand and head jitter by about a quarter and halve how far
    the chest strays from the body's heading. ``Settings(keep_compatible=False, sync_blend=False,
    splice_posture=False, splice_timing=False)`` is the thesis' plain behaviour.
    """

    min_rate: float = 0.8
    max_rate: float = 1.25
    return_seconds: float = 3.0  # longest return + time-warp before a forced blend
    keep_compatible: bool = True  # keep a child's motion across a parent change when it fits (measured better)
    keep_oms_bound: float = 1.25  # ... if its OMS to the new parent clip <= bound x to the current one
    request_timeout: float = 10.0  # seconds a request may wait for a path before it is refused
    splice_posture: bool = True  # a part keeps its posture relative to the body's heading (Heck 2006)
    splice_timing: bool = True  # a periodic part follows the parent's rhythm (Heck 2006)
    blending: str = "crossfade"  # or "inertialize": the destination plays at once, the offset fades
    sync_blend: bool = True  # a returning part blends into its parent as soon as a transition would be good
    child_choice: str = "oms"  # or "path": a child takes the nearest candidate, ignoring OMS (thesis baseline)

    def __post_init__(self) -> None:
        if self.child_choice not in ("oms", "path"):
            raise RequestError(f"child_choice must be 'oms' or 'path', not {self.child_choice!r}")
        if self.blending not in ("crossfade", "inertialize"):
            raise RequestError(f"blending must be 'crossfade' or 'inertialize', not {self.blending!r}")
        if not 0 < self.min_rate <= 1 <= self.max_rate:
            raise RequestError("time-warp rates must satisfy 0 < min_rate <= 1 <= max_rate")


@dataclass
class _Blend:
    rotations: np.ndarray
    translations: np.ndarray
    edge: int
    t: int = 0


@dataclass
class _Track:
    layer: int
    mode: str = FOLLOW
    clip: int = -1
    frame: float = 0.0
    rate: float = 1.0
    align: tuple[float, float, float] = (0.0, 0.0, 0.0)  # root only: theta, x0, z0
    plan: list[int] = field(default_factory=list)
    blend: _Blend | None = None
    home: int = -1
    pending: np.ndarray | None = None
    pending_since: float = 0.0
    fade_t: int = 0
    return_since: float = 0.0
    sync_checked: float = -1.0  # the parent frame expected on the next sync step
    sync_hops: int = 0
    arrived: bool = True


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
        self.fps = graph.fps
        self.window = graph.window
        self.searches = [LayerSearch(lg.graph, self.fps, level=lg.level) for lg in graph.layers]
        self.order = [int(i) for i in graph.tree.order]
        self.root = graph.root_layer
        self.tracks = [_Track(layer=i) for i in range(len(graph.layers))]
        self.events = EventLog(event_limit)
        self.rhythms = [ClipRhythm(clip) for clip in graph.clips]
        self._clouds: dict[tuple[int, int], np.ndarray] = {}  # (layer, clip) -> point cloud, made lazily
        self._cloud_weights = [lg.weights[cloud_mask(graph.skeleton, lg.layer)] for lg in graph.layers]
        self._kept: frozenset[int] = frozenset()
        self._blend_cache: OrderedDict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = (
            OrderedDict()
        )  # children that keep their motion (keep_compatible)
        self.taken: list[tuple[int, int, int]] = []  # (output frame of the blend's start, layer, edge)
        self.n_steps = 0
        root_graph = graph.layers[self.root].graph
        present = root_graph.clips_present()
        if start is None:
            clip = int(present[self.rng.integers(present.size)])
        else:
            clip = start if isinstance(start, int) else graph.clip_index(start)
        if clip not in present:
            names = ", ".join(graph.clip_names[c] for c in present)
            raise RequestError(f"clip {graph.clip_names[clip]!r} is not in the root graph; it has: {names}")
        nodes = root_graph.node_frame[root_graph.node_clip == clip]
        first = int(nodes[0]) if frame is None else int(frame)
        if not nodes[0] <= first <= nodes[-1]:
            raise RequestError(f"start frame {first} is outside the graph's frames {nodes[0]}..{nodes[-1]}")
        root = self.tracks[self.root]
        root.mode, root.clip, root.frame, root.home = PLAY, clip, float(first), clip
        self._log(self.root, "start")

    # --- requests ---------------------------------------------------------------------------

    @property
    def time(self) -> float:
        return self.n_steps / self.fps

    def request(self, layer: str | int, clips: str | int | Sequence[str | int]) -> RequestResult:
        """Ask ``layer`` to play one of ``clips`` (names or indices); the answer says why not."""
        li = layer if isinstance(layer, int) else self.graph.layer_index(layer)
        items = [clips] if isinstance(clips, str | int) else list(clips)
        targets = np.array(
            sorted({c if isinstance(c, int) else self.graph.clip_index(c) for c in items}), dtype=np.int64
        )
        lg = self.graph.layers[li]
        present = lg.graph.clips_present()
        usable = targets[np.isin(targets, present)]
        names = ", ".join(self.graph.clip_names[c] for c in targets)
        if usable.size == 0:
            return self._refuse(li, f"{names}: not in the {lg.name} graph")
        if li != self.root:
            parent_clip = self.effective(lg.parent)[0]
            if parent_clip not in present:
                return self._refuse(
                    li,
                    f"rule 1: the {self.graph.layers[lg.parent].name} motion "
                    f"{self.graph.clip_names[parent_clip]!r} is not in the {lg.name} graph",
                )
            if usable.size > 1 and self.settings.child_choice == "oms":
                # thesis 5.2: the candidate that fits the parent's motion best,
                fit = lg.oms[parent_clip, usable]  # ties broken by the global path from here
                tied = usable[fit <= fit.min() + 1e-9]
                here = self.effective(li)[0]
                usable = tied[np.argsort(lg.level.dist[here, tied], kind="stable")[:1]]
        track = self.tracks[li]
        track.pending = usable
        track.pending_since = self.time
        self._log(li, "request", ", ".join(self.graph.clip_names[c] for c in usable))
        return RequestResult(True)

    def release(self, layer: str | int) -> RequestResult:
        """Hand ``layer`` back to its parent: return to the parent's clip and synchronize."""
        li = layer if isinstance(layer, int) else self.graph.layer_index(layer)
        if li == self.root:
            return RequestResult(False, "the root layer cannot be released")
        track = self.tracks[li]
        track.pending = None
        if track.mode == PLAY:
            for child in self.graph.tree.children[li]:
                self.release(child)
            track.mode, track.plan, track.return_since, track.sync_hops = RETURN, [], self.time, 0
            self._log(li, "return")
        return RequestResult(True)

    def transition_rms(self) -> list[float]:
        """The RMS point error of every transition taken so far, in skeleton units."""
        return [float(self.graph.layers[li].graph.transitions.rms[e]) for _, li, e in self.taken]

    def blend_boundaries(self) -> list[int]:
        """Output frames where a blend started or ended."""
        return sorted({f for start, _, _ in self.taken for f in (start, start + self.window)})

    def _refuse(self, li: int, reason: str) -> RequestResult:
        self._log(li, "refused", reason)
        return RequestResult(False, reason)

    # --- state ------------------------------------------------------------------------------

    def effective(self, li: int) -> tuple[int, float]:
        """The clip and frame a layer shows: its own if active, else its parent's."""
        track = self._owner(li)
        return track.clip, track.frame

    def active(self, li: int) -> bool:
        return self.tracks[li].mode != FOLLOW

    def arrived(self, li: int) -> bool:
        """True once a layer's last request is answered: it plays the clip it was asked for."""
        track = self.tracks[li]
        if track.pending is not None or track.blend is not None:
            return False
        return track.mode == FOLLOW or (track.mode == PLAY and track.arrived)

    def status(self) -> dict[str, dict]:
        out = {}
        for li, track in enumerate(self.tracks):
            clip, frame = self.effective(li)
            out[self.graph.layers[li].name] = {
                "mode": track.mode,
                "clip": self.graph.clip_names[clip],
                "frame": int(frame),
                "blending": track.blend is not None,
                "pending": None if track.pending is None else [self.graph.clip_names[c] for c in track.pending],
                "planned_transitions": len(track.plan),
            }
        return out

    def _log(self, li: int, event: str, detail: str = "") -> None:
        clip, frame = self.effective(li)
        self.events.append(
            Event(
                round(self.time, 4), self.graph.layers[li].name, self.graph.clip_names[clip], int(frame), event, detail
            )
        )

    # --- stepping ---------------------------------------------------------------------------

    def step(self) -> tuple[np.ndarray, np.ndarray]:
        """Advance one frame; the composed local rotations (J, 4) and translations (J, 3)."""
        for li in reversed(self.order):  # children settle before their parents decide
            self._handle_pending(li)
        for li in self.order:
            track = self.tracks[li]
            if track.mode != FOLLOW:
                self._advance(track)
        self.n_steps += 1
        return self.pose()

    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The current composed pose: each joint from the deepest active layer that owns it."""
        root = self.tracks[self.root]
        rot, trans = self._track_pose(root)
        rot, trans = rot.copy(), trans.copy()
        for li in self.order:
            track = self.tracks[li]
            if li == self.root or track.mode == FOLLOW:
                continue
            joints = np.asarray(self.graph.layers[li].layer.joints)
            r, t = self._track_pose(track)
            if self.settings.splice_posture:
                r = self._splice_posture(li, track, rot, r)
            if track.mode == FADE:
                w = source_weights(self.window)[min(track.fade_t, self.window - 1)]
                r = quat.slerp(rot[joints], r[joints], w)
                t = trans[joints] + (t[joints] - trans[joints]) * w
                rot[joints], trans[joints] = r, t
            else:
                rot[joints], trans[joints] = r[joints], t[joints]
        return rot, trans

    def _splice_posture(self, li: int, track: _Track, composed: np.ndarray, own: np.ndarray) -> np.ndarray:
        """The layer root re-oriented to keep its posture relative to the body's heading."""
        sk = self.graph.skeleton
        root_joint = sk.index(self.graph.layers[li].layer.root)
        chain = sk.ancestors(int(sk.parents[root_joint]))
        attach_world = composed[chain[0]]
        for j in chain[1:]:
            attach_world = quat.multiply(attach_world, composed[j])
        body = self.tracks[self.root]
        heading = self.rhythms[body.clip].heading[min(int(body.frame), self.graph.clips[body.clip].n_frames - 1)]
        heading += body.align[0]

        def corrected(clip: int, frame: float) -> np.ndarray:
            f = min(int(frame), self.graph.clips[clip].n_frames - 1)
            return posture_rotation(self.rhythms[clip], f, root_joint, attach_world, heading)

        own = own.copy()
        if track.blend is None:
            own[root_joint] = corrected(track.clip, track.frame)
        else:  # blend the corrected orientations, so the correction never jumps at a blend's ends
            t, e = track.blend.t, track.blend.edge
            table = self.graph.layers[li].graph.transitions
            src = corrected(int(table.src_clip[e]), table.src_frame[e] + t)
            dst = corrected(int(table.dst_clip[e]), table.dst_frame[e] + t)
            own[root_joint] = quat.slerp(src, dst, np.float64(1.0 - source_weights(self.window)[t]))
        return own

    def _track_pose(self, track: _Track) -> tuple[np.ndarray, np.ndarray]:
        if track.blend is not None:
            return track.blend.rotations[track.blend.t], track.blend.translations[track.blend.t]
        clip = self.graph.clips[track.clip]
        f = min(track.frame, clip.n_frames - 1)
        lo = int(np.floor(f))
        if f - lo < 1e-6 or lo + 1 >= clip.n_frames:
            rot, trans = clip.rotations[lo], clip.translations[lo]
        else:
            w = f - lo
            rot = quat.slerp(clip.rotations[lo], clip.rotations[lo + 1], np.float64(w))
            trans = clip.translations[lo] * (1 - w) + clip.translations[lo + 1] * w
        if track.layer == self.root and track.align != (0.0, 0.0, 0.0):
            r, t = align_root(self.graph.skeleton, rot[None], trans[None], *track.align)
            return r[0], t[0]
        return rot, trans

    def _handle_pending(self, li: int) -> None:
        track = self.tracks[li]
        if track.pending is None or track.blend is not None:
            return
        clip, frame = self.effective(li)
        if clip in track.pending:  # already there: no change of motion, so nothing unwinds
            if track.mode == PLAY:
                track.home, track.arrived = clip, True
            track.pending = None
            self._log(li, "arrive", "already playing it")
            return
        busy = [c for c in self.graph.tree.descendants[li] if self.tracks[c].mode != FOLLOW]
        if busy and self.settings.keep_compatible and track.pending.size > 1:
            # settle on the target first: whether a child may stay depends on which clip it is
            plan = self.searches[li].plan(track.clip, track.frame, track.pending)
            if plan is not None:
                track.pending = np.array([plan.target_clip])
        if busy:
            self._unwind(li, busy, track.pending)
            if any(self.tracks[c].mode != FOLLOW for c in self.graph.tree.descendants[li] if c not in self._kept):
                return
        if li != self.root and track.mode == FOLLOW:
            track.clip, track.frame, track.rate, track.mode = clip, frame, 1.0, PLAY
            self._log(li, "take-over")
        plan = self.searches[li].plan(track.clip, track.frame, track.pending)
        if plan is None:
            if self.time - track.pending_since > self.settings.request_timeout:
                self._log(li, "refused", "no path to the target in time")
                track.pending = None
            return
        self._adopt(track, plan)
        track.pending = None

    def _unwind(self, li: int, busy: list[int], targets: np.ndarray) -> None:
        """Rule 2: the active layers below ``li`` return, deepest first (or stay if they fit)."""
        kept = set()
        if self.settings.keep_compatible:
            for c in busy:
                if self.tracks[c].mode != PLAY:  # already handed back: it finishes returning first
                    continue
                lg = self.graph.layers[c]
                own = self.tracks[c].clip
                parent_now = self.effective(lg.parent)[0]
                fit_now = lg.oms[own, parent_now]
                fits = lg.oms[own, targets] <= self.settings.keep_oms_bound * fit_now
                if np.all(np.isin(targets, lg.graph.clips_present())) and np.all(fits):
                    kept.add(c)
        self._kept = frozenset(kept)
        deepest = max(int(self.graph.tree.depth[c]) for c in busy if c not in kept) if set(busy) - kept else None
        for c in busy:
            if c in kept or int(self.graph.tree.depth[c]) != deepest:
                continue
            if self.tracks[c].mode == PLAY:
                child = self.tracks[c]
                child.pending, child.mode, child.plan, child.return_since = None, RETURN, [], self.time
                child.sync_hops = 0
                self._log(c, "return", "rule 2")

    def _adopt(self, track: _Track, plan: Plan) -> None:
        track.plan = list(plan.transitions)
        track.home = plan.target_clip
        track.arrived = not plan.transitions
        names = self.graph.clip_names
        if not plan.transitions:
            self._log(track.layer, "arrive", names[plan.target_clip])
            return
        table = self.graph.layers[track.layer].graph.transitions
        via = [names[track.clip]] + [names[int(table.dst_clip[e])] for e in plan.transitions]
        self._log(
            track.layer,
            "plan",
            f"{len(plan.transitions)} transitions, {plan.arrival:.2f} s, via {' -> '.join(via)}",
        )

    def _advance(self, track: _Track) -> None:
        li = track.layer
        if track.blend is not None:
            self._advance_blend(track)
            return
        if track.mode == FADE:
            track.fade_t += 1
            track.frame = min(track.frame + 1, self.graph.clips[track.clip].n_frames - 1)
            if track.fade_t >= self.window:
                self._to_follow(track, "blended into the parent")
            return
        if track.mode in (RETURN, SYNC):
            if self.time - track.return_since > self.settings.return_seconds:
                self._start_fade(track, f"not back within {self.settings.return_seconds:g} s")
                return
            if not self._steer_back(track):
                return
        if track.mode == PLAY and li != self.root and self.settings.splice_timing:
            parent_clip = self.effective(self.graph.layers[li].parent)[0]
            track.rate = timing_rate(
                self.rhythms[track.clip], self.rhythms[parent_clip], self.settings.min_rate, self.settings.max_rate
            )
        g = self.graph.layers[li].graph
        last = self._last_node_frame(li, track.clip)
        if track.plan and int(g.transitions.src_clip[track.plan[0]]) != track.clip:
            track.plan = []  # stale (we were moved): plan again
        if not track.plan and track.frame + track.rate >= last - LOOP_LOOKAHEAD * self.fps:
            # nearing the end of the clip's part of the graph (plan before stepping past it)
            if track.mode != PLAY:  # returning or synchronizing and out of clip: blend back now
                if track.frame + track.rate > last:
                    self._start_fade(track, "ran out of frames while returning")
                    return
            else:
                self._plan_loop(track)
                if track.mode != PLAY:
                    return
        track.frame += track.rate
        if track.plan and track.frame >= g.transitions.src_frame[track.plan[0]]:
            track.frame = float(g.transitions.src_frame[track.plan[0]])
            self._start_blend(track, track.plan.pop(0))

    def _plan_loop(self, track: _Track) -> None:
        """Commit to the cleanest way on from this clip, back home (the clip is ending, or a
        child needs to know where its parent will be)."""
        li = track.layer
        search = self.searches[li]
        plan = search.plan(track.clip, track.frame, np.array([track.home]), leave=True, smooth=True)
        if plan is None:
            plan = search.plan(
                track.clip, track.frame, self.graph.layers[li].graph.clips_present(), leave=True, smooth=True
            )
        if plan is None or not plan.transitions:
            if li != self.root:
                self._start_fade(track, "end of clip")
                return
            last = self._last_node_frame(li, track.clip)
            raise RequestError(
                f"{self.graph.layers[li].name}: dead end at {self.graph.clip_names[track.clip]} frame {last}"
            )
        track.plan = list(plan.transitions)
        self._log(li, "loop", f"via {len(plan.transitions)} transitions")

    def _advance_blend(self, track: _Track) -> None:
        blend = track.blend
        assert blend is not None
        blend.t += 1
        if blend.t < self.window:
            return
        li, e = track.layer, blend.edge
        t = self.graph.layers[li].graph.transitions
        if li == self.root:
            track.align = compose(track.align, (t.theta[e], t.x0[e], t.z0[e]))
        track.clip, track.frame = int(t.dst_clip[e]), float(t.dst_frame[e] + self.window)
        track.blend = None
        if not track.plan and track.mode == PLAY and track.clip == track.home and not track.arrived:
            track.arrived = True
            self._log(li, "arrive")

    def _sync_penalty(self, child: _Track) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
        """Seconds of time-warp a landing in the parent's clip would need to meet the parent,
        which plays on meanwhile; landings after the parent leaves its clip count as misses."""
        parent = self._owner(self.graph.layers[child.layer].parent)
        if parent.mode == PLAY and not parent.plan and parent.blend is None:
            self._plan_loop(parent)  # commit the parent's way on now, so its future is known
        parent_clip, parent_frame = parent.clip, parent.frame
        leaves = self._last_node_frame(parent.layer, parent_clip)
        if parent.plan:
            e = parent.plan[0]
            leaves = int(self.graph.layers[parent.layer].graph.transitions.src_frame[e])
        speed_up, slow_down = self.settings.max_rate - 1.0, 1.0 - self.settings.min_rate

        def penalty(frames: np.ndarray, arrival: np.ndarray) -> np.ndarray:
            there = parent_frame + arrival * self.fps
            gap = there - frames
            warp = np.where(gap > 0, gap / speed_up, -gap / slow_down)
            met = there + np.where(gap > 0, gap / speed_up, -gap / slow_down)
            return warp / self.fps + np.where(met > leaves, MISSED_SYNC_SECONDS, 0.0)

        return penalty

    def _owner(self, li: int) -> _Track:
        """The track that actually plays for layer ``li`` (itself, or the ancestor it follows)."""
        track = self.tracks[li]
        while track.mode == FOLLOW:
            track = self.tracks[self.graph.layers[track.layer].parent]
        return track

    def _steer_back(self, track: _Track) -> bool:
        """Rule 2 for a returning layer: head for the parent's clip, then match its frame.

        Returns False when the track must not play on this step (it was released or faded)."""
        li = track.layer
        parent_clip, parent_frame = self.effective(self.graph.layers[li].parent)
        if (
            self.settings.sync_blend
            and track.blend is None
            and self._matches_parent(li, track, parent_clip, parent_frame)
        ):
            self._start_fade(track, "matched the parent's motion", event="sync-blend")
            return False
        if track.clip != parent_clip:
            if track.mode == SYNC:
                track.mode, track.rate = RETURN, 1.0
            planned_to = self.graph.layers[li].graph.transitions.dst_clip[track.plan[-1]] if track.plan else -1
            if planned_to != parent_clip:
                plan = self.searches[li].plan(
                    track.clip,
                    track.frame,
                    np.array([parent_clip]),
                    landing_penalty=self._sync_penalty(track),
                )
                if plan is None:
                    self._start_fade(track, "no path back")
                    return False
                track.plan = list(plan.transitions)
            return True
        if track.mode == RETURN and track.plan:
            return True  # a hop within the parent's clip is under way
        if track.mode == RETURN:
            track.mode = SYNC
            track.sync_checked = -1.0
            self._log(li, "sync-start", f"{parent_frame - track.frame:+.0f} frames from the parent")
        gap = parent_frame - track.frame
        if abs(gap) < 0.5:
            self._to_follow(track, "synchronized")
            return False
        left = self.settings.return_seconds - (self.time - track.return_since)
        warp = gap / (self.settings.max_rate - 1.0) if gap > 0 else -gap / (1.0 - self.settings.min_rate)
        jumped = track.sync_checked >= 0 and abs(parent_frame - track.sync_checked) > 1.5
        track.sync_checked = parent_frame + 1.0
        if (warp / self.fps > left and track.sync_hops < 2) or jumped:
            # too far to warp in time (or the parent just jumped): hop within the clip instead
            plan = self.searches[li].plan(
                track.clip,
                track.frame,
                np.array([parent_clip]),
                leave=True,
                landing_penalty=self._sync_penalty(track),
            )
            if plan is not None and plan.transitions:
                track.mode, track.plan, track.rate = RETURN, list(plan.transitions), 1.0
                track.sync_hops += 1
                return True
        # close the gap as fast as the rate bounds allow, without overshooting
        track.rate = float(np.clip(1.0 + gap, self.settings.min_rate, self.settings.max_rate))
        return True

    def _last_node_frame(self, li: int, clip: int) -> int:
        g = self.graph.layers[li].graph
        hi = np.searchsorted(g.node_clip, clip, side="right")
        if hi == 0 or g.node_clip[hi - 1] != clip:
            return self.graph.clips[clip].n_frames - 1
        return int(g.node_frame[hi - 1])

    def _start_blend(self, track: _Track, e: int) -> None:
        li = track.layer
        t = self.graph.layers[li].graph.transitions
        rot, trans = self._transition_frames(li, e)
        if li == self.root and track.align != (0.0, 0.0, 0.0):
            rot, trans = align_root(self.graph.skeleton, rot, trans, *track.align)
        track.blend = _Blend(rot, trans, e)
        track.rate = 1.0
        self.taken.append((self.n_steps, li, e))
        dst = self.graph.clip_names[int(t.dst_clip[e])]
        self._log(li, "transition", f"to {dst} frame {int(t.dst_frame[e]) + self.window}, rms {t.rms[e]:.2f}")

    def _transition_frames(self, li: int, e: int) -> tuple[np.ndarray, np.ndarray]:
        """A transition's blended frames in its source clip's own frame, made once and cached
        (thesis 4.2.3.2: the graph stores no transition frames). A rigid move of the whole
        blend equals the blend of the moved clips, so one cached copy serves every alignment."""
        key = (li, e)
        cached = self._blend_cache.get(key)
        if cached is not None:
            self._blend_cache.move_to_end(key)
            return cached
        t = self.graph.layers[li].graph.transitions
        k = self.window
        a, b = self.graph.clips[int(t.src_clip[e])], self.graph.clips[int(t.dst_clip[e])]
        i, j = int(t.src_frame[e]), int(t.dst_frame[e])
        src_r, src_t = a.rotations[i : i + k], a.translations[i : i + k]
        dst_r, dst_t = b.rotations[j : j + k], b.translations[j : j + k]
        if li == self.root:
            dst_r, dst_t = align_root(self.graph.skeleton, dst_r, dst_t, t.theta[e], t.x0[e], t.z0[e])
        make = inertialize_poses if self.settings.blending == "inertialize" else blend_poses
        frames = make(self.graph.skeleton, src_r, src_t, dst_r, dst_t, world_pelvis=li == self.root)
        self._blend_cache[key] = frames
        if len(self._blend_cache) > BLEND_CACHE_SIZE:
            self._blend_cache.popitem(last=False)
        return frames

    def _matches_parent(self, li: int, track: _Track, parent_clip: int, parent_frame: float) -> bool:
        """Could a transition join the returning layer to its parent right now? The windowed
        distance between the two (the layer's point cloud, in its own frame, over the next k
        frames) is under the layer's threshold: then blending in is as good as any transition
        of the graph, and far quicker than reaching the parent's exact frame by time-warping."""
        k = self.window
        mine, theirs = int(track.frame), int(parent_frame)
        if track.clip == parent_clip and abs(mine - theirs) < 1:
            return False  # already together: the time-warp finishes it
        a, b = self._cloud(li, track.clip), self._cloud(li, parent_clip)
        if mine + k > a.shape[0] or theirs + k > b.shape[0]:
            return False
        w = self._cloud_weights[li]
        sq = np.einsum("fj,j->", np.square(a[mine : mine + k] - b[theirs : theirs + k]).sum(axis=-1), w)
        return float(np.sqrt(sq / (k * w.sum()))) <= self.graph.layers[li].threshold

    def _cloud(self, li: int, clip: int) -> np.ndarray:
        key = (li, clip)
        if key not in self._clouds:
            world_rot, world_pos = self.rhythms[clip].world_transforms
            self._clouds[key] = layer_points(world_rot, world_pos, self.graph.skeleton, self.graph.layers[li].layer)
        return self._clouds[key]

    def _start_fade(self, track: _Track, why: str, event: str = "forced-blend") -> None:
        track.mode = FADE
        track.fade_t = 0
        track.plan = []
        self._log(track.layer, event, why)

    def _to_follow(self, track: _Track, why: str) -> None:
        track.mode = FOLLOW
        track.rate = 1.0
        track.plan = []
        track.blend = None
        self._log(track.layer, "release", why)

