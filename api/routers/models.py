"""The models that can serve (no key needed)."""

from __future__ import annotations

from fastapi import APIRouter

from api import schemas
from api.deps import ServicesDep

router = APIRouter(prefix="/v1/models", tags=["models"])


@router.get("", response_model=schemas.ModelList, summary="Models loaded by this server")
def list_models(services: ServicesDep) -> schemas.ModelList:
    return schemas.ModelList(models=[m.info() for m in services.models.all()])
