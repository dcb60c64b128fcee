"""Building at scale: one task graph on any executor gives the same bytes, a killed build resumes,
an edited clip recomputes only its tiles, the transition budget is exact, and the run time's
structures (CSR out-edges, memory-mapped arrays, the clip-level corridor) hold on real data."""

from __future__ import annotations

import hashlib
import os
import platform
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w
from conftest import EXAMPLE_CONFIG, REPO, SAMPLES

import mlmg
from mlmg.construct.distance import WindowPairs, scan
from mlmg.construct.distance.budget import BudgetStore, _span_order, kept_by_budget, select
from mlmg.construct.distance.cache import TileCache
from mlmg.construct.executors import DaskExecutor, LocalExecutor
from mlmg.construct.layers import build_multilayer
from mlmg.construct.plan import tile_counts
from mlmg.graph.store import content_digest, load_graph, save_graph
from mlmg.project import load_project
from mlmg.runtime import search

pytestmark = pytest.mark.long  # runs first under pytest-xdist (tests/numba_cache.py)


SUBSET = ["walk_normal", "walk_tired", "run_happy", "bye_normal", "byebye_happy", "guide_normal", "bow_tired"]
FIELDS = ("oms", "hist_counts", "direction")  # a scan's arrays beside its pairs' columns


def subset_config(folder: Path, names: list[str] | None = SUBSET, **build) -> Path:
    """The sample config's four layers over some of its clips (all: None), written to folder."""
    config = tomllib.loads(EXAMPLE_CONFIG.read_text())
    config["clip_dir"] = str(SAMPLES)
    config["clips"] = [c for c in config["clips"] if names is None or c["name"] in names]
    config["build"] |= build
    config.pop("transitions", None)
    path = folder / "subset.toml"
    path.write_bytes(tomli_w.dumps(config).encode("utf-8"))
    return path


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def columns(res) -> list[np.ndarray]:  # noqa: ANN001 - a ScanResult
    """A scan's arrays: its pairs' columns, then FIELDS."""
    return [*vars(res.pairs).values(), *(getattr(res, f) for f in FIELDS)]


def same_scan(a, b) -> bool:
    return all(np.array_equal(x, y) for x, y in zip(columns(a), columns(b), strict=True))


@pytest.fixture(scope="module")
def clips() -> list[np.ndarray]:
    return [mlmg.load_bvh(SAMPLES / f"dataset-1_{n}_001.bvh").positions() for n in SUBSET]


def test_local_cluster_builds_the_same_file_even_when_its_workers_die(tmp_path):
    project = load_project(subset_config(tmp_path, tile=64))
    save_graph(build_multilayer(project), tmp_path / "local.mlmg")
    cluster = DaskExecutor(workers=2)
    try:
        assert cluster.threads == 2
        save_graph(build_multilayer(project, executor=cluster), tmp_path / "dask.mlmg")
        pids = cluster.client.run(os.getpid)
        killed = []

        def kill_all(layer: str, done: int, total: int) -> None:
            # mid-layer, every worker: the nannies restart them; the tiles they held are run again,
            # and the scattered blocks they held (no task can recompute those) are scattered again
            if done == 10 and not killed:
                for pid in pids.values():
                    os.kill(pid, signal.SIGKILL)
                killed.extend(pids.values())

        save_graph(build_multilayer(project, kill_all, executor=cluster), tmp_path / "lost.mlmg")
        assert killed and not set(killed) & set(cluster.client.run(os.getpid).values())
    finally:
        cluster.close()
    assert digest(tmp_path / "local.mlmg") == digest(tmp_path / "dask.mlmg") == digest(tmp_path / "lost.mlmg")


def _weighted_sum(block: np.ndarray, scale: float) -> float:
    return float(block.sum() * scale)


