# ruff: noqa: E501  (the fault table below is Markdown for the README: one row per line)
"""The fault matrix: a misbehaving OpenAI-compatible server, met by the client, the reasoner and the pointer.

Every row drives `OpenAIReasoner.decide` (and the `openai` pointer where it applies) over real HTTP
against `mocks.chat_server.ScriptedChatServer` and checks the exception type, its exact message
(scrubbed of the key), the model calls recorded, the requests that reached the server, and that it
ends in bounded time (a hang guard computed from the retry settings, not a speed threshold).

| fault | behaviour |
|---|---|
| `content: null` with `refusal` | not re-asked; `DecisionError` "... the model refused: '<text>'"; `ModelCall.refusal` holds the text; not cached; the pointer records the names as missing |
| every answer invalid | re-asked `max_reasks` times, each time with the exact error; `DecisionError.calls` holds every call (text, finish reason, latency, tokens); the rejected replies are dropped from the cache |
| `finish_reason: length`, cut-off JSON | re-asked to be brief; `DecisionError` "the answer was cut off at the output token limit (finish_reason=length after N completion tokens); raise VLMConfig.max_output_tokens (now N)" (+ "or lower VLMConfig.reasoning_effort" for reasoning models); `ModelCall.finish_reason` on every call; never cached, so a re-run asks again |
| an example object, then the answer | the last object that validates is taken |
| a placeholder example (invalid ids), then the answer | the valid object is taken at the first request |
| prose with many `{...}` groups, then the answer | found (the scan's work is bounded by the text's length, not by a brace count) |
| a `NaN` in a JSON point list | only that point is dropped |
| 400 whose message echoes `Authorization` | `BackendUnavailableError` "... rejected the request ... (400): ... Bearer [redacted]" (after one JSON-in-text fallback); the key appears nowhere |
| connection closed after the headers | retried; "the reply was cut off mid-body (the connection closed after 0 of N bytes)": the server or a proxy dropped it |
| 401 | not retried; "refused the credentials (401: <server's words>); set $VAR to a valid key" |
| 403 | not retried; "denied access to '<model>' (403: ...); check that the key in $VAR may use this model" |
| 404 model not found | not retried; "has no model '<model>' or no chat-completions endpoint (404: ...); check --model, and that --base-url ends in /v1" |
| 429 with `retry-after` | retried after the server's wait (capped by `max_backoff_s`); "HTTP 429 (rate limited, retry-after S s: ...) after N attempt(s); you are rate limited: ..." |
| 500 | retried; "HTTP 500 (<message>) after N attempt(s); the server keeps failing: check its logs ..." |
| 502 with an HTML body | retried; "HTTP 502 (502 Bad Gateway) after N attempt(s); a gateway or proxy in front of the model server got no answer from it ..." |
| timeout | retried; "no answer within T s after N attempt(s); raise --timeout (VLMConfig.timeout_s) ..." |
| malformed JSON body | not retried; "sent a body that is not JSON (it starts: ...)" |
| empty body | not retried; "sent an empty body" |
| TLS error (https to a plain-HTTP server) | not retried; "the TLS handshake failed (SSLError: ...); a local server (vLLM, Ollama) usually speaks plain http:// ..." |
"""

import json
import re
import time
from dataclasses import dataclass

import numpy as np
import pytest

from mocks.chat_server import BAD_GATEWAY_HTML, PROMPT_TOKENS, Reply, ScriptedChatServer
from skillpoint.errors import BackendUnavailableError, DecisionError, SkillpointError
from skillpoint.perception import OpenAIPointer, OpenAIPointerConfig, mark
from skillpoint.primitives import PRIMITIVES
from skillpoint.reasoning import OpenAIReasoner, OpenAIReasonerConfig
from skillpoint.types import DecisionContext, Point, PointingResult, SceneImages
from skillpoint.vlm import VLMConfig

KEY_ENV = "SKILLPOINT_FAULT_KEY"
KEY = "sk-fault-matrix-key-0123456789abcdef"
TIMEOUT_S = 0.3
MAX_RETRIES = 2
BACKOFF_S = 0.01
RETRY_AFTER_S = 0.2

OBJECTS = ("small gear", "large gear")
LOCATIONS = ("left shaft",)


def _scene():
    img = np.full((64, 64, 3), 128, np.uint8)
    images = SceneImages({"object": img, "current": img, "goal": img})
    pts = [Point("object", "small gear", 10, 10), Point("object", "large gear", 30, 10)]
    pts += [Point("current", "small gear", 10, 50), Point("current", "large gear", 30, 50)]
    pts += [Point("current", "left shaft", 50, 20), Point("goal", "small gear", 50, 20)]
    return images, mark(images, PointingResult(points=tuple(pts)), OBJECTS, LOCATIONS)


