"""A call that must not block (an open of a FIFO waits for a writer forever): run in a thread and
failed, not hung, when it does."""

from __future__ import annotations

import threading
from collections.abc import Callable


def raised_within(call: Callable[[], object], seconds: float = 10.0) -> BaseException | None:
    """What ``call`` raised (None if nothing), run in a thread that must finish within ``seconds``."""
    raised: list[BaseException | None] = [None]

    def target() -> None:
        try:
            call()
        except BaseException as exc:  # noqa: BLE001 - handed to the test
            raised[0] = exc

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(seconds)
    assert not thread.is_alive(), f"still blocked after {seconds} s"
    return raised[0]
