"""The bad-input catalogue: every case of tests/bad_inputs/cases.toml run through the command line
(`mlmg info|build|explain|run ...`, the real entry point, in one child process) exits with status 2
and prints its expected message, one ``error:`` line (a Motion Script syntax error adds the line
and a caret), with no traceback, within a time limit and under 500 MB of peak RSS. The .mlmg cases
marked ``generated`` are made by the test from the sample graph (a stored copy would be 9 MB each).
docs/bad-inputs.md is generated from the same table (`python tests/test_bad_inputs.py --docs`)."""

from __future__ import annotations

import contextlib
import copy
import io
import json
import os
import resource
import signal
import subprocess
import sys
import tomllib
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
from graph_files import read_parts, scramble_deflated, write_parts

REPO = Path(__file__).resolve().parents[1]
BAD = REPO / "tests" / "bad_inputs"
DOCS_PAGE = REPO / "docs" / "bad-inputs.md"
CASES = tomllib.loads((BAD / "cases.toml").read_text(encoding="utf-8"))["case"]
MAX_RSS_MB = 500
CASE_SECONDS = 60  # a case still running after this is a hang


def _set(key: str, index, value) -> Callable[[dict, dict], None]:
    def edit(meta: dict, arrays: dict) -> None:
        a = arrays[key].copy()
        a[index] = value
        arrays[key] = a

    return edit


def _meta(change: Callable[[dict], None]) -> Callable[[dict, dict], None]:
    return lambda meta, arrays: change(meta)


def _npy_header(shape: tuple, descr: str = "<f8") -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": descr, "fortran_order": False, "shape": shape})
    return buf.getvalue()


# generated .mlmg cases: the sample graph with one edit, its checksums recomputed (graph_files)
EDITS: dict[str, Callable[[dict, dict], None]] = {
    "own-parent": _meta(lambda m: m["layers"][2].update(parent=2)),
    "parent-cycle": _meta(lambda m: (m["layers"][2].update(parent=3), m["layers"][3].update(parent=2))),
    "skeleton-cycle": _set("skeleton/parents", 3, 5),
    "node-out-of-range": _set("layers/1/trans_dst", 0, 10**6),
    "clip-out-of-range": _set("layers/0/node_clip", -1, 21),
    "fps-zero": _meta(lambda m: m["clips"][0].update(fps=0)),
    "fps-nan": _meta(lambda m: m["clips"][0].update(fps=float("nan"))),
    "fps-text": _meta(lambda m: m["clips"][0].update(fps="x")),
    "no-clips": _meta(lambda m: m.update(clips=[])),
    "no-layers": _meta(lambda m: m.update(layers=[])),
    "nan-rotation": _set("clips/rotations", (0, 0, 0), np.nan),
    "unknown-channel": _meta(lambda m: m["skeleton"]["channels"][1].__setitem__(0, "Wrotation")),
    "window-1e9": _meta(lambda m: m.update(window=10**9)),
    "resampled-text": _meta(lambda m: m["build_info"].update(resampled="all")),
    "members-empty": lambda m, a: a.update({"layers/1/members": np.zeros(0, np.int64)}),
    "rotation-1e300": _set("clips/rotations", (0, 0, 0), 1e300),
    "rotation-zero": _set("clips/rotations", (0, 0), 0.0),
    "fps-1e300": _meta(lambda m: m["clips"][0].update(fps=1e300)),
    "fps-1e-300": _meta(lambda m: m["clips"][0].update(fps=1e-300)),
    "fps-1e6": _meta(lambda m: m["clips"][1].update(fps=1e6)),
    "fps-mixed": _meta(lambda m: m["clips"][1].update(fps=60.0)),
    "curve-nan": _set("layers/0/connectivity_curve", (0, 1), np.nan),
    "clip-name-twice": _meta(lambda m: m["clips"][1].update(name=m["clips"][0]["name"].upper())),
    "layer-name-twice": _meta(lambda m: m["layers"][1].update(name=m["layers"][0]["name"])),
    "position-1e200": _set("clips/translations", (0, 0, 0), 1e200),
    "plausibility-nan": _set("layers/2/plausibility_depths", (0, 1), np.nan),
    "plausibility-clip": _set("layers/2/plausibility_pairs", (1, 0), 21),
    "plausibility-bound-zero": _meta(lambda m: m["layers"][2]["plausibility"].update(bounds=[1.0, 0.0, 1.0])),
}
# generated .mlmg cases of a size measured in hundreds of MB once unpacked (entry, its .npy header's
# shape and the array it replaces): deflated zeros, checksums right
BOMBS: dict[str, tuple[str, tuple[int, ...], str]] = {
    "oms-900mb": ("arrays/layers/0/oms.npy", (10_607, 10_607), "layers/0/oms"),  # past the inflate cap
    "oms-200mb": ("arrays/layers/0/oms.npy", (5_000, 5_000), "layers/0/oms"),  # under it: against meta.json
}
# generated cases whose damage is in the container: (meta.json bytes, or None to keep it; extra raw entries;
# arrays to leave out; compression of the arrays)
CONTAINERS: dict[str, tuple[bytes | None, dict[str, bytes], tuple[str, ...], int]] = {
    "npy-trillion": (None, {"arrays/layers/0/oms.npy": _npy_header((10**12,)) + bytes(64)}, ("layers/0/oms",),
                     zipfile.ZIP_STORED),
    "npy-objects": (None, {"arrays/clips/lengths.npy": _npy_header((2,), "|O") + bytes(64)}, ("clips/lengths",),
                    zipfile.ZIP_STORED),
    "meta-70mb": (b"{}" + b" " * (70 << 20), {}, (), zipfile.ZIP_STORED),
    "meta-nested": (b"[" * 100_000 + b"]" * 100_000, {}, (), zipfile.ZIP_STORED),
    "meta-not-utf8": (b'{"name": "\xff"}', {}, (), zipfile.ZIP_STORED),
    "bzip2": (None, {}, (), zipfile.ZIP_BZIP2),
}


