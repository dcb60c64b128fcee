"""The local executor's memory: a tile's output is the caller's once handed on, not kept until the
scan ends (each output of a large library's scan holds its candidates)."""

from __future__ import annotations

import gc
import weakref

from mlmg.construct.executors import LocalExecutor


class Output:
    """Stands in for a tile's output (weak references need a class of one's own)."""


def make(n: int) -> Output:
    return Output()


def test_the_local_executor_holds_at_most_the_output_it_is_handing_on():
    tasks = [(n,) for n in range(40)]
    handed: list[weakref.ref] = []
    alive_while_running = []
    for _, out in LocalExecutor(threads=2).run(make, {}, tasks):
        handed.append(weakref.ref(out))
        del out
        gc.collect()
        alive_while_running.append(sum(r() is not None for r in handed))
    assert len(handed) == len(tasks)
    # its frame holds the last one until the next: one, not every output so far (40 before)
    assert max(alive_while_running) == 1
