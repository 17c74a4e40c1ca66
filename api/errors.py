"""Errors of the service and their one mapping onto HTTP (RFC 9457 problems).

The service layer raises the domain errors below (or ``ValueError`` from the
optimizer and the simulator for input they refuse); nothing outside the api
layer knows about status codes. :func:`install` registers the handlers that
turn every error, including request validation and unexpected ones, into an
``application/problem+json`` body ``{type, title, status, detail, instance,
errors?}``.
"""

from __future__ import annotations

import logging
import secrets
from typing import Any

import pydantic
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

log = logging.getLogger(__name__)

PROBLEM_MEDIA_TYPE = "application/problem+json"


class ServiceError(Exception):
    """Base of the domain errors; ``status`` and ``title`` say how it maps."""

    status = 500
    title = "Internal error"
    #: seconds for a ``Retry-After`` header (None: none)
    retry_after: int | None = None

    def __init__(self, detail: str, **extra: Any) -> None:
        super().__init__(detail)
        self.detail = detail
        self.extra = extra


class NotFound(ServiceError):
    status, title = 404, "Not found"


class InvalidRequest(ServiceError):
    status, title = 422, "Invalid request"


class NotReady(ServiceError):
    status, title = 503, "Service not ready"


class TooManyJobs(ServiceError):
    # a full job queue drains at about one job per evaluation's time
    status, title, retry_after = 429, "Too many pending jobs", 5


class KeyOverLimit(ServiceError):
    """This key has as many requests of one kind in progress as it may; the
    others' are unaffected (:class:`api.limits.KeyQueues`)."""

    status, title = 429, "Too many requests for this key"

    def __init__(self, detail: str, retry_after: int = 2, **extra: Any) -> None:
        super().__init__(detail, **extra)
        self.retry_after = retry_after


class ModelBusy(ServiceError):
    """The model's lock was not free within ``model_lock_wait_s``."""

    status, title = 503, "Model busy"

    def __init__(self, detail: str, retry_after: int, **extra: Any) -> None:
        super().__init__(detail, **extra)
        self.retry_after = retry_after


class Unauthorized(ServiceError):
    status, title = 401, "Unauthorized"


class Forbidden(ServiceError):
    status, title = 403, "Forbidden"


class ClientGone(ServiceError):
    """The client closed its connection while its request waited; the work was
    not started. Nobody reads the answer: the handler logs it (INFO)."""

    status, title = 499, "Client closed request"


class Conflict(ServiceError):
    status, title = 409, "Conflict"


class ProblemResponse(JSONResponse):
    media_type = PROBLEM_MEDIA_TYPE


def problem(
    status: int,
    title: str,
    detail: str,
    request: Request,
    headers: dict[str, str] | None = None,
    **extra: Any,
) -> ProblemResponse:
    body = {
        "type": "about:blank",
        "title": title,
        "status": status,
        "detail": detail,
        "instance": request.url.path,
        **extra,
    }
    return ProblemResponse(body, status_code=status, headers=headers)


#: longest part of an error's location echoed back (a key the client sent)
MAX_LOC_TEXT = 64
#: longest error message echoed back
MAX_MSG_TEXT = 256


def _cut(text: str, most: int) -> str:
    return text if len(text) <= most else text[: most - 1] + "\u2026"


def _jsonable_errors(errors: list[dict[str, Any]]) -> list[dict[str, Any]]:
    # pydantic puts the offending input and exception objects in ``input`` and
    # ``ctx``; they may be huge or not JSON (NaN), so keep the location and text,
    # each cut short: a location names the client's own keys, of any length
    return [
        {
            "loc": [_cut(str(p), MAX_LOC_TEXT) for p in e.get("loc", ())],
            "msg": _cut(str(e.get("msg", "")), MAX_MSG_TEXT),
            "type": _cut(str(e.get("type", "")), MAX_LOC_TEXT),
        }
        for e in errors[:50]
    ]


def install(app: FastAPI) -> None:
    """Register the problem+json handlers on ``app``."""

    @app.exception_handler(ServiceError)
    async def _service(request: Request, exc: ServiceError) -> ProblemResponse:
        headers = (
            {"WWW-Authenticate": "ApiKey"}
            if exc.status == 401
            else {"Retry-After": str(exc.retry_after)}
            if exc.retry_after is not None
            else None
        )
        if isinstance(exc, ClientGone):
            # nobody reads this answer (uvicorn drops it unsent, before its
            # access log): the log line is the only trace of the request
            log.info("%s %s: %s", request.method, request.url.path, exc.detail)
        return problem(exc.status, exc.title, exc.detail, request, headers, **exc.extra)

    @app.exception_handler(ValueError)
    async def _value(request: Request, exc: ValueError) -> ProblemResponse:
        # The optimizer and the simulator validate at their edges with
        # ValueError; for the client that is a request it cannot fulfil. A
        # pydantic ValidationError (also a ValueError) here comes from building
        # a response, never from the request (that is RequestValidationError):
        # a bug of ours, so a 500.
        if isinstance(exc, pydantic.ValidationError):
            return await _unexpected(request, exc)
        return problem(422, "Invalid request", str(exc), request)

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError) -> ProblemResponse:
        errors = _jsonable_errors(list(exc.errors()))
        first = errors[0] if errors else {"loc": [], "msg": "invalid request"}
        detail = f"{'.'.join(first['loc'])}: {first['msg']}"
        if len(errors) > 1:
            detail += f" (and {len(errors) - 1} more)"
        return problem(422, "Request validation failed", detail, request, errors=errors)

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> ProblemResponse:
        detail = exc.detail if isinstance(exc.detail, str) else str(exc.detail)
        title = {404: "Not found", 405: "Method not allowed", 413: "Request too large"}.get(
            exc.status_code, "HTTP error")
        headers = dict(exc.headers or {})
        if exc.status_code == 405:
            # Starlette's Allow names only the first route whose path matched; a
            # path served by several routes (GET and DELETE of a job) needs them all
            from starlette.routing import Match

            def leaves(routes):
                for route in routes:
                    inner = getattr(route, "original_router", None)  # an included router
                    yield from leaves(inner.routes) if inner is not None else (route,)

            allowed: set[str] = set()
            for route in leaves(request.app.router.routes):
                if route.matches(request.scope)[0] == Match.PARTIAL:
                    allowed |= set(getattr(route, "methods", None) or ())
            if allowed:
                headers["Allow"] = ", ".join(sorted(allowed))
        return problem(exc.status_code, title, detail, request, headers)

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception) -> ProblemResponse:
        # the client learns an id to quote, never the exception's text (paths,
        # values, internals): that is in the log, under the same id
        error_id = secrets.token_hex(6)
        log.exception("unhandled error %s on %s %s", error_id, request.method, request.url.path)
        return problem(500, "Internal error",
                       f"internal error {error_id}; the server log has the details", request)
