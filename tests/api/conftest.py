import pytest
from fastapi.testclient import TestClient

from api.app import create_app
from api.settings import ApiSettings

from api_fakes import KEY


@pytest.fixture
def settings():
    return ApiSettings(api_keys=(KEY,), max_samples=64, max_eval_controls=8, max_pending_jobs=4)


@pytest.fixture
def fake_client(settings):
    from api_fakes import fake_services

    services = fake_services(settings)
    with TestClient(create_app(settings, services)) as client:
        client.headers["X-API-Key"] = KEY
        yield client
    services.jobs.shutdown()
