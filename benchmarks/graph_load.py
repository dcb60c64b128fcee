"""What validating a .mlmg file on load costs: load_graph with and without its checks.

Loads one graph file (default: the bundled sample, built into a temporary folder if no
``--graph`` is given) with ``verify`` on and off, and the same loads with the part checks
(mlmg.graph.validate.check_parts) replaced by nothing: the reference. Times are the fastest of
``--runs`` loads after a warm-up (on a shared machine the fastest is the least disturbed). Prints
JSON, then a plain table.

    .venv/bin/python benchmarks/graph_load.py [--graph out/sample.mlmg] [--runs 21]
"""

from __future__ import annotations

import argparse
import io
import json
import tempfile
import time
from pathlib import Path
from unittest import mock

import numpy as np

from mlmg.graph import multilayer, store
from mlmg.graph.validate import check_parts

ROOT = Path(__file__).resolve().parents[1]


def fastest_load(path: Path, verify: bool, runs: int) -> float:
    store.load_graph(path, verify=verify)
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        store.load_graph(path, verify=verify)
        times.append(time.perf_counter() - start)
    return min(times)


def sample_graph(folder: Path) -> Path:
    from mlmg.construct.layers import build_multilayer
    from mlmg.project import load_project

    path = folder / "sample.mlmg"
    store.save_graph(build_multilayer(load_project(ROOT / "examples" / "bandai.toml")), path)
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--graph", type=Path)
    parser.add_argument("--runs", type=int, default=21)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = args.graph or sample_graph(Path(tmp))
        rows = {}
        for verify in (True, False):
            checked = fastest_load(path, verify, args.runs)
            with mock.patch.object(multilayer, "check_parts", lambda meta, arrays: None):
                unchecked = fastest_load(path, verify, args.runs)
            rows[f"verify={verify}"] = {"checked_ms": checked * 1e3, "unchecked_ms": unchecked * 1e3}
        with store.zipfile.ZipFile(path) as zf:
            meta = json.loads(zf.read(store.META))
            arrays = {store._key(n): np.load(io.BytesIO(zf.read(n)), allow_pickle=False)
                      for n in zf.namelist() if n.endswith(".npy")}
        checks = []
        for _ in range(args.runs):
            start = time.perf_counter()
            check_parts(meta, arrays)
            checks.append(time.perf_counter() - start)
        check_ms = min(checks) * 1e3
        result = {"graph": str(path), "bytes": path.stat().st_size, "runs": args.runs, "loads": rows,
                  "check_parts_ms": check_ms}
    print(json.dumps(result, indent=1))
    print(f"\n{'load':<14}{'checked ms':>12}{'reference ms':>14}{'added':>8}")
    for name, row in rows.items():
        added = row["checked_ms"] / row["unchecked_ms"] - 1
        print(f"{name:<14}{row['checked_ms']:>12.1f}{row['unchecked_ms']:>14.1f}{added:>8.0%}")
    print(f"check_parts alone: {check_ms:.2f} ms on {result['bytes']:,} bytes")


if __name__ == "__main__":
    main()
