"""Scrubbing credentials out of text before it is shown, logged or written. A pure function.

A misconfigured proxy or server can quote the request back in an error (``Authorization: Bearer
sk-...``); whatever a message builder puts together from a server's words goes through `scrub` first.
It removes:

- every configured secret value given (the API key read from the environment), wherever it appears;
- ``Bearer <token>`` (a token of 8 or more characters, any letter case) -> ``Bearer [redacted]``;
- OpenAI-shaped keys (``sk-`` followed by 16 or more key characters, e.g. ``sk-proj-...``);
- the value after an ``api-key`` / ``api_key`` / ``api key`` / ``x-api-key`` name and ``:`` or ``=``.
"""

from __future__ import annotations

import re
from collections.abc import Iterable

REDACTED = "[redacted]"
"""What a removed secret is replaced with."""

MIN_SECRET_CHARS = 4
"""Configured secrets shorter than this are not searched for: no real key is that short, and
replacing every ``"x"`` of a message would make it unreadable."""

_BEARER = re.compile(r"(?i)\b(bearer)\s+[A-Za-z0-9._~+/=\-]{8,}")
_OPENAI_KEY = re.compile(r"(?<![A-Za-z0-9_-])sk-[A-Za-z0-9_-]{16,}")
_KEY_PARAM = re.compile(r"(?i)\b((?:x-)?api[-_ ]?key\b[\"']?\s*[:=]\s*[\"']?)[^\s\"'&,;()\[\]{}]+")


def scrub(text: str, secrets: Iterable[str] = ()) -> str:
    """The text with credentials replaced by ``[redacted]``.

    Args:
        text: a message that may quote a server's or a proxy's words.
        secrets: exact values to remove (e.g. the configured API key); empty and very short values
            (under `MIN_SECRET_CHARS`) are ignored.

    Returns:
        The scrubbed text (the same text when it held nothing to remove).
    """
    for secret in sorted({s for s in secrets if s and len(s) >= MIN_SECRET_CHARS}, key=len, reverse=True):
        text = text.replace(secret, REDACTED)
    text = _BEARER.sub(lambda m: f"{m.group(1)} {REDACTED}", text)
    text = _OPENAI_KEY.sub(REDACTED, text)
    return _KEY_PARAM.sub(lambda m: f"{m.group(1)}{REDACTED}", text)


_SECRET_NAME = re.compile(r"(?i)(KEY|TOKEN|SECRET|PASSWORD)")


def env_secrets() -> tuple[str, ...]:
    """The values of environment variables whose names say they hold a credential.

    Names containing ``KEY``, ``TOKEN``, ``SECRET`` or ``PASSWORD``: what `scrub_env` removes besides
    the key shapes.
    """
    import os

    return tuple(v for k, v in os.environ.items() if _SECRET_NAME.search(k) and len(v) >= MIN_SECRET_CHARS)


def scrub_env(text: str) -> str:
    """`scrub` with every credential-named environment variable's value.

    For text about to be written to a trace, a results file or the terminal, wherever it was built.
    """
    return scrub(text, env_secrets())
