"""The scan's budget store at library scale, with and without dropping on arrival what a full
span can no longer keep.

    .venv/bin/python benchmarks/budget_store.py [--frames 385000] [--arrivals 30000000]

Feeds the store as a layer's tiles would: directed candidates from clips of about 117 frames,
in batches of one tile's candidates, with the default budget (24 per 3-frame span), and reports
the CPU seconds of the store's adds and compactions (not of drawing the candidates), how many
entries the cut dropped, and whether both stores keep the same entries.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np


def feed(frames: int, arrivals: int, batch: int, early: bool, seed: int = 0) -> tuple[float, int, np.ndarray]:
    from mlmg.construct.distance.budget import BudgetStore

    rng = np.random.default_rng(seed)
    n_w = np.full(frames // 117, 117 - 10 + 1)
    span, per_span = 3, 24
    store = BudgetStore(None, per_span, span, limit=max(1 << 20, int(n_w.sum()) * 8),
                        spans=-(-n_w // span) if early else None)
    cpu = 0.0  # the store's own time, not the drawing of the candidates
    for start in range(0, arrivals, batch):
        n = min(batch, arrivals - start)
        clip = rng.integers(0, n_w.size, n)
        src = clip << 32 | rng.integers(0, n_w[0], n)
        dst = rng.integers(0, n_w.size, n) << 32 | rng.integers(0, n_w[0], n)
        rms, ids = rng.random(n) * 40.0, np.arange(start, start + n)
        t0 = time.process_time()
        store.add(src, dst, rms, ids)
        cpu += time.process_time() - t0
    t0 = time.process_time()
    kept = store.compact()
    return cpu + time.process_time() - t0, store.dropped, np.sort(kept[3])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=385_000)
    parser.add_argument("--arrivals", type=int, default=30_000_000)
    parser.add_argument("--batch", type=int, default=10_000, help="directed candidates per tile")
    args = parser.parse_args()
    t_plain, _, kept_plain = feed(args.frames, args.arrivals, args.batch, early=False)
    t_early, dropped, kept_early = feed(args.frames, args.arrivals, args.batch, early=True)
    report = {
        "frames": args.frames,
        "arrivals": args.arrivals,
        "kept": int(kept_plain.size),
        "cpu_s_without_cut": round(t_plain, 2),
        "cpu_s_with_cut": round(t_early, 2),
        "dropped_on_arrival": dropped,
        "same_kept": bool(np.array_equal(kept_plain, kept_early)),
    }
    print(json.dumps(report, indent=2))
    return 0 if report["same_kept"] else 1


if __name__ == "__main__":
    sys.exit(main())
