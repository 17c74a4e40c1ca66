"""Editing controls to satisfy actuator constraints without retraining."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Request
from fastapi.responses import Response

from api import schemas, service
from api.deps import ApiKeyDep, QueuesDep, ServicesDep, SettingsDep, require_api_key
from api.limits import run_model_work
from api.routers._responses import problems

router = APIRouter(
    prefix="/v1/edits",
    tags=["edit"],
    dependencies=[Depends(require_api_key)],
    responses=problems(400, 401, 404, 413, 422, 429, 503),
)


@router.post("", response_model=schemas.EditResponse, summary="Edit controls under constraints")
async def create_edit(
    req: schemas.EditRequest,
    settings: SettingsDep,
    services: ServicesDep,
    queues: QueuesDep,
    key: ApiKeyDep,
    request: Request,
) -> Response:
    """RePaint-style editing with the run's diffusion model: the constrained
    channels are held (or kept in their bounds) at every reverse step and
    projected exactly at the end; the rest is re-generated to stay good. At
    most ``max_pending_edits_per_key`` of a key's edits are in progress (429
    beyond); one waits at most ``model_lock_wait_s`` for the model (503 past it),
    and one whose client closes the connection meanwhile leaves the line
    unserved."""
    model = services.models.get(req.run)
    return await run_model_work(
        queues, "edits", key, request,
        lambda deadline, gone: service.edit(settings, model, req, deadline, gone),
    )
