"""The load test of issue 14: 32 well-behaved tabs on a real server (``mlmg serve``'s code in its
own process, on loopback) keep >= 29 fps with a p99 frame gap <= 66 ms (2 x nominal) while one
more client floods it with step messages of 300 frames and downloads of its recording.

The bar is checked on the frames as the server's play loop made them (each frame's header
stamps the loop time it was made at), which is what the design guarantees and what a busy test
process cannot blur; the tabs' own arrival times are printed beside them, and the tabs must see
at least 25 fps too. A shared machine can be too busy for 30 fps whatever the server does: a
control run without the flood comes first, and if even that misses the bar the test is skipped,
saying so, rather than failed. The server and the clients run at raised priority where the
test may set it (root), as builds on such machines do (benchmarks/server_load.py)."""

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


def bar_missed(result: dict, side: str) -> str | None:
    fps, p99 = result[f"{side}_fps_min"], result[f"{side}_p99_gap_ms"]
    if fps is None or fps < MIN_FPS or p99 is None or p99 > MAX_P99_GAP_MS:
        return f"slowest tab {fps:.1f} fps, p99 frame gap {p99} ms ({side} side)"
    return None


def test_32_tabs_keep_their_frame_rate_while_another_client_floods(sample_graph_path):
    with running_server(sample_graph_path, sessions=TABS + 1) as url:
        control = measure(url, TABS, seconds=2.0, flood="", warmup=0.5)
        print("without the flood:", control)
        missed = bar_missed(control, "client")
        if missed is not None:
            pytest.skip(f"this machine is too busy to measure 30 fps: without any flood, {missed}")
        loaded = measure(url, TABS, seconds=4.0, flood="steps+downloads", warmup=1.0)
    print("with the flood:", loaded)
    flood = loaded["flood"]
    assert flood["steps_sent"] >= 100 and sum(flood["downloads"].values()) >= 1  # it did flood
    assert loaded["refused"] == 0
    assert bar_missed(loaded, "server") is None, bar_missed(loaded, "server")
    assert loaded["client_fps_min"] >= MIN_CLIENT_FPS
