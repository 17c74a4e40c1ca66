"""Sampling controls for a direction and a target objective."""

from __future__ import annotations

from fastapi import APIRouter, Depends

from api import schemas, service
from api.deps import ServicesDep, SettingsDep, require_api_key
from api.routers._responses import problems

router = APIRouter(
    prefix="/v1/samples",
    tags=["sample"],
    dependencies=[Depends(require_api_key)],
    responses=problems(400, 401, 404, 422, 503),
)


@router.post("", response_model=schemas.SampleResponse, summary="Sample N controls")
def create_samples(
    req: schemas.SampleRequest, settings: SettingsDep, services: ServicesDep
) -> schemas.SampleResponse:
    """Draw N controls from the run's diffusion model at the target, rotate them
    toward the commanded direction (``u_phi = A_delta P^gamma u``) and predict
    their objective with the surrogate ensemble."""
    return service.sample(settings, services.models.get(req.run), req)
