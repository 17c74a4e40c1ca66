"""Editing controls to satisfy actuator constraints without retraining."""

from __future__ import annotations

from fastapi import APIRouter, Depends

from api import schemas, service
from api.deps import ServicesDep, SettingsDep, require_api_key
from api.routers._responses import problems

router = APIRouter(
    prefix="/v1/edits",
    tags=["edit"],
    dependencies=[Depends(require_api_key)],
    responses=problems(400, 401, 404, 422, 503),
)


@router.post("", response_model=schemas.EditResponse, summary="Edit controls under constraints")
def create_edit(
    req: schemas.EditRequest, settings: SettingsDep, services: ServicesDep
) -> schemas.EditResponse:
    """RePaint-style editing with the run's diffusion model: the constrained
    channels are held (or kept in their bounds) at every reverse step and
    projected exactly at the end; the rest is re-generated to stay good."""
    return service.edit(settings, services.models.get(req.run), req)
