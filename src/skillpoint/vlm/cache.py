"""Content-addressed on-disk cache of model responses.

The key is the SHA-256 of the logical request: model, sampling parameters, the schema, the prompt text
and the SHA-256 of every image's bytes (plus a sample index, so self-consistency votes are distinct
entries). Neither the API key nor the base URL is part of a request or of an entry. Entries are JSON
files under ``<root>/<key[:2]>/<key>.json``, written atomically, so concurrent writers never leave a
half-written entry.

Modes:
    ``off``: neither read nor written. ``read``: hits are served, misses go to the server and are not
    stored. ``write``: every request goes to the server and its answer is stored (refreshes entries).
    ``readwrite``: hits are served, misses are stored.

Only whole answers are served: `VLMClient` stores no empty, refused, filtered or cut-off reply, drops
the entry of a reply its caller rejected (`ResponseCache.drop`), and `ResponseCache.get` treats an
entry that is empty or was cut off (written by an older version) as a miss.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

CacheMode = Literal["off", "read", "write", "readwrite"]
CACHE_MODES: tuple[CacheMode, ...] = ("off", "read", "write", "readwrite")
CACHE_FORMAT = 1
UNFINISHED = frozenset({"length", "content_filter"})
"""Finish reasons of a reply that stopped before the answer was whole; never served."""


def cache_key(request: Mapping[str, Any]) -> str:
    """SHA-256 of a request's canonical JSON (sorted keys, no whitespace)."""
    blob = json.dumps(request, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    return hashlib.sha256(blob.encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class CachedResponse:
    """A stored answer.

    Attributes:
        text: the model's text.
        usage: token counts of the call that produced it.
        finish_reason: why generation stopped, as the server said.
    """

    text: str
    usage: Mapping[str, int] = field(default_factory=dict)
    finish_reason: str | None = None

    @property
    def usable(self) -> bool:
        """Whether it is a whole answer worth serving (not empty, not cut off or filtered)."""
        return bool(self.text.strip()) and self.finish_reason not in UNFINISHED


@dataclass(frozen=True)
class ResponseCache:
    """A response cache in a directory.

    Attributes:
        root: the cache directory (created on first write).
        mode: see the module docstring.
    """

    root: Path
    mode: CacheMode = "readwrite"

    def __post_init__(self) -> None:
        if self.mode not in CACHE_MODES:
            raise ValueError(f"cache mode must be one of {CACHE_MODES}, got {self.mode!r}")
        object.__setattr__(self, "root", Path(self.root))

    @property
    def reads(self) -> bool:
        """Whether hits are served."""
        return self.mode in ("read", "readwrite")

    @property
    def writes(self) -> bool:
        """Whether answers are stored."""
        return self.mode in ("write", "readwrite")

    def path(self, key: str) -> Path:
        """Where the entry for a key lives."""
        return self.root / key[:2] / f"{key}.json"

    def get(self, key: str) -> CachedResponse | None:
        """The stored answer for a key, or None.

        None also when reading is off, the entry is unreadable, or it is not `CachedResponse.usable`.
        """
        if not self.reads:
            return None
        try:
            entry = json.loads(self.path(key).read_text(encoding="utf-8"))
            response = entry["response"]
            hit = CachedResponse(
                text=str(response["text"]),
                usage={str(k): int(v) for k, v in response.get("usage", {}).items()},
                finish_reason=response.get("finish_reason"),
            )
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            return None
        return hit if hit.usable else None

    def drop(self, key: str) -> bool:
        """Delete the entry for a key (no-op when writing is off).

        Args:
            key: `cache_key` of the request whose answer was rejected.

        Returns:
            Whether an entry was deleted.
        """
        if not self.writes:
            return False
        try:
            self.path(key).unlink()
        except FileNotFoundError:
            return False
        return True

    def put(self, key: str, request: Mapping[str, Any], response: CachedResponse) -> None:
        """Store an answer (no-op when writing is off, or for a response that is not usable).

        Args:
            key: `cache_key` of the request.
            request: the logical request (stored for inspection; it holds no credentials).
            response: the answer.
        """
        if not self.writes or not response.usable:
            return
        path = self.path(key)
        path.parent.mkdir(parents=True, exist_ok=True)
        entry = {
            "format": CACHE_FORMAT,
            "key": key,
            "created_unix_s": round(time.time(), 3),
            "request": request,
            "response": {
                "text": response.text,
                "usage": dict(response.usage),
                "finish_reason": response.finish_reason,
            },
        }
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".json")
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                json.dump(entry, f, indent=1, sort_keys=True, ensure_ascii=False)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
