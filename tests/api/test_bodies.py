"""Request bodies: parsed by :func:`json.loads` (FastAPI's own way) at every
size, and bounded before that by the body limit (``max_body_bytes``, by
default derived from the control limits) and by the count of ``,``, ``[`` and
``{`` bytes (an upper bound of the body's JSON values)."""

from __future__ import annotations

import json

from api.schemas import MAX_CHANNEL_TEXT, MAX_CONSTRAINTS, MAX_PATTERNS, EditRequest
from api.settings import BODY_MARGIN, ApiSettings, largest_valid_body, largest_valid_items
from sim.control import DIM, channel_names

#: the longest text of a double in [-1, 1] (17 significant digits, 3-digit exponent)
LONGEST = -2.2250738585072014e-308
HEADERS = {"content-type": "application/json"}


def _largest_edit(controls: int) -> dict:
    """The largest valid edit: ``controls`` controls and ``MAX_CONSTRAINTS``
    constraints of ``DIM`` selectors, ``MAX_PATTERNS`` of them patterns of
    ``MAX_CHANNEL_TEXT`` characters, every number the longest."""
    names = channel_names()
    patterns = [names[i] + "*" * (MAX_CHANNEL_TEXT - len(names[i])) for i in range(MAX_PATTERNS)]
    selectors = patterns + sorted(names, key=len, reverse=True)[: DIM - MAX_PATTERNS]
    return {"run": "r" * 200, "preset": "arms_1357_off",
            "controls": [[LONGEST] * DIM] * controls,
            "constraints": [{"channels": selectors, "lower": LONGEST, "upper": -LONGEST}]
            * MAX_CONSTRAINTS,
            "target": LONGEST, "noise_level": 0.123456789012345678, "resample_steps": 100,
            "jump": 1024, "guidance_scale": 19.999999999999996, "seed": 2**53}


def _items(text: str) -> int:
    return sum(text.count(c) for c in ",[{")


def test_the_default_body_limit_admits_the_largest_valid_request():
    """The default limit is :data:`BODY_MARGIN` x the largest valid request,
    derived from ``max_edit_controls`` and ``max_eval_controls``; that request,
    actually built and validated, fits :func:`largest_valid_body` written
    compactly and the limit indented, and its values fit the item limit.

    Failed with ``NUMBER_TEXT = 20`` in :mod:`api.settings` (a number's text
    assumed shorter than the longest double's): the compact body was larger
    than the derived size."""
    for edit_controls in (1, 256, 1024):
        settings = ApiSettings(max_edit_controls=edit_controls)
        body = _largest_edit(edit_controls)
        EditRequest.model_validate(body)
        compact, indented = json.dumps(body), json.dumps(body, indent=2)
        assert len(compact) <= largest_valid_body(edit_controls, settings.max_eval_controls)
        assert len(indented) <= settings.body_limit()
        assert settings.body_limit() == int(
            BODY_MARGIN * largest_valid_body(edit_controls, settings.max_eval_controls))
        assert _items(compact) <= settings.item_limit() == largest_valid_items(
            edit_controls, settings.max_eval_controls)
    assert ApiSettings().body_limit() < 4_000_000  # the defaults: 3.6 MB
    assert ApiSettings(max_body_bytes=5_000).body_limit() == 5_000  # still configurable


def _edit_padded_to(size: int) -> bytes:
    body = json.dumps({"run": "not-served", "preset": "arms_1357_off",
                       "controls": [[0.5] * DIM]}).encode()
    return body + b" " * (size - len(body))


def test_a_body_one_byte_over_the_limit_is_refused_and_one_at_it_parsed(fake_client, settings):
    """A valid edit padded with spaces to exactly the limit is parsed and
    validated (404: its run is not served); one byte more is 413, whether the
    size is declared (Content-Length) or only counted as the body arrives
    (chunked).

    Failed with the guard's counted check as ``size >= limit``: the body at
    the limit got 413."""
    limit = settings.body_limit()
    at, over = _edit_padded_to(limit), _edit_padded_to(limit + 1)
    assert len(at) == limit and len(over) == limit + 1

    def chunked(body: bytes):
        for i in range(0, len(body), 2**16):
            yield body[i:i + 2**16]

    for send in (lambda b: b, chunked):
        r = fake_client.post("/v1/edits", content=send(at), headers=HEADERS)
        assert r.status_code == 404 and "not-served" in r.text, r.text
        r = fake_client.post("/v1/edits", content=send(over), headers=HEADERS)
        assert r.status_code == 413 and "above the limit" in r.text, r.text


