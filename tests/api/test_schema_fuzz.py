"""Property-based tests generated from the OpenAPI schema (schemathesis), sent over real
HTTP to the real app serving the model of the small real run: no generated request,
valid or not, with or without a key, gets a server error.

The schema is the app's own ``/openapi.json`` (it does not depend on what is served),
so it is read at import; the requests go to a uvicorn server started per module.
(``schemathesis.pytest.from_fixture`` does not work with pytest 9: it reads the
removed ``Function._nodeid``.)
"""

from __future__ import annotations

import os

import pytest
import schemathesis
from api_fakes import KEY
from hypothesis import HealthCheck, settings
from schemathesis.checks import not_a_server_error, positive_data_acceptance
from schemathesis.errors import FailureGroup

from api.app import create_app
from api.backends import build_services
from api.server import serve_in_thread
from api.settings import ApiSettings

pytestmark = pytest.mark.timeout(300)

#: examples per operation; DUO_API_FUZZ_EXAMPLES raises it for a longer hunt
MAX_EXAMPLES = int(os.environ.get("DUO_API_FUZZ_EXAMPLES", "20"))
#: fixed example sequence in the default suite (reproducible); random when hunting
DERANDOMIZE = "DUO_API_FUZZ_EXAMPLES" not in os.environ
PUBLIC = ("/v1/health", "/v1/ready", "/v1/models")

schema = schemathesis.openapi.from_dict(create_app(ApiSettings(api_keys=(KEY,))).openapi())


@pytest.fixture(scope="module")
def fuzz_server(real_run):
    root, run_id = real_run
    # Small limits keep generated requests cheap: a generated evaluation runs
    # the real simulator, and only one may be pending at a time.
    s = ApiSettings(
        api_keys=(KEY,),
        runs_dir=root,
        serve_runs=(run_id,),
        torch_threads=1,
        max_samples=16,
        max_edit_controls=4,
        max_resample_steps=4,
        max_eval_controls=1,
        max_eval_cost=2.0,  # trajectories are synchronous: no paper-preset one (20.8 each)
        max_pending_jobs=1,
        max_wait_s=0.0,
    )
    services = build_services(s)
    with serve_in_thread(create_app(s, services)) as url:
        yield url
    services.close()


@schema.parametrize()
@settings(
    max_examples=MAX_EXAMPLES,
    deadline=None,
    derandomize=DERANDOMIZE,
    suppress_health_check=list(HealthCheck),
)
def test_no_server_error_with_key(case, fuzz_server):
    # All of schemathesis' checks (no 5xx, documented status codes, content types
    # and response schemas, invalid data rejected) except "schema-valid data is
    # accepted": the cross-field rules are in the schema now (test_schema_rules),
    # but this server's deliberately lower limits (max_samples=16, ...) and
    # lower <= upper are not, and answer a documented 422.
    # A schema-violating body may also be refused 413 (a body larger than this
    # server's limits allow, derived from its lower control limits) before it is
    # parsed: a rejection schemathesis does not list (ST201), and the only
    # failure let pass.
    headers = {"X-API-Key": KEY}
    response = case.call(base_url=fuzz_server, headers=headers)
    try:
        case.validate_response(response, excluded_checks=[positive_data_acceptance],
                               headers=headers)
    except FailureGroup as group:
        if response.status_code != 413 or any(f.code != "ST201" for f in group.exceptions):
            raise


@schema.parametrize()
@settings(
    max_examples=4, deadline=None, derandomize=DERANDOMIZE, suppress_health_check=list(HealthCheck)
)
def test_no_server_error_without_key(case, fuzz_server):
    response = case.call_and_validate(base_url=fuzz_server, checks=[not_a_server_error])
    if case.path not in PUBLIC:
        assert response.status_code in (400, 401, 404, 405, 422), response.text