IMAGES, SCENE = _scene()
CONTEXT = DecisionContext("Put the small gear on the left shaft.", OBJECTS, LOCATIONS)
SMALL = next(m.id for m in SCENE.in_image("current") if m.label == "small gear")
LARGE = next(m.id for m in SCENE.in_image("current") if m.label == "large gear")


def answer(object_id=SMALL, skill="pick", reasoning="the small gear goes first"):
    return json.dumps({"reasoning": reasoning, "skill": skill, "object_id": object_id, "target_id": None})


@dataclass(frozen=True)
class Fault:
    """One row: what the server does, and what the reasoner must end with.

    ``message`` is the exact error (``{server}`` and ``{model}`` filled in); ``calls`` the
    (finish_reason, completion_tokens, refusal) of every recorded call of a `DecisionError`;
    ``decision`` the object_id of a decision that must come out instead.
    """

    reply: Reply
    error: type[SkillpointError] | None
    message: str = ""
    requests: int = 1
    calls: tuple[tuple[str, int, str | None], ...] = ()
    decision: int | None = None
    https: bool = False
    pointer_reply: Reply | None = None  # what the pointer is sent instead (point answers)


_VALID = ", ".join(PRIMITIVES)
_CUT = answer()[:40]
_ATTEMPTS = MAX_RETRIES + 1

FAULTS = {
    "refusal": Fault(
        Reply(None, refusal="I can't help with that."),
        DecisionError,
        "{model} gave no valid decision in 1 attempt(s); last error: "
        'the model refused: "I can\'t help with that."',
        calls=(("stop", 0, "I can't help with that."),),
    ),
    "invalid every time": Fault(
        Reply(answer(skill="fly")),
        DecisionError,
        "{model} gave no valid decision in 3 attempt(s); last error: skill 'fly' is not a primitive; "
        f"valid: {_VALID}",
        requests=3,
        calls=(("stop", 12, None),) * 3,  # the mock counts words: the answer has 12
    ),
    "cut off at the token limit": Fault(
        Reply(_CUT, finish_reason="length", completion_tokens=16384),
        DecisionError,
        "{model} gave no valid decision in 3 attempt(s); last error: the answer was cut off at the output "
        "token limit (finish_reason=length after 16384 completion tokens); raise VLMConfig.max_output_tokens "
        "(now 16384) or lower VLMConfig.reasoning_effort",
        requests=3,
        calls=(("length", 16384, None),) * 3,
        pointer_reply=Reply(
            '{"points": [{"label": "small gear", "x": 500, "y": 500}, {"label": "lar', finish_reason="length"
        ),
    ),
    "an example, then the answer": Fault(
        Reply(f"For example: {answer(LARGE, reasoning='an example')}\nMy answer: {answer()}"),
        None,
        decision=SMALL,
    ),
    "a placeholder, then the answer": Fault(
        Reply(f"Format: {answer(0, reasoning='<why>')}\n```json\n{answer()}\n```"), None, decision=SMALL
    ),
    "many brace groups, then the answer": Fault(
        Reply(" ".join(f"marker {{{i}}} at {{x, y}}" for i in range(400)) + "\n" + answer()),
        None,
        decision=SMALL,
    ),
    "NaN in a point list": Fault(
        Reply(answer()),
        None,
        decision=SMALL,
        pointer_reply=Reply(
            '{"points": [{"label": "small gear", "x": NaN, "y": 1}, '
            '{"label": "large gear", "x": 500, "y": 500}]}'
        ),
    ),
    "400 echoing the Authorization header": Fault(
        Reply(status=400, error="Invalid request", echo_authorization=True),
        BackendUnavailableError,
        "{server} rejected the request for '{model}' (400): Invalid request "
        "(request header Authorization: Bearer [redacted])",
        requests=2,  # the JSON-in-text fallback, then the same 400
    ),
    "connection closed after the headers": Fault(
        Reply(answer(), cut_body_at=0),
        BackendUnavailableError,
        "{server} ({model}): the reply was cut off mid-body (the connection closed after 0 of {size} bytes) "
        "after 3 attempt(s); the server or a proxy in front of it dropped the connection mid-reply: "
        "check their logs and their response size and time limits",
        requests=_ATTEMPTS,
    ),
    "401": Fault(
        Reply(status=401, error="Incorrect API key provided: sk-faul****cdef"),
        BackendUnavailableError,
        "{server} refused the credentials (401: Incorrect API key provided: sk-faul****cdef); "
        f"set {KEY_ENV} to a valid key",
    ),
    "403": Fault(
        Reply(status=403, error="Project does not have access to this model"),
        BackendUnavailableError,
        "{server} denied access to '{model}' (403: Project does not have access to this model); "
        f"check that the key in {KEY_ENV} may use this model",
    ),
    "404 model not found": Fault(
        Reply(status=404, error="The model does not exist or you do not have access to it."),
        BackendUnavailableError,
        "{server} has no model '{model}' or no chat-completions endpoint (404: The model does not exist or "
        "you do not have access to it.); check --model, and that --base-url ends in /v1",
    ),
    "429 with retry-after": Fault(
        Reply(status=429, error="Rate limit reached", headers={"retry-after": str(RETRY_AFTER_S)}),
        BackendUnavailableError,
        f"{{server}} ({{model}}): HTTP 429 (rate limited, retry-after {RETRY_AFTER_S:g} s: "
        "Rate limit reached) after 3 attempt(s); you are rate limited: wait, lower --votes, "
        "or use the cache (--cache)",
        requests=_ATTEMPTS,
    ),
    "500": Fault(
        Reply(status=500, error="upstream crashed"),
        BackendUnavailableError,
        "{server} ({model}): HTTP 500 (upstream crashed) after 3 attempt(s); the server keeps failing: "
        "check its logs, or try again later",
        requests=_ATTEMPTS,
    ),
    "502 with an HTML body": Fault(
        Reply(status=502, raw_body=BAD_GATEWAY_HTML, content_type="text/html"),
        BackendUnavailableError,
        "{server} ({model}): HTTP 502 (502 Bad Gateway) after 3 attempt(s); a gateway or proxy in front of "
        "the model server got no answer from it: check that the model server behind it is running",
        requests=_ATTEMPTS,
    ),
    "timeout": Fault(
        Reply(answer(), delay_s=5.0),
        BackendUnavailableError,
        f"{{server}} ({{model}}): no answer within {TIMEOUT_S:g} s after 3 attempt(s); "
        "raise --timeout (VLMConfig.timeout_s) or use a smaller model",
        requests=_ATTEMPTS,
    ),
    "malformed JSON body": Fault(
        Reply(raw_body='{"choices": ['),
        BackendUnavailableError,
        "{server} sent a body that is not JSON (it starts: '{\"choices\": ['; Expecting value: line 1 "
        "column 14 (char 13)); is --base-url an OpenAI-compatible /v1 root?",
    ),
    "empty body": Fault(
        Reply(raw_body=""),
        BackendUnavailableError,
        "{server} sent an empty body; is --base-url an OpenAI-compatible /v1 root?",
    ),
    "TLS error": Fault(
        Reply(answer()),
        BackendUnavailableError,
        "{server}: the TLS handshake failed (SSLError: {ssl}); a local server (vLLM, Ollama) usually speaks plain http://: check the scheme of "
        "--base-url, or the server's certificate",
        requests=0,
        https=True,
    ),
}


