import contextlib
import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from skillpoint.errors import ModelOutputError, SkillpointError
from skillpoint.vlm import extract_json_object, find_json_values, jsontext
from skillpoint.vlm.jsontext import MIN_WORK, WORK_PER_CHAR, find_json_objects

ANSWER = {"skill": "pick", "object_id": 4, "target_id": None}
ANSWER_TEXT = json.dumps(ANSWER)


@pytest.mark.parametrize(
    "text",
    [
        '{"skill": "pick", "object_id": 4}',
        'Looking at marker 4, the large gear is not placed.\n{"skill": "pick", "object_id": 4} Done.',
        '```json\n{"skill": "pick", "object_id": 4}\n```',
        'I think {not json} but then {"skill": "pick", "object_id": 4}',
    ],
)
def test_finds_the_object(text):
    assert extract_json_object(text) == {"skill": "pick", "object_id": 4}


@pytest.mark.parametrize("text", ["", "   ", "pick 4", '{"skill": "pick", "object_id": 4', "[1, 2]"])
def test_no_object_is_a_model_output_error(text):
    with pytest.raises(ModelOutputError):
        extract_json_object(text)


def test_non_finite_numbers_read_as_null():
    # JSON has no NaN or infinity; one such number spoils only the item that holds it
    assert find_json_values('{"x": NaN} [Infinity, -Infinity] {"x": 1e999, "y": 2.5} {"x": 1}') == [
        {"x": None},
        [None, None],
        {"x": None, "y": 2.5},
        {"x": 1},
    ]


def test_deep_nesting_does_not_escape():
    assert find_json_values("[" * 100_000) == []


@pytest.mark.parametrize("groups", [300, 5000])
def test_an_answer_after_many_brace_groups_is_found(groups):
    # the old scan gave up after 256 braces
    prose = " ".join(f"{{m{i}}} {{a, b}} {{}}" for i in range(groups))
    text = f"Markers: {prose}\nAnswer: {ANSWER_TEXT}"
    assert find_json_objects(text)[-1] == ANSWER
    assert extract_json_object(text) == {}  # "{}" is the first object, as written


def test_an_answer_after_json_like_placeholders_is_found():
    text = 'Format: {"skill": <skill>, "object_id": <id>}. ' * 2000 + ANSWER_TEXT
    assert find_json_objects(text) == [ANSWER]


def test_fenced_values_are_preferred_unless_asked_for_all():
    text = 'An example: {"skill": "done"}\n```json\n' + ANSWER_TEXT + "\n```"
    assert find_json_values(text) == [ANSWER]
    assert extract_json_object(text) == ANSWER
    assert find_json_values(text, prefer_fenced=False) == [{"skill": "done"}, ANSWER]
    assert find_json_objects(text) == [{"skill": "done"}, ANSWER]


def test_objects_are_those_not_inside_another_object():
    assert find_json_objects('[{"a": 1}] then {"b": [{"c": 2}]}') == [{"a": 1}, {"b": [{"c": 2}]}]
    assert find_json_values('[{"a": 1}] then {"b": 2}') == [[{"a": 1}], {"b": 2}]


def test_a_big_value_and_a_broken_one_before_an_answer():
    big = json.dumps({"points": [{"label": f"p{i}", "x": i, "y": i} for i in range(3000)]})
    assert find_json_values("x " + big + " y") == [json.loads(big)]
    # the outer object is cut short: its 3000 inner objects are found, then the answer
    found = find_json_values(big[:-2] + " " + ANSWER_TEXT)
    assert len(found) == 3001 and found[-1] == ANSWER


def test_unknown_opening_is_a_value_error():
    with pytest.raises(ValueError, match="opening"):
        find_json_values("{}", opening="(")


