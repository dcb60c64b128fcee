"""Fuzzing the viewer's websocket protocol: whatever a tab sends (any JSON, any known message
type with any fields, any text), its session answers and plays on, and the server logs no error.
``MLMG_FUZZ`` messages lists per run (`make fuzz`); a few in `make test`."""

from __future__ import annotations

import json
import logging

import pytest
from fastapi.testclient import TestClient
from fuzzing import budget
from hypothesis import given
from hypothesis import strategies as st
from test_server import next_frame, next_text

from mlmg.apps.server import create_app
from mlmg.apps.server.session import _HANDLERS

pytestmark = pytest.mark.fuzz

JSON = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.floats() | st.text(max_size=40),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=12,
)
FIELDS = st.sampled_from(["layer", "clips", "text", "value", "frames", "paused", "id", "clip", "seconds"])
MESSAGE = st.one_of(  # a known type with fields of any value, any JSON, any text
    st.builds(lambda kind, fields: json.dumps({**fields, "type": kind}),
              st.sampled_from(sorted(_HANDLERS)), st.dictionaries(FIELDS, JSON, max_size=4)),
    JSON.map(json.dumps),
    st.text(max_size=200),
)
ALIVE = "alive \u2603 check"  # the id of the last message, which no fuzzed one has


@pytest.fixture(scope="module")
def fuzz_client(sample_graph_path):
    with TestClient(create_app(graph_path=sample_graph_path, max_sessions=2)) as client:
        yield client


@budget(15)
@given(messages=st.lists(MESSAGE, min_size=1, max_size=6))
def test_any_message_gets_an_answer_and_the_session_plays_on(fuzz_client, messages):
    records: list[logging.LogRecord] = []
    handler = logging.Handler(logging.ERROR)
    handler.emit = records.append  # type: ignore[method-assign]
    logging.getLogger().addHandler(handler)
    try:
        with fuzz_client.websocket_connect("/ws") as ws:
            assert next_text(ws)["type"] == "hello"
            for text in messages:
                ws.send_text(text)
            ws.send_json({"type": "pause", "paused": False})
            ws.send_json({"type": "speed", "value": 1, "id": ALIVE})
            for _ in range(50):  # answers to the fuzzed messages come first, in order
                reply = next_text(ws, "reply")
                if reply.get("id") == ALIVE:
                    break
            assert reply.get("id") == ALIVE and reply["ok"] is True, messages
            next_frame(ws)
    finally:
        logging.getLogger().removeHandler(handler)
    assert not records, [r.getMessage() for r in records]