@pytest.fixture(autouse=True)
def _key(monkeypatch):
    monkeypatch.setenv(KEY_ENV, KEY)


def _vlm(server, fault, model, **kw):
    return VLMConfig(
        model=model,
        base_url=server.https_url if fault.https else server.base_url,
        api_key_env=KEY_ENV,
        timeout_s=TIMEOUT_S,
        max_retries=MAX_RETRIES,
        backoff_s=BACKOFF_S,
        max_backoff_s=1.0,
        **kw,
    )


def _hang_guard_s(requests_per_attempt=1):
    """The longest a faulty call may take: every attempt timing out, every wait at its cap, plus slack."""
    return requests_per_attempt * _ATTEMPTS * (TIMEOUT_S + 1.0) + 5.0


def _matches(message, template):
    """The exact message, with what only the run knows (a body's size, OpenSSL's words) read from it."""
    pattern = re.escape(template).replace(r"\{size\}", r"\d+").replace(r"\{ssl\}", r".+")
    return re.fullmatch(pattern, message) is not None


@pytest.mark.parametrize("name", list(FAULTS))
def test_reasoner_fault_matrix(name):
    fault = FAULTS[name]
    model = "gpt-5-mini"
    with ScriptedChatServer(default=fault.reply) as server:
        vlm = _vlm(server, fault, model)
        reasoner = OpenAIReasoner(OpenAIReasonerConfig(vlm=vlm, max_reasks=2))
        start = time.monotonic()
        if fault.error is None:
            decision = reasoner.decide(SCENE, CONTEXT)
            assert decision.object_id == fault.decision
            assert [c.finish_reason for c in decision.calls] == ["stop"] * fault.requests
        else:
            with pytest.raises(fault.error) as info:
                reasoner.decide(SCENE, CONTEXT)
            message = str(info.value)
            template = fault.message.replace("{server}", vlm.server).replace("{model}", model)
            assert _matches(message, template), f"{message!r}\n!=\n{template!r}"
            assert KEY not in message and KEY[:12] not in message
            if fault.error is DecisionError:
                got = [(c.finish_reason, c.usage["completion_tokens"], c.refusal) for c in info.value.calls]
                assert got == list(fault.calls)
                assert all(
                    c.usage["prompt_tokens"] == PROMPT_TOKENS and c.latency_s > 0 for c in info.value.calls
                )
                assert [c.response for c in info.value.calls] == list(info.value.attempts)
        elapsed = time.monotonic() - start
        assert len(server.chat_requests) == fault.requests
    assert elapsed < _hang_guard_s()
    if name == "429 with retry-after":  # the client waited as long as the server asked, each time
        gaps = np.diff([r.at_s for r in server.chat_requests])
        assert list(gaps >= RETRY_AFTER_S) == [True, True]


