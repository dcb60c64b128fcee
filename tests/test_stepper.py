"""The server's one play loop: every due tab in one batched crowd step, each tab's frames in its
own outbox, a failing tab ended alone, paused and slow tabs not stepped."""

from __future__ import annotations

import anyio
import pytest
from conftest import break_on_next_step

from mlmg.apps.server.session import MAX_SPEED, MAX_STEP_FRAMES, GraphPlayer, Session
from mlmg.apps.server.stepper import OUTBOX_FRAMES, LoopClock, Stepper
from mlmg.runtime.crowd import Crowd


def tabs(graph, n, clock=None):
    crowd = Crowd(graph)
    stepper = Stepper(graph.fps, clock or LoopClock(), crowd)
    sessions, outboxes = [], []
    for i in range(n):
        player = GraphPlayer(crowd.add("walk_normal", seed=i))
        sessions.append(Session(player, graph.skeleton, graph.fps, run_script=player.run_script))
        outboxes.append(stepper.join(sessions[-1]))
    return crowd, stepper, sessions, outboxes


def test_due_tabs_share_one_batched_step(sample_graph, monkeypatch):
    async def main():
        crowd, stepper, sessions, outboxes = tabs(sample_graph, 4)
        calls = []
        original = crowd.step
        monkeypatch.setattr(crowd, "step", lambda members=None: (calls.append(len(members)), original(members))[1])
        sessions[3].paused = True
        now = anyio.current_time()
        stepper.tick([s for s in sessions if not s.paused], now)
        assert calls == [3]
        for session, outbox in zip(sessions[:3], outboxes, strict=False):
            frame = outbox.receive_nowait()
            assert isinstance(frame[0], bytes) and session.frames_sent == 1
        with pytest.raises(anyio.WouldBlock):
            outboxes[3].receive_nowait()
        assert sessions[0].source.controller.n_steps == 1 and sessions[3].source.controller.n_steps == 0

    anyio.run(main)


def test_a_tab_whose_controller_fails_ends_alone(sample_graph, monkeypatch):
    async def main():
        crowd, stepper, sessions, outboxes = tabs(sample_graph, 3)
        break_on_next_step(monkeypatch, sessions[1].source.controller)
        stepper.tick(sessions, anyio.current_time())
        failure = stepper.failure(sessions[1])
        assert isinstance(failure, RuntimeError) and "boom" in str(failure)
        with pytest.raises(anyio.EndOfStream):  # closed: the connection raises the failure
            outboxes[1].receive_nowait()
        assert stepper.failure(sessions[0]) is None
        assert isinstance(outboxes[0].receive_nowait()[0], bytes)
        assert isinstance(outboxes[2].receive_nowait()[0], bytes)
        assert not stepper._ready(sessions[1], stepper._seats[sessions[1]], anyio.current_time() + 1)

    anyio.run(main)


def test_a_tab_that_does_not_read_is_not_stepped(sample_graph):
    async def main():
        _, stepper, sessions, outboxes = tabs(sample_graph, 1)
        seat = stepper._seats[sessions[0]]
        for _ in range(3 * OUTBOX_FRAMES):
            if stepper._ready(sessions[0], seat, seat.next_tick):
                stepper.tick(sessions, seat.next_tick)
        assert sessions[0].frames_sent == OUTBOX_FRAMES
        outboxes[0].receive_nowait()
        assert stepper._ready(sessions[0], seat, seat.next_tick)

    anyio.run(main)


class SetClock:
    """A clock that shows the time the test sets."""

    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        return self.t

    async def sleep(self, seconds: float) -> None:
        raise AssertionError("the test drives the loop's cycles itself")


