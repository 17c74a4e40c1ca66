"""Liveness and readiness (no key needed)."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import JSONResponse

from api import __version__, schemas
from api.deps import ServicesDep

router = APIRouter(prefix="/v1", tags=["health"])


@router.get("/health", response_model=schemas.Health, summary="The process answers")
def health() -> schemas.Health:
    return schemas.Health(version=__version__)


@router.get(
    "/ready",
    response_model=schemas.Readiness,
    summary="A model is loaded and the store answers",
    responses={
        503: {"model": schemas.Readiness, "description": "not ready; the failed checks say why"}
    },
)
def ready(services: ServicesDep) -> JSONResponse:
    checks = []
    models = services.models.all()
    loaded = ", ".join(f"{m.run}@{m.iteration}" for m in models)
    failed = "; ".join(f"{run}: {err}" for run, err in services.models.errors.items())
    checks.append(
        schemas.Check(name="model", ok=bool(models), detail=loaded or failed or "no run served")
    )
    if services.catalog is None:
        checks.append(schemas.Check(name="store", ok=False, detail="no run store configured"))
    else:
        try:
            checks.append(schemas.Check(name="store", ok=True, detail=services.catalog.ping()))
        except Exception as err:  # readiness reports the failure, it does not raise it
            checks.append(
                schemas.Check(name="store", ok=False, detail=f"{type(err).__name__}: {err}")
            )
    body = schemas.Readiness(ready=all(c.ok for c in checks), checks=checks)
    return JSONResponse(body.model_dump(), status_code=200 if body.ready else 503)
