"""HTTP connections that make no progress are let go: one whose client reads none of its answer, or sends none of
its request, for STOPY_CLIENT_STALL_S (uvicorn's HTTP/1.1 protocol, timed)."""

from __future__ import annotations

import asyncio
import functools
import logging

import h11
from uvicorn.protocols.http.h11_impl import H11Protocol

log = logging.getLogger("stopy.service")


@functools.cache
def client_stall_s() -> float:
    from service.settings import Settings

    return Settings().client_stall_s  # (read once a process: each worker of `--workers` reads its environment)


class StallLimitedProtocol(H11Protocol):
    """H11Protocol whose connections are dropped after `client_stall_s()` without progress:

    - an answer the client does not read: the socket's buffer stays full. Each was held until the client closed:
      ten unread 90 MB walks took the server from 410 MB to 1.5 GB;
    - a request that stops coming: its head or body half sent, or nothing sent at all on a new connection (uvicorn
      times out only the wait between requests).
    """

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        self._read_timer: asyncio.TimerHandle | None = None
        self._write_timer: asyncio.TimerHandle | None = None
        super().connection_made(transport)
        self._await_request()

    def data_received(self, data: bytes) -> None:
        self._await_request()
        super().data_received(data)

    def pause_writing(self) -> None:
        super().pause_writing()
        if self._write_timer is None:
            self._write_timer = self.loop.call_later(client_stall_s(), self._unread)

    def resume_writing(self) -> None:
        super().resume_writing()
        self._cancel_write_timer()

    def connection_lost(self, exc: Exception | None) -> None:
        self._cancel_timers()
        super().connection_lost(exc)

    def handle_websocket_upgrade(self, event: h11.Request) -> None:
        self._cancel_timers()  # the WebSocket protocol takes the connection over, with limits of its own
        super().handle_websocket_upgrade(event)

    # ------------------------------------------------------------------------------------------------------------
    def _await_request(self) -> None:
        """(Re)start the wait for the request's next bytes: progress resets it."""
        if self._read_timer is not None:
            self._read_timer.cancel()
        self._read_timer = self.loop.call_later(client_stall_s(), self._unsent)

    def _unsent(self) -> None:
        self._read_timer = None
        if self.flow.read_paused:  # the app has not taken what came: not the client's stall
            self._await_request()
        # only while a request is coming in (its head, or its body): the answer's wait is the app's, and uvicorn
        # closes an idle keep-alive connection itself
        elif self.conn.their_state in (h11.IDLE, h11.SEND_BODY) and not self.transport.is_closing():
            log.info("a client sent nothing more of its request for %g s: its connection is closed", client_stall_s())
            self.transport.close()

    def _unread(self) -> None:
        self._write_timer = None
        log.warning("a client read nothing of its answer for %g s: its connection is dropped (STOPY_CLIENT_STALL_S)",
                    client_stall_s())
        self.transport.abort()  # (close() would wait to send what is buffered: for as long as the client stays)

    def _cancel_write_timer(self) -> None:
        if self._write_timer is not None:
            self._write_timer.cancel()
            self._write_timer = None

    def _cancel_timers(self) -> None:
        self._cancel_write_timer()
        if self._read_timer is not None:
            self._read_timer.cancel()
            self._read_timer = None
