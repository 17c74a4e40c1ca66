"""Error responses shared by the routers' OpenAPI descriptions."""

from api.errors import PROBLEM_MEDIA_TYPE
from api.schemas import Problem


def problems(*codes: int) -> dict[int | str, dict]:
    """``responses=`` entries for the given status codes, all problem+json."""
    text = {
        401: "missing or invalid API key",
        404: "no such resource",
        422: "the request is invalid (see detail and errors)",
        429: "too many pending jobs",
        503: "not ready (no model loaded, or the store does not answer)",
    }
    return {
        c: {"model": Problem, "description": text[c], "content": {PROBLEM_MEDIA_TYPE: {}}} for c in codes
    }
