"""What the experiments share: their command line, and writing pictures and JSON atomically."""

from __future__ import annotations

import argparse
import io
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from sample import sample_graph  # noqa: E402

from mlmg.fileio import atomic_write_bytes  # noqa: E402
from mlmg.graph.multilayer import MultiLayerGraph  # noqa: E402

OUT = Path(__file__).resolve().parent / "out"


def arguments(doc: str, **extra: int) -> tuple[argparse.Namespace, MultiLayerGraph]:
    """``--graph`` (default: build the sample), ``--out`` and any ``--NAME`` integers given."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("--graph", type=Path, default=None, help="a .mlmg file (default: build the sample)")
    parser.add_argument("--out", type=Path, default=OUT, help="folder for the picture and the JSON")
    for name, default in extra.items():
        parser.add_argument(f"--{name}", type=int, default=default)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    return args, sample_graph(args.graph)


def save_figure(fig, path: Path) -> None:  # noqa: ANN001 - a matplotlib Figure
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    atomic_write_bytes(path, buf.getvalue())


def save_json(data: object, path: Path) -> None:
    atomic_write_bytes(path, json.dumps(data, indent=1).encode("utf-8"))