POINTER_FAULTS = [n for n, f in FAULTS.items() if f.error is BackendUnavailableError or f.pointer_reply]


@pytest.mark.parametrize("name", POINTER_FAULTS)
def test_pointer_fault_matrix(name):
    fault = FAULTS[name]
    model = "gpt-4.1"
    reply = fault.pointer_reply or fault.reply
    with ScriptedChatServer(default=reply) as server:
        vlm = _vlm(server, fault, model)
        pointer = OpenAIPointer(OpenAIPointerConfig(vlm=vlm, format="json-1000", max_workers=3))
        start = time.monotonic()
        if fault.pointer_reply is None:
            with pytest.raises(BackendUnavailableError) as info:
                pointer.point(IMAGES, OBJECTS, LOCATIONS)
            template = fault.message.replace("{server}", vlm.server).replace("{model}", model)
            assert _matches(str(info.value), template), f"{info.value}\n!=\n{template!r}"
            assert KEY not in str(info.value)
        else:
            result = pointer.point(IMAGES, OBJECTS, LOCATIONS)
            assert len(result.calls) == 3
            assert {c.finish_reason for c in result.calls} == {reply.finish_reason}
            if name == "NaN in a point list":  # 500/1000 of 64 px: 31.5; the NaN point alone is dropped
                assert [(p.image, p.label, p.u, p.v) for p in result.points] == [
                    (image, "large gear", 31.5, 31.5) for image in ("object", "current", "goal")
                ]
            else:  # cut off after the first point
                assert [(p.image, p.label, p.u) for p in result.points] == [
                    (image, "small gear", 31.5) for image in ("object", "current", "goal")
                ]
        elapsed = time.monotonic() - start
    assert elapsed < _hang_guard_s(requests_per_attempt=3)


def test_pointer_records_a_refusal_as_missing_with_the_refusal_on_the_call():
    with ScriptedChatServer(default=Reply(None, refusal="I can't help with that.")) as server:
        vlm = _vlm(server, FAULTS["refusal"], "gpt-4.1")
        result = OpenAIPointer(OpenAIPointerConfig(vlm=vlm)).point(IMAGES, OBJECTS, LOCATIONS)
    assert result.points == ()
    assert len(result.missing) == 2 + 3 + 3
    assert [c.refusal for c in result.calls] == ["I can't help with that."] * 3


@pytest.mark.parametrize("name", ["refusal", "invalid every time", "cut off at the token limit"])
def test_a_failure_is_never_replayed_from_the_cache(name, tmp_path):
    fault = FAULTS[name]
    with ScriptedChatServer(default=fault.reply) as server:
        config = OpenAIReasonerConfig(vlm=_vlm(server, fault, "gpt-5-mini", cache_dir=tmp_path))
        for _ in range(2):
            with pytest.raises(DecisionError):
                OpenAIReasoner(config).decide(SCENE, CONTEXT)
        assert len(server.chat_requests) == 2 * fault.requests  # the second run asked the server again
    assert [f for f in tmp_path.rglob("*") if f.is_file()] == []


def test_a_valid_answer_is_still_cached_and_served(tmp_path):
    # the counterpart of the test above: the cache still serves what deserves it
    with ScriptedChatServer(default=Reply(answer())) as server:
        config = OpenAIReasonerConfig(vlm=_vlm(server, FAULTS["refusal"], "gpt-5-mini", cache_dir=tmp_path))
        first = OpenAIReasoner(config).decide(SCENE, CONTEXT)
        again = OpenAIReasoner(config).decide(SCENE, CONTEXT)
        assert len(server.chat_requests) == 1
    assert (first.object_id, again.object_id, again.calls[0].cached) == (SMALL, SMALL, True)
