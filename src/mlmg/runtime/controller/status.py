"""One layer's state as the REPL's ``:status`` and the browser's status line show it."""

from __future__ import annotations

from dataclasses import dataclass

from mlmg.runtime.controller.track import Mode


@dataclass(frozen=True)
class LayerStatus:
    """What a layer shows: its mode, the clip and frame it plays (its parent's when following),
    whether it is blending, the clips it is heading for and how many transitions it has planned."""

    mode: Mode
    clip: str
    frame: int
    blending: bool = False
    pending: tuple[str, ...] | None = None
    planned_transitions: int = 0

    def as_dict(self) -> dict:
        """The JSON the viewer page reads (viewer.js): the mode by its name, pending as a list."""
        return {
            "mode": self.mode.value,
            "clip": self.clip,
            "frame": self.frame,
            "blending": self.blending,
            "pending": None if self.pending is None else list(self.pending),
            "planned_transitions": self.planned_transitions,
        }
