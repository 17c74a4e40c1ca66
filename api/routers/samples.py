"""Sampling controls for a direction and a target objective."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Request
from fastapi.responses import Response

from api import schemas, service
from api.deps import ApiKeyDep, QueuesDep, ServicesDep, SettingsDep, require_api_key
from api.limits import run_model_work
from api.routers._responses import problems

router = APIRouter(
    prefix="/v1/samples",
    tags=["sample"],
    dependencies=[Depends(require_api_key)],
    responses=problems(400, 401, 404, 413, 422, 429, 503),
)


@router.post("", response_model=schemas.SampleResponse, summary="Sample N controls")
async def create_samples(
    req: schemas.SampleRequest,
    settings: SettingsDep,
    services: ServicesDep,
    queues: QueuesDep,
    key: ApiKeyDep,
    request: Request,
) -> Response:
    """Draw N controls from the run's diffusion model at the target, rotate them
    toward the commanded direction (``u_phi = A_delta P^gamma u``) and predict
    their objective with the surrogate ensemble. At most
    ``max_pending_samples_per_key`` of a key's samples are in progress (429
    beyond); one waits at most ``model_lock_wait_s`` for the model (503 past it),
    and one whose client closes the connection meanwhile leaves the line
    unserved."""
    model = services.models.get(req.run)
    return await run_model_work(
        queues, "samples", key, request,
        lambda deadline, gone: service.sample(settings, model, req, deadline, gone),
    )
