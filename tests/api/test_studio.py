"""``POST /v1/trajectories`` and the studio's other endpoints, in process, against
the shipped model and the real simulator."""

from __future__ import annotations

import math

import numpy as np
import pytest
from api_fakes import KEY
from fastapi.testclient import TestClient

from api.app import create_app
from api.settings import ApiSettings
from sim.control import DIM

pytestmark = pytest.mark.timeout(300)

#: 8 medium controls toward 90 degrees cost 8 x 1.5 = 12 medium equivalents
MAX_COST = 10.0


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    from coordinator.bundles import SHIPPED_MODEL

    settings = ApiSettings(
        api_keys=(KEY,), serve_models=(SHIPPED_MODEL,), runs_dir=tmp_path_factory.mktemp("runs"),
        torch_threads=1, eval_isolation="thread", max_eval_cost=MAX_COST, max_eval_controls=8,
    )
    with TestClient(create_app(settings)) as c:
        c.headers["X-API-Key"] = KEY
        yield c


@pytest.fixture(scope="module")
def best(client):
    r = client.get("/v1/best-controls")
    assert r.status_code == 200, r.text
    return r.json()


def test_best_controls_are_the_bundles(client, best):
    """Failed once with api/trajectories.py answering the bundle's best reversed
    (``best_u[::-1]``, worst first)."""
    from coordinator.bundles import SHIPPED_MODEL, from_bundle

    model = from_bundle(SHIPPED_MODEL).model
    assert best["source"] == "model" and len(best["controls"]) == 64
    np.testing.assert_array_equal([c["control"] for c in best["controls"]], model.best_u)
    assert [c["value"] for c in best["controls"]] == model.best_y.tolist()
    named = client.get(f"/v1/best-controls/{SHIPPED_MODEL.stem}").json()
    assert named["controls"] == best["controls"]
    ref = client.get("/v1/reference-gait").json()["controls"][0]["control"]
    from sim.octopus.gaits import reference_gait

    assert ref == reference_gait().tolist()
    assert client.get("/v1/best-controls/nope").status_code == 503  # not served, no store


def test_trajectory_f_is_the_evaluations(client, best):
    """The frames endpoint's f is /v1/evaluations' f for the same control and
    preset; toward 90 degrees the recorded crawl goes along +y.

    Failed once with f computed from the recorded run's displacement (``rec``)
    instead of the canonical run's (``canon``) in api/trajectories.py."""
    u = best["controls"][0]["control"]
    body = {"controls": [u], "sim_preset": "fast", "max_frames": 12}
    r0 = client.post("/v1/trajectories", json=body)
    r90 = client.post("/v1/trajectories", json={**body, "direction_deg": 90.0})
    job = client.post("/v1/evaluations", json={"controls": [u], "sim_preset": "fast", "wait_s": 60})
    assert r0.status_code == r90.status_code == 200 and job.status_code == 200, r0.text
    t0, t90 = r0.json()["trajectories"][0], r90.json()["trajectories"][0]
    result = job.json()["results"][0]
    assert t0["f"] == result["value"] == t90["f"]
    assert t0["dx_m"] == result["info"]["dx_m"] and t0["dy_m"] == result["info"]["dy_m"]
    assert t0["rotation_rad"] == result["info"]["dphi_rad"]
    assert t90["dy_m"] > 0.5 * math.hypot(t90["dx_m"], t90["dy_m"])
    assert t90["bearing_error_rad"] < math.radians(30)
    resp = r0.json()
    f = resp["frames"]
    assert f == 12 and len(resp["t_s"]) == f and resp["t_s"][0] == 0.0
    assert np.shape(t0["arms"]) == (f, 8, 3, resp["n_nodes"])
    assert np.shape(t0["mantle"]) == (f, 3) and np.shape(t0["activation"]) == (f, 8, 9)
    assert np.shape(t0["contacts"]) == (f, 8, 2) and resp["channels"][7:] == ["Sp", "Sm"]
    act = np.array(t0["activation"])
    assert act.max() > 0.1 and act[-1].max() == 0.0  # the rest phase: no activation
    assert resp["cost"] == pytest.approx(2 / 3, rel=0.01)  # one fast control, 2 sims


