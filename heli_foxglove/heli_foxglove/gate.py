"""The bridge's front door: refuses a WebSocket handshake from a foreign Origin with 403.

A TCP server (asyncio, on a thread of its own) that reads each handshake and passes the
accepted ones byte for byte to the SDK's server on a loopback port; it also ends TLS, so it
can read the handshake. No rclpy, no SDK. foxglove-sdk's server has no hook on the handshake
and accepts any Origin, so it listens on 127.0.0.1 at a free port and this front where the
user asked. A page could still find that port (browsers let a page open ws://127.0.0.1:N for
any N): `cut_bypassers()` shuts every connection to it the gate did not open; the bridge
calls it each second and before it answers any request.
"""

from __future__ import annotations

import asyncio
import os
import socket
import ssl
import threading
from collections.abc import Callable
from http.client import HTTPMessage, parse_headers
from io import BytesIO

from heli_foxglove.access import origin_refusal

HEADER_LIMIT = 16384      # bytes of a handshake's request line and headers
HANDSHAKE_SECONDS = 10.0  # to send them, before the connection is dropped
CHUNK = 65536


def handshake_origins(head: bytes) -> list[str]:
    """The Origin header values of an HTTP request's head (request line and headers)."""
    _, _, rest = head.partition(b"\r\n")
    headers: HTTPMessage = parse_headers(BytesIO(rest))
    return headers.get_all("Origin") or []


def forbidden(reason: str) -> bytes:
    body = (reason + "\n").encode()
    return (b"HTTP/1.1 403 Forbidden\r\nContent-Type: text/plain; charset=utf-8\r\n"
            b"Connection: close\r\nContent-Length: " + str(len(body)).encode()
            + b"\r\n\r\n" + body)


class Gate:
    """Listen on (host, port), check each Origin, forward accepted ones to backend_port.

    refused(reason) is called for each refusal, on the gate's thread."""

    def __init__(self, host: str, port: int, backend_port: int, allowed: list[str], *,
                 tls: ssl.SSLContext | None = None,
                 refused: Callable[[str], None] = lambda reason: None):
        self.backend_port = backend_port
        self.allowed = list(allowed)
        self.refused = refused
        self.refusals = 0
        self._open: set[asyncio.StreamWriter] = set()
        self._upstream: set[tuple[str, int]] = set()   # our own sockets to the backend
        self._loop = asyncio.new_event_loop()
        self._server = self._loop.run_until_complete(asyncio.start_server(
            self._serve, host, port, ssl=tls, limit=HEADER_LIMIT,
            ssl_handshake_timeout=HANDSHAKE_SECONDS if tls else None))
        self.port = self._server.sockets[0].getsockname()[1]
        self._thread = threading.Thread(target=self._loop.run_forever, name="foxglove-gate",
                                        daemon=True)
        self._thread.start()

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter):
        self._open.add(writer)
        try:
            await self._handshake(reader, writer)
        finally:
            self._open.discard(writer)

    async def _handshake(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter):
        try:
            head = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), HANDSHAKE_SECONDS)
        except (asyncio.IncompleteReadError, asyncio.LimitOverrunError, TimeoutError,
                ConnectionError, ssl.SSLError):
            writer.close()
            return
        reason = origin_refusal(handshake_origins(head), self.allowed)
        if reason is not None:
            self.refusals += 1
            self.refused(reason)
            writer.write(forbidden(reason))
            await self._close(writer)
            return
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setblocking(False)
        sock.bind(("127.0.0.1", 0))      # known before it connects: never taken for a bypass
        here = sock.getsockname()
        self._upstream.add(here)
        try:
            await asyncio.get_running_loop().sock_connect(sock, ("127.0.0.1", self.backend_port))
            up_reader, up_writer = await asyncio.open_connection(sock=sock)
        except OSError:
            sock.close()
            self._upstream.discard(here)
            writer.close()
            return
        self._open.add(up_writer)
        up_writer.write(head)
        try:
            await asyncio.gather(self._pipe(reader, up_writer), self._pipe(up_reader, writer))
        finally:
            self._open.discard(up_writer)
            self._upstream.discard(here)

    @staticmethod
    async def _pipe(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        """Copy until either side ends; then end the other, so both sockets close."""
        try:
            while data := await reader.read(CHUNK):
                writer.write(data)
                await writer.drain()
        except (ConnectionError, ssl.SSLError, OSError):
            pass
        finally:
            await Gate._close(writer)

    @staticmethod
    async def _close(writer: asyncio.StreamWriter) -> None:
        try:
            writer.close()
            await writer.wait_closed()
        except (ConnectionError, ssl.SSLError, OSError):
            pass

    def cut_bypassers(self) -> list[str]:
        """Shut every backend connection the gate did not open (both ends are ours); their peers."""
        import psutil

        cut = []
        ours = set(self._upstream)
        for c in psutil.Process().net_connections(kind="tcp4"):
            if (c.status != psutil.CONN_ESTABLISHED or not c.raddr or c.fd < 0
                    or c.laddr.port != self.backend_port or tuple(c.raddr) in ours):
                continue
            try:
                with socket.socket(fileno=os.dup(c.fd)) as s:
                    s.shutdown(socket.SHUT_RDWR)
            except OSError:
                continue   # closed meanwhile
            cut.append(f"{c.raddr.ip}:{c.raddr.port}")
        return cut

    def stop(self) -> None:
        """Stop listening and drop every connection (the clients see the server go)."""
        async def shutdown():
            self._server.close()
            for writer in list(self._open):
                writer.transport.abort()
            tasks = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]
            await asyncio.wait(tasks, timeout=2.0) if tasks else None

        if self._loop.is_running():
            asyncio.run_coroutine_threadsafe(shutdown(), self._loop).result(timeout=5.0)
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(timeout=5.0)
        self._loop.close()
