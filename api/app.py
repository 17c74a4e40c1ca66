"""The FastAPI application factory.

``create_app(settings)`` builds the real service from the settings (the
runs named in ``serve_runs`` are loaded at start-up); tests of the layers
above the service may pass ``services`` built from in-process parts.
"""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI

from api import __version__, errors, routers
from api.deps import Services
from api.settings import ApiSettings

log = logging.getLogger(__name__)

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
    errors.install(app)
    for router in routers.ALL:
        app.include_router(router)
    return app
