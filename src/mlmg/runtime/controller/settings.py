"""The controller's tunable behaviour, and the one time-warp formula its rate bounds imply."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, fields, replace

import numpy as np

from mlmg.errors import RequestError
from mlmg.motion.units import METRES
from mlmg.names import did_you_mean

_TRUE, _FALSE = ("true", "yes", "on", "1"), ("false", "no", "off", "0")


MAX_SECONDS = 3600.0  # an hour: any time setting (fade_in_seconds may also be inf: never blend in)
# every number's range, as the config's: low < value <= high (low <= value for the keys in _LOW_ALLOWED)
_RANGES: dict[str, tuple[float, float]] = {
    "min_rate": (0.1, 1.0),  # slower than a tenth of the speed, a part would all but stop
    "max_rate": (1.0, 10.0),
    "return_seconds": (0.0, MAX_SECONDS),
    "keep_oms_bound": (0.0, 1000.0),  # a ratio of OMS values
    "request_timeout": (0.0, MAX_SECONDS),
    "fade_in_seconds": (0.0, float("inf")),
    "inertia_halflife": (0.0, MAX_SECONDS),
    "min_loop_seconds": (0.0, MAX_SECONDS),
    "loop_margin": (0.0, MAX_SECONDS),
}
_LOW_ALLOWED = frozenset({"min_rate", "max_rate", "min_loop_seconds", "loop_margin"})


def _allowed(key: str, low: float, high: float) -> str:
    return f"{low:g} {'<=' if key in _LOW_ALLOWED else '<'} {key} <= {high:g}"


@dataclass
class Settings:
    """Tunable behaviour: the thesis' rules with bounded synchronization, plus options beyond it.

    Each option beyond the thesis is on by default because it measured better (the figures are in
    docs/benchmarks.md, "Run-time settings"):
    ``keep_compatible`` shortens a parent change under an active child and lowers hand and head
    jitter; ``sync_blend`` lets a returning part blend into its parent's motion the moment the two
    are as close as a transition of the graph must be, rather than only after time-warping to the
    parent's exact frame (the part is synchronized before the parent moves on either way, in half
    the time), and at once when neither time-warp nor a hop can meet the parent before it leaves
    its clip, rather than after ``return_seconds``; the splice corrections cut hand and head jitter
    by about a quarter and halve how far the chest strays from the body's heading;
    ``fade_in_seconds`` bounds a part's wait as ``return_seconds`` bounds its way back: a part
    whose graph has no way to its target within it plays the target at once, blended in from its
    parent's motion over one to three windows, as gently as a transition at the layer's threshold
    (on the sample it never comes into play by default); ``adaptive_blends`` lets a
    cross-fade start up to two windows early where the two motions are still and their gap would
    show, never mixing a planted foot with a swinging one (blend_length).
    ``Settings(keep_compatible=False, sync_blend=False, splice_posture=False,
    splice_timing=False, fade_in_seconds=inf, adaptive_blends=False, early_children=False)`` is
    the thesis' plain behaviour. ``min_rate=1`` or ``max_rate=1`` turns time-warp off in that direction.

    ``early_children`` (on) sends a script's part request once its parent has its path rather
    than when the parent arrives, unless the part's way from the clip the body shows now is
    rougher than from where the parent will land (requests.early_fits): on the sample 2 / 3 layers
    answer in a median 0.93 / 1.42 s instead of 1.12 / 1.83 s and return in 1.15 / 1.63 s instead
    of 1.33 / 1.70 s, the mean transition RMS lower (5.44 / 4.65 against 5.65 / 4.74); on a
    29-clip library of 17 motion types (benchmarks/libraries.py) 2-layer commands answer in 1.87 s
    instead of 2.40 s at the same RMS (7.44 against 7.45; at 120 fps 1.80 against 2.22 s, 7.49
    against 7.46). Without the guard they answered in 0.90 / 1.07 s, at 3-layer RMS 2.4 % higher.
    ``early_start`` (off) lets a request's last transition start early, within its basin: 0.98 /
    0.93 / 1.38 s for 1 / 2 / 3 layers, the 1- and 3-layer mean RMS 0.6 and 0.9 % higher
    (benchmarks/runtime.py).

    ``units`` is not the controller's: it names the length unit of the graph's files for Motion
    Script's goals (``WALK to (6 m, 2 m)``), where the figure's height does not tell it
    (``mlmg.motion.units``); ``--set units=cm`` reaches run, repl, serve and explain alike.
    """

    min_rate: float = 0.8
    max_rate: float = 1.25
    return_seconds: float = 3.0  # longest return + time-warp before a forced blend
    keep_compatible: bool = True  # keep a child's motion across a parent change when it fits (measured better)
    keep_oms_bound: float = 1.25  # ... if its OMS to the new parent clip <= bound x to the current one
    request_timeout: float = 10.0  # seconds a request may wait for a path before it is refused
    units: str = ""  # the files' length unit for Motion Script goals (m, cm, mm, in, ft); "": guessed (graph.units)
    fade_in_seconds: float = 3.0  # a part whose graph has no way to its target this soon blends in (inf: off)
    splice_posture: bool = True  # a part keeps its posture relative to the body's heading (Heck 2006)
    splice_timing: bool = True  # a periodic part follows the parent's rhythm (Heck 2006)
    adaptive_blends: bool = True  # a cross-fade lasts as long as its gap and the motion's pace ask (blend_length)
    blending: str = "crossfade"  # or "inertialize": the destination plays at once, the offset fades
    inertia_halflife: float = 0.15  # seconds: how fast inertialization's offset and velocity decay
    min_loop_seconds: float = 2.0  # a loop that replays less than this is taken only if no longer one exists
    loop_margin: float = 1.0  # loops within this (weighted seconds) of the cleanest are drawn by the seed
    foot_lock: bool = True  # planted feet stay put through transitions, blends and layers (two-bone IK)
    sync_blend: bool = True  # a returning part blends into its parent as soon as a transition would be good
    child_choice: str = "oms"  # or "path": a child takes the nearest candidate, ignoring OMS (thesis baseline)
    avoid_implausible: bool = True  # a child avoids clips the build flagged over its parent's (plausibility)
    early_children: bool = True  # a script's child request goes out once its parent has a path (if no rougher)
    early_start: bool = False  # a request's last transition may start early, within its basin (basin.py)

    def __post_init__(self) -> None:
        if self.child_choice not in ("oms", "path"):
            raise RequestError(f"child_choice must be 'oms' or 'path', not {self.child_choice!r}")
        if self.blending not in ("crossfade", "inertialize"):
            raise RequestError(f"blending must be 'crossfade' or 'inertialize', not {self.blending!r}")
        for key, (low, high) in _RANGES.items():
            value = getattr(self, key)
            floor = low < value if key not in _LOW_ALLOWED else low <= value
            if not (floor and value <= high):  # NaN fails both
                raise RequestError(f"{key} is {value}, outside the allowed range {_allowed(key, low, high)}")
        if self.units and self.units not in METRES:
            raise RequestError(f"units must be one of {', '.join(METRES)} (or empty: guessed), not {self.units!r}")

    def with_pairs(self, pairs: Iterable[str]) -> Settings:
        """These settings with ``KEY=VALUE`` pairs applied (as ``mlmg run --set`` gives them): the
        key a field's name, the value read as that field's type (a bool as true/false, yes/no,
        on/off or 1/0; a number as a float, ``inf`` too); a bad pair names itself and what was
        expected."""
        kinds = {f.name: f.type for f in fields(self)}
        changes: dict[str, object] = {}
        for pair in pairs:
            key, eq, text = pair.partition("=")
            key, text = key.strip(), text.strip()
            if not eq or not key:
                raise RequestError(f"setting {pair!r}: expected KEY=VALUE, e.g. blending=inertialize")
            if key not in kinds:
                raise RequestError(f"setting {pair!r}: no setting {key!r}{did_you_mean(key, list(kinds))}")
            kind = kinds[key]
            kind = kind if isinstance(kind, str) else kind.__name__  # the annotation, as text
            if kind == "bool":
                if text.lower() not in _TRUE + _FALSE:
                    raise RequestError(f"setting {pair!r}: {key} is true or false, not {text!r}")
                changes[key] = text.lower() in _TRUE
            elif kind == "float":
                try:
                    changes[key] = float(text)
                except ValueError:
                    raise RequestError(f"setting {pair!r}: {key} is a number, not {text!r}") from None
            else:
                changes[key] = text
            try:
                replace(self, **{key: changes[key]})
            except RequestError as exc:
                raise RequestError(f"setting {pair!r}: {exc}") from None
        return replace(self, **changes)

    def warp_frames(self, gap: np.ndarray | float) -> np.ndarray:
        """Frames of time-warp that close a ``gap`` of frames to the parent (positive: the parent
        is ahead, so play fast at ``max_rate``; negative: play slow at ``min_rate``). Infinite
        when the rate bound in that direction is 1 (warp off), zero for no gap."""
        gap = np.asarray(gap, dtype=np.float64)
        per_frame = np.where(gap > 0, self.max_rate - 1.0, 1.0 - self.min_rate)
        with np.errstate(divide="ignore", invalid="ignore"):
            frames = np.abs(gap) / per_frame
        return np.where(gap == 0, 0.0, frames)
