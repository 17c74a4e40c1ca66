"""An ASGI guard in front of the app: the API key, the declared size and the
pace of a request body are checked before (and while) the body is read.

A body costs the server memory, time and an open connection, so nothing of it
is read for a request that will be refused anyway:

* a request with a body (POST, PUT, PATCH) and a missing or wrong
  ``X-API-Key`` is answered 401 at once, before any of its body is read, and
  the connection is closed (``Connection: close``). A client that declares a
  large body and then sends it slowly, or never (slowloris), gets its answer
  in milliseconds and holds nothing here (it used to be drained first, which
  held the connection for up to 10 s per client, or forever when no byte came);
* a declared ``Content-Length`` above ``max_body_bytes`` is answered 413 the
  same way;
* a keyed body is read here in its chunks: counted whatever the headers say
  (413 once it passes the limit; the rest of a keyed body is received and
  dropped within the same timeouts, so that a client still sending reads the
  answer instead of a reset connection), each chunk awaited at most
  ``body_receive_timeout_s`` and the whole body at most ``body_deadline_s``
  (408 past either, connection closed), then replayed to the app unchanged;
* a body of more ``,``, ``[`` and ``{`` bytes than the largest valid request
  has (:meth:`api.settings.ApiSettings.item_limit`, an upper bound of its
  JSON values; counted in C, about a millisecond for the largest body) is
  answered 413 before it is parsed: :func:`json.loads` of a body of the
  largest size made of empty arrays or short keys took ten times longer than
  of the largest valid request;
* a request without a body (GET, DELETE) passes straight through (the routers'
  own key dependency still applies); a body it declares anyway is never read
  by the app, and uvicorn's connection is closed within ``header_timeout_s``
  of the answer unless a next request arrives.
"""

from __future__ import annotations

import asyncio
import json
import time
from typing import Any

from api.errors import PROBLEM_MEDIA_TYPE
from api.keys import key_matches
from api.settings import API_KEY_HEADER, ApiSettings

_BODY_METHODS = frozenset({"POST", "PUT", "PATCH"})


async def _problem(send, status: int, title: str, detail: str, path: str) -> None:
    """Answer with an ``application/problem+json`` body, as :mod:`api.errors` does,
    and ``Connection: close``: the server closes the connection after it, so a
    body that was not read is never read."""
    body = json.dumps(
        {"type": "about:blank", "title": title, "status": status, "detail": detail,
         "instance": path[:200]}
    ).encode()
    await send({
        "type": "http.response.start",
        "status": status,
        "headers": [
            (b"content-type", PROBLEM_MEDIA_TYPE.encode()),
            (b"content-length", str(len(body)).encode()),
            (b"connection", b"close"),
            *([(b"www-authenticate", b"ApiKey")] if status == 401 else []),
        ],
    })
    await send({"type": "http.response.body", "body": body})


def _declared(headers) -> tuple[int | None, bool]:
    """(Content-Length or None, chunked) as the request's headers declare them;
    a malformed length is -1."""
    length, chunked = None, False
    for k, v in headers:
        if k == b"content-length":
            length = int(v) if v.isdigit() else -1
        elif k == b"transfer-encoding" and b"chunked" in v.lower():
            chunked = True
    return length, chunked


#: a keyed body found too large as it comes is received and dropped (never kept
#: or parsed) up to this much, within the body's deadline, before the 413, so
#: that the client reads the answer: closing a socket with unread data resets
#: it, and a client still sending would see no response at all
DRAIN_MAX_BYTES = 256 * 2**20


async def _drain(receive, deadline: float, per_receive: float) -> None:
    seen, more = 0, True
    while more and seen < DRAIN_MAX_BYTES:
        wait = min(per_receive, deadline - time.monotonic())
        if wait <= 0:
            return
        try:
            async with asyncio.timeout(wait):
                message = await receive()
        except TimeoutError:
            return
        if message["type"] == "http.disconnect":
            return
        seen += len(message.get("body", b""))
        more = message.get("more_body", False)


