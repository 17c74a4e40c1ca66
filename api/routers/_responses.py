"""Error responses shared by the routers' OpenAPI descriptions."""

from api.schemas import Problem


def problems(*codes: int) -> dict[int | str, dict]:
    """``responses=`` entries for the given status codes, all problem+json."""
    text = {
        400: "the body could not be parsed (not JSON)",
        401: "missing or invalid API key",
        403: "this key may not ask for that (e.g. paper-preset evaluations)",
        404: "no such resource",
        409: "the job is running and this server cannot interrupt it (thread isolation)",
        413: "the body is larger than max_body_bytes",
        422: "the request is invalid (see detail and errors)",
        429: "too many pending jobs or requests (of all keys, or of this key); see Retry-After",
        503: "not ready (no model loaded, or the store does not answer), or the model was "
        "busy for model_lock_wait_s (see Retry-After)",
    }
    # The content is rewritten to application/problem+json in api.app._openapi.
    return {c: {"model": Problem, "description": text[c]} for c in codes}
