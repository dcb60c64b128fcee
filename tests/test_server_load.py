"""The load test of issue 14: 32 well-behaved tabs on a real server (``mlmg serve``'s code in its
own process, on loopback) keep >= 29 fps with a p99 frame gap <= 66 ms (2 x nominal) while one
more client floods it with step messages of 300 frames and downloads of its recording.

The bar is checked on the frames as the server's play loop made them (each frame's header
stamps the loop time it was made at), which is what the design guarantees and what a busy test
process cannot blur; the tabs' own arrival times are printed beside them, and the tabs must see
at least 25 fps too. A shared machine can be too busy for 30 fps whatever the server does: how
late a process at the same priority wakes from a frame's sleep is measured meanwhile, and if
that left no budget the test is skipped, saying so, rather than failed. The server and the clients
run at raised priority where the test may set it (root), as builds on such machines do
(benchmarks/server_load.py)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from server_load import measure, running_server  # noqa: E402

TABS = 32
MIN_FPS = 29.0
MAX_P99_GAP_MS = 66.0
MIN_CLIENT_FPS = 25.0
MAX_MACHINE_LAG_MS = 10.0  # a process waking later than this (p99) leaves the 66 ms bar no budget: a frame is 33 ms
# and the server's own jitter with 33 tabs about 20 ms (p99 gap 49-55 ms on a quiet machine)


def bar_missed(result: dict) -> str | None:
    fps, p99 = result["server_fps_min"], result["server_p99_gap_ms"]
    if fps is None or fps < MIN_FPS or p99 is None or p99 > MAX_P99_GAP_MS:
        return f"slowest tab {fps} fps, p99 frame gap {p99} ms"
    return None


def test_32_tabs_keep_their_frame_rate_while_another_client_floods(sample_graph_path):
    with running_server(sample_graph_path, sessions=TABS + 1) as url:
        result = measure(url, TABS, seconds=4.0, flood="steps+downloads", warmup=1.0)
    print("with the flood:", result)
    lag = result["machine_lag_ms"]
    if lag > MAX_MACHINE_LAG_MS:
        pytest.skip(f"this machine was too busy to measure 30 fps: a process woke {lag} ms late (p99) meanwhile")
    flood = result["flood"]
    assert flood["steps_sent"] >= 100 and sum(flood["downloads"].values()) >= 1  # it did flood
    assert result["refused"] == 0
    assert bar_missed(result) is None, bar_missed(result)
    assert result["client_fps_min"] >= MIN_CLIENT_FPS
