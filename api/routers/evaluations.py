"""Evaluating controls on the simulator as background jobs."""

from __future__ import annotations

from typing import Annotated

import numpy as np
from fastapi import APIRouter, Depends, Path, Query, Response

from api import schemas
from api.deps import ApiKeyDep, ServicesDep, SettingsDep, require_api_key
from api.errors import Forbidden, NotReady
from api.routers._responses import problems

router = APIRouter(
    prefix="/v1/evaluations",
    tags=["evaluate"],
    dependencies=[Depends(require_api_key)],
    responses=problems(400, 401, 404, 422, 503),
)

JobId = Annotated[str, Path(min_length=1, max_length=64, pattern=r"^[0-9a-f]+$")]


def _jobs(services: ServicesDep):
    if services.jobs is None:
        raise NotReady("this server has no evaluator")
    return services.jobs


@router.post(
    "",
    response_model=schemas.Job,
    status_code=202,
    summary="Evaluate controls on the simulator",
    responses={
        200: {"model": schemas.Job, "description": "finished within wait_s"},
        **problems(403, 413, 429),
    },
)
def create_evaluation(
    req: schemas.EvaluateRequest,
    settings: SettingsDep,
    services: ServicesDep,
    response: Response,
    key: ApiKeyDep,
) -> schemas.Job:
    """Start a job that runs each control through the crawling objective (two
    simulations per control) on the plant with the given modifiers. Answers
    202 with the job to poll at ``Location``, or 200 with the finished job if
    it completed within ``wait_s``."""
    jobs = _jobs(services)
    model = services.models.get(req.run) if req.run is not None else None
    if model is None and services.models.all():
        model = services.models.get(None)
    preset = req.sim_preset or (model.sim_preset() if model else None) or "fast"
    if preset == "paper" and not settings.may_run_paper(key):
        raise Forbidden(
            "paper-preset evaluations (about 13 s of CPU per control) are only for the keys "
            "in DUO_API_PAPER_KEYS; ask for sim_preset fast, medium or medium40"
        )
    job = jobs.submit(
        np.asarray(req.controls, dtype=np.float64),
        preset,
        req.modifiers or schemas.Modifiers(),
        base=model.spec if model is not None else None,
        key=key,
    )
    wait_s = min(req.wait_s, settings.max_wait_s)
    if wait_s > 0:
        job = jobs.get(job.id, wait_s)
    response.headers["Location"] = f"{router.prefix}/{job.id}"
    if job.status in ("done", "failed"):
        response.status_code = 200
    return job


@router.get("/{job_id}", response_model=schemas.Job, summary="One evaluation job")
def get_evaluation(
    job_id: JobId,
    services: ServicesDep,
    settings: SettingsDep,
    wait_s: Annotated[
        float, Query(ge=0.0, le=600.0, description="wait up to this long for it to finish")
    ] = 0.0,
) -> schemas.Job:
    return _jobs(services).get(job_id, min(wait_s, settings.max_wait_s))


@router.delete(
    "/{job_id}",
    response_model=schemas.Job,
    summary="Cancel a queued or running evaluation job",
    responses=problems(409),
)
def cancel_evaluation(job_id: JobId, services: ServicesDep) -> schemas.Job:
    """Cancel a queued job (it never runs) or a running one (its evaluation
    process is killed): status ``cancelled``. A server that runs jobs in
    threads (``DUO_API_EVAL_ISOLATION=thread``) cannot interrupt a running
    job and answers 409. A finished job is returned as is."""
    return _jobs(services).cancel(job_id)
