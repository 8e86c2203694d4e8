"""One OpenAI-compatible chat client for every model server (OpenAI, vLLM, Ollama), on the official SDK.

Retries are this module's own loop, not the SDK's (the SDK is built with ``max_retries=0``): the loop is
bounded by `VLMConfig.max_retries`, its backoff is configurable (tests run it at milliseconds), every
transient failure is noted in the `ModelCall`, and when it gives up the error says what to do.
Retried: timeouts, refused or dropped connections (also a reply cut off mid-body), 408, 409, 429
(waiting as long as the server's ``retry-after`` says, up to `VLMConfig.max_backoff_s`) and 5xx. Not
retried: 400/422 (but see the structured-output fallback), 401, 403, 404, a failed TLS handshake, and a
body that is not a chat completion (HTML, malformed or empty JSON).

Structured output: a request with a `JsonSchema` is sent with ``response_format`` (strict JSON schema).
A server that rejects it (400/422) is asked again once with the schema written into the prompt
instead, and the client remembers not to send ``response_format`` to that server again.

A reply that came back but cannot be an answer as it stands (the model refused, a content filter
stopped it, it was cut off at the output token limit, or it is empty) is returned with
`VLMReply.problem` saying so, and is never stored in the response cache. A caller that rejects a reply
for its own reasons (an invalid decision) calls `VLMClient.forget`, and the cache never serves it again.

The API key is read from the environment variable named in the config and handed to the SDK only; it is
never part of a `ModelCall`, a cache entry, a log line or an error message: every message this module
builds from a server's words goes through `skillpoint.vlm.secrets.scrub` (the key's value, ``Bearer``
tokens and ``sk-`` keys), because a proxy may quote the request's ``Authorization`` header back.
"""

from __future__ import annotations