def make_graphs(sample: Path, folder: Path) -> None:
    """Every generated .mlmg case of the catalogue into ``folder``."""
    meta, arrays = read_parts(sample)
    for name, edit in EDITS.items():
        m, a = copy.deepcopy(meta), dict(arrays)
        edit(m, a)
        write_parts(folder / f"{name}.mlmg", m, a)
    for name, (meta_bytes, raw, drop, compress) in CONTAINERS.items():
        a = {k: v for k, v in arrays.items() if k not in drop}
        # one array entry compressed is what the case needs (the message names the first), not seconds of bzip2
        write_parts(
            folder / f"{name}.mlmg", meta_bytes or meta, a, raw, compress=compress, compressed=("skeleton/parents",)
        )
    for name, (entry, shape, replaced) in BOMBS.items():
        header = _npy_header(shape)
        a = {k: v for k, v in arrays.items() if k != replaced}
        write_parts(folder / f"{name}.mlmg", meta, a, zeros={entry: (header, 8 * int(np.prod(shape)))})
    lists = {**meta, "build_info": {**meta["build_info"], "notes": "LISTS"}}
    write_parts(folder / "meta-20m-lists.mlmg",  # 60 MB of JSON that deflates to 60 kB
                json.dumps(lists).encode().replace(b'"LISTS"', b"[" + b"[]," * 20_000_000 + b"[]]"), arrays)
    write_parts(folder / "newer-schema.mlmg", meta, arrays, manifest={"schema": 99, "mlmg_version": "9.0"})
    (folder / "truncated.mlmg").write_bytes(sample.read_bytes()[:5000])
    deflated = write_parts(folder / "damaged-deflate.mlmg", meta, arrays, compress=zipfile.ZIP_DEFLATED)
    scramble_deflated(deflated, "arrays/clips/rotations.npy")


def make_inputs(folder: Path) -> None:
    """The generated cases that are not graphs, into ``folder`` (gen/): special files (FIFOs, links
    to devices, a directory named like a graph), BVH files of 40 to 100 MB, and configs of clips
    beside them."""
    folder.mkdir()
    for name in ("fifo.bvh", "fifo.toml", "fifo.ms", "fifo.mlmg"):
        os.mkfifo(folder / name)
    (folder / "zero.mlmg").symlink_to("/dev/zero")
    (folder / "urandom.mlmg").symlink_to("/dev/urandom")
    (folder / "folder.mlmg").mkdir()
    walk = REPO / "data" / "bandai-namco-1" / "dataset-1_walk_normal_001.bvh"
    (folder / "walk.bvh").symlink_to(walk)
    data = walk.read_bytes()
    frames = data.index(b"\n", data.index(b"Frame Time")) + 1
    (folder / "newlines.bvh").write_bytes(data[:frames] + b"\n" * 100_000_000)
    (folder / "junk-header.bvh").write_bytes(b"HIERARCHY\n" + b"x " * 20_000_000 + b"\n" + data[data.index(b"MOTION"):])
    (folder / "slow.bvh").write_bytes(data.replace(b"Frame Time:\t0.0333333", b"Frame Time: 100"))
    (folder / "slow.toml").write_text('[[layers]]\nname = "Full-Body"\nroot = "joint_Root"\n\n'
                                      '[[clips]]\nfile = "walk.bvh"\n\n[[clips]]\nfile = "slow.bvh"\n')
    (folder / "fifo-clip.toml").write_text('[[layers]]\nname = "Full-Body"\nroot = "joint_Root"\n\n'
                                           '[[clips]]\nfile = "fifo.bvh"\n')


