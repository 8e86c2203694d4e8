"""What a chat request is made of: text, images (PNG bytes) and an optional JSON schema.

Images travel as base64 ``data:`` URLs in Chat Completions ``image_url`` parts. They are encoded once,
here, so the bytes the server receives are the bytes the response cache hashes.
"""

from __future__ import annotations

import base64
import hashlib
import io
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

Role = Literal["user", "assistant"]


@dataclass(frozen=True)
class EncodedImage:
    """An image ready to send.

    Attributes:
        name: what the prompt calls it (``"current"``); traces show ``<image:current>`` in its place.
        data: the encoded file bytes.
        mime: their media type.
    """

    name: str
    data: bytes = field(repr=False)
    mime: str = "image/png"

    @property
    def sha256(self) -> str:
        """Hex digest of the bytes (the cache key uses it)."""
        return hashlib.sha256(self.data).hexdigest()

    def data_url(self) -> str:
        """The image as a ``data:`` URL."""
        return f"data:{self.mime};base64,{base64.b64encode(self.data).decode('ascii')}"


def encode_png(name: str, image: np.ndarray) -> EncodedImage:
    """Encode an (H, W, 3) uint8 RGB array as PNG (fixed settings, so equal pixels give equal bytes)."""
    from PIL import Image

    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"image {name!r} must be uint8 (H, W, 3), got {image.dtype} {image.shape}")
    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="PNG", compress_level=6, optimize=False)
    return EncodedImage(name=name, data=buf.getvalue(), mime="image/png")


Part = str | EncodedImage


@dataclass(frozen=True)
class Turn:
    """One chat message: text and images in the order the model should see them."""

    role: Role
    parts: tuple[Part, ...]

    @classmethod
    def user(cls, *parts: Part) -> Turn:
        """A user message."""
        return cls("user", tuple(parts))

    @classmethod
    def assistant(cls, text: str) -> Turn:
        """An assistant message (a model's earlier answer, when re-asking)."""
        return cls("assistant", (text,))


@dataclass(frozen=True)
class JsonSchema:
    """A JSON schema for structured output.

    Attributes:
        name: the schema's name (letters, digits, ``_`` and ``-``).
        schema: the schema itself; strict mode needs every property in ``required`` and
            ``additionalProperties: false``.
    """

    name: str
    schema: Mapping[str, Any]

    def response_format(self) -> dict[str, Any]:
        """The Chat Completions ``response_format`` value."""
        return {
            "type": "json_schema",
            "json_schema": {"name": self.name, "strict": True, "schema": self.schema},
        }

    def instructions(self) -> str:
        """The JSON-in-text instruction used when a server rejects ``response_format``."""
        return (
            "Reply with only one JSON object that matches this JSON schema, with no other text:\n"
            + json.dumps(self.schema, sort_keys=True)
        )


def to_openai_messages(turns: Sequence[Turn], system: str | None, detail: str) -> list[dict[str, Any]]:
    """Chat Completions ``messages`` for a conversation (images as data URLs)."""
    messages: list[dict[str, Any]] = []
    if system:
        messages.append({"role": "system", "content": system})
    for turn in turns:
        if turn.role == "assistant" or all(isinstance(p, str) for p in turn.parts):
            messages.append({"role": turn.role, "content": "\n".join(str(p) for p in turn.parts)})
            continue
        content: list[dict[str, Any]] = []
        for part in turn.parts:
            if isinstance(part, str):
                content.append({"type": "text", "text": part})
            else:
                content.append({"type": "image_url", "image_url": {"url": part.data_url(), "detail": detail}})
        messages.append({"role": turn.role, "content": content})
    return messages


def render_text(turns: Sequence[Turn], system: str | None = None) -> str:
    """The conversation as plain text, images shown as ``<image:NAME>`` (for traces and ModelCall)."""
    blocks: list[str] = []
    if system:
        blocks.append(f"[system]\n{system}")
    for turn in turns:
        lines = [p if isinstance(p, str) else f"<image:{p.name}>" for p in turn.parts]
        blocks.append(f"[{turn.role}]\n" + "\n".join(lines))
    return "\n\n".join(blocks)


def fingerprint(turns: Sequence[Turn]) -> list[list[str]]:
    """The conversation with each image replaced by its hash (what the cache key covers)."""
    return [
        [turn.role, *[p if isinstance(p, str) else f"<image:{p.name}:{p.sha256}>" for p in turn.parts]]
        for turn in turns
    ]
