"""Request bodies decoded off the event loop, in pieces of bounded work.

FastAPI decodes a JSON body with :func:`json.loads` on the event loop: a
valid 15 MB body (the body limit is 16 MB) held the loop, and so every
other request, health and readiness included, for about 0.5 s, and a body
of a million keys for 2.5 s. Moving that call into a thread alone does not
help: the C decoder holds the GIL from start to end, so the loop still
waited for it (the longest pause of a loop beside a thread decoding 15 MB
was 341 ms).

:class:`BoundedJSONRoute` (the route class of the routers that take a body)
gives FastAPI a request whose ``json()``

* decodes a small body (at most :data:`INLINE_BYTES`) at once, with the C
  decoder (under 2 ms);
* decodes a larger one in a thread of a pool of its own (at most
  :data:`DECODE_THREADS` at a time) with the standard library's pure-Python
  scanner, whose bytecode lets the GIL go to the event loop every few
  milliseconds, except for flat arrays of numbers (a control's 216 values)
  of at most :data:`FLAT_SPAN` characters, handed whole to the C decoder;
* counts the values as it goes and refuses a body of more than
  :data:`MAX_JSON_VALUES` or with an object of more than
  :data:`MAX_OBJECT_KEYS` keys (413, before it is decoded to the end): the
  largest valid request (an edit or evaluation of 1024 controls, with 64
  constraints of 216 channels) has fewer, and validating a body of many
  values with errors costs seconds (pydantic, on the loop, holding the GIL).

The decoded value is the one :func:`json.loads` gives for the same body (the
same scanner, with the same constants, numbers and errors).
"""

from __future__ import annotations

import json
import json.decoder
import json.scanner
import re
from collections.abc import Callable, Coroutine
from typing import Any

import anyio.to_thread
from anyio import CapacityLimiter
from anyio.lowlevel import RunVar
from fastapi import HTTPException, Request, Response
from fastapi.routing import APIRoute

#: a body up to this size is decoded at once, on the loop (C decoder, < 2 ms)
INLINE_BYTES = 64 * 1024
#: a flat array of numbers up to this many characters is decoded by the C decoder
FLAT_SPAN = 64 * 1024
#: bodies decoded at the same time (each in a thread of its own pool)
DECODE_THREADS = 2
#: most JSON values (numbers, strings, arrays, objects, literals) of one body:
#: the largest valid request has 1024 x 216 control values plus 64 x 216
#: channels and a few hundred others (236,000 in all)
MAX_JSON_VALUES = 2**18
#: most keys of one object of a body (the request models have at most 11 fields)
MAX_OBJECT_KEYS = 64

_FLAT_NUMBERS = re.compile(r"\[[0-9eE.+\-, \t\n\r]*\]")
_WS = json.decoder.WHITESPACE.match
#: the decoding threads' limiter, one per event loop (as anyio's own default)
_limiter: RunVar[CapacityLimiter] = RunVar("duo_body_decode_limiter")


class TooManyValues(Exception):
    """The body has more than :data:`MAX_JSON_VALUES` values, or an object of
    more than :data:`MAX_OBJECT_KEYS` keys."""