def workspace(sample: Path, folder: Path) -> Path:
    """A folder to run the cases in: the stored cases linked in, the generated ones made, and the
    good sample graph as sample.mlmg, so every path in a message is relative and the same each run."""
    for area in ("bvh", "config", "script", "events", "gltf"):
        (folder / area).symlink_to(BAD / area, target_is_directory=True)
    (folder / "mlmg").mkdir()
    for stored in (BAD / "mlmg").iterdir():
        (folder / "mlmg" / stored.name).symlink_to(stored)
    make_graphs(sample, folder / "mlmg")
    make_inputs(folder / "gen")
    (folder / "sample.mlmg").symlink_to(sample)
    (folder / "paths").mkdir()  # path files git cannot hold: a FIFO no one writes, a 2 MiB file
    os.mkfifo(folder / "paths" / "fifo.json")
    with open(folder / "paths" / "huge.csv", "wb") as fh:
        fh.truncate(2 << 20)
    return folder


def run_cases(cases: list[dict]) -> list[dict]:
    """Each case through the command line's entry point, in this process: exit status, what it
    printed, and the peak RSS so far (MB)."""
    from mlmg.apps.cli import app

    def hang(signum, frame):  # noqa: ANN001 - a signal handler
        raise TimeoutError(f"still running after {CASE_SECONDS} s")

    signal.signal(signal.SIGALRM, hang)
    results = []
    for case in cases:
        out, err = io.StringIO(), io.StringIO()
        signal.alarm(CASE_SECONDS)
        try:
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                app(args=case["args"], prog_name="mlmg")
            code: int | str = 0
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 1
        except BaseException as exc:  # noqa: BLE001 - reported, not raised: the test names the case
            code = f"Traceback: {type(exc).__name__}: {exc}"
        finally:
            signal.alarm(0)
        results.append({"id": case["id"], "code": code, "stderr": err.getvalue(), "peak_mb": peak_rss_mb()})
    return results


def peak_rss_mb() -> float:
    """This process's peak RSS since it started its program (VmHWM: getrusage's maxrss keeps the
    peak of the process it was forked from, across exec, so a busy pytest worker's leaks in)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # not Linux: the closest there is


def test_every_bad_input_gives_its_one_line_message(sample_graph_path, tmp_path):
    folder = workspace(sample_graph_path, tmp_path)
    cases_file = tmp_path / "cases.json"
    cases_file.write_text(json.dumps(CASES))
    env = {**os.environ, "COLUMNS": "80"}
    child = subprocess.run([sys.executable, __file__, "--run", str(cases_file)], cwd=folder, env=env,
                           capture_output=True, text=True, timeout=20 * 60)
    assert child.returncode == 0, child.stderr[-3000:]
    results = {r["id"]: r for r in json.loads(child.stdout.splitlines()[-1])}
    wrong = []
    for case in CASES:
        got = results[case["id"]]
        lines = got["stderr"].splitlines()
        one_error_line = len(lines) >= 1 and lines[0].startswith("error: ") and not any(
            line.startswith("error:") for line in lines[1:]
        )
        if got["code"] != 2 or got["stderr"] != case["expected"] + "\n" or not one_error_line:
            wrong.append(f"{case['id']}: exit {got['code']}, printed {got['stderr']!r}")
        assert "Traceback" not in got["stderr"], case["id"]
    assert not wrong, "\n".join(wrong)
    peak = max(r["peak_mb"] for r in results.values())
    assert peak < MAX_RSS_MB, f"peak RSS {peak:.0f} MB"


def markdown() -> str:
    """docs/bad-inputs.md: the catalogue as tables, one per area."""
    areas: dict[str, list[dict]] = {}
    for case in CASES:
        areas.setdefault(case["area"], []).append(case)
    total = ", ".join(f"{len(v)} {k}" for k, v in areas.items())
    lines = [
        "# Bad input",
        "",
        "What mlmg says to input it cannot use: each row is a case of the catalogue in `tests/bad_inputs/`",
        "(`cases.toml`), run through the command line by `tests/test_bad_inputs.py`, which checks the exit",
        f"status (2), the exact message below, no traceback and a peak RSS under {MAX_RSS_MB} MB.",
        f"{len(CASES)} cases: {total}. Generated by `python tests/test_bad_inputs.py --docs`; do not edit.",
        "",
    ]
    for area, cases in areas.items():
        lines += [f"## {area}", "", "| case | command | message |", "|---|---|---|"]
        for case in cases:
            command = " ".join(a if a and " " not in a else repr(a) for a in ["mlmg", *case["args"]])
            message = case["expected"].splitlines()[0].removeprefix("error: ")
            cells = [case["what"], f"`{command}`", message.replace("|", "\\|").replace("`", "'")]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def test_the_docs_table_is_the_catalogue():
    assert DOCS_PAGE.read_text(encoding="utf-8") == markdown(), "run: python tests/test_bad_inputs.py --docs"


if __name__ == "__main__":
    if sys.argv[1] == "--run":
        print(json.dumps(run_cases(json.loads(Path(sys.argv[2]).read_text()))))
    elif sys.argv[1] == "--docs":
        DOCS_PAGE.write_text(markdown(), encoding="utf-8")
