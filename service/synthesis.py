"""The threads walks and steps are synthesised on: a fixed few, shared by every request of the process."""

# As many threads as the process's share of the cores: more only adds GIL contention. Always the same threads,
# so the memory the synthesis frees is reused: spread over the request thread pool's 40 threads, each keeping
# its own malloc arena, the server grew by 56 MB over 1,000 walks instead of 16 (bench/bench_service.py).

from __future__ import annotations

import asyncio
import itertools
import queue
import threading
from collections.abc import Awaitable, Callable
from concurrent.futures import Future
from typing import Any, TypeVar

T = TypeVar("T")


class ClientGone(Exception):
    """The client of a request closed its connection before its answer was made."""


class ServerStopping(Exception):
    """The server stopped before a request's turn at synthesis came."""


class Synthesis:
    """Runs synthesis work on its own threads, in the order it comes but for urgent work (a live walk's steps),
    which goes first; callers wait for the result (their exceptions come back to them). Shut down with the app, it
    starts its threads again for an app that starts again."""

    def __init__(self, threads: int):
        self.threads = threads
        self._queue: queue.PriorityQueue | None = None
        self._lock = threading.Lock()
        self._order = itertools.count()  # (ties in priority go in the order they came; futures are never compared)

    def _submit(self, work: Callable[..., T], args, kwargs, urgent: bool = False) -> Future:
        future: Future = Future()
        with self._lock:
            if self._queue is None:
                self._queue = queue.PriorityQueue()
                for i in range(self.threads):
                    threading.Thread(target=_serve, args=(self._queue,), name=f"synthesis_{i}", daemon=True).start()
            self._queue.put((URGENT if urgent else IN_TURN, next(self._order), future, work, args, kwargs))
        return future

    async def run_async(self, work: Callable[..., T], *args: Any, abandoned: Callable[[], Awaitable[Any]] | None = None,
                        urgent: bool = False, **kwargs: Any) -> T:
        """`work(*args, **kwargs)` on a synthesis thread, awaited on the event loop; `urgent`: before the work
        waiting its turn (a live walk's step waited 12 s behind 200 queued walks). With `abandoned` (an awaitable
        that ends when the caller's client has gone): work still queued then is dropped, and ClientGone raised
        (100 walks whose clients had given up were all made, and a walk sent after them waited 16 s)."""
        future = asyncio.wrap_future(self._submit(work, args, kwargs, urgent))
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
        """Let the threads go once the work queued before is done."""
        with self._lock:
            work, self._queue = self._queue, None
        if work is not None:
            for _ in range(self.threads):
                work.put((STOP, next(self._order), None, None, None, None))


URGENT, IN_TURN, STOP = 0, 1, 2  # the queue's priorities, first first


def _serve(work: queue.PriorityQueue) -> None:
    """A synthesis thread: runs the queue's work, most urgent first, until told to stop."""
    while True:
        _, _, future, task, args, kwargs = work.get()
        if future is None:
            return
        if not future.set_running_or_notify_cancel():  # (dropped while it waited)
            continue
        try:
            future.set_result(task(*args, **kwargs))
        except BaseException as error:  # noqa: BLE001 (it goes to the caller, as an executor's does)
            future.set_exception(error)
