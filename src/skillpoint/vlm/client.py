"""One OpenAI-compatible chat client for every model server (OpenAI, vLLM, Ollama), on the official SDK.

Retries are this module's own loop, not the SDK's (the SDK is built with ``max_retries=0``): the loop is
bounded by `VLMConfig.max_retries`, its backoff is configurable (tests run it at milliseconds), every
transient failure is noted in the `ModelCall`, and when it gives up the error says what to do.
Retried: timeouts, connection errors, 408, 409, 429 and 5xx. Not retried: 400/422 (but see the
structured-output fallback), 401/403, 404.

Structured output: a request with a `JsonSchema` is sent with ``response_format`` (strict JSON schema).
A server that rejects it (400/422) is asked again once with the schema written into the prompt
instead, and the client remembers not to send ``response_format`` to that server again.

The API key is read from the environment variable named in the config and handed to the SDK only; it is
never part of a `ModelCall`, a cache entry, a log line or an error message.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

from skillpoint.errors import BackendUnavailableError, ConfigError, import_optional
from skillpoint.types import ModelCall
from skillpoint.vlm.cache import CACHE_MODES, CachedResponse, CacheMode, ResponseCache, cache_key
from skillpoint.vlm.messages import JsonSchema, Turn, fingerprint, render_text, to_openai_messages
from skillpoint.vlm.profiles import REASONING_EFFORTS, ModelProfile, ReasoningEffort, profile_for

log = logging.getLogger(__name__)

StructuredOutput = Literal["auto", "json_schema", "text"]
ImageDetail = Literal["auto", "low", "high"]
_RETRY_STATUS = frozenset({408, 409, 429})
OPENAI_DEFAULT_URL = "https://api.openai.com/v1"


@dataclass(frozen=True)
class VLMConfig:
    """How to reach a model and how to ask it.

    Attributes:
        model: the model id as the server knows it (``gpt-5-mini``, ``Qwen/Qwen2.5-VL-7B-Instruct``).
        base_url: the server's OpenAI-compatible root, ending in ``/v1`` (vLLM:
            ``http://localhost:8000/v1``, Ollama: ``http://localhost:11434/v1``); None uses
            ``$OPENAI_BASE_URL`` or OpenAI itself.
        api_key_env: the environment variable that holds the API key. Local servers need none.
        timeout_s: per-attempt limit for one request, seconds.
        max_retries: retries after the first attempt on transient failures.
        backoff_s: wait before the first retry; it doubles each retry up to ``max_backoff_s``. A
            server's ``Retry-After`` is honoured up to that cap.
        max_backoff_s: the longest wait between attempts.
        temperature: sampling temperature; None takes the model profile's (0 for chat models; reasoning
            models accept none).
        max_output_tokens: output budget; None takes the profile's.
        reasoning_effort: for reasoning models only; None takes the profile's (``medium``).
        image_detail: the ``detail`` of every image part.
        structured_output: ``auto`` sends ``response_format`` and falls back to JSON-in-text when the
            server rejects it; ``json_schema`` never falls back; ``text`` never sends it.
        cache_dir: response cache directory; None: no cache.
        cache_mode: see `skillpoint.vlm.cache`.
    """

    model: str = "gpt-5-mini"
    base_url: str | None = None
    api_key_env: str = "OPENAI_API_KEY"
    timeout_s: float = 120.0
    max_retries: int = 2
    backoff_s: float = 1.0
    max_backoff_s: float = 30.0
    temperature: float | None = None
    max_output_tokens: int | None = None
    reasoning_effort: ReasoningEffort | None = None
    image_detail: ImageDetail = "high"
    structured_output: StructuredOutput = "auto"
    cache_dir: Path | None = None
    cache_mode: CacheMode = "readwrite"

    def __post_init__(self) -> None:
        if not self.model.strip():
            raise ConfigError("model must name a model, e.g. gpt-5-mini")
        if self.timeout_s <= 0:
            raise ConfigError(f"timeout_s must be positive, got {self.timeout_s}")
        if self.max_retries < 0:
            raise ConfigError(f"max_retries must be >= 0, got {self.max_retries}")
        if self.backoff_s < 0 or self.max_backoff_s < 0:
            raise ConfigError("backoff_s and max_backoff_s must be >= 0")
        if self.image_detail not in ("auto", "low", "high"):
            raise ConfigError(f"image_detail must be auto|low|high, got {self.image_detail!r}")
        if self.structured_output not in ("auto", "json_schema", "text"):
            raise ConfigError(
                f"structured_output must be auto|json_schema|text, got {self.structured_output!r}"
            )
        if self.cache_mode not in CACHE_MODES:
            raise ConfigError(f"cache_mode must be one of {CACHE_MODES}, got {self.cache_mode!r}")
        if self.max_output_tokens is not None and self.max_output_tokens <= 0:
            raise ConfigError(f"max_output_tokens must be positive, got {self.max_output_tokens}")
        if self.reasoning_effort is not None and self.reasoning_effort not in REASONING_EFFORTS:
            raise ConfigError(
                f"reasoning_effort must be one of {REASONING_EFFORTS}, got {self.reasoning_effort!r}"
            )
        kind = profile_for(self.model).kind
        if kind == "reasoning" and self.temperature is not None:
            raise ConfigError(f"{self.model} is a reasoning model and accepts no temperature; leave it unset")
        if kind == "chat" and self.reasoning_effort is not None:
            raise ConfigError(
                f"{self.model} is not a reasoning model; reasoning_effort applies to gpt-5/o-series"
            )
        if self.cache_dir is not None:
            object.__setattr__(self, "cache_dir", Path(self.cache_dir))

    @property
    def profile(self) -> ModelProfile:
        """The model's profile with this config's overrides applied."""
        base = profile_for(self.model)
        return replace(
            base,
            temperature=self.temperature if self.temperature is not None else base.temperature,
            max_output_tokens=self.max_output_tokens or base.max_output_tokens,
            reasoning_effort=self.reasoning_effort or base.reasoning_effort,
        )

    @property
    def server(self) -> str:
        """The server's URL, for messages."""
        return self.base_url or os.environ.get("OPENAI_BASE_URL") or OPENAI_DEFAULT_URL