class BodyGuard:
    """ASGI middleware: key first, then a counted, bounded, timed body (see the module)."""

    def __init__(self, app: Any, settings: ApiSettings) -> None:
        self.app = app
        self.settings = settings
        self.header = API_KEY_HEADER.lower().encode()

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        path = scope.get("path", "")
        length, chunked = _declared(scope["headers"])
        if scope["method"] not in _BODY_METHODS:
            # the app answers (405 where the path takes no such method) without
            # reading a body; uvicorn drops one as it comes, and closes the
            # connection within the header timeout of api.server
            await self.app(scope, receive, send)
            return
        key = next((v for k, v in scope["headers"] if k == self.header), None)
        if key is None or not key_matches(key.decode("latin-1"), self.settings.accepted_keys()):
            detail = (
                f"missing API key: send it in the {API_KEY_HEADER} header"
                if key is None
                else "invalid API key"
            )
            await _problem(send, 401, "Unauthorized", detail, path)
            return
        limit = self.settings.body_limit()
        if length is not None and length > limit:
            await _problem(send, 413, "Request too large",
                           f"body of {length} bytes is above the limit of {limit}", path)
            return
        if length == -1:
            await _problem(send, 400, "Bad request", "malformed Content-Length", path)
            return
        body = await self._read(receive, send, path)
        if body is None:
            return
        items = body.count(b",") + body.count(b"[") + body.count(b"{")
        if items > self.settings.item_limit():
            await _problem(send, 413, "Request too large",
                           f"body of more than {self.settings.item_limit()} JSON values; "
                           "the largest valid request has fewer", path)
            return
        replayed = False

        async def replay():
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        await self.app(scope, replay, send)

    async def _read(self, receive, send, path: str) -> bytes | None:
        """The whole body, or None once it was refused (or the client left)."""
        limit = self.settings.body_limit()
        per_receive = self.settings.body_receive_timeout_s
        deadline = time.monotonic() + self.settings.body_deadline_s
        chunks, size, more = [], 0, True
        while more:
            wait = min(per_receive, deadline - time.monotonic())
            try:
                if wait <= 0:
                    raise TimeoutError
                async with asyncio.timeout(wait):
                    message = await receive()
            except TimeoutError:
                chunks.clear()
                await _problem(
                    send, 408, "Request timeout",
                    f"the body did not arrive in time (at most {per_receive:g} s between "
                    f"chunks, {self.settings.body_deadline_s:g} s in all)", path)
                return None
            if message["type"] == "http.disconnect":
                return None
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > limit:
                chunks.clear()
                if message.get("more_body", False):
                    await _drain(receive, deadline, per_receive)
                await _problem(send, 413, "Request too large",
                               f"body is above the limit of {limit} bytes", path)
                return None
            chunks.append(chunk)
            more = message.get("more_body", False)
        return b"".join(chunks)


class KeyedResponses:
    """ASGI middleware: the answer to a request that presents an API key is the
    key's own (its runs, jobs, limits), so it says ``Cache-Control: private,
    no-store`` and ``Vary: X-API-Key``: no shared cache keeps it or gives it to
    another key."""

    HEADERS = ((b"cache-control", b"private, no-store"), (b"vary", API_KEY_HEADER.encode()))

    def __init__(self, app: Any) -> None:
        self.app = app
        self.header = API_KEY_HEADER.lower().encode()

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] != "http" or not any(k == self.header for k, _ in scope["headers"]):
            await self.app(scope, receive, send)
            return

        async def keyed(message) -> None:
            if message["type"] == "http.response.start":
                headers = [(k, v) for k, v in message.get("headers", ())
                           if k.lower() not in (b"cache-control", b"vary")]
                message = {**message, "headers": [*headers, *self.HEADERS]}
            await send(message)

        await self.app(scope, receive, keyed)
