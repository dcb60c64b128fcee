"""A layer's playback track: its mode and what it plays. The mode changes are in ``modes``."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from mlmg.motion.alignment import IDENTITY, Alignment
from mlmg.runtime.controller.outcome import RequestOutcome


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


@dataclass
class Blend:
    """A transition under way: its blended frames (``frames`` of them: blend_length) and how far
    into them the track is; ``offset`` (<= 0) frames before the stored transition's frames, when
    it started early."""

    rotations: np.ndarray
    translations: np.ndarray
    edge: int
    t: int = 0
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


@dataclass
class Track:
    layer: int
    mode: Mode = Mode.FOLLOW
    clip: int = -1
    frame: float = 0.0
    rate: float = 1.0
    align: Alignment = IDENTITY  # root only: theta, x0, z0
    plan: list[int] = field(default_factory=list)
    blend: Blend | None = None
    home: int = -1  # the clip the last adopted plan leads to
    homes: tuple[int, ...] = ()  # every clip that answers the track's request: its loops may go to any
    arrived: bool = True  # at home, with no transition left to take
    pending: Pending | None = None
    fade_t: int = 0
    fade_frames: int = 0  # how long a blend-in (FADE_IN) lasts; a fade out lasts one window
    homing: Homing = field(default_factory=Homing)