@dataclass(frozen=True)
class VLMReply:
    """A model's answer.

    Attributes:
        text: the reply text ("" when the model said nothing).
        call: the record of the call (prompt text, response, latency, token usage, cache hit, notes).
        finish_reason: why generation stopped (``stop``, ``length``, ...), when known.
    """

    text: str
    call: ModelCall
    finish_reason: str | None = None


@dataclass
class _Outcome:
    text: str
    usage: dict[str, int] = field(default_factory=dict)
    finish_reason: str | None = None
    prompt: str = ""
    notes: list[str] = field(default_factory=list)


class VLMClient:
    """Chat Completions with images, structured output, retries and a response cache.

    Thread-safe: the Stage-1 pointers call one client from several threads.

    Args:
        config: the server, model and request settings.
        backend: the name recorded in every `ModelCall` (``"openai"``).
    """

    def __init__(self, config: VLMConfig, backend: str = "openai") -> None:
        self.config = config
        self.backend = backend
        self.profile = config.profile
        self.cache = (
            ResponseCache(config.cache_dir, config.cache_mode)
            if config.cache_dir is not None and config.cache_mode != "off"
            else None
        )
        self._structured = config.structured_output != "text"
        self._lock = threading.Lock()
        self._sdk: Any = None
        self._openai: Any = None

    def _client(self) -> Any:
        """The SDK client, made on the first request (a cache hit needs neither the SDK nor a key)."""
        with self._lock:
            if self._sdk is None:
                openai = import_optional("openai", "vlm")
                key = os.environ.get(self.config.api_key_env)
                if not key:
                    if self.config.server == OPENAI_DEFAULT_URL:
                        raise ConfigError(
                            f"no API key for {OPENAI_DEFAULT_URL}: "
                            f"export {self.config.api_key_env}=<your key>, "
                            "or pass --base-url for a local server (vLLM, Ollama)"
                        )
                    key = "unused"  # vLLM and Ollama accept any key
                self._openai = openai
                self._sdk = openai.OpenAI(
                    api_key=key, base_url=self.config.base_url, timeout=self.config.timeout_s, max_retries=0
                )
            return self._sdk

    def sampling_params(self, temperature: float | None = None) -> dict[str, Any]:
        """The sampling parameters sent with every request.

        Args:
            temperature: overrides the profile's (chat models only; self-consistency votes use it).
        """
        p = self.profile
        params: dict[str, Any] = {p.token_param: p.max_output_tokens}
        if p.kind == "reasoning":
            if temperature is not None:
                raise ConfigError(f"{self.config.model} is a reasoning model and accepts no temperature")
            if p.reasoning_effort is not None:
                params["reasoning_effort"] = p.reasoning_effort
        else:
            t = p.temperature if temperature is None else temperature
            if t is not None:
                params["temperature"] = t
        return params

    def complete(
        self,
        turns: Sequence[Turn],
        *,
        schema: JsonSchema | None = None,
        system: str | None = None,
        temperature: float | None = None,
        sample: int = 0,
    ) -> VLMReply:
        """Ask the model; served from the cache when the same request was answered before.

        Args:
            turns: the conversation, oldest first; the last is the user's question.
            schema: ask for JSON matching this schema (structured output, or JSON-in-text fallback).
            system: an optional system message.
            temperature: overrides the profile's temperature (chat models only).
            sample: distinguishes repeated samples of one request in the cache (votes).

        Raises:
            BackendUnavailableError: the server could not be reached, kept failing after the bounded
                retries, or refused the request; the message says what to check.
            ConfigError: no API key for OpenAI, or a parameter the model does not accept.
        """
        if not turns or turns[-1].role != "user":
            raise ValueError("a conversation must end with a user turn")
        params = self.sampling_params(temperature)
        request = {
            "model": self.config.model,
            "params": params,
            "schema": None if schema is None else {"name": schema.name, "schema": schema.schema},
            "system": system,
            "turns": fingerprint(turns),
            "sample": sample,
        }
        key = cache_key(request)
        if self.cache is not None and (hit := self.cache.get(key)) is not None:
            call = ModelCall(
                backend=self.backend,
                model=self.config.model,
                prompt=render_text(turns, system),
                response=hit.text,
                latency_s=0.0,
                usage=hit.usage,
                cached=True,
            )
            return VLMReply(hit.text, call, hit.finish_reason)

        self._client()  # outside the timing: the first call imports the SDK
        start = time.monotonic()
        outcome = self._request(turns, schema, system, params)
        latency = time.monotonic() - start
        if not outcome.text:
            outcome.notes.append(f"empty reply (finish_reason={outcome.finish_reason})")
        if self.cache is not None:
            request["prompt"] = outcome.prompt
            self.cache.put(key, request, CachedResponse(outcome.text, outcome.usage, outcome.finish_reason))
        call = ModelCall(
            backend=self.backend,
            model=self.config.model,
            prompt=outcome.prompt,
            response=outcome.text,
            latency_s=latency,
            usage=outcome.usage,
            cached=False,
            error="; ".join(outcome.notes) or None,
        )
        return VLMReply(outcome.text, call, outcome.finish_reason)

    def _request(
        self, turns: Sequence[Turn], schema: JsonSchema | None, system: str | None, params: Mapping[str, Any]
    ) -> _Outcome:
        """Send one logical request: bounded retries, structured-output fallback, error translation."""
        sdk = self._client()
        openai = self._openai
        cfg = self.config
        notes: list[str] = []
        attempt = 0
        while True:
            use_schema = schema is not None and self._structured
            sent = list(turns) if schema is None or use_schema else _with_instructions(turns, schema)
            kwargs: dict[str, Any] = {
                "model": cfg.model,
                "messages": to_openai_messages(sent, system, cfg.image_detail),
                **params,
            }
            if use_schema:
                kwargs["response_format"] = schema.response_format()
            try:
                response = sdk.chat.completions.create(**kwargs)
            except (openai.BadRequestError, openai.UnprocessableEntityError) as exc:
                if use_schema and cfg.structured_output == "auto":
                    self._structured = False
                    note = f"server rejected response_format ({exc.status_code}); asked for JSON in the text"
                    log.warning("%s: %s", cfg.server, note)
                    notes.append(note)
                    continue
                raise BackendUnavailableError(
                    f"{cfg.server} rejected the request for {cfg.model!r} "
                    f"({exc.status_code}): {_message(exc)}"
                ) from None
            except (openai.AuthenticationError, openai.PermissionDeniedError) as exc:
                raise BackendUnavailableError(
                    f"{cfg.server} refused the credentials ({exc.status_code}): "
                    f"set {cfg.api_key_env} to a valid key"
                ) from None
            except openai.NotFoundError:
                raise BackendUnavailableError(
                    f"{cfg.server} has no model {cfg.model!r} or no chat-completions endpoint (404): "
                    "check --model, and that --base-url ends in /v1"
                ) from None
            except (openai.APITimeoutError, openai.APIConnectionError, openai.APIStatusError) as exc:
                status = getattr(exc, "status_code", None)
                if isinstance(exc, openai.APIStatusError) and not (status in _RETRY_STATUS or status >= 500):
                    raise BackendUnavailableError(
                        f"{cfg.server} answered {status} for {cfg.model!r}: {_message(exc)}"
                    ) from None
                reason = _describe(exc, cfg.timeout_s)
                if attempt >= cfg.max_retries:
                    raise BackendUnavailableError(_give_up_message(cfg, reason, attempt + 1)) from None
                delay = min(cfg.max_backoff_s, max(cfg.backoff_s * 2**attempt, _retry_after_s(exc)))
                notes.append(f"attempt {attempt + 1}: {reason}; retried after {delay:.2f} s")
                log.warning("%s: %s; retrying in %.2f s", cfg.server, reason, delay)
                time.sleep(delay)
                attempt += 1
                continue
            except openai.APIError as exc:
                raise BackendUnavailableError(
                    f"{cfg.server} sent an unusable response: {_message(exc)}"
                ) from None
            except ValueError as exc:  # the SDK lets a body that is not JSON through as JSONDecodeError
                raise BackendUnavailableError(
                    f"{cfg.server} sent a response that is not JSON ({exc}); "
                    "is --base-url an OpenAI-compatible /v1 root?"
                ) from None
            return _read_response(response, render_text(sent, system), notes, cfg.server)


