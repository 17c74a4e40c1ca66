"""The FastAPI application factory.

``create_app(settings)`` builds the real service from the settings (the
runs named in ``serve_runs`` are loaded at start-up); tests of the layers
above the service may pass ``services`` built from in-process parts.
"""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

from api import __version__, errors, routers
from api.deps import Services
from api.guard import BodyGuard, KeyedResponses
from api.limits import KeyQueues
from api.routers.health import ReadyCache
from api.schemas import Problem
from api.settings import ApiSettings

DESCRIPTION = """\
Sample, edit and evaluate crawling controls of the CyberOctopus with a DUO
model trained by a run of the coordinator.

Every endpoint except `/v1/health`, `/v1/ready` and `/v1/models` needs an API
key in the `X-API-Key` header. Errors are `application/problem+json`.
"""


def create_app(settings: ApiSettings | None = None, services: Services | None = None) -> FastAPI:
    """The app; ``services`` defaults to the real ones built from ``settings``."""
    settings = settings if settings is not None else ApiSettings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        owned = app.state.services is None
        if owned:
            from api.backends import build_services

            app.state.services = build_services(settings)
        try:
            yield
        finally:
            app.state.ready_cache.close()
            if owned:
                app.state.services.close()

    app = FastAPI(
        title="DUO CyberOctopus API",
        version=__version__,
        description=DESCRIPTION,
        lifespan=lifespan,
    )
    app.state.settings = settings
    app.state.services = services
    app.state.ready_cache = ReadyCache(settings.ready_cache_s)
    app.state.key_queues = KeyQueues(settings)
    errors.install(app)

    # the key and the body size are checked before a body is read (api.guard)
    app.add_middleware(BodyGuard, settings=settings)
    # outermost: a keyed answer, the guard's own included, is never cached shared
    app.add_middleware(KeyedResponses)

    for router in routers.ALL:
        app.include_router(router)
    app.openapi = lambda: _openapi(app)  # type: ignore[method-assign]
    return app


def _openapi(app: FastAPI) -> dict[str, Any]:
    """FastAPI's schema, with every error response described as what it is:
    ``application/problem+json`` with the :class:`~api.schemas.Problem` body
    (FastAPI documents its 422 as ``application/json`` HTTPValidationError)."""
    if app.openapi_schema is not None:
        return app.openapi_schema
    spec = get_openapi(
        title=app.title, version=app.version, description=app.description, routes=app.routes
    )
    components = spec.setdefault("components", {}).setdefault("schemas", {})
    components["Problem"] = Problem.model_json_schema(ref_template="#/components/schemas/{model}")
    problem = {errors.PROBLEM_MEDIA_TYPE: {"schema": {"$ref": "#/components/schemas/Problem"}}}
    ours = {f"#/components/schemas/{name}" for name in ("Problem", "HTTPValidationError")}
    for operations in spec["paths"].values():
        for op in operations.values():
            for response in op.get("responses", {}).values():
                ref = (
                    response.get("content", {})
                    .get("application/json", {})
                    .get("schema", {})
                    .get("$ref")
                )
                if ref in ours:
                    response["content"] = problem
    for unused in ("HTTPValidationError", "ValidationError"):
        components.pop(unused, None)
    app.openapi_schema = spec
    return spec
