"""The server's one stepping loop: every due tab in one batched crowd step, each tab's frames in
its own outbox, a failing tab ended alone, paused and slow tabs not stepped."""

from __future__ import annotations

import anyio
import pytest
from conftest import break_on_next_step

from mlmg.apps.server.session import GraphPlayer, Session
from mlmg.apps.server.stepper import OUTBOX_FRAMES, Stepper
from mlmg.runtime.crowd import Crowd


def tabs(graph, n):
    crowd = Crowd(graph)
    stepper = Stepper(graph.fps, crowd)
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
        failure = outboxes[1].receive_nowait()
        assert isinstance(failure, RuntimeError) and "boom" in str(failure)
        assert isinstance(outboxes[0].receive_nowait()[0], bytes)
        assert isinstance(outboxes[2].receive_nowait()[0], bytes)
        assert not stepper._due(sessions[1], stepper._seats[sessions[1]], anyio.current_time() + 1)

    anyio.run(main)


def test_a_tab_that_does_not_read_is_not_stepped(sample_graph):
    async def main():
        _, stepper, sessions, outboxes = tabs(sample_graph, 1)
        seat = stepper._seats[sessions[0]]
        for _ in range(3 * OUTBOX_FRAMES):
            if stepper._due(sessions[0], seat, seat.next_tick):
                stepper.tick(sessions, seat.next_tick)
        assert sessions[0].frames_sent == OUTBOX_FRAMES - 1  # one place kept for an error
        outboxes[0].receive_nowait()
        assert stepper._due(sessions[0], seat, seat.next_tick)

    anyio.run(main)