def test_a_body_of_more_values_than_any_valid_request_is_refused_unparsed(fake_client, settings):
    """An array of ``item_limit`` numbers passes the guard (and is refused by
    the schema, 422); one more value is 413 before it is parsed.

    Failed with the guard's item count removed: both were parsed (422)."""
    n = settings.item_limit()
    at = ("[" + "0," * (n - 1) + "0]").encode()
    over = ("[" + "0," * n + "0]").encode()
    assert _items(at.decode()) == n and len(over) < settings.body_limit()
    assert fake_client.post("/v1/edits", content=at, headers=HEADERS).status_code == 422
    r = fake_client.post("/v1/edits", content=over, headers=HEADERS)
    assert r.status_code == 413 and "JSON values" in r.text, r.text


def test_non_ascii_digits_are_refused_at_any_size(fake_client):
    """``0.\\u0665`` (an Arabic-Indic five) is not a JSON number: 422 for a
    1 KB body and for the same body padded past 64 KB.

    Failed against the previous decoder of bodies over 64 KB (the standard
    library's pure-Python scanner): the padded body was read as 0.5 and
    validated (404, its run not served) while the 1 KB one got 422."""
    row = "[" + ",".join(["0.\u0665"] * DIM) + "]"
    small = ('{"run":"not-served","preset":"arms_1357_off","controls":[' + row + "]}").encode()
    assert 1000 < len(small) < 2000
    for body in (small, small + b" " * 70_000):
        r = fake_client.post("/v1/edits", content=body, headers=HEADERS)
        assert r.status_code == 422, (len(body), r.status_code, r.text[:200])
        assert "JSON decode error" in r.text or "json_invalid" in r.text, r.text[:300]


def test_validation_errors_echo_the_clients_keys_cut_short(fake_client):
    """An unknown key of 10,000 characters (inside a constraint, so that the
    field count lets it through to pydantic) is echoed in the error's
    location cut to 64 characters; the whole answer stays small.

    Failed with the location parts echoed in full: a 10,000-character part."""
    key = "k" * 10_000
    body = {"run": "not-served", "controls": [[0.5] * DIM],
            "constraints": [{"channels": [0], "value": 0.5, key: 1}]}
    r = fake_client.post("/v1/edits", json=body)
    assert r.status_code == 422, r.text
    errors = r.json()["errors"]
    assert any(p.startswith("kkk") for e in errors for p in e["loc"]), errors
    assert all(len(p) <= 64 for e in errors for p in e["loc"]) and all(
        len(e["msg"]) <= 256 for e in errors)
    assert len(r.content) < 2_000


def test_keyed_answers_are_private_and_vary_by_key(fake_client):
    """Every answer to a request with a key (an answer, a validation error,
    the guard's own 413) says ``Cache-Control: private, no-store`` and
    ``Vary: X-API-Key``; an answer to one without (health) does not.

    Failed with the :class:`api.guard.KeyedResponses` middleware left out:
    no Cache-Control on any of them."""
    answers = [fake_client.get("/v1/models"), fake_client.post("/v1/edits", json={}),
               fake_client.post("/v1/edits", content=b" " * (ApiSettings().body_limit() + 1),
                                headers=HEADERS)]
    assert [r.status_code for r in answers] == [200, 422, 413]
    for r in answers:
        assert r.headers["cache-control"] == "private, no-store", r.headers
        assert r.headers["vary"] == "X-API-Key", r.headers
    del fake_client.headers["X-API-Key"]
    r = fake_client.get("/v1/health")
    assert r.status_code == 200 and "no-store" not in r.headers.get("cache-control", "")
