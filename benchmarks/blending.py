"""Cross-fade blending (Kovar) against inertialization (offset decay), measured on one script.

A 60-second Motion Script that walks, stands, talks and waves is played with each blending
mode and the same seed; the table gives the metrics of mlmg.runtime.metrics: transition RMS error,
foot skating, and the velocity jump at blend boundaries next to the same statistic elsewhere.

    python benchmarks/blending.py [--graph bandai.mlmg]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from sample import sample_graph

from mlmg.apps.synthesis import run_script
from mlmg.runtime.controller import Settings
from mlmg.script import parse_script

SCRIPT = """
WALK for 6 sec
IDLE for 5 sec
WALK with Upper-Body TALK for 8 sec
TALK and IDLE for 6 sec
WALK with Upper-Body WAVE for 8 sec
RUN for 5 sec
WALK for 6 sec
IDLE with Upper-Body WAVE for 6 sec
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--graph", type=Path, default=None)
    parser.add_argument("--seconds", type=float, default=60.0)
    args = parser.parse_args()
    graph = sample_graph(args.graph)
    script = parse_script(SCRIPT)
    result = {}
    for mode in ("crossfade", "inertialize"):
        run = run_script(
            graph, script, seconds=args.seconds, seed=1, start="walk_normal", settings=Settings(blending=mode)
        )
        result[mode] = run.metrics.as_dict()
    print(json.dumps(result, indent=1))
    print()
    print(f"{'mode':>12} {'transitions':>11} {'rms mean':>9} {'skating':>8} {'jump@blend':>11} {'elsewhere':>10}")
    for mode, m in result.items():
        print(
            f"{mode:>12} {m['transitions']:>11} {m['transition_rms_mean']:>9.2f} {m['foot_skating_ratio']:>8.1%} "
            f"{m['velocity_jump_boundary']:>11.1f} {m['velocity_jump_elsewhere']:>10.1f}"
        )


if __name__ == "__main__":
    main()