import logging
import os
import re
import ssl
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
from skillpoint.vlm.secrets import scrub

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
        call: the record of the call (prompt text, response, latency, token usage, finish reason,
            refusal, cache hit, notes).
        finish_reason: why generation stopped (``stop``, ``length``, ...), when known.
        refusal: the model's refusal text, when it refused (OpenAI's ``message.refusal``).
        problem: why the reply cannot be an answer as it stands (refused, stopped by a content filter,
            cut off at the output token limit, empty), in words for the user; None for a whole answer.
            A reply with a problem is never cached.
        cache_key: the request's response-cache key ("" without a cache), for `VLMClient.forget`.
    """

    text: str
    call: ModelCall
    finish_reason: str | None = None
    refusal: str | None = None
    problem: str | None = None
    cache_key: str = ""


@dataclass
class _Outcome:
    text: str
    usage: dict[str, int] = field(default_factory=dict)
    finish_reason: str | None = None
    refusal: str | None = None
    prompt: str = ""
    notes: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class _Failure:
    """A failed attempt, classified (`VLMClient._classify`).

    Attributes:
        retryable: whether another attempt may succeed (a transient failure).
        message: a transient failure: what happened (the give-up message adds the attempts and the
            hint); any other: the whole error message.
        hint: what to do if a transient failure keeps happening.
        wait_s: how long the server asked to wait (``Retry-After``), s; 0 when it did not say.
    """

    retryable: bool
    message: str
    hint: str = ""
    wait_s: float = 0.0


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
        self._secrets: tuple[str, ...] = ()
        self._rejected: set[str] = set()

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
                else:
                    self._secrets = (key,)
                self._openai = openai
                self._sdk = openai.OpenAI(
                    api_key=key, base_url=self.config.base_url, timeout=self.config.timeout_s, max_retries=0
                )
            return self._sdk

    def scrub(self, text: str) -> str:
        """A message with this client's API key and anything key-shaped removed (see `scrub`)."""
        return scrub(text, self._secrets)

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

        A reply that came back is returned even when it cannot be an answer (refused, filtered, cut
        off, empty): `VLMReply.problem` says why, and it is not cached.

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
        key = cache_key(request) if self.cache is not None else ""
        if self.cache is not None and key not in self._rejected and (hit := self.cache.get(key)) is not None:
            call = ModelCall(
                backend=self.backend,
                model=self.config.model,
                prompt=render_text(turns, system),
                response=hit.text,
                latency_s=0.0,
                usage=hit.usage,
                cached=True,
                finish_reason=hit.finish_reason,
            )
            return VLMReply(hit.text, call, hit.finish_reason, cache_key=key)

        self._client()  # outside the timing: the first call imports the SDK
        start = time.monotonic()
        outcome = self._request(turns, schema, system, params)
        latency = time.monotonic() - start
        problem = self._problem(outcome)
        if problem is not None:
            outcome.notes.append(problem)
        elif self.cache is not None:
            request["prompt"] = outcome.prompt
            self.cache.put(key, request, CachedResponse(outcome.text, outcome.usage, outcome.finish_reason))
            with self._lock:
                self._rejected.discard(key)
        call = ModelCall(
            backend=self.backend,
            model=self.config.model,
            prompt=outcome.prompt,
            response=outcome.text,
            latency_s=latency,
            usage=outcome.usage,
            cached=False,
            error=self.scrub("; ".join(outcome.notes)) or None,
            finish_reason=outcome.finish_reason,
            refusal=outcome.refusal,
        )
        return VLMReply(outcome.text, call, outcome.finish_reason, outcome.refusal, problem, key)

    def forget(self, reply: VLMReply) -> None:
        """Never serve this reply from the cache again: the caller rejected it (an invalid answer).

        Its entry is deleted (when the cache is written to) and, for the rest of this client's life,
        the same request goes to the server even in ``read`` mode. No-op without a cache.

        Args:
            reply: a reply `complete` returned.
        """
        if self.cache is None or not reply.cache_key:
            return
        with self._lock:
            self._rejected.add(reply.cache_key)
        self.cache.drop(reply.cache_key)

    def _problem(self, outcome: _Outcome) -> str | None:
        """Why a reply that came back cannot be an answer as it stands, for the user; None if it can."""
        finish = outcome.finish_reason
        if outcome.refusal:
            return self.scrub(f"the model refused: {outcome.refusal!r}")
        if finish == "content_filter":
            return "the server's content filter stopped the answer (finish_reason=content_filter)"
        if finish == "length":
            used = outcome.usage.get("completion_tokens")
            thinking = outcome.usage.get("reasoning_tokens")
            spent = "" if used is None else f" after {used} completion tokens"
            if used is not None and thinking:
                spent += f", {thinking} of them reasoning"
            advice = f"raise VLMConfig.max_output_tokens (now {self.profile.max_output_tokens})"
            if self.profile.kind == "reasoning":
                advice += " or lower VLMConfig.reasoning_effort"
            return f"the answer was cut off at the output token limit (finish_reason=length{spent}); {advice}"
        if not outcome.text.strip():
            return f"the reply is empty (finish_reason={finish})"
        return None

    def _request(
        self, turns: Sequence[Turn], schema: JsonSchema | None, system: str | None, params: Mapping[str, Any]
    ) -> _Outcome:
        """Send one logical request: send, classify a failure, back off; the structured-output fallback."""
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
            except (openai.APIError, ValueError) as exc:  # a body that is not JSON comes as ValueError
                if use_schema and self._rejects_schema(exc):
                    self._structured = False
                    note = f"server rejected response_format ({exc.status_code}); asked for JSON in the text"
                    log.warning("%s: %s", cfg.server, note)
                    notes.append(note)
                    continue
                failure = self._classify(exc)
            else:
                return self._read_response(response, render_text(sent, system), notes)
            if not failure.retryable:
                raise BackendUnavailableError(self.scrub(failure.message)) from None
            if attempt >= cfg.max_retries:
                gave_up = f"{cfg.server} ({cfg.model}): {failure.message} after {attempt + 1} attempt(s)"
                raise BackendUnavailableError(self.scrub(f"{gave_up}; {failure.hint}")) from None
            delay = min(cfg.max_backoff_s, max(cfg.backoff_s * 2**attempt, failure.wait_s))
            note = self.scrub(f"attempt {attempt + 1}: {failure.message}; retried after {delay:.2f} s")
            notes.append(note)
            log.warning("%s: %s", cfg.server, note)
            time.sleep(delay)
            attempt += 1

    def _rejects_schema(self, exc: Exception) -> bool:
        """Whether a server refused ``response_format`` (400/422) and JSON-in-text may be asked instead."""
        return (
            isinstance(exc, self._openai.APIStatusError)
            and exc.status_code in (400, 422)
            and self.config.structured_output == "auto"
        )

    def _classify(self, exc: Exception) -> _Failure:
        """What a failed attempt means: whether to retry, the message, and the server's wait.

        Retried: 408, 409, 429 and 5xx, timeouts, refused or dropped connections. Not retried: any
        other status (`_refused`), a failed TLS handshake, and a body that is not a chat completion.
        """
        openai = self._openai
        cfg = self.config
        if isinstance(exc, openai.APIStatusError):
            if exc.status_code in _RETRY_STATUS or exc.status_code >= 500:
                return _status_failure(exc)
            return _Failure(False, self._refused(exc))
        if isinstance(exc, openai.APITimeoutError):
            return _Failure(
                True,
                f"no answer within {cfg.timeout_s:g} s",
                "raise --timeout (VLMConfig.timeout_s) or use a smaller model",
            )
        if isinstance(exc, openai.APIConnectionError):
            if _tls_failure(exc):
                return _Failure(
                    False,
                    f"{cfg.server}: the TLS handshake failed ({_cause_text(exc)}); a local server "
                    "(vLLM, Ollama) usually speaks plain http://: check the scheme of --base-url, "
                    "or the server's certificate",
                )
            return _connection_failure(exc)
        if isinstance(exc, openai.APIError):
            return _Failure(False, f"{cfg.server} sent an unusable response: {_message(exc)}")
        return _Failure(False, _not_json_message(cfg.server, exc))

    def _refused(self, exc: Any) -> str:
        """The message for a status that is not retried (the request itself is wrong)."""
        cfg = self.config
        status = exc.status_code
        said = _message(exc)
        if status == 401:
            return f"{cfg.server} refused the credentials (401: {said}); set {cfg.api_key_env} to a valid key"
        if status == 403:
            return (
                f"{cfg.server} denied access to {cfg.model!r} (403: {said}); check that the key in "
                f"{cfg.api_key_env} may use this model"
            )
        if status == 404:
            return (
                f"{cfg.server} has no model {cfg.model!r} or no chat-completions endpoint (404: {said}); "
                "check --model, and that --base-url ends in /v1"
            )
        if status in (400, 422):
            return f"{cfg.server} rejected the request for {cfg.model!r} ({status}): {said}"
        return f"{cfg.server} answered {status} for {cfg.model!r}: {said}"

    def _read_response(self, response: Any, prompt: str, notes: list[str]) -> _Outcome:
        """Text, finish reason, refusal and token usage of a ChatCompletion (tolerating omitted fields).

        Raises:
            BackendUnavailableError: the body is not a chat completion (HTML from a proxy, no choices).
        """
        server = self.config.server
        if isinstance(response, str | bytes):  # the SDK hands a non-JSON content type over as text
            snippet = _summary(response if isinstance(response, str) else response.decode("utf-8", "replace"))
            raise BackendUnavailableError(
                self.scrub(
                    f"{server} sent a page that is not a chat completion (it reads: {snippet!r}); is "
                    "--base-url the OpenAI-compatible /v1 root of the model server, not a proxy's page?"
                )
            )
        try:
            choice = response.choices[0]
            message = choice.message
            text = message.content or ""
            finish = choice.finish_reason
        except (AttributeError, IndexError, TypeError):
            raise BackendUnavailableError(f"{server} sent a response without choices") from None
        refusal = getattr(message, "refusal", None)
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
            finish_reason=finish if isinstance(finish, str) else None,
            refusal=refusal if isinstance(refusal, str) and refusal else None,
            prompt=prompt,
            notes=notes,
        )


