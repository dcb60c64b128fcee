"""The protocols ``mlmg serve`` runs its connections on: uvicorn's, with the limits a viewer open
to a network needs and uvicorn lacks (a deadline for a request's head, a cut-off for a client
that stops reading) and a send on a connection closed under the app made a disconnect."""

from __future__ import annotations

import asyncio

import h11
from starlette.types import Message
from uvicorn.protocols.http.h11_impl import H11Protocol
from uvicorn.protocols.utils import ClientDisconnected
from uvicorn.protocols.websockets.websockets_sansio_impl import WebSocketsSansIOProtocol

HEAD_TIMEOUT = 5.0  # seconds a client has to send a request's head, from connecting or its first byte after a response


class HeadDeadline(H11Protocol):
    """uvicorn's HTTP/1.1 protocol, except that a connection whose request head (request line and
    headers) is not all in HEAD_TIMEOUT seconds after it was opened, or after the first byte of
    its next request, is closed. uvicorn waits for a head for ever: 1,500 half-sent requests were
    all still open after 7 s, each holding a socket. The deadline does not move as bytes trickle
    in; a connection idle between requests is uvicorn's keep-alive timeout's."""

    _deadline: asyncio.TimerHandle | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:  # type: ignore[override]
        super().connection_made(transport)  # type: ignore[arg-type]
        self._deadline = self.loop.call_later(HEAD_TIMEOUT, self._expire)

    def data_received(self, data: bytes) -> None:
        super().data_received(data)
        if self.conn.their_state is not h11.IDLE:  # the head is in (and may have been upgraded to a websocket)
            self._cancel()
        elif self._deadline is None and not self.transport.is_closing():  # the first byte of the next request
            self._deadline = self.loop.call_later(HEAD_TIMEOUT, self._expire)

    def connection_lost(self, exc: Exception | None) -> None:
        self._cancel()
        super().connection_lost(exc)

    def _cancel(self) -> None:
        if self._deadline is not None:
            self._deadline.cancel()
            self._deadline = None

    def _expire(self) -> None:
        self._deadline = None
        if self.conn.their_state is h11.IDLE and not self.transport.is_closing():
            self.transport.close()


class ViewerWebSocket(WebSocketsSansIOProtocol):
    """uvicorn's websocket protocol with two changes.

    A client whose ping goes unanswered is cut off. uvicorn only starts the closing handshake
    then, which a client that does not read never finishes: its connection, and the session on
    it, would live on (kept open by the unsent data) until the client went away.

    A message the app sends after the protocol closed the connection itself (a message over
    WS_MAX_BYTES, bad UTF-8, a ping unanswered) is a disconnect: ClientDisconnected, an OSError,
    as ASGI asks of a send on a closed connection. uvicorn raised RuntimeError ("Unexpected ASGI
    message 'websocket.send', after sending 'websocket.close'"), and the app cannot avoid that
    send: it learns of the close from a message it may not have read yet, and until the unsent
    data is out (slow, on a loaded machine) the connection is not reported lost."""

    def keepalive_timeout(self) -> None:
        super().keepalive_timeout()
        self.transport.abort()  # connection_lost follows: the app is told the client went away

    async def send(self, message: Message) -> None:  # type: ignore[override]
        if self.close_sent and self.handshake_complete and self.initial_response is None:
            if message["type"] == "websocket.close":
                return  # closed already
            raise ClientDisconnected
        await super().send(message)
