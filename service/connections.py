"""HTTP connections that make no progress are let go: one whose client reads none of its answer, or sends none of
its request, for STOPY_CLIENT_STALL_S (uvicorn's HTTP/1.1 protocol, timed)."""

from __future__ import annotations

import asyncio
import functools
import logging
import struct

try:
    import fcntl
    import termios
except ImportError:  # (not on Windows: there the transport's buffer alone tells)
    fcntl = termios = None

import h11
from uvicorn.protocols.http.h11_impl import H11Protocol

log = logging.getLogger("stopy.service")


@functools.cache
def client_stall_s() -> float:
    from service.settings import Settings

    return Settings().client_stall_s  # (read once a process: each worker of `--workers` reads its environment)


class StallLimitedProtocol(H11Protocol):
    """H11Protocol whose connections are dropped after `client_stall_s()` without progress:

    - an answer the client does not read: what is buffered for it does not go down. Each was held until the client
      closed: ten unread 90 MB walks took the server from 410 MB to 1.5 GB. (A slow reader goes on: an answer is
      written whole, so the buffer stays full for as long as it takes to read.)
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
            self._await_reading(self._unread_bytes())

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
        # only while a request is coming in: its body, or its head (on a new connection, or begun after an answer:
        # between requests uvicorn's keep-alive timeout closes an idle connection itself)
        elif not self.transport.is_closing() and (self.conn.their_state is h11.SEND_BODY or (
                self.conn.their_state is h11.IDLE and (self.cycle is None or self.conn.trailing_data[0]))):
            log.info("a client sent nothing more of its request for %g s: its connection is closed", client_stall_s())
            self.transport.close()

    def _await_reading(self, buffered: int) -> None:
        """Check after `client_stall_s()` that fewer than `buffered` bytes are left for the client to take."""
        self._write_timer = self.loop.call_later(client_stall_s(), self._unread, buffered)

    def _unread_bytes(self) -> int:
        """Bytes of the answer the client has not taken yet: the transport's buffer, and the socket's send queue
        where the system tells it (the kernel takes more from the buffer in large pieces: a client reading 1.3 MB/s
        left the buffer as it was for over a second)."""
        queued = 0
        sock = self.transport.get_extra_info("socket")
        if sock is not None and hasattr(termios, "TIOCOUTQ"):
            try:
                queued = struct.unpack("i", fcntl.ioctl(sock.fileno(), termios.TIOCOUTQ, b"\0\0\0\0"))[0]
            except OSError:
                pass
        return self.transport.get_write_buffer_size() + queued

    def _unread(self, buffered: int) -> None:
        self._write_timer = None
        if not self.flow.write_paused:
            return
        if (left := self._unread_bytes()) < buffered:
            self._await_reading(left)  # the client reads on, however slowly
            return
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