def test_a_round_whose_connection_closes_runs_again_and_one_that_keeps_failing_says_so(clips, monkeypatch):
    """A worker that dies while the scheduler scatters to it closes the client's stream (seen in CI
    as CommClosedError from ConnectionPool.scatter): that round runs again; a cluster whose stream
    never comes back ends in a BuildError after the retries, not a traceback or a hang."""
    from distributed.comm import CommClosedError

    from mlmg.construct import executors
    from mlmg.construct.executors import Shared

    shared = {"walk": clips[0], "run": clips[2]}
    tasks = [(Shared("walk"), 1.0), (Shared("run"), 2.0), (Shared("walk"), -3.0)]
    expected = {i: _weighted_sum(shared[t[0].key], t[1]) for i, t in enumerate(tasks)}
    cluster = DaskExecutor(workers=1)
    try:
        real_scatter, calls = cluster.client.scatter, []

        def scatter_closing_once(data, **kw):
            calls.append(1)
            if len(calls) == 1:
                raise CommClosedError("in <TCP (closed) ConnectionPool.scatter>: Stream is closed")
            return real_scatter(data, **kw)

        monkeypatch.setattr(cluster.client, "scatter", scatter_closing_once)
        assert dict(cluster.run(_weighted_sum, shared, tasks)) == expected
        assert len(calls) == 1 + len({t[0].key for t in tasks})  # the closed one, then each block once

        def scatter_closing(data, **kw):
            calls.append(1)
            raise CommClosedError("Stream is closed")

        monkeypatch.setattr(cluster.client, "scatter", scatter_closing)
        calls.clear()
        with pytest.raises(mlmg.errors.BuildError, match="Dask cluster failed.*CommClosedError.*resumes"):
            list(cluster.run(_weighted_sum, shared, tasks))
        assert len(calls) == 1 + executors.LOST_DATA_RETRIES
    finally:
        cluster.close()


def test_a_killed_build_resumes_to_the_same_file(tmp_path):
    config = subset_config(tmp_path, None, tile=64)  # 924 small tiles: time to kill it half way
    clean = tmp_path / "clean.mlmg"
    save_graph(build_multilayer(load_project(config)), clean)
    cache = tmp_path / "tiles"
    cmd = [sys.executable, "-m", "mlmg", "build", str(config), "-o", str(tmp_path / "g.mlmg"), "--cache", str(cache)]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    total = sum(tile_counts(load_project(config)).values())
    try:
        deadline = time.monotonic() + 120
        while len(list(cache.glob("*/*.npz"))) < 50:
            assert proc.poll() is None, "the build ended before it could be killed"
            assert time.monotonic() < deadline
            time.sleep(0.01)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    done = len(list(cache.glob("*/*.npz")))
    assert 50 <= done < total and not (tmp_path / "g.mlmg").exists()
    resumed = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, env=os.environ | {"COLUMNS": "200"})
    assert resumed.returncode == 0, resumed.stderr
    assert f"{done} of {total} tiles from the cache" in resumed.stdout
    assert content_digest(tmp_path / "g.mlmg") == content_digest(clean)  # mlmg build's file adds its profile


def test_tile_size_executor_and_threads_do_not_change_a_bit(clips):
    """Blocks of one to all clips, a long clip cut in pieces or whole: the same bits."""
    w = np.linspace(0.5, 1.5, clips[0].shape[1])
    long = np.concatenate(clips)  # 1,164 frames: two pieces (cut at 640 windows) when tiles are small
    for align in (True, False):
        pts = [p if align else p - p[:, 1:2] for p in [*clips, long]]
        runs = [scan(pts, w, 10, align=align, keep_below=9.0, oms_segment=10, tile=t, per_clip=2, per_span=12, span=3,
                     executor=LocalExecutor(n)) for t, n in ((64, 1), (300, 2), (4096, 2))]
        assert runs[0].stats["tiles"] == 45 and runs[2].stats["tiles"] == 1
        assert all(same_scan(r, runs[0]) for r in runs[1:])


