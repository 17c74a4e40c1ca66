"""The gait studio: recorded trajectories, controls to watch, and the static page.

``router`` is part of the v1 API (key needed); ``pages`` serves the studio's
files at ``/studio`` (no key: the page asks for one and keeps it in the
tab's ``sessionStorage``) with a strict Content-Security-Policy.
"""

from __future__ import annotations

from importlib import resources
from typing import Annotated

from fastapi import APIRouter, Depends, Path, Request
from fastapi.responses import Response

from api import schemas, trajectories
from api.controls import short
from api.deps import ApiKeyDep, QueuesDep, ServicesDep, SettingsDep, require_api_key
from api.errors import InvalidRequest, NotFound
from api.limits import client_gone, run_pooled
from api.routers._responses import problems

router = APIRouter(
    prefix="/v1",
    tags=["studio"],
    dependencies=[Depends(require_api_key)],
    responses=problems(400, 401, 404, 422, 503),
)


@router.post(
    "/trajectories",
    response_model=schemas.TrajectoryResponse,
    summary="Simulate controls and answer their recorded crawls",
    responses=problems(403, 413, 429),
)
async def create_trajectories(
    req: schemas.TrajectoryRequest,
    request: Request,
    settings: SettingsDep,
    services: ServicesDep,
    queues: QueuesDep,
    key: ApiKeyDep,
) -> Response:
    """Simulate each control once with trajectory recording (toward
    ``direction_deg``) and once more (twice at a direction other than 0) for
    its objective f; answer the downsampled frames (arm nodes, mantle path,
    sucker grips, the nine activations of each arm) and f, dx, dy, bearing
    error and rotation. Synchronous, bounded like an evaluation job: 422
    above ``max_eval_controls`` or ``max_eval_cost``, 403 for ``paper``
    without a paper key; 429 (``Retry-After``) when the key already has
    ``max_pending_trajectories_per_key`` in progress, or while the simulator
    stays busy with other trajectories. Runs in a thread pool of its own,
    never in the one the other routes share. A request whose client closes
    the connection while it waits for the simulator is never simulated."""
    model = trajectories.resolve_model(services.models, req.run)
    async with client_gone(request) as gone:
        return await run_pooled(
            queues, "trajectories", key,
            lambda: trajectories.trajectories(settings, model, req, key, gone),
        )


def _only(*names: str):
    """A dependency refusing query parameters other than ``names`` (422): a
    misspelt parameter is an error, not a silent default."""

    def check(request: Request) -> None:
        extra = sorted(set(request.query_params) - set(names))
        if extra:
            shown = [short(n) for n in extra[:3]] + (["..."] if len(extra) > 3 else [])
            raise InvalidRequest(
                f"unknown query parameters {shown}; expected some of {list(names)}"
            )

    return Depends(check)


RunName = Annotated[str, Path(min_length=1, max_length=200)]


@router.get(
    "/best-controls",
    response_model=schemas.ControlList,
    summary="The best controls of the default served model",
    dependencies=[_only()],
)
def default_best_controls(services: ServicesDep) -> schemas.ControlList:
    """Up to 64 of them, best first (the bundle's ``best_u`` / ``best_y``)."""
    return trajectories.best_controls(services.models, services.catalog, None, trajectories.BEST_K)


@router.get(
    "/best-controls/{run}",
    response_model=schemas.ControlList,
    summary="The best controls of a served model or of a run in the store",
    dependencies=[_only()],
    responses=problems(429),
)
async def best_controls(
    run: RunName, services: ServicesDep, queues: QueuesDep, key: ApiKeyDep
) -> Response:
    """Up to 64, best first: a served model's (its bundle's), else the store's
    evaluations of the run (by id or name). 429 (``Retry-After``) when the key
    already has ``max_pending_best_controls_per_key`` in progress; runs in a
    thread pool of its own, never in the one the other routes share."""
    return await run_pooled(
        queues, "best_controls", key,
        lambda: trajectories.best_controls(
            services.models, services.catalog, run, trajectories.BEST_K
        ),
    )


@router.get(
    "/reference-gait",
    response_model=schemas.ControlList,
    summary="The hand-made reference gait",
    dependencies=[_only()],
)
def reference_gait() -> schemas.ControlList:
    return trajectories.reference_gait(1.0)


# --- the page -------------------------------------------------------------------

#: the studio's Content-Security-Policy: its own files and its own origin only
CSP = (
    "default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
    "connect-src 'self'; font-src 'self'; object-src 'none'; base-uri 'none'; "
    "form-action 'none'; frame-ancestors 'none'"
)
STUDIO_HEADERS = {
    "Content-Security-Policy": CSP,
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    "Cross-Origin-Opener-Policy": "same-origin",
    "Cross-Origin-Resource-Policy": "same-origin",
    "X-Frame-Options": "DENY",
    "Cache-Control": "no-cache",
}
FILES = {
    "index.html": "text/html; charset=utf-8",
    "studio.js": "text/javascript; charset=utf-8",
    "studio.css": "text/css; charset=utf-8",
}

pages = APIRouter(include_in_schema=False)


def _file(name: str) -> Response:
    if name not in FILES:
        raise NotFound(f"no studio file {name!r}")
    body = resources.files("api").joinpath("studio", name).read_bytes()
    return Response(body, media_type=FILES[name], headers=STUDIO_HEADERS)


@pages.get("/studio")
def studio_page() -> Response:
    return _file("index.html")


@pages.get("/studio/{name}")
def studio_file(name: Annotated[str, Path(max_length=64)]) -> Response:
    return _file(name)
