"""The coordinator's runs: list, progress, per-iteration statistics."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Path

from api import schemas
from api.deps import ApiKeyDep, ServicesDep, SettingsDep, require_api_key
from api.errors import NotReady
from api.routers._responses import problems

router = APIRouter(
    prefix="/v1/runs",
    tags=["runs"],
    dependencies=[Depends(require_api_key)],
    responses=problems(401, 404, 503),
)

#: the fields of an iteration's versions shown to admin keys only
BUILD_DETAILS = ("git_describe", "deps_digest")

RunName = Annotated[str, Path(min_length=1, max_length=200)]


def _catalog(services: ServicesDep):
    if services.catalog is None:
        raise NotReady("this server has no run store")
    return services.catalog


@router.get("", response_model=schemas.RunList, summary="All runs, newest first")
def list_runs(services: ServicesDep) -> schemas.RunList:
    return schemas.RunList(runs=_catalog(services).list_runs())


@router.get("/{run}", response_model=schemas.RunDetail, summary="One run's progress and iterations")
def get_run(
    run: RunName, services: ServicesDep, settings: SettingsDep, key: ApiKeyDep
) -> schemas.RunDetail:
    """Its summary and every iteration's statistics, timings and code versions.
    The build details of the versions (``git_describe``, ``deps_digest``) are
    shown to the keys of ``admin_keys`` only (every key in development mode);
    other keys get null for them."""
    detail = _catalog(services).run(run)
    if settings.may_see_build(key):
        return detail
    return detail.model_copy(update={"iterations": [
        i if i.versions is None else i.model_copy(update={
            "versions": i.versions.model_copy(update=dict.fromkeys(BUILD_DETAILS))})
        for i in detail.iterations
    ]})

