"""The load test of issue 14: 32 well-behaved tabs on a real server (``mlmg serve``'s code in its
own process, on loopback) keep >= 29 fps with a p99 frame gap <= 66 ms (2 x nominal) while one
more client floods it with step messages of 300 frames and 16 KB frames of escaped quotes (each
on a session of its own) and downloads of its recording.

What is measured is what the server controls: the frames as its play loop made them (each
frame's header stamps the loop time it was made at), with the server at a real-time priority
where the test may give one (root), so that no other job on the machine, however busy, takes the
CPU from it when it wants it (mlmg.testing.server_load). The flood runs at the normal priority,
like any other job. The tabs' own arrival times are printed beside the stamps, and the tabs must
see at least 25 fps too. The test never skips: where no real-time priority may be given, a miss
says how long the server waited for a CPU meanwhile."""

from __future__ import annotations

from mlmg.testing.server_load import FLOOD_SESSIONS, measure, running_server

TABS = 32
MIN_FPS = 29.0
MAX_P99_GAP_MS = 66.0
MIN_CLIENT_FPS = 25.0


def bar_missed(result: dict) -> str | None:
    fps, p99 = result["server_fps_min"], result["server_p99_gap_ms"]
    if fps is None or fps < MIN_FPS or p99 is None or p99 > MAX_P99_GAP_MS:
        return (
            f"slowest tab {fps} fps, p99 frame gap {p99} ms, with the server at {result['priority']} priority "
            f"(its loop waited {result['server_wait_ms_per_s']} ms a second for a CPU)"
        )
    return None


def test_32_tabs_keep_their_frame_rate_while_another_client_floods(sample_graph_path):
    with running_server(sample_graph_path, sessions=TABS + FLOOD_SESSIONS) as server:
        result = measure(server, TABS, seconds=4.0, flood="steps+downloads+hostile", warmup=1.0)
    print("with the flood:", result)
    flood = result["flood"]
    sent = flood["sent"]
    assert sent["steps"] >= 100 and sent["hostile"] >= 100 and flood["downloads"].get(200, 0) >= 1  # it did flood
    assert result["refused"] == 0
    assert bar_missed(result) is None, bar_missed(result)
    assert result["client_fps_min"] >= MIN_CLIENT_FPS
