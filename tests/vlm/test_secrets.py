import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from skillpoint.vlm.secrets import REDACTED, scrub

KEY = "sk-proj-Ab3dEfGhIjKlMnOpQrStUvWx_yz-0123"


@pytest.mark.parametrize(
    ("text", "secrets", "expected"),
    [
        (f"header Authorization: Bearer {KEY} sent", (), "header Authorization: Bearer [redacted] sent"),
        ("authorization: bearer abcdefgh.ijk/lmn=", (), "authorization: bearer [redacted]"),
        (f"key {KEY}.", (), "key [redacted]."),
        ("a local key my-local-key-42 leaked", ("my-local-key-42",), "a local key [redacted] leaked"),
        ("?api_key=abc123&model=x", (), "?api_key=[redacted]&model=x"),
        ('{"x-api-key": "zzzz"}', (), '{"x-api-key": "[redacted]"}'),
        ("API key: hunter22", (), "API key: [redacted]"),
        # what is not a secret stays
        ("the bearer of bad news; task-abcdefghijklmnopqrstu; sk-short", (), None),
        ("Incorrect API key provided: sk-proj-****abcd", (), None),
        ("model 'gpt-4.1' not found", ("", "abc"), None),  # empty and very short secrets are ignored
    ],
)
def test_scrub(text, secrets, expected):
    assert scrub(text, secrets) == (text if expected is None else expected)


def test_the_configured_key_goes_even_where_no_pattern_would_find_it():
    key = "local.key.without.any.shape"
    assert scrub(f"echo: {key}{key}", [key]) == f"echo: {REDACTED}{REDACTED}"
    assert key in scrub(f"echo: {key}")  # not key-shaped: only the configured value finds it


def test_scrub_is_idempotent():
    once = scrub(f"Bearer {KEY} api_key={KEY} {KEY}", [KEY])
    assert once == f"Bearer {REDACTED} api_key={REDACTED} {REDACTED}"
    assert scrub(once, [KEY]) == once


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=60), st.text(max_size=60), st.text(alphabet="abcXYZ0123456789_-", min_size=8))
def test_a_configured_secret_never_survives(before, after, secret):
    assert secret not in scrub(before + secret + after, [secret])
