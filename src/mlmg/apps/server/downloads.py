""""Download what played": a session's recording as a BVH file, streamed in pieces that a worker
process formats, so that neither the text of a long recording (21 MB for five minutes) nor the
seconds of CPU it takes to write ever sit in the server's process. (A thread would not do: it
would hold the GIL for most of those seconds, and every frame the play loop sends would wait for
it.) The worker runs at a lower priority than the server, so live tabs come first."""

from __future__ import annotations

import asyncio
import concurrent.futures
import multiprocessing
import os
from collections.abc import AsyncIterator, Callable
from typing import TypeVar

from starlette.responses import StreamingResponse
from starlette.types import Receive, Scope, Send

from mlmg.motion.bvh import format_bvh, pose_to_channels
from mlmg.motion.clip import Clip

PIECE_FRAMES = 256  # frames formatted per piece of a download (~0.6 MB of text)
WORKER_NICE = 10  # the worker process's priority, below the server's
T = TypeVar("T")


class Formatter:
    """The worker process (started at the first download) and the pieces it formats."""

    def __init__(self) -> None:
        self._pool: concurrent.futures.ProcessPoolExecutor | None = None

    async def pieces(self, clip: Clip) -> AsyncIterator[bytes]:
        """The BVH file of ``clip``, PIECE_FRAMES frames at a time. Its Euler angles are unwrapped
        over the whole clip first, so that the file is the one ``format_bvh`` would write."""
        table = await self._run(pose_to_channels, clip.skeleton, clip.rotations, clip.translations)
        for start in range(0, clip.n_frames, PIECE_FRAMES):
            stop = min(start + PIECE_FRAMES, clip.n_frames)
            piece = Clip(clip.skeleton, clip.rotations[start:stop], clip.translations[start:stop], clip.fps,
                         channel_values=table[start:stop])
            yield await self._run(_piece, piece, clip.n_frames, start == 0)

    async def _run(self, function: Callable[..., T], *args: object) -> T:
        if self._pool is None:
            self._pool = concurrent.futures.ProcessPoolExecutor(
                1,
                mp_context=multiprocessing.get_context("spawn"),  # the server has threads: no fork
                initializer=os.nice,
                initargs=(WORKER_NICE,),
            )
        return await asyncio.wrap_future(self._pool.submit(function, *args))

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)


def _piece(clip: Clip, total: int, first: bool) -> bytes:
    """The BVH text of ``clip``'s frames (from its channel table): the rows, and the file's header
    first if ``first`` (with the file's frame count, ``total``)."""
    text = format_bvh(clip)
    hierarchy, _, motion = text.partition("\nMOTION\n")
    _, frame_time, rows = motion.split("\n", 2)  # the piece's "Frames:" line is replaced by the file's
    return (f"{hierarchy}\nMOTION\nFrames: {total}\n{frame_time}\n{rows}" if first else rows).encode()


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
