"""One stepping loop for every session of a process: at each tick the sessions due for a frame
(each by its own speed, unpaused, with room in its outbox) are stepped together, those playing
the graph in one batched step of their shared ``Crowd``, and each session's messages go to its
outbox, which its connection drains. Sessions at the same speed share a clock grid, so 32 tabs
at x1 cost one batched step per frame; a tab that falls behind (a slow client) is not stepped
until it catches up, and drops its backlog past ``LAG_RESET_SECONDS`` instead of bursting."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import anyio
from anyio.streams.memory import MemoryObjectReceiveStream, MemoryObjectSendStream

from mlmg.apps.server.session import GraphPlayer, Session
from mlmg.runtime.crowd import Crowd, CrowdStepError

LAG_RESET_SECONDS = 0.25
IDLE_POLL_SECONDS = 0.05  # the longest wait, so a new or unpaused session starts promptly
OUTBOX_FRAMES = 8  # frames a connection may have waiting to be sent

log = logging.getLogger("mlmg.apps.server")

Outbox = MemoryObjectReceiveStream[list[bytes | dict] | BaseException]


@dataclass
class _Seat:
    outbox: MemoryObjectSendStream[list[bytes | dict] | BaseException]
    next_tick: float
    failed: bool = False


class Stepper:
    """The loop (:meth:`run`) and the sessions it plays; ``crowd`` holds the graph sessions' controllers."""

    def __init__(self, fps: float, crowd: Crowd | None = None):
        self.fps = fps
        self.crowd = crowd
        self._seats: dict[Session, _Seat] = {}

    def join(self, session: Session) -> Outbox:
        """Play ``session`` from the next tick of its clock; its frames come out of the outbox."""
        send, receive = anyio.create_memory_object_stream[list[bytes | dict] | BaseException](OUTBOX_FRAMES)
        self._seats[session] = _Seat(send, self._grid(session, anyio.current_time()))
        return receive

    def leave(self, session: Session) -> None:
        seat = self._seats.pop(session, None)
        if seat is not None:
            seat.outbox.close()

    async def run(self) -> None:
        while True:
            now = anyio.current_time()
            due = [s for s, seat in self._seats.items() if self._due(s, seat, now)]
            try:
                self.tick(due, now)
            except Exception as exc:  # a failure of the batched step itself ends the sessions in it
                log.error("the stepping loop failed", exc_info=exc)
                for session in due:
                    if not self._seats[session].failed:
                        self._fail(session, exc)
            waits = [seat.next_tick - anyio.current_time() for s, seat in self._seats.items() if not s.paused]
            await anyio.sleep(max(0.0, min([IDLE_POLL_SECONDS, *waits])))

    def tick(self, due: list[Session], now: float) -> None:
        """One frame of each session in ``due``: graph sessions in one crowd step."""
        batched = [s for s in due if isinstance(s.source, GraphPlayer) and self.crowd is not None]
        if batched:
            assert self.crowd is not None
            try:
                rotations, translations = self.crowd.step([s.source.controller for s in batched])
            except CrowdStepError as failed:
                broken = {id(controller): exc for controller, exc in failed.failures}
                for session in batched:
                    if id(session.source.controller) in broken:
                        self._fail(session, broken[id(session.source.controller)])
                rotations, translations = self.crowd.poses
            for session in batched:
                if self._seats[session].failed:
                    continue
                row = self.crowd.index(session.source.controller)
                self._deliver(session, lambda s=session, r=row: _played(s, rotations[r], translations[r]), now)
        for session in due:
            if session not in batched:
                self._deliver(session, session.advance, now)

    def _deliver(self, session: Session, frame, now: float) -> None:  # noqa: ANN001 - () -> messages
        seat = self._seats[session]
        try:
            seat.outbox.send_nowait(frame())
        except Exception as exc:  # one session's failure ends only that session
            self._fail(session, exc)
            return
        period = 1.0 / (self.fps * session.speed)
        seat.next_tick = round((seat.next_tick + period) / period) * period  # on its speed's grid
        if seat.next_tick < now - LAG_RESET_SECONDS:
            seat.next_tick = self._grid(session, now)

    def _fail(self, session: Session, exc: BaseException) -> None:
        seat = self._seats[session]
        seat.failed = True
        seat.outbox.send_nowait(exc)  # room was checked: the connection raises it and closes

    def _due(self, session: Session, seat: _Seat, now: float) -> bool:
        if seat.failed:
            return False
        if session.paused:
            seat.next_tick = self._grid(session, now)  # a paused session starts afresh when played
            return False
        room = seat.outbox.statistics().current_buffer_used < OUTBOX_FRAMES - 1  # one kept for an error
        return room and seat.next_tick <= now + 1e-4

    def _grid(self, session: Session, now: float) -> float:
        """The first tick of ``session``'s clock at or after ``now``: multiples of its frame time."""
        period = 1.0 / (self.fps * session.speed)
        return math.ceil(now / period - 1e-6) * period


def _played(session: Session, rotations, translations) -> list[bytes | dict]:  # noqa: ANN001
    assert isinstance(session.source, GraphPlayer)
    session.source.played(rotations, translations)
    return session.show(rotations, translations)
