"""Request timeouts against slow clients (slowloris): headers and bodies must arrive in time.

uvicorn times out only *idle* keep-alive connections (``timeout_keep_alive``); a client that
sends its request headers one byte at a time, or a declared body a byte every few seconds,
holds its connection (and a body's worker thread) for ever. Issue 26: 300 such connections
stayed open for 40 s and more. Two bounds close that:

* **Headers** (:func:`header_timeout_protocol`): uvicorn's h11 protocol, subclassed so that a
  connection must complete each request's headers within ``header_seconds`` of the connection
  opening or the previous response ending; otherwise it is closed (a bare close: the client
  had not yet sent a request to answer).
* **Bodies** (:class:`BodyTimeout`, ASGI middleware): a request body must arrive completely
  within ``body_seconds`` of the application's first read; otherwise **408** (one line).
  After the body is complete, ``receive`` is passed through untouched (disconnect detection).
"""
from __future__ import annotations

import asyncio
import json

from uvicorn.protocols.http.h11_impl import H11Protocol


def header_timeout_protocol(header_seconds: float) -> type:
    """An ``H11Protocol`` subclass closing connections whose request headers take longer than
    ``header_seconds`` (given to ``uvicorn.run(http=...)``)."""

    class HeaderTimeoutH11(H11Protocol):
        def connection_made(self, transport):  # noqa: D401 - asyncio protocol callback
            super().connection_made(transport)
            self._header_timer = None
            self._arm()

        def _arm(self) -> None:
            self._disarm()
            self._header_timer = self.loop.call_later(header_seconds, self._expired)

        def _disarm(self) -> None:
            timer = getattr(self, "_header_timer", None)
            if timer is not None:
                timer.cancel()
                self._header_timer = None

        def _expired(self) -> None:
            self._header_timer = None
            if self.cycle is None or self.cycle.response_complete:  # still waiting for a request's headers
                self.logger.info("closing a connection from %s: no complete request headers in %g s",
                                 "%s:%d" % self.client if self.client else "?", header_seconds)
                self.transport.close()

        def data_received(self, data: bytes) -> None:
            before = self.cycle
            super().data_received(data)
            if self.cycle is not None and self.cycle is not before:  # a new request's headers are complete
                self._disarm()

        def on_response_complete(self) -> None:
            super().on_response_complete()
            if not self.transport.is_closing():
                self._arm()  # the next request on this keep-alive connection gets its own bound

        def connection_lost(self, exc) -> None:
            self._disarm()
            super().connection_lost(exc)

    return HeaderTimeoutH11


class _BodyTimedOut(Exception):
    pass


class BodyTimeout:
    """ASGI middleware: 408 unless the request body is complete ``seconds`` after the first read."""

    def __init__(self, app, seconds: float):
        self.app, self.seconds = app, float(seconds)

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        loop = asyncio.get_running_loop()
        state = {"deadline": None, "complete": False, "started": False}

        async def timed_receive():
            if state["complete"]:
                return await receive()
            if state["deadline"] is None:
                state["deadline"] = loop.time() + self.seconds
            try:
                message = await asyncio.wait_for(receive(), max(0.0, state["deadline"] - loop.time()))
            except asyncio.TimeoutError:
                raise _BodyTimedOut from None
            if message["type"] != "http.request" or not message.get("more_body", False):
                state["complete"] = True
            return message

        async def tracked_send(message):
            if message["type"] == "http.response.start":
                state["started"] = True
            await send(message)

        try:
            await self.app(scope, timed_receive, tracked_send)
        except _BodyTimedOut:
            if state["started"]:
                return
            body = json.dumps({"detail": [f"<request>: the body did not arrive within {self.seconds:g} s; "
                                          "send it at once"]}).encode()
            await send({"type": "http.response.start", "status": 408,
                        "headers": [(b"content-type", b"application/json"), (b"connection", b"close"),
                                    (b"content-length", str(len(body)).encode())]})
            await send({"type": "http.response.body", "body": body})