def _with_instructions(turns: Sequence[Turn], schema: JsonSchema) -> list[Turn]:
    """The conversation with the schema written into the last user turn (JSON-in-text fallback)."""
    last = turns[-1]
    return [*turns[:-1], Turn(last.role, (*last.parts, schema.instructions()))]


_TAGS = re.compile(r"<[^>]{0,500}>")
_TITLE = re.compile(r"<title[^>]{0,200}>(.{0,300}?)</title>", re.IGNORECASE | re.DOTALL)


def _summary(text: str, limit: int = 160) -> str:
    """A short plain-text summary of a body: an HTML page's title (or its text without tags)."""
    title = _TITLE.search(text)
    plain = title.group(1) if title else _TAGS.sub(" ", text)
    return " ".join(plain.split())[:limit]


def _message(exc: Exception) -> str:
    """The server's error message, short (an HTML body is summarised)."""
    body = getattr(exc, "body", None)
    if isinstance(body, dict):
        inner = body.get("error", body)
        if isinstance(inner, dict) and inner.get("message"):
            return str(inner["message"])[:300]
        if isinstance(inner, str):
            return inner[:300]
    if isinstance(body, str) and body.strip():
        return _summary(body, 300)
    return str(exc)[:300]


def _status_failure(exc: Any) -> _Failure:
    """A retried status (408, 409, 429, 5xx): what it was and what to do if it persists."""
    status = exc.status_code
    said = _message(exc)
    retry_after = _retry_after_s(exc)
    if status == 429:
        wait = f", retry-after {retry_after:g} s" if retry_after else ""
        return _Failure(
            True,
            f"HTTP 429 (rate limited{wait}: {said})",
            "you are rate limited: wait, lower --votes, or use the cache (--cache)",
            retry_after,
        )
    reason = f"HTTP {status} ({said})" if said and said != f"Error code: {status}" else f"HTTP {status}"
    if status in (502, 504):
        hint = (
            "a gateway or proxy in front of the model server got no answer from it: check that the model "
            "server behind it is running"
        )
    elif status == 503:
        hint = "the server is overloaded or still loading the model: wait and try again"
    else:
        hint = "the server keeps failing: check its logs, or try again later"
    return _Failure(True, reason, hint, retry_after)