def _with_instructions(turns: Sequence[Turn], schema: JsonSchema) -> list[Turn]:
    """The conversation with the schema written into the last user turn (JSON-in-text fallback)."""
    last = turns[-1]
    return [*turns[:-1], Turn(last.role, (*last.parts, schema.instructions()))]


def _read_response(response: Any, prompt: str, notes: list[str], server: str) -> _Outcome:
    """Text, finish reason and token usage of a ChatCompletion (tolerating servers that omit fields)."""
    try:
        choice = response.choices[0]
        message = choice.message
        text = message.content or ""
        finish = choice.finish_reason
    except (AttributeError, IndexError, TypeError):
        raise BackendUnavailableError(f"{server} sent a response without choices") from None
    refusal = getattr(message, "refusal", None)
    if refusal:
        notes.append(f"refusal: {refusal}")
    usage: dict[str, int] = {}
    u = getattr(response, "usage", None)
    for name in ("prompt_tokens", "completion_tokens", "total_tokens"):
        value = getattr(u, name, None)
        if isinstance(value, int):
            usage[name] = value
    reasoning = getattr(getattr(u, "completion_tokens_details", None), "reasoning_tokens", None)
    if isinstance(reasoning, int):
        usage["reasoning_tokens"] = reasoning
    return _Outcome(
        text=text if isinstance(text, str) else str(text),
        usage=usage,
        finish_reason=finish,
        prompt=prompt,
        notes=notes,
    )