def test_trajectory_modifiers_change_the_plant(client, best):
    """Every arm disabled: no activation, no grip, no crawl.

    Failed once with api/trajectories.py dropping ``disabled_arms`` from the plant."""
    u = best["controls"][0]["control"]
    body = {"controls": [u], "sim_preset": "fast", "max_frames": 4,
            "modifiers": {"disabled_arms": [1, 2, 3, 4, 5, 6, 7, 8]}}
    t = client.post("/v1/trajectories", json=body).json()["trajectories"][0]
    assert np.array(t["activation"]).max() == 0.0 and np.array(t["contacts"]).max() == 0
    assert abs(t["dx_m"]) < 1e-3


@pytest.mark.parametrize(
    ("change", "why"),
    [
        ({"max_frames": 241}, "max_frames"),
        ({"max_frames": 1}, "max_frames"),
        ({"controls": [[0.0] * DIM] * 9}, "controls"),
        ({"controls": []}, "controls"),
        ({"controls": [[0.0] * (DIM - 1)]}, "controls"),
        ({"controls": [[1.5] + [0.0] * (DIM - 1)]}, "controls"),
        ({"direction_deg": 400.0}, "direction_deg"),
        ({"sim_preset": "huge"}, "sim_preset"),
        ({"modifiers": {"disabled_arms": [1, 1]}}, "modifiers"),
        ({"modifiers": {"muscle_scale": 3.0}}, "muscle_scale"),
        ({"frames": 10}, "frames"),
        # the cost: 8 medium controls toward 90 degrees are 12 medium equivalents
        ({"controls": [[0.0] * DIM] * 8, "sim_preset": "medium", "direction_deg": 90.0},
         "DUO_API_MAX_EVAL_COST"),
    ],
)
def test_trajectory_bounds_are_422(client, change, why):
    """Failed once (the cost case) with the cost check of api/trajectories.py
    disabled (``if cost > 1e9``)."""
    body = {"controls": [[0.0] * DIM], "sim_preset": "fast", **change}
    r = client.post("/v1/trajectories", json=body)
    assert r.status_code == 422, r.text
    assert r.headers["content-type"] == "application/problem+json"
    assert why in r.text


def test_trajectories_need_the_key_and_paper_needs_a_paper_key(tmp_path):
    """Failed once with the paper-key check of api/trajectories.py disabled (``if False``)."""
    from coordinator.bundles import SHIPPED_MODEL

    settings = ApiSettings(
        mode="production", api_keys=(KEY,), serve_models=(SHIPPED_MODEL,), runs_dir=tmp_path,
        torch_threads=1, eval_isolation="thread",
    )
    body = {"controls": [[0.0] * DIM], "sim_preset": "paper", "max_frames": 2}
    with TestClient(create_app(settings)) as c:
        assert c.post("/v1/trajectories", json=body).status_code == 401
        r = c.post("/v1/trajectories", json=body, headers={"X-API-Key": KEY})
        assert r.status_code == 403 and "DUO_API_PAPER_KEYS" in r.text
        assert c.get("/v1/best-controls").status_code == 401
        assert c.post("/v1/trajectories", json={**body, "run": "nope"},
                      headers={"X-API-Key": KEY}).status_code == 404
        # the page itself needs no key, its calls do
        assert c.get("/studio").status_code == 200


def test_unknown_query_parameters_are_422(client):
    """Failed once with FastAPI's default (unknown query parameters ignored)."""
    assert client.get("/v1/reference-gait", params={"amplitude": 0.5}).status_code == 422
    assert client.get("/v1/best-controls", params={"k": 3}).status_code == 422
    assert client.get("/v1/reference-gait").status_code == 200


def test_the_studio_offers_every_preset_the_trajectory_api_takes():
    """The studio's preset menu is the API's list (plus the model's own).
    Failed before medium40, the optimisation default, was on the menu."""
    import re
    import typing
    from pathlib import Path

    from api.schemas import TrajectoryRequest

    html = (Path(__file__).resolve().parents[2] / "api" / "studio" / "index.html").read_text()
    menu = re.search(r'<select id="watch-preset">(.*?)</select>', html, re.S).group(1)
    offered = re.findall(r'<option value="([^"]*)">', menu)
    (literal, _none) = typing.get_args(TrajectoryRequest.model_fields["sim_preset"].annotation)
    assert offered == ["", *typing.get_args(literal)]