def _decoded_chars(monkeypatch):
    """Count the characters handed to the decoder by failed and by successful attempts."""
    spent = {"failed": 0, "found": 0}
    decode = jsontext._DECODER.raw_decode

    def counting(s, idx=0):
        try:
            value = decode(s, idx)
        except (ValueError, RecursionError):
            spent["failed"] += len(s) - idx
            raise
        spent["found"] += len(s) - idx
        return value

    monkeypatch.setattr(jsontext._DECODER, "raw_decode", counting)
    return spent


ADVERSARIAL = {
    "deep arrays": "[" * 50_000,
    "deep objects": '{"a":' * 20_000 + ANSWER_TEXT,
    "unterminated string": "[" * 2000 + '"' + "x" * 200_000,
    "braces": "{" * 100_000 + ANSWER_TEXT,
    "open keys": '{"' * 50_000 + ANSWER_TEXT,
    "spaced nesting": ("[" + " " * 100) * 2000,
    "brace groups": "{x} " * 50_000 + ANSWER_TEXT,
    "empty objects": "{}" * 50_000,
}


@pytest.mark.parametrize("name", sorted(ADVERSARIAL))
def test_work_is_bounded_by_the_text_length(monkeypatch, name):
    text = ADVERSARIAL[name]
    spent = _decoded_chars(monkeypatch)
    values = find_json_values(text)
    n = len(text)
    # failures: the budget, plus the last attempt's growing windows (64 + 256 + ... < 16/3 n + 64)
    assert spent["failed"] <= max(MIN_WORK, WORK_PER_CHAR * n) + 6 * n + 64
    # successes: each value's windows (< 16/3 of its length + its first window); values do not overlap
    assert spent["found"] <= 6 * n + 64 * len(values)


@pytest.mark.parametrize("name", ["braces", "open keys", "brace groups"])
def test_an_answer_after_dense_openers_is_found(name):
    assert find_json_values(ADVERSARIAL[name])[-1] == ANSWER


_jsonish_alphabet = st.sampled_from(list('{}[]":,0123456789.-eE aNItrufls\\n'))


@settings(max_examples=300, deadline=None)
@given(st.text(alphabet=_jsonish_alphabet, max_size=80) | st.text())
def test_fuzz_only_model_output_error_escapes(text):
    with contextlib.suppress(ModelOutputError):
        assert isinstance(extract_json_object(text), dict)


_json_values = st.recursive(
    st.none() | st.booleans() | st.floats(allow_nan=True) | st.integers() | st.text(max_size=6),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=4), inner, max_size=4),
    max_leaves=10,
)
_replies = st.one_of(
    st.text(alphabet=_jsonish_alphabet, max_size=300),
    st.text(max_size=300),
    st.lists(
        st.one_of(
            _json_values.map(json.dumps),
            st.text(alphabet=_jsonish_alphabet, max_size=40),
            st.sampled_from(["```json\n", "```", "{", "[", '"', "\\", "NaN", "1e999", "9" * 50]),
        ),
        max_size=8,
    ).map("".join),
)


@pytest.mark.slow
@settings(max_examples=2000, deadline=None)
@given(_replies)
def test_fuzz_at_scale_json_extraction(text):
    try:
        value = extract_json_object(text)
    except SkillpointError:
        value = None
    assert value is None or isinstance(value, dict)
    for fenced in (True, False):
        for v in find_json_values(text, prefer_fenced=fenced):
            json.dumps(v, allow_nan=False)  # what it returns is plain JSON: no NaN, no infinity
    assert all(isinstance(o, dict) for o in find_json_objects(text))


@settings(max_examples=200, deadline=None)
@given(_json_values.filter(lambda v: isinstance(v, dict)), st.text(alphabet="abc {}()", max_size=30))
def test_an_object_in_prose_round_trips(value, prose):
    text = prose.replace("{", "(").replace("}", ")") + " " + json.dumps(value) + " " + prose
    found = find_json_objects(text)
    assert found[0] == json.loads(json.dumps(value), parse_constant=lambda _: None)
