"""Both names of Foxglove's WebSocket subprotocol, in front of foxglove-sdk's server.

foxglove-sdk's server accepts only the subprotocol ``foxglove.sdk.v1`` and
answers a client that offers only ``foxglove.websocket.v1`` (older Foxglove
Studio and Lichtblick releases, ws-protocol clients) with HTTP 400, though
the two protocols are the same but for the name (Foxglove's word, which
Lichtblick's support of the new name relies on). This module owns the relay
that `zswarm foxglove` listens with: it reads each connection's upgrade
request, and when the client offers the old name only, asks the server for
the new one and tells the client the old one; then it copies the bytes both
ways untouched. A client that offers ``foxglove.sdk.v1`` passes through as
it is. docs/monitoring.md, "Foxglove".
"""

from __future__ import annotations

import asyncio
import contextlib
import threading

from zswarm.params import StartError

SDK = "foxglove.sdk.v1"
LEGACY = "foxglove.websocket.v1"
HEAD_MAX = 16 * 1024  # an upgrade request is a few hundred bytes
_HEADER = b"sec-websocket-protocol"


def _rewrite(head: bytes, offered: str, wanted: str, only_if_missing: str | None) -> tuple[bytes, bool]:
    lines = head.split(b"\r\n")
    for q, line in enumerate(lines):
        name, sep, value = line.partition(b":")
        if not sep or name.strip().lower() != _HEADER:
            continue
        names = [v.strip() for v in value.decode("latin-1").split(",")]
        if offered in names and (only_if_missing is None or only_if_missing not in names):
            lines[q] = b"Sec-WebSocket-Protocol: " + wanted.encode()
            return b"\r\n".join(lines), True
    return head, False


def request_for_sdk(head: bytes) -> tuple[bytes, bool]:
    """The client's upgrade request as the SDK's server accepts it, and
    whether it was changed (the client offered only the old name)."""
    return _rewrite(head, LEGACY, SDK, only_if_missing=SDK)


def response_for_legacy(head: bytes) -> bytes:
    """The server's answer naming the old subprotocol, for a client that offered only it."""
    return _rewrite(head, SDK, LEGACY, only_if_missing=None)[0]


async def _pipe(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
    try:
        while data := await reader.read(65536):
            writer.write(data)
            await writer.drain()
    except (ConnectionError, OSError):
        pass
    finally:
        with contextlib.suppress(ConnectionError, OSError):
            writer.close()


class Relay:
    """Listens on host:port (0: a free one) and relays each connection to the
    server on 127.0.0.1:`inner`, on a thread of its own."""

    def __init__(self, host: str, port: int, inner: int) -> None:
        self.host, self.inner = host, inner
        self.port = port
        self._loop = asyncio.new_event_loop()
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._stop: asyncio.Event | None = None
        self._thread = threading.Thread(target=self._run, name="foxglove-relay", daemon=True)

    def start(self) -> Relay:
        self._thread.start()
        self._ready.wait()
        if self._error is not None:
            why = getattr(self._error, "strerror", None) or self._error
            raise StartError(f"cannot listen on {self.host}:{self.port}: {why}")
        return self

    def _run(self) -> None:
        asyncio.set_event_loop(self._loop)
        self._loop.run_until_complete(self._serve())
        self._loop.close()

    async def _serve(self) -> None:
        self._stop = asyncio.Event()
        try:
            server = await asyncio.start_server(self._relay, self.host, self.port, limit=HEAD_MAX)
        except OSError as exc:
            self._error = exc
            self._ready.set()
            return
        self.port = server.sockets[0].getsockname()[1]
        self._ready.set()
        async with server:
            await self._stop.wait()
        relays = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]
        for t in relays:  # the connections still open
            t.cancel()
        await asyncio.gather(*relays, return_exceptions=True)

    async def _relay(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            head = await reader.readuntil(b"\r\n\r\n")
            up_reader, up_writer = await asyncio.open_connection("127.0.0.1", self.inner, limit=HEAD_MAX)
        except (asyncio.IncompleteReadError, asyncio.LimitOverrunError, ConnectionError, OSError):
            writer.close()
            return
        head, legacy = request_for_sdk(head)
        up_writer.write(head)
        if legacy:
            try:
                answer = await up_reader.readuntil(b"\r\n\r\n")
            except (asyncio.IncompleteReadError, asyncio.LimitOverrunError, ConnectionError, OSError):
                writer.close()
                up_writer.close()
                return
            writer.write(response_for_legacy(answer))
        await asyncio.gather(_pipe(reader, up_writer), _pipe(up_reader, writer))

    def stop(self) -> None:
        if self._stop is not None and self._thread.is_alive():
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(timeout=2.0)