def test_tabs_joining_at_different_times_share_one_step_per_frame(sample_graph, monkeypatch):
    """Tabs at one speed join the schedule of those already playing, so once all have joined,
    each of their frames is one batched step of all three, whenever each joined; a tab at twice
    the speed keeps its own pace (riding along when it is due at the same time)."""

    async def main():
        crowd, stepper, sessions, _ = tabs(sample_graph, 4)
        for session in sessions:
            stepper.leave(session)
        stepper.clock = clock = SetClock()
        batches = []
        original = crowd.step

        def step(members=None):
            batches.append({id(m) for m in members})
            return original(members)

        monkeypatch.setattr(crowd, "step", step)
        sessions[3].speed = 2.0
        period = 1.0 / sample_graph.fps
        joins = {0: 0.0, 1: 0.37 * period, 2: 1.74 * period, 3: 2.2 * period}  # tab -> when it opens
        outboxes, until = {}, 0.0
        while clock.t < 40 * period:
            clock.t = min([until, *(t for i, t in joins.items() if i not in outboxes and t > clock.t - 1e-12)])
            for i, t in joins.items():
                if i not in outboxes and t <= clock.t:
                    outboxes[i] = stepper.join(sessions[i])
            until = stepper.cycle(clock.t)
            for outbox in outboxes.values():  # the tabs read everything at once
                while True:
                    try:
                        outbox.receive_nowait()
                    except anyio.WouldBlock:
                        break
        ones = {id(s.source.controller) for s in sessions[:3]}
        after = [b for b in batches[-60:] if b & ones]
        assert after and all(ones <= b for b in after)  # never split between steps
        steps = [s.source.controller.n_steps for s in sessions]
        assert steps[3] == pytest.approx(2 * (steps[0] - 2), abs=2)

    anyio.run(main)


def drain(outbox) -> list:
    items = []
    while True:
        try:
            items += outbox.receive_nowait()
        except anyio.WouldBlock:
            return items


def test_step_frames_are_played_by_the_loop_at_a_bounded_rate(sample_graph):
    """A tab sending 100 step messages of 300 frames: the handler plays none of them (all but the
    first are refused, as more than MAX_STEP_FRAMES would wait); the loop plays them at MAX_SPEED
    x fps a second, never more than MAX_SPEED in a cycle, while the other tab keeps its 30 fps."""

    async def main():
        clock = SetClock()
        _, stepper, (flooder, other), outboxes = tabs(sample_graph, 2, clock)
        answers = [flooder.handle({"type": "step", "frames": MAX_STEP_FRAMES, "id": i}) for i in range(100)]
        assert answers[0] == [] and flooder.frames_sent == 0
        assert all(a[0]["type"] == "error" and "busy: 300 frames" in a[0]["message"] for a in answers[1:])
        fps, seconds = sample_graph.fps, 2.0
        got = {flooder: [], other: []}
        until = 0.0
        while until < seconds:
            clock.t = until
            before = flooder.frames_sent
            until = stepper.cycle(clock.t)
            assert flooder.frames_sent - before <= MAX_SPEED
            for session, outbox in zip((flooder, other), outboxes, strict=True):
                got[session] += [(clock.t, m) for m in drain(outbox)]
        step_frames = [t for t, m in got[flooder] if isinstance(m, bytes)]
        assert len(step_frames) == pytest.approx(MAX_SPEED * fps * seconds, abs=MAX_SPEED)
        assert len([m for _, m in got[other] if isinstance(m, bytes)]) == pytest.approx(fps * seconds, abs=1)
        while flooder.steps_queued:  # the rest of the 300
            clock.t = stepper.cycle(clock.t)
            got[flooder] += [(clock.t, m) for m in drain(outboxes[0])]
        messages = [m for _, m in got[flooder]]
        assert sum(isinstance(m, bytes) for m in messages) == MAX_STEP_FRAMES
        reply = next(i for i, m in enumerate(messages) if isinstance(m, dict) and m["type"] == "reply")
        assert messages[reply] == {"type": "reply", "re": "step", "id": 0, "ok": True, "message": "stepped 300 frames"}
        assert sum(isinstance(m, bytes) for m in messages[:reply]) == MAX_STEP_FRAMES  # after the last frame
        assert flooder.paused and flooder.handle({"type": "step", "frames": 5})[:1] == []  # room again

    anyio.run(main)
