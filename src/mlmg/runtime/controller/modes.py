"""Every change of a track's mode, one function each, so what a mode means (which fields it
sets, what it logs) is written once."""

from __future__ import annotations

from collections.abc import Sequence

from mlmg.runtime.controller.state import State
from mlmg.runtime.controller.track import Homing, Mode, Track


def start(state: State, track: Track, clip: int, frame: float) -> None:
    """(root) FOLLOW -> PLAY at the start of a run."""
    track.mode, track.clip, track.frame, track.home, track.homes = Mode.PLAY, clip, frame, clip, (clip,)
    state.log(track.layer, "start")


def take_over(state: State, track: Track, clip: int, frame: float) -> None:
    """FOLLOW -> PLAY: a child starts from exactly what its parent shows (rule 1 allowed it)."""
    track.clip, track.frame, track.rate, track.mode = clip, frame, 1.0, Mode.PLAY
    track.homes = ()  # the last request's clips no longer answer: until a plan is adopted, loops go home
    state.log(track.layer, "take-over")


def hand_back(state: State, track: Track, why: str = "") -> None:
    """PLAY -> RETURN: head back to the parent's clip (released, or rule 2)."""
    track.mode, track.plan = Mode.RETURN, []
    track.homing = Homing(since=state.time)
    state.log(track.layer, "return", why)


def start_sync(state: State, track: Track, gap: float) -> None:
    """RETURN -> SYNC: in the parent's clip, time-warp to its frame ``gap`` frames away."""
    track.mode = Mode.SYNC
    track.homing.expected_parent_frame = -1.0
    state.log(track.layer, "sync-start", f"{gap:+.0f} frames from the parent")


def resume_return(track: Track, hop: Sequence[int] | None = None) -> None:
    """SYNC -> RETURN: the parent changed clip (head for its new one), or ``hop`` transitions
    within the parent's clip meet it sooner than time-warp would."""
    track.mode, track.rate = Mode.RETURN, 1.0
    if hop is not None:
        track.plan = list(hop)
        track.homing.hops += 1


def start_fade(state: State, track: Track, why: str, event: str = "forced-blend") -> None:
    """RETURN, SYNC or PLAY -> FADE: blend into the parent's motion over one window."""
    track.mode = Mode.FADE
    track.fade_t = 0
    state.fades.append((state.n_steps, track.layer, state.window))  # shown from this step's frame on
    track.plan = []
    state.log(track.layer, event, why, blend_frames=state.window)


def start_fade_in(state: State, track: Track, clip: int, frame: int, frames: int, why: str) -> None:
    """FOLLOW -> FADE_IN: the layer plays ``clip`` from ``frame`` at once, blended in from its
    parent's motion over ``frames`` (its graph has no way there soon enough)."""
    track.mode, track.clip, track.frame, track.rate = Mode.FADE_IN, clip, float(frame), 1.0
    track.plan, track.home, track.arrived, track.fade_frames = [], clip, False, frames
    state.fades.append((state.n_steps, track.layer, frames))
    state.log(track.layer, "fade-in", why, blend_frames=frames)
    # requests are handled before the tracks advance: this step's advance brings the blend to its
    # first frame (0), and ``frame`` is the first the layer shows
    track.frame, track.fade_t = float(frame - 1), -1


def faded_in(state: State, track: Track) -> None:
    """FADE_IN -> PLAY: the layer shows its own clip alone; the request has arrived."""
    track.mode, track.arrived = Mode.PLAY, True
    state.log(track.layer, "arrive")


def follow(state: State, track: Track, why: str) -> None:
    """SYNC or FADE -> FOLLOW: the layer shows its parent's motion again."""
    track.mode = Mode.FOLLOW
    track.rate = 1.0
    track.plan = []
    track.blend = None
    state.log(track.layer, "release", why)
