"""The threads walks and steps are synthesised on: a fixed few, shared by every request of the process."""

# As many threads as the process's share of the cores: more only adds GIL contention. Always the same threads,
# so the memory the synthesis frees is reused: spread over the request thread pool's 40 threads, each keeping
# its own malloc arena, the server grew by 56 MB over 1,000 walks instead of 16 (bench/bench_service.py).

from __future__ import annotations

import asyncio
import threading
from collections.abc import Awaitable, Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any, TypeVar

T = TypeVar("T")


class ClientGone(Exception):
    """The client of a request closed its connection before its answer was made."""


class ServerStopping(Exception):
    """The server stopped before a request's turn at synthesis came."""


class Synthesis:
    """Runs synthesis work on its own threads; callers wait for the result (their exceptions come back to them).
    Shut down with the app, it starts its threads again for an app that starts again."""

    def __init__(self, threads: int):
        self.threads = threads
        self._pool: ThreadPoolExecutor | None = None
        self._lock = threading.Lock()

    def _submit(self, work: Callable[..., T], args, kwargs) -> Future:
        with self._lock:
            if self._pool is None:
                self._pool = ThreadPoolExecutor(max_workers=self.threads, thread_name_prefix="synthesis")
            return self._pool.submit(work, *args, **kwargs)

    def run(self, work: Callable[..., T], *args: Any, **kwargs: Any) -> T:
        """`work(*args, **kwargs)` on a synthesis thread, from a request's own (blocking) thread."""
        return self._submit(work, args, kwargs).result()

    async def run_async(self, work: Callable[..., T], *args: Any, abandoned: Callable[[], Awaitable[Any]] | None = None,
                        **kwargs: Any) -> T:
        """`work(*args, **kwargs)` on a synthesis thread, awaited on the event loop. With `abandoned` (an awaitable
        that ends when the caller's client has gone): work still queued then is dropped, and ClientGone raised
        (100 walks whose clients had given up were all made, and a walk sent after them waited 16 s)."""
        future = asyncio.wrap_future(self._submit(work, args, kwargs))
        gone = None if abandoned is None else asyncio.ensure_future(abandoned())
        try:
            await asyncio.wait({future} if gone is None else {future, gone}, return_when=asyncio.FIRST_COMPLETED)
            if not future.done():
                raise ClientGone
            return future.result()
        finally:  # (also where the awaiting request itself is cancelled: a stream whose client went)
            if not future.done():
                future.cancel()  # a job still queued is dropped; one running finishes unseen (a thread cannot stop)
            if gone is not None:
                gone.cancel()

    def shutdown(self) -> None:
        """Let the threads go once their work is done."""
        with self._lock:
            pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=False)