class _Scanner:
    """The standard library's pure-Python scanner, counting values, with the C
    decoder for short flat arrays of numbers."""

    def __init__(self) -> None:
        plain = json.JSONDecoder()
        self.strict = True
        self.object_hook = None
        self.object_pairs_hook = None
        self.parse_float = plain.parse_float
        self.parse_int = plain.parse_int
        self.parse_constant = plain.parse_constant
        self.parse_string = json.decoder.scanstring
        self.memo: dict[str, str] = {}
        self.values = 0
        inner = json.scanner.py_make_scanner(self)

        def counted(s: str, idx: int) -> tuple[Any, int]:
            self._spend(1)
            return inner(s, idx)

        self.scan_once = counted

    def _spend(self, n: int) -> None:
        self.values += n
        if self.values > MAX_JSON_VALUES:
            raise TooManyValues(f"the body has more than {MAX_JSON_VALUES} JSON values; the "
                                "largest valid request has fewer")

    def parse_object(self, s_and_end, strict, scan_once, object_hook, pairs_hook, memo):
        """An object, as the standard library's decoder reads one (the same
        errors at the same places), into a dict directly: its decoder keeps a
        (key, value) tuple per key first, and the garbage collector's full
        passes over a quarter of a million of them held the GIL for 0.3 s."""
        s, end = s_and_end
        out: dict[str, Any] = {}
        end = _WS(s, end).end()
        if s[end:end + 1] == "}":
            return out, end + 1
        while True:
            if s[end:end + 1] != '"':
                raise json.JSONDecodeError(
                    "Expecting property name enclosed in double quotes", s, end)
            key, end = json.decoder.scanstring(s, end + 1, strict)
            end = _WS(s, end).end()
            if s[end:end + 1] != ":":
                raise json.JSONDecodeError("Expecting ':' delimiter", s, end)
            end = _WS(s, end + 1).end()
            try:
                out[key], end = self.scan_once(s, end)
            except StopIteration as err:
                raise json.JSONDecodeError("Expecting value", s, err.value) from None
            if len(out) > MAX_OBJECT_KEYS:
                raise TooManyValues(f"an object of the body has more than {MAX_OBJECT_KEYS} "
                                    "keys; the largest valid request has objects of 11")
            end = _WS(s, end).end()
            sep = s[end:end + 1]
            if sep == "}":
                return out, end + 1
            if sep != ",":
                raise json.JSONDecodeError("Expecting ',' delimiter", s, end)
            end = _WS(s, end + 1).end()

    def parse_array(self, s_and_end, scan_once):
        s, end = s_and_end
        flat = _FLAT_NUMBERS.match(s, end - 1, end - 1 + FLAT_SPAN)
        if flat is None:
            return json.decoder.JSONArray(s_and_end, self.scan_once)
        try:
            values = json.loads(flat.group())
        except json.JSONDecodeError as err:
            raise json.JSONDecodeError(err.msg, s, end - 1 + err.pos) from None
        self._spend(len(values))
        return values, flat.end()


def decode(body: bytes) -> Any:
    """``json.loads(body)``, decoded in pieces of bounded work (see the module);
    :class:`TooManyValues` past :data:`MAX_JSON_VALUES`."""
    s = body.decode(json.detect_encoding(body), "surrogatepass")
    scanner = _Scanner()
    idx = _WS(s, 0).end()
    try:
        value, end = scanner.scan_once(s, idx)
    except StopIteration as err:
        raise json.JSONDecodeError("Expecting value", s, err.value) from None
    end = _WS(s, end).end()
    if end != len(s):
        raise json.JSONDecodeError("Extra data", s, end)
    return value


def _decode_limiter() -> CapacityLimiter:
    try:
        return _limiter.get()
    except LookupError:
        limiter = CapacityLimiter(DECODE_THREADS)
        _limiter.set(limiter)
        return limiter


class BoundedJSONRequest(Request):
    """A request whose JSON body is decoded as :func:`decode` says."""

    async def json(self) -> Any:
        if not hasattr(self, "_json"):
            body = await self.body()
            if len(body) <= INLINE_BYTES:
                self._json = json.loads(body)
            else:
                try:
                    self._json = await anyio.to_thread.run_sync(
                        decode, body, limiter=_decode_limiter())
                except TooManyValues as err:
                    raise HTTPException(413, str(err)) from None
        return self._json


class BoundedJSONRoute(APIRoute):
    """An API route whose request body is decoded by :class:`BoundedJSONRequest`."""

    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
        handler = super().get_route_handler()

        async def bounded(request: Request) -> Response:
            return await handler(BoundedJSONRequest(request.scope, request.receive))

        return bounded
