import contextlib

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from skillpoint.errors import ModelOutputError
from skillpoint.vlm import extract_json_object, find_json_values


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


def test_non_finite_numbers_are_skipped():
    assert find_json_values('{"x": NaN} [Infinity] {"x": 1}') == [{"x": 1}]


def test_deep_nesting_does_not_escape():
    assert find_json_values("[" * 100_000) == []


@settings(max_examples=300, deadline=None)
@given(st.text(alphabet=st.sampled_from(list('{}[]":,0123456789.-eE aNtrufls\\n')), max_size=80) | st.text())
def test_fuzz_only_model_output_error_escapes(text):
    with contextlib.suppress(ModelOutputError):
        assert isinstance(extract_json_object(text), dict)