SCAN_DIGEST = """
import hashlib, sys
import numpy as np
import mlmg
from mlmg.construct.distance import scan
clips = [mlmg.load_bvh(f).positions() for f in sys.argv[1:]]
w = np.linspace(0.5, 1.5, clips[0].shape[1])
out, size = hashlib.sha256(), 0
rng = np.random.default_rng(0)
plain = rng.standard_normal((300, 77)) @ rng.standard_normal((77, 190))  # an inexact GEMM: its kernel shows
for align in (True, False):
    pts = clips if align else [p - p[:, 1:2] for p in clips]
    res = scan(pts, w, 10, align=align, keep_below=9.0, oms_segment=10, tile=int(64 if align else 300))
    for column in [*vars(res.pairs).values(), *(getattr(res, f) for f in {fields!r})]:
        out.update(np.ascontiguousarray(column).tobytes())
    size += res.size
print(out.hexdigest(), size, hashlib.sha256(plain.tobytes()).hexdigest())
"""


@pytest.mark.skipif(
    platform.machine().lower() not in ("x86_64", "amd64")
    or "openblas" not in np.__config__.CONFIG["Build Dependencies"]["blas"]["name"],
    reason="the kernels are forced by OPENBLAS_CORETYPE, whose names are OpenBLAS' x86 ones",
)
def test_every_blas_kernel_gives_the_same_bits():
    """OpenBLAS picks its GEMM kernel by CPU (OPENBLAS_CORETYPE forces one): a scan must not
    see which. Four kernel families (AVX2, AVX-512, AVX, SSE3), one or two threads."""
    files = [str(SAMPLES / f"dataset-1_{n}_001.bvh") for n in SUBSET]
    code = SCAN_DIGEST.format(fields=FIELDS)
    runs = {}
    for core, threads in (("Haswell", "2"), ("SkylakeX", "1"), ("Sandybridge", "2"), ("Prescott", "1")):
        env = os.environ | {"OPENBLAS_CORETYPE": core, "OPENBLAS_NUM_THREADS": threads}
        done = subprocess.run([sys.executable, "-c", code, *files], env=env, capture_output=True, text=True,
                              timeout=300)
        assert done.returncode == 0, done.stderr
        runs[core] = done.stdout.split()
    first = runs["Haswell"]
    assert int(first[1]) > 100  # candidates to compare
    assert all(r[:2] == first[:2] for r in runs.values()), runs
    assert len({r[2] for r in runs.values()}) > 1  # the kernels do differ: a plain GEMM's bits change


def test_an_edited_clip_recomputes_only_its_tiles(clips, tmp_path):
    w = np.ones(clips[0].shape[1])
    ids = [f"clip{i}" for i in range(len(clips))]
    cache = TileCache(tmp_path / "tiles")
    first = scan(clips, w, 10, keep_below=9.0, oms_segment=10, tile=128, clip_ids=ids, cache=cache)
    edited = [p.copy() for p in clips]
    edited[3][40] += 0.5  # one frame of one clip moves
    again = scan(edited, w, 10, keep_below=9.0, oms_segment=10, tile=128, clip_ids=ids, cache=cache)
    fresh = scan(edited, w, 10, keep_below=9.0, oms_segment=10, tile=128, clip_ids=ids)
    tiles = int(first.stats["tiles"])
    blocks = int((np.sqrt(8 * tiles + 1) - 1) / 2)  # tiles = blocks (blocks + 1) / 2
    assert again.stats["tiles"] == tiles and blocks > 3
    assert again.stats["cached"] == tiles - blocks  # every tile but the edited block's row and column
    assert same_scan(again, fresh) and not same_scan(again, first)


