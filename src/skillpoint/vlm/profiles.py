"""Model profiles: which request parameters a model family accepts.

OpenAI's reasoning models (the o-series and the gpt-5 family, except the ``-chat`` variants) reject
``temperature`` and ``max_tokens``: they take ``max_completion_tokens`` (which also pays for the hidden
reasoning tokens) and ``reasoning_effort``. Every other model, including those served by vLLM and
Ollama, is treated as a chat model: ``temperature`` 0 for repeatable answers and ``max_tokens``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Literal

ReasoningEffort = Literal["minimal", "low", "medium", "high"]
REASONING_EFFORTS: tuple[ReasoningEffort, ...] = ("minimal", "low", "medium", "high")

_REASONING_MODEL = re.compile(r"^(o\d|gpt-5)")


@dataclass(frozen=True)
class ModelProfile:
    """What a model family accepts.

    Attributes:
        kind: ``"chat"`` or ``"reasoning"``.
        temperature: the temperature to send, or None to leave it at the server default (reasoning
            models reject any other value).
        token_param: the name of the output-length parameter.
        max_output_tokens: default output budget (reasoning models spend part of it thinking).
        reasoning_effort: the effort to send, or None where the model takes none.
    """

    kind: Literal["chat", "reasoning"]
    temperature: float | None
    token_param: Literal["max_tokens", "max_completion_tokens"]
    max_output_tokens: int
    reasoning_effort: ReasoningEffort | None = None

    def __post_init__(self) -> None:
        if self.kind == "reasoning" and self.temperature is not None:
            raise ValueError("reasoning models take no temperature")
        if self.reasoning_effort is not None and self.reasoning_effort not in REASONING_EFFORTS:
            raise ValueError(
                f"reasoning_effort must be one of {REASONING_EFFORTS}, got {self.reasoning_effort!r}"
            )
        if self.max_output_tokens <= 0:
            raise ValueError(f"max_output_tokens must be positive, got {self.max_output_tokens}")


CHAT_PROFILE = ModelProfile(kind="chat", temperature=0.0, token_param="max_tokens", max_output_tokens=1024)
REASONING_PROFILE = ModelProfile(
    kind="reasoning",
    temperature=None,
    token_param="max_completion_tokens",
    max_output_tokens=16384,
    reasoning_effort="medium",
)


def is_reasoning_model(model: str) -> bool:
    """Whether a model id names an OpenAI reasoning model (``o3``, ``o4-mini``, ``gpt-5-mini``, ...).

    A provider prefix (``openai/gpt-5-mini``) is ignored; ``gpt-5-chat-latest`` is a chat model.
    """
    name = model.strip().lower().rsplit("/", 1)[-1]
    return bool(_REASONING_MODEL.match(name)) and "-chat" not in name


def profile_for(model: str) -> ModelProfile:
    """The request profile for a model id (``gpt-4.1`` -> chat, ``gpt-5-mini`` -> reasoning)."""
    return REASONING_PROFILE if is_reasoning_model(model) else CHAT_PROFILE
