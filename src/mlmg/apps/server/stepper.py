"""One play loop for every session of a process: each time it wakes, the sessions due for a frame
(each at 1 / (fps x speed) on its own schedule, unpaused, with room in its outbox) are stepped
together, those playing the graph in one batched step of their shared ``Crowd``, and each
session's messages go to its outbox, which its connection drains; the answers to the session's
own messages go through the same outbox (:meth:`Stepper.post`), so the tab sees them in order.

A session starts on the schedule of the others at its speed and the loop takes every session due
within half a frame, so 32 tabs at the same speed cost one batched step per frame. A session
that falls more than ``LAG_RESET_SECONDS`` behind (a stalled machine) plays one frame at once
and goes on from there instead of bursting; one whose client does not read is not stepped until
its outbox has room. The loop keeps time by a ``Clock`` (wall time, or a test's virtual one).

Frames asked for by ``step`` messages are played here too, never in the message handler: at most
``MAX_SPEED`` x fps a second per session (a token bucket of ``MAX_SPEED`` frames, so a cycle
plays at most that many of one session's), in the batched steps of the cycles they fall in. So
the work one session can cause a second is bounded, whatever it sends."""

from __future__ import annotations

import logging
from collections.abc import Callable, Collection
from dataclasses import dataclass
from typing import Protocol

import anyio
import numpy as np
from anyio.streams.memory import MemoryObjectReceiveStream, MemoryObjectSendStream

from mlmg.apps.server.session import MAX_SPEED, GraphPlayer, Session
from mlmg.runtime.crowd import Crowd, CrowdStepError

LAG_RESET_SECONDS = 0.25
COALESCE_FRAMES = 0.5  # sessions due within this much of their frame time are stepped in the same batch
OUTBOX_FRAMES = 8  # frames a connection may have waiting to be sent

log = logging.getLogger("mlmg.apps.server")
Frame = list[bytes | dict]
Outbox = MemoryObjectReceiveStream[Frame]
Pose = tuple[np.ndarray, np.ndarray]


class Clock(Protocol):
    """The time the play loop keeps: wall time by default; tests give a virtual one, so they
    advance frames without waiting for them."""

    def now(self) -> float: ...

    async def sleep(self, seconds: float) -> None: ...


class LoopClock:
    """Wall time, as the event loop keeps it."""

    def now(self) -> float:
        return anyio.current_time()

    async def sleep(self, seconds: float) -> None:
        await anyio.sleep(seconds)


@dataclass
class _Seat:
    outbox: MemoryObjectSendStream[Frame]
    next_tick: float
    speed: float
    credit: float  # step frames the session may play now (the token bucket)
    credit_at: float  # when the credit was last brought up to date
    failed: BaseException | None = None