def _message(exc: Exception) -> str:
    """The server's error message, short."""
    body = getattr(exc, "body", None)
    if isinstance(body, dict):
        inner = body.get("error", body)
        if isinstance(inner, dict) and inner.get("message"):
            return str(inner["message"])[:300]
        if isinstance(inner, str):
            return inner[:300]
    return str(exc)[:300]


def _describe(exc: Exception, timeout_s: float) -> str:
    """One phrase for a transient failure."""
    status = getattr(exc, "status_code", None)
    if status is not None:
        return f"HTTP {status}" + (" (rate limited)" if status == 429 else "")
    if "Timeout" in type(exc).__name__:
        return f"no answer within {timeout_s:g} s"
    return f"connection failed ({type(exc).__name__})"


def _give_up_message(cfg: VLMConfig, reason: str, attempts: int) -> str:
    """What to do when the retries are spent."""
    advice = {
        "no answer": "raise --timeout or use a smaller model",
        "connection": "is the server running and is --base-url right (it should end in /v1)?",
        "HTTP 429": "you are rate limited: wait, lower --votes, or use the cache",
    }
    hint = next(
        (v for k, v in advice.items() if reason.startswith(k)), "the server keeps failing; try again later"
    )
    return f"{cfg.server} ({cfg.model}): {reason} after {attempts} attempt(s); {hint}"


def _retry_after_s(exc: Exception) -> float:
    """A server's ``Retry-After`` (or ``retry-after-ms``) in seconds, 0 when absent."""
    headers = getattr(getattr(exc, "response", None), "headers", None)
    if headers is None:
        return 0.0
    try:
        if (ms := headers.get("retry-after-ms")) is not None:
            return max(0.0, float(ms) / 1000.0)
        if (s := headers.get("retry-after")) is not None:
            return max(0.0, float(s))
    except (TypeError, ValueError):
        return 0.0
    return 0.0
