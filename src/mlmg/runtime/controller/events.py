"""The run log: what happened to which layer, when, for the browser's event list and ``mlmg run``'s
events file. Readers keep an absolute position, so a bounded log can drop its oldest entries."""

from __future__ import annotations

from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass
from itertools import islice
from typing import overload

_OPTIONAL = {"detail": "", "to": "", "blend": 0.0}  # left out of an event's dict when they are this


@dataclass
class Event:
    """One line of the run log: motion time, layer, clip, frame and what happened. A blend's
    start also says how many seconds it lasts from here (``blend``), and a transition's the clip
    it goes to (``to``), which the layer shows from the blend's end on: the timeline's lanes
    (mlmg.apps.timeline) are made from these alone."""

    time: float
    layer: str
    clip: str
    frame: int
    event: str
    detail: str = ""
    to: str = ""
    blend: float = 0.0

    def as_dict(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k not in _OPTIONAL or v != _OPTIONAL[k]}


class EventLog:
    """The run log. Readers keep an absolute position (``end``) and ask for what came ``since``
    it, so a long-lived log (a browser session) keeps only its newest ``limit`` events without
    moving anyone's place."""

    def __init__(self, limit: int | None = None):
        if limit is not None and limit < 1:
            raise ValueError(f"an event log keeps at least one event, not {limit}")
        self.limit = limit
        self._items: deque[Event] = deque(maxlen=limit)
        self._end = 0

    def append(self, event: Event) -> None:
        self._items.append(event)
        self._end += 1

    @property
    def end(self) -> int:
        """How many events were ever logged: the position after the newest."""
        return self._end

    def since(self, position: int) -> list[Event]:
        """The kept events from absolute ``position`` on (those dropped already are gone)."""
        dropped = self._end - len(self._items)
        return list(islice(self._items, max(0, position - dropped), None))

    def __iter__(self) -> Iterator[Event]:
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)

    @overload
    def __getitem__(self, index: int) -> Event: ...
    @overload
    def __getitem__(self, index: slice) -> list[Event]: ...
    def __getitem__(self, index: int | slice) -> Event | list[Event]:
        """Indexing over the kept events, oldest first."""
        if isinstance(index, slice):
            return list(self._items)[index]
        return self._items[index]
