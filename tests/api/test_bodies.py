"""The bounded JSON decoder of request bodies (:mod:`api.bodies`) against
:func:`json.loads`: the same values and the same errors at the same places,
and its bounds on values and keys."""

from __future__ import annotations

import json
import random

import pytest

from api.bodies import MAX_JSON_VALUES, MAX_OBJECT_KEYS, TooManyValues, decode


def _value(rng: random.Random, depth: int = 0):
    r = rng.random()
    if depth > 4 or r < 0.3:
        return rng.choice([0, -3, 1.5e-7, 12345678901234567890, True, False, None,
                           "x\u00e9\\\"y\n", "", 1e300, -0.0, float("nan")])
    if r < 0.6:
        return [_value(rng, depth + 1) for _ in range(rng.randrange(6))]
    if r < 0.8:  # a flat array of numbers: the C decoder's part
        return [rng.uniform(-1, 1) for _ in range(rng.randrange(300))]
    return {f"k{rng.randrange(9)}": _value(rng, depth + 1) for _ in range(rng.randrange(5))}


def test_decode_gives_what_json_loads_gives():
    """1,000 random documents (nested arrays and objects, flat number arrays,
    NaN, big integers, escapes), compact and indented: the same value.

    Failed with the flat-array fast path taking any text up to the first
    closing bracket (not only the characters of numbers): a nested array was
    handed to the C decoder cut short (JSONDecodeError); with the next test
    (3 of its cases differed)."""
    rng = random.Random(1)
    for _ in range(1000):
        text = json.dumps(_value(rng), indent=rng.choice([None, 0, 2]))
        assert repr(decode(text.encode())) == repr(json.loads(text)), text


BAD = ["", " ", "[1,]", "[1 2]", "[1,,2]", "[01]", "[1]x", "[-]", "[1.]", '{"a" 1}',
       "{", '{"a"', '{"a":', '{"a":1', "{,}", '{"a":1 "b":2}', '{"a":1,"b"}', "{1:2}",
       '{"a":1, }', '{"a":[1,{"b":}]}', '["\t"]', "[1,\u20282]", "[1e5000000000]"]
ODD = ["NaN", "[NaN, Infinity, -Infinity]", "[1e309]", "\ufeff[1]", '"\\ud800"',
       '{ "a" : 1 , "a" : 2 }', "[" * 50 + "]" * 50, "[" + "9" * 5000 + "]"]


@pytest.mark.parametrize("text", BAD + ODD)
def test_decode_fails_where_json_loads_fails(text):
    """Malformed and odd documents: the same value, or the same exception type
    with the same message and position."""
    def outcome(fn):
        try:
            return "ok", repr(fn(text.encode()))
        except Exception as err:  # the exact type and place are the point
            return type(err).__name__, str(err)

    assert outcome(decode) == outcome(json.loads)


def test_too_many_values_or_keys_are_refused_early():
    """A body of more values than any valid request, or an object of more
    keys than any request model, raises :class:`TooManyValues`.

    Failed with the flat arrays' values left uncounted (the C decoder's part):
    the rows of 216 numbers passed."""
    with pytest.raises(TooManyValues, match="JSON values"):
        decode(json.dumps([[0.5] * 216] * (MAX_JSON_VALUES // 216 + 1)).encode())
    with pytest.raises(TooManyValues, match="keys"):
        decode(json.dumps({f"k{i}": 0 for i in range(MAX_OBJECT_KEYS + 1)}).encode())
    decode(json.dumps({f"k{i}": 0 for i in range(MAX_OBJECT_KEYS)}).encode())