def directed(p: WindowPairs) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pairs' transitions a -> b then b -> a, as the budget sees them: (source clip << 32 |
    frame, destination clip, destination frame)."""
    a, b = (c.astype(np.int64) << 32 for c in (p.clip_a, p.clip_b))
    src = np.concatenate([a | p.frame_a, b | p.frame_b])
    dst_clip = np.concatenate([p.clip_b, p.clip_a]).astype(np.int64)
    dst_frame = np.concatenate([p.frame_b, p.frame_a]).astype(np.int64)
    return src, dst_clip, dst_frame


def test_the_budget_keeps_exactly_the_best_per_span_and_target_clip(clips):
    w = np.ones(clips[0].shape[1])
    full = scan(clips, w, 10, keep_below=10.0)
    src, dst_clip, dst_frame = directed(full.pairs)
    kept = select(src, dst_clip, dst_frame, np.concatenate([full.pairs.rms, full.pairs.rms]), 2, 5, span=3)
    expected = np.zeros(full.size, dtype=np.uint8)
    np.bitwise_or.at(expected, kept % full.size, np.where(kept < full.size, 1, 2).astype(np.uint8))
    budgeted = scan(clips, w, 10, keep_below=10.0, per_clip=2, per_span=5, span=3, tile=100)
    pick = expected > 0
    assert 0 < budgeted.size < full.size
    for f in ("clip_a", "frame_a", "clip_b", "frame_b", "rms"):
        assert np.array_equal(getattr(budgeted.pairs, f), getattr(full.pairs, f)[pick])
    assert np.array_equal(budgeted.direction, expected[pick])
    # the rule itself, on the directed transitions: per 3 frames of a source clip at most 5, at
    # most 2 into one target clip; and every candidate left out had 5 (or 2) better ones there
    span = (src >> 32) * 100_000 + (src & 0xFFFFFFFF) // 3
    per_span = np.unique(span[kept], return_counts=True)[1]
    per_clip = np.unique(span[kept] * 64 + dst_clip[kept], return_counts=True)[1]
    assert per_span.max() == 5 and per_clip.max() == 2
    dropped = np.setdiff1d(np.arange(src.size), kept)
    spans, kept_in = np.unique(span[kept], return_counts=True)
    full_of = dict(zip(spans.tolist(), kept_in.tolist(), strict=True))
    pair_spans, kept_pair = np.unique(span[kept] * 64 + dst_clip[kept], return_counts=True)
    full_pair = dict(zip(pair_spans.tolist(), kept_pair.tolist(), strict=True))
    assert all(full_of.get(s) == 5 or full_pair.get(s * 64 + c) == 2
               for s, c in zip(span[dropped].tolist(), dst_clip[dropped].tolist(), strict=True))


@pytest.mark.parametrize(("per_clip", "per_span", "span"), [(None, 5, 3), (2, 5, 3), (2, None, 1), (None, None, 3)])
def test_the_tile_budget_mask_is_the_set_select_keeps(clips, per_clip, per_span, span):
    """A tile asks only which candidates stay; uncrowded spans skip the sort, the set is the same."""
    full = scan(clips, np.ones(clips[0].shape[1]), 10, keep_below=10.0)
    src, dst_clip, dst_frame = directed(full.pairs)
    rms = np.concatenate([full.pairs.rms, full.pairs.rms])
    rms[::7] = rms[0]  # ties, broken by the same total order
    expected = np.zeros(src.size, dtype=bool)
    expected[select(src, dst_clip, dst_frame, rms, per_clip, per_span, span)] = True
    mask = kept_by_budget(src, dst_clip, dst_frame, rms, per_clip, per_span, span)
    spans = np.unique((src >> 32 << 32) | ((src & 0xFFFFFFFF) // span), return_counts=True)[1]
    assert spans.min() <= 2 and spans.max() > 5  # both kinds of span are there
    assert np.array_equal(mask, expected)
    assert (per_clip is None and per_span is None) == bool(mask.all())


@pytest.mark.parametrize(("per_clip", "per_span"), [(None, 5), (2, 5)])
def test_the_store_drops_on_arrival_only_what_the_budget_never_keeps(clips, per_clip, per_span):
    """Entries worse than a full span's worst are dropped as they arrive (a share of them here, in
    many small batches with ties); what the store keeps is still exactly select() of all of them."""
    full = scan(clips, np.ones(clips[0].shape[1]), 10, keep_below=None)
    src, dst_clip, dst_frame = directed(full.pairs)
    rms = np.concatenate([full.pairs.rms, full.pairs.rms])
    rms[::7] = rms[0]  # ties, broken by the same total order
    order = np.random.default_rng(3).permutation(src.size)
    n_w = np.array([c.shape[0] - 10 + 1 for c in clips])
    store = BudgetStore(per_clip, per_span, 20, limit=200, spans=-(-n_w // 20))
    dst = dst_clip << 32 | dst_frame
    for part in np.array_split(order, 60):
        store.add(src[part], dst[part], rms[part], part)
    kept = store.compact()
    expected = select(src, dst_clip, dst_frame, rms, per_clip, per_span, 20)
    assert store.dropped > src.size // 10
    assert np.array_equal(np.sort(kept[3]), np.sort(expected))


def test_the_span_order_is_the_lexsort_of_its_five_keys():
    """The store's one-key sort gives lexsort's order, also where the keys' rms bits tie: exact
    ties, values a bit apart, zeros of both signs; one group, many, and too many to pack."""
    rng = np.random.default_rng(7)
    n = 20_000
    rms = rng.random(n) * 8
    rms[::50] = 1.5  # exact ties, broken by target and source
    rms[1::50] = np.nextafter(1.5, 2.0)  # equal in the key's high bits, not equal
    rms[2::50], rms[3::50] = 0.0, -0.0
    for clips, spans in ((1, 1), (40, 3), (5000, 3), (2**30, 2**20)):  # the last: ranked, not packed
        group = rng.integers(0, clips, n).astype(np.int64) << 32 | rng.integers(0, spans, n)
        dst_clip, dst_frame, src = (rng.integers(0, 30, n) for _ in range(3))
        expected = np.lexsort((src, dst_frame, dst_clip, rms, group))
        assert np.array_equal(_span_order(group, rms, dst_clip, dst_frame, src), expected)


def test_whole_build_progress_counts_every_tile(tmp_path):
    project = load_project(subset_config(tmp_path, tile=96))
    seen: dict[str, tuple[int, int]] = {}
    build_multilayer(project, lambda layer, done, total: seen.__setitem__(layer, (done, total)))
    assert seen == {name: (n, n) for name, n in tile_counts(project).items()}


def test_the_file_is_deterministic_and_memory_mapped(sample_graph, tmp_path):
    save_graph(sample_graph, tmp_path / "a.mlmg")
    time.sleep(1.1)  # a zip entry's date would differ by now
    save_graph(sample_graph, tmp_path / "b.mlmg")
    assert digest(tmp_path / "a.mlmg") == digest(tmp_path / "b.mlmg")
    graph = load_graph(tmp_path / "a.mlmg")
    for array in (graph.clips[0].rotations, graph.layers[0].graph.transitions.cost, graph.layers[1].oms):
        assert not array.flags.writeable and not array.flags.owndata and array.ctypes.data % 64 == 0


def test_out_transitions_are_csr_rows(sample_graph):
    g = sample_graph.layers[0].graph
    for node in range(0, g.n_nodes, 7):
        assert np.array_equal(g.out_transitions(node), np.flatnonzero(g.trans_src == node))


def test_the_clip_level_corridor_plans_like_the_full_search(sample_graph, monkeypatch):
    """Forced on the sample graph, the corridor search stays within its clips, never beats the
    full search (it is a restriction of it) and mostly finds the same plan."""
    lg = sample_graph.layers[sample_graph.root_layer]
    finder = search.LayerSearch(lg.graph, sample_graph.fps, level=lg.level)
    rng = np.random.default_rng(0)
    present = lg.graph.clips_present()
    found = same = 0
    for _ in range(60):
        start, target = (int(c) for c in rng.choice(present, 2, replace=False))
        frames = lg.graph.node_frame[lg.graph.node_clip == start]
        frame = int(rng.integers(frames[0], frames[-1] + 1))
        monkeypatch.setattr(search, "CORRIDOR_NODES", 10**9)
        full = finder.plan(start, frame, np.array([target]))
        monkeypatch.setattr(search, "CORRIDOR_NODES", 0)
        narrow = finder.plan(start, frame, np.array([target]))
        if narrow is None:
            continue
        found += 1
        assert narrow.target_clip == target and narrow.arrival >= full.arrival - 1e-9
        allowed = finder.corridor(start, np.array([target]), False)
        assert all(allowed[lg.graph.transitions.dst_clip[e]] for e in narrow.transitions)
        same += full.transitions == narrow.transitions
    assert found >= 50 and same >= found // 2
