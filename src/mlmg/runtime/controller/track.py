"""A layer's playback track: its mode and what it plays, a typed view of the layer's columns in
its character's row (``rows.Rows.tracks``). The mode changes are in ``modes``."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import Enum
from typing import TYPE_CHECKING, Any

import numpy as np

from mlmg.motion.alignment import Alignment
from mlmg.runtime.controller import kernels as k  # the columns
from mlmg.runtime.controller.outcome import RequestOutcome

if TYPE_CHECKING:
    from mlmg.runtime.controller.state import State


class Mode(Enum):
    """FOLLOW shows the parent's motion; PLAY plays the layer's own graph; RETURN heads back to
    the parent's clip, SYNC time-warps to the parent's frame, FADE blends into the parent, FADE_IN
    blends from the parent into the layer's own clip (a request whose path would take too long)."""

    FOLLOW = "follow"
    PLAY = "play"
    RETURN = "return"
    SYNC = "sync"
    FADE = "fade"
    FADE_IN = "fade-in"


MODES = tuple(Mode)  # by code: kernels.FOLLOW ... kernels.FADE_IN
MODE_CODE = {mode: code for code, mode in enumerate(MODES)}


@dataclass(frozen=True, eq=False)
class Blend:
    """A transition's blended frames (``frames`` of them: blend_length), ``offset`` (<= 0) frames
    before the stored transition's frames when it started early. Whether a track is in it, and
    how far (``Track.blend_t``), is in the track's columns, which the kernels step."""

    rotations: np.ndarray
    translations: np.ndarray
    edge: int
    offset: int = 0
    frames: int = 0


@dataclass
class Pending:
    """A request waiting for a path: the candidate clips, when it came, and its outcome."""

    targets: np.ndarray
    since: float
    outcome: RequestOutcome


@dataclass
class Homing:
    """Bookkeeping of a return to the parent (RETURN and SYNC)."""

    since: float = 0.0
    expected_parent_frame: float = -1.0  # the parent frame expected on the next sync step
    hops: int = 0  # hops within the parent's clip taken instead of time-warp


class Column:
    """A track's number held in column ``index`` of its row: read as ``kind``, stored as
    ``store`` makes it; with ``shifts``, a change also sets the column of how early the next
    transition starts (it depends on it: State.head_shift)."""

    def __init__(self, index: int, kind: Callable[[Any], Any], store: Callable[[Any], float] = float,
                 shifts: bool = False):  # fmt: skip
        self.index, self.kind, self.store, self.shifts = index, kind, store, shifts

    def __get__(self, track: Track, owner: type | None = None) -> Any:
        return self.kind(track.fields[self.index])

    def __set__(self, track: Track, value: Any) -> None:
        track.fields[self.index] = self.store(value)
        if self.shifts:
            track.fields[k.HOFF] = track._state.head_shift(track)


class Track:
    """Layer ``layer``'s track of one character. Its numbers live in ``fields``, the layer's
    columns of the character's row (``State.bind`` points it there), so the kernels and the
    Python code share one copy; a new one is a column in ``kernels`` and a ``Column`` line here.
    What only the Python code reads (the plan, a waiting request, the clips that answer it, the
    way home, a blend's frames) is held here; setting the plan, the request, the mode or the
    arrival also sets what the kernels read of them (PLAN_LEN, PLAN_HEAD, PENDING, HOFF)."""

    __slots__ = ("layer", "fields", "homes", "homing", "_state", "_plan", "_pending", "_blend")

    mode = Column(k.MODE, lambda code: MODES[int(code)], MODE_CODE.__getitem__, shifts=True)
    arrived = Column(k.ARRIVED, bool, shifts=True)  # at home, with no transition left to take
    frame = Column(k.FRAME, float)
    rate = Column(k.RATE, float)
    home = Column(k.HOME, int)  # the clip the last adopted plan leads to
    fade_t = Column(k.FADE_T, int)
    fade_frames = Column(k.FADE_LEN, int)  # how long a blend-in (FADE_IN) lasts; a fade out lasts one window
    blend_t = Column(k.BT, int)  # how far into its blend's frames the track is

    def __init__(self, state: State, layer: int, fields: np.ndarray):
        self.layer, self.fields, self._state = layer, fields, state
        self.homes: tuple[int, ...] = ()  # every clip that answers the track's request: its loops may go to any
        self.homing = Homing()
        self._plan: tuple[int, ...] = ()
        self._pending: Pending | None = None
        self._blend: Blend | None = None
        fields[:] = 0.0
        fields[k.MODE], fields[k.CLIP], fields[k.RATE], fields[k.EDGE] = MODE_CODE[Mode.FOLLOW], -1, 1.0, -1
        fields[k.HOME], fields[k.ARRIVED], fields[k.PLAN_HEAD] = -1, 1, -1

    @property
    def clip(self) -> int:
        """The clip played (-1: a layer that has only ever followed)."""
        return int(self.fields[k.CLIP])

    @clip.setter
    def clip(self, clip: int) -> None:
        self.fields[k.CLIP] = clip
        self._state.tables.fill((clip,))

    @property
    def align(self) -> Alignment:
        """The root's alignment (theta, x0, z0)."""
        f = self.fields
        return float(f[k.THETA]), float(f[k.X0]), float(f[k.Z0])

    @align.setter
    def align(self, align: Alignment) -> None:
        self.fields[k.THETA], self.fields[k.X0], self.fields[k.Z0] = align

    @property
    def plan(self) -> tuple[int, ...]:
        """The transitions still to take."""
        return self._plan

    @plan.setter
    def plan(self, plan: Sequence[int]) -> None:
        self._plan = tuple(int(e) for e in plan)
        self.fields[k.PLAN_LEN], self.fields[k.PLAN_HEAD] = len(self._plan), self._plan[0] if self._plan else -1
        self.fields[k.HOFF] = self._state.head_shift(self)  # as Column(shifts=True)

    @property
    def pending(self) -> Pending | None:
        return self._pending

    @pending.setter
    def pending(self, pending: Pending | None) -> None:
        self._pending = pending
        self.fields[k.PENDING] = pending is not None

    @property
    def blend(self) -> Blend | None:
        """The transition under way (its frames; ``blend_t`` says how far), or None: a kernel
        that ends a blend marks the column (EDGE), so this reads it."""
        return self._blend if self.fields[k.EDGE] >= 0.0 else None

    @blend.setter
    def blend(self, blend: Blend | None) -> None:
        """Start a blend at its first frame (its frames go to the row's slot the kernels read), or end one."""
        f = self.fields
        self._blend = blend
        if blend is None:
            f[k.EDGE], f[k.BT], f[k.BOFF], f[k.BLEN] = -1, 0, 0, 0
            return
        f[k.EDGE], f[k.BT], f[k.BOFF], f[k.BLEN] = blend.edge, 0, blend.offset, blend.frames
        self._state.show_blend(self.layer, blend)
