"""The "download what played" of a session: its recording as a BVH file, streamed in pieces that a worker
process formats, so that neither the text of a long recording (21 MB for five minutes) nor the
seconds of CPU it takes to write ever sit in the server's process. (A thread would not do: it
would hold the GIL for most of those seconds, and every frame the play loop sends would wait for
it.) The worker runs at a lower priority than the server, so live tabs come first. (Being a
spawned process, it imports the main module again: a script that serves the app must keep its
own work under ``if __name__ == "__main__"``, as ``mlmg`` does.)"""

from __future__ import annotations

import asyncio
import concurrent.futures
import concurrent.futures.process
import contextlib
import itertools
import multiprocessing
import os
import threading
import time
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
from starlette.responses import StreamingResponse
from starlette.types import Receive, Scope, Send

from mlmg.apps.recording import Recorder
from mlmg.motion.bvh import format_bvh, pose_to_channels
from mlmg.motion.clip import Clip
from mlmg.motion.skeleton import Skeleton

PIECE_FRAMES = 256  # frames formatted per piece of a download (~0.6 MB of text)
WORKER_NICE = 10  # the worker process's priority, below the server's
T = TypeVar("T")


@dataclass(frozen=True)
class Snapshot:
    """A session's recording as it was when its download was asked for: the filled part of its
    float32 ring (a copy, 5.5 MB for five minutes; the loop goes on writing the ring)."""

    skeleton: Skeleton
    rotations: np.ndarray
    translations: np.ndarray
    count: int
    fps: float

    @classmethod
    def of(cls, recorder: Recorder, skeleton: Skeleton, fps: float) -> Snapshot:
        filled = min(recorder.count, len(recorder.rotations))
        return cls(skeleton, recorder.rotations[:filled].copy(), recorder.translations[:filled].copy(),
                   recorder.count, fps)


class Formatter:
    """The worker process (started at the first download) and the pieces it formats."""

    def __init__(self) -> None:
        self._pool: concurrent.futures.ProcessPoolExecutor | None = None
        self._downloads = itertools.count()

    async def pieces(self, snapshot: Snapshot) -> AsyncIterator[bytes]:
        """The BVH file of ``snapshot``, PIECE_FRAMES frames at a time. The worker keeps the
        recording and its channel table (Euler angles unwrapped over the whole of it, so that the
        file is the one ``format_bvh`` would write) until the download ends."""
        key = next(self._downloads)
        try:
            n_frames = await self._run(_prepare, key, snapshot)
            for start in range(0, n_frames, PIECE_FRAMES):
                yield await self._run(_piece, key, start)
        finally:
            if self._pool is not None:
                with contextlib.suppress(RuntimeError):  # shut down, or broken: nothing kept there
                    self._pool.submit(_forget, key)

    async def _run(self, function: Callable[..., T], *args: object) -> T:
        if self._pool is None:
            self._pool = concurrent.futures.ProcessPoolExecutor(
                1,
                mp_context=multiprocessing.get_context("spawn"),  # the server has threads: no fork
                initializer=_start_worker,
                initargs=(os.getpid(),),
            )
        try:
            return await asyncio.wrap_future(self._pool.submit(function, *args))
        except concurrent.futures.process.BrokenProcessPool:
            self._pool = None  # the worker died (this download with it): the next starts another
            raise

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)


def _start_worker(server: int) -> None:
    """In the worker: a lower priority, and an end when the server ends, however it ends (a
    killed server cannot tell its worker to go)."""
    os.nice(WORKER_NICE)

    def end_with_the_server() -> None:
        while os.getppid() == server:
            time.sleep(1.0)
        os._exit(0)

    threading.Thread(target=end_with_the_server, daemon=True).start()


_PREPARED: dict[int, Clip] = {}  # in the worker: the recordings being downloaded, with their tables


def _prepare(key: int, snapshot: Snapshot) -> int:
    """Keep ``snapshot``'s recording, oldest frame first, with its channel table; its frame count."""
    recorder = Recorder(snapshot.skeleton.n_joints, len(snapshot.rotations))
    recorder.rotations, recorder.translations = snapshot.rotations, snapshot.translations
    recorder.count = snapshot.count
    rotations, translations = recorder.poses()
    table = pose_to_channels(snapshot.skeleton, rotations, translations)
    _PREPARED[key] = Clip(snapshot.skeleton, rotations, translations, snapshot.fps, channel_values=table)
    return len(rotations)


def _piece(key: int, start: int) -> bytes:
    """Frames [start, start + PIECE_FRAMES) of the BVH text of recording ``key``; the first piece
    starts with the file's header."""
    clip = _PREPARED[key]
    text = format_bvh(clip.frames(start, min(start + PIECE_FRAMES, clip.n_frames)))
    hierarchy, _, motion = text.partition("\nMOTION\n")
    _, frame_time, rows = motion.split("\n", 2)  # the piece's "Frames:" line is replaced by the file's
    return (f"{hierarchy}\nMOTION\nFrames: {clip.n_frames}\n{frame_time}\n{rows}" if start == 0 else rows).encode()


def _forget(key: int) -> None:
    _PREPARED.pop(key, None)


class Download(StreamingResponse):
    """A streamed response that calls ``done`` when it ends, however it ends (finished, failed, or
    the client gone), so that its download slot is given back."""

    def __init__(self, content: AsyncIterator[bytes], filename: str, done: Callable[[], None]):
        super().__init__(
            content,
            media_type="text/plain; charset=utf-8",
            headers={"Content-Disposition": f'attachment; filename="{filename}"'},
        )
        self.done = done

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        try:
            await super().__call__(scope, receive, send)
        finally:
            self.done()
