"""The viewer under load: 32 well-behaved tabs on a real server (``mlmg serve`` on loopback, in its
own process) while one more client floods it with ``step`` messages of 300 frames and
downloads of its recording, 10 at a time.

Prints JSON and a table: for the 32 tabs, frames per second (the slowest tab and the mean) and
the p99 and largest gap between frames, as the tabs' clock saw them arrive ("client") and as the
server's play loop stamped them ("server": header float 3, the loop time each frame was made
at, which a busy client process cannot blur), without and with the flooding client, and how
long the server's loop waited for a CPU meanwhile ("cpu wait"); with ``--baseline REV`` the
same runs on the server of an older commit (from ``git archive``) beside it, measured by the
client only (an old server stamps nothing).

The server plays at a real-time priority where this process may give one (root), the tabs at a
lower one, the flood at the normal one: the machine's other jobs, however many, then take
nothing from the server (its cpu wait is ~0 ms/s with load average 14 here), and what is
measured is what the server itself does with the flood.

    python benchmarks/server_load.py [--graph bandai.mlmg] [--clients 32] [--seconds 4] [--baseline REV]

The harness (``running_server``, ``measure``) is :mod:`mlmg.testing.server_load`, which
tests/test_server_load.py runs too.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

from mlmg.testing.server_load import FLOOD_SESSIONS, FLOODS, measure, running_server

REPO = Path(__file__).resolve().parents[1]


def _old_source(rev: str, into: Path) -> Path:
    """The src/ tree of commit ``rev``."""
    archive = subprocess.run(["git", "-C", str(REPO), "archive", rev, "src"], check=True, capture_output=True).stdout
    archive_path = into / "src.tar"
    archive_path.write_bytes(archive)
    with tarfile.open(archive_path) as tar:
        tar.extractall(into, filter="data")
    return into / "src"


def _table(rows: list[tuple[str, dict]]) -> str:
    head = f"{'server':<10} {'flood':<16} {'fps min':>8} {'fps mean':>9} {'p99 gap':>8} {'max gap':>8}" \
           f" {'srv fps min':>12} {'srv p99':>8} {'srv max':>8} {'cpu wait':>9}"
    lines = [head, "-" * len(head)]
    for name, r in rows:
        def ms(v: float | None) -> str:
            return "-" if v is None else f"{v:.0f} ms"

        lines.append(
            f"{name.split(':')[0]:<10} {name.split(':')[1]:<16} {r['client_fps_min']:>8.1f}"
            f" {r['client_fps_mean']:>9.1f} {ms(r['client_p99_gap_ms']):>8} {ms(r['client_max_gap_ms']):>8}"
            f" {'-' if r['server_fps_min'] is None else format(r['server_fps_min'], '.1f'):>12}"
            f" {ms(r['server_p99_gap_ms']):>8} {ms(r['server_max_gap_ms']):>8}"
            f" {r['server_wait_ms_per_s']:>5.0f} ms/s"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--graph", type=Path, help="a .mlmg file (default: the bundled sample, built now)")
    parser.add_argument("--clients", type=int, default=32)
    parser.add_argument("--seconds", type=float, default=4.0)
    parser.add_argument("--baseline", help="also measure the server of this commit (e.g. the one before the fix)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="mlmg-load-") as tmp:
        graph = args.graph
        if graph is None:
            from sample import sample_graph

            from mlmg.graph.store import save_graph

            graph = Path(tmp) / "bandai.mlmg"
            save_graph(sample_graph(None), graph)
        servers = [("current", None)]
        if args.baseline:
            servers.append((args.baseline[:10], _old_source(args.baseline, Path(tmp))))
        rows = []
        for name, source in servers:
            for flood in FLOODS if source is None else (FLOODS[0], FLOODS[-1]):
                with running_server(graph, args.clients + FLOOD_SESSIONS, source) as server:
                    rows.append((f"{name}:{flood or 'none'}", measure(server, args.clients, args.seconds, flood)))
                print(_table(rows[-1:]).splitlines()[-1], file=sys.stderr, flush=True)  # as each run ends
    print(json.dumps({"clients": args.clients, "seconds": args.seconds, "runs": dict(rows)}, indent=2))
    print(_table(rows))


if __name__ == "__main__":
    main()