class Stepper:
    """The loop (:meth:`run`) and the sessions it plays; ``crowd`` holds the graph sessions' controllers."""

    def __init__(self, fps: float, clock: Clock, crowd: Crowd | None = None):
        self.fps = fps
        self.clock = clock
        self.crowd = crowd
        self.step_burst = MAX_SPEED  # step frames one session may play in a cycle
        self.step_rate = MAX_SPEED * fps  # step frames one session may play a second
        self._seats: dict[Session, _Seat] = {}
        self._wake: anyio.Event | None = None  # made by run(), on the event loop it runs on

    def join(self, session: Session) -> Outbox:
        """Play ``session`` from now (or the next frame of the others at its speed)."""
        send, receive = anyio.create_memory_object_stream[Frame](OUTBOX_FRAMES)
        now = self.clock.now()
        self._seats[session] = _Seat(send, self._peer_tick(session, now, now), session.speed, self.step_burst, now)
        self.wake()
        return receive

    def leave(self, session: Session) -> None:
        seat = self._seats.pop(session, None)
        if seat is not None:
            seat.outbox.close()

    async def post(self, session: Session, items: Frame) -> None:
        """Send ``items`` (the answer to a message) after the frames already made for the session."""
        seat = self._seats.get(session)
        if seat is not None and seat.failed is None:
            if items:  # a step message's answer is the frames it asks for, which this loop plays
                await seat.outbox.send(items)
            self.wake()

    def failure(self, session: Session) -> BaseException | None:
        """The error that ended ``session``'s play, if one did (its outbox is closed then)."""
        seat = self._seats.get(session)
        return None if seat is None else seat.failed

    def wake(self) -> None:
        """Wake a waiting loop: a session joined, was resumed or changed speed, or its outbox drained."""
        if self._wake is not None:
            self._wake.set()
            self._wake = anyio.Event()

    async def run(self) -> None:
        self._wake = anyio.Event()
        while True:
            until = self.cycle(self.clock.now())
            if until is None:  # nothing plays, or every player's client is behind: wait for a message
                await self._wake.wait()
            else:
                await self.clock.sleep(max(0.0, until - self.clock.now()))

    def cycle(self, now: float) -> float | None:
        """Step the sessions due at ``now``; when to look again (None: when woken)."""
        due = [s for s, seat in self._seats.items() if self._ready(s, seat, now) and self._due(s, seat, now)]
        steps = self._steps_due(now)
        try:
            self.tick(due, now, steps)
        except Exception as exc:  # a failure of the batched step itself ends the sessions in it
            log.error("the play loop failed", exc_info=exc)
            for session in [*due, *steps]:
                if self._seats[session].failed is None:
                    self._fail(session, exc)
        waiting = [seat.next_tick for s, seat in self._seats.items() if self._ready(s, seat, now)]
        waiting += [  # a stepping session, once its bucket is full again
            seat.credit_at + (self.step_burst - seat.credit) / self.step_rate
            for s, seat in self._seats.items()
            if s.steps_queued and seat.failed is None and self._room(seat)
        ]
        return min(waiting) if waiting else None

    def tick(self, due: list[Session], now: float, steps: dict[Session, int] | None = None) -> None:
        """One frame of each session in ``due`` and ``steps[s]`` step frames of each in ``steps``
        (sessions with frames to step are never due): in rounds, each one crowd step of the
        graph sessions in it."""
        steps = steps or {}
        for k in range(max(1, *steps.values()) if steps else 1):
            batch = (due if k == 0 else []) + [s for s, n in steps.items() if n > k and not self._seats[s].failed]
            self._play(batch, now, stepping=steps.keys())

    def _play(self, batch: list[Session], now: float, stepping: Collection[Session]) -> None:
        """One frame of each session in ``batch``: graph sessions in one crowd step."""
        batched = [s for s in batch if isinstance(s.source, GraphPlayer)] if self.crowd is not None else []
        if batched:
            assert self.crowd is not None
            try:
                rotations, translations = self.crowd.step([_controller(s) for s in batched])
            except CrowdStepError as failed:
                broken = {id(controller): exc for controller, exc in failed.failures}
                for session in batched:
                    if id(_controller(session)) in broken:
                        self._fail(session, broken[id(_controller(session))])
                rotations, translations = self.crowd.poses
            for session in batched:
                if self._seats[session].failed is None:
                    row = self.crowd.index(_controller(session))
                    pose = (rotations[row], translations[row])
                    self._deliver(session, lambda s=session, p=pose: _played(s, *p), now, session in stepping)
        for session in batch:
            if session not in batched:
                self._deliver(session, session.source.step, now, session in stepping)

    def _steps_due(self, now: float) -> dict[Session, int]:
        """How many step frames each session with some waiting plays now: what its bucket,
        its waiting steps and its outbox allow."""
        steps = {}
        for session, seat in self._seats.items():
            seat.credit = min(self.step_burst, seat.credit + (now - seat.credit_at) * self.step_rate)
            seat.credit_at = now
            if seat.failed is None and session.steps_queued:
                n = min(int(seat.credit), session.steps_queued, self._room(seat))
                if n > 0:
                    steps[session] = n
                    seat.credit -= n
        return steps

    def _deliver(self, session: Session, pose: Callable[[], Pose], now: float, step: bool) -> None:
        """Send the frame of the pose ``pose()`` plays: a step frame, or the next of its schedule."""
        seat = self._seats[session]
        try:
            frame = session.stepped(*pose(), now) if step else session.show(*pose(), now)
            seat.outbox.send_nowait(frame)
        except Exception as exc:  # one session's failure ends only that session
            self._fail(session, exc)
            return
        if step:
            return
        if session.speed != seat.speed:  # a new speed: join the schedule of the others at it
            seat.speed = session.speed
            seat.next_tick = self._peer_tick(session, now, seat.next_tick + self._period(session))
        else:
            seat.next_tick += self._period(session)
        if seat.next_tick < now - LAG_RESET_SECONDS:
            seat.next_tick = now  # far behind: one frame now, then on schedule from here

    def _fail(self, session: Session, exc: BaseException) -> None:
        seat = self._seats[session]
        seat.failed = exc
        seat.outbox.close()  # the connection sends what is left, then raises the error

    def _ready(self, session: Session, seat: _Seat, now: float) -> bool:
        """Playing, and its client keeping up."""
        if seat.failed is not None:
            return False
        if session.paused or session.steps_queued:
            seat.next_tick = self._peer_tick(session, now, now)  # played again from then
            return False
        return self._room(seat) > 0

    def _room(self, seat: _Seat) -> int:
        """Frames the session's outbox can take: none while its client is not reading."""
        return OUTBOX_FRAMES - seat.outbox.statistics().current_buffer_used

    def _due(self, session: Session, seat: _Seat, now: float) -> bool:
        return seat.next_tick <= now + COALESCE_FRAMES * self._period(session)

    def _period(self, session: Session) -> float:
        return 1.0 / (self.fps * session.speed)

    def _peer_tick(self, session: Session, now: float, otherwise: float) -> float:
        """The next frame time of another playing session at the same speed, if there is one."""
        peers = [
            seat.next_tick
            for s, seat in self._seats.items()
            if s is not session and not (s.paused or s.steps_queued) and seat.failed is None
            and s.speed == session.speed
        ]
        return min(peers) if peers and min(peers) >= now else otherwise


def _controller(session: Session):  # noqa: ANN202 - the Controller of a graph session
    assert isinstance(session.source, GraphPlayer)
    return session.source.controller


def _played(session: Session, rotations: np.ndarray, translations: np.ndarray) -> Pose:
    """The pose a graph session's controller played in the crowd step, followed up."""
    assert isinstance(session.source, GraphPlayer)
    session.source.played(rotations, translations)
    return rotations, translations
