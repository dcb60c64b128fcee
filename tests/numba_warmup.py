"""The test session's numba warm-up on a fresh clone: `mlmg demo --no-serve`'s work in two steps,
each marked by a file in the folder given, so that a pytest-xdist worker starts a test module as
soon as the kernels it needs are in numba's on-disk cache (numba_cache.warmup_step) instead of
compiling them itself at the same time:

- ``build``: the sample project loaded and its graph built (the BVH scanner, the distance kernels);
- ``all``: the sample script run on that graph and written (the run time's kernels).

A step that fails still writes its file (and the ones after it): the tests that need those
kernels then compile them themselves and report the failure."""

from __future__ import annotations

import sys
from pathlib import Path


def main(folder: Path) -> None:
    try:
        from mlmg.apps.cli import build_graph_file, read_script
        from mlmg.apps.synthesis import run_script, write_run
        from mlmg.project.sample import sample_config, sample_script
        from mlmg.script import parse_script

        graph = build_graph_file(sample_config(), folder / "bandai.mlmg", use_cache=False)
        (folder / "build").touch()
        script = sample_script()
        result = run_script(graph, parse_script(read_script(script), source=str(script)), seed=0)
        write_run(result, folder / "demo.bvh")
    finally:
        for step in ("build", "all"):
            if not (folder / step).exists():
                (folder / step).touch()


if __name__ == "__main__":
    main(Path(sys.argv[1]))