def _causes(exc: BaseException) -> list[BaseException]:
    """The exception's chain of causes (``__cause__`` / ``__context__``), innermost last."""
    chain: list[BaseException] = []
    current = exc.__cause__ or exc.__context__
    while current is not None and current not in chain and len(chain) < 10:
        chain.append(current)
        current = current.__cause__ or current.__context__
    return chain


def _cause_text(exc: BaseException) -> str:
    """The innermost non-empty cause message (what httpx or ssl said), short."""
    for cause in reversed(_causes(exc)):
        if str(cause):
            return f"{type(cause).__name__}: {str(cause)[:200]}"
    return type(exc).__name__


def _tls_failure(exc: BaseException) -> bool:
    """Whether a connection failed in the TLS handshake (not worth retrying: it fails the same way)."""
    return any(isinstance(c, ssl.SSLError) or "SSL" in str(c) for c in _causes(exc))


_INCOMPLETE = re.compile(r"received (\d+) bytes, expected (\d+)")


def _connection_failure(exc: BaseException) -> _Failure:
    """A connection that failed or dropped: refused or unreachable, closed unanswered, or cut mid-body."""
    text = " ".join(str(c) for c in _causes(exc))
    if "complete message body" in text or "incomplete" in text.lower():
        got = _INCOMPLETE.search(text)
        size = f" after {got.group(1)} of {got.group(2)} bytes" if got else ""
        return _Failure(
            True,
            f"the reply was cut off mid-body (the connection closed{size})",
            "the server or a proxy in front of it dropped the connection mid-reply: check their logs "
            "and their response size and time limits",
        )
    if "without sending a response" in text or "disconnected" in text.lower():
        return _Failure(
            True,
            "the server closed the connection without answering",
            "it may have crashed on the request (check its logs), or --base-url is not its HTTP address",
        )
    return _Failure(
        True,
        f"connection failed ({_cause_text(exc)})",
        "is the server running and is --base-url right (it should end in /v1)?",
    )


def _not_json_message(server: str, exc: ValueError) -> str:
    """The message for a 2xx body that is not JSON (malformed, or empty)."""
    doc = getattr(exc, "doc", None)
    if isinstance(doc, str) and not doc.strip():
        what = "an empty body"
    elif isinstance(doc, str):
        what = f"a body that is not JSON (it starts: {_summary(doc, 80)!r}; {exc})"
    else:
        what = f"a response that is not JSON ({exc})"
    return f"{server} sent {what}; is --base-url an OpenAI-compatible /v1 root?"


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
