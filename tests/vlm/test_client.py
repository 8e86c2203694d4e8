import base64
import io
import json
import socket

import numpy as np
import pytest
from PIL import Image

from mocks.chat_server import Reply, ScriptedChatServer
from skillpoint.errors import BackendUnavailableError, ConfigError
from skillpoint.vlm import (
    JsonSchema,
    ResponseCache,
    Turn,
    VLMClient,
    VLMConfig,
    encode_png,
    is_reasoning_model,
    profile_for,
)

SECRET = "sk-leak-check-not-a-real-key-0042"
KEY_ENV = "SKILLPOINT_TEST_KEY"
SCHEMA = JsonSchema(
    "answer",
    {
        "type": "object",
        "properties": {"n": {"type": "integer"}},
        "required": ["n"],
        "additionalProperties": False,
    },
)


@pytest.fixture
def server():
    with ScriptedChatServer() as s:
        yield s


@pytest.fixture(autouse=True)
def _key(monkeypatch):
    monkeypatch.setenv(KEY_ENV, SECRET)


def _client(server, model="gpt-4.1", **kw):
    kw.setdefault("max_retries", 2)
    kw.setdefault("backoff_s", 0.001)
    kw.setdefault("timeout_s", 5.0)
    return VLMClient(VLMConfig(model=model, base_url=server.base_url, api_key_env=KEY_ENV, **kw))


def _image(seed=0):
    rng = np.random.default_rng(seed)
    return encode_png("current", rng.integers(0, 256, size=(12, 16, 3), dtype=np.uint8))


def test_chat_model_request_carries_images_schema_and_temperature_zero(server):
    server.push(Reply('{"n": 1}'))
    img = _image()
    reply = _client(server).complete([Turn.user("Image:", img, "How many?")], schema=SCHEMA)
    assert reply.text == '{"n": 1}'
    (req,) = server.chat_requests
    body = req.body
    assert body["model"] == "gpt-4.1"
    assert body["temperature"] == 0
    assert "max_tokens" in body and "max_completion_tokens" not in body
    assert "reasoning_effort" not in body
    assert body["response_format"]["type"] == "json_schema"
    assert body["response_format"]["json_schema"]["strict"] is True
    assert body["response_format"]["json_schema"]["schema"] == SCHEMA.schema
    parts = body["messages"][0]["content"]
    assert [p["type"] for p in parts] == ["text", "image_url", "text"]
    url = parts[1]["image_url"]["url"]
    assert url.startswith("data:image/png;base64,")
    decoded = np.asarray(Image.open(io.BytesIO(base64.b64decode(url.split(",", 1)[1]))))
    assert decoded.shape == (12, 16, 3)
    assert req.headers["authorization"] == f"Bearer {SECRET}"
    assert reply.call.usage["prompt_tokens"] == 100
    assert reply.call.prompt.count("<image:current>") == 1
    assert SECRET not in repr(reply.call)


@pytest.mark.parametrize("model", ["gpt-5-mini", "gpt-5", "o3", "o4-mini", "openai/gpt-5-nano"])
def test_reasoning_models_get_no_temperature(server, model):
    server.push(Reply('{"n": 2}'))
    _client(server, model=model).complete([Turn.user("q", _image())], schema=SCHEMA)
    body = server.chat_requests[0].body
    assert "temperature" not in body
    assert "max_tokens" not in body
    assert body["max_completion_tokens"] > 0
    assert body["reasoning_effort"] == "medium"


@pytest.mark.parametrize(
    ("model", "reasoning"),
    [
        ("gpt-4.1", False),
        ("gpt-4.1-2025-04-14", False),
        ("gpt-5-mini-2025-08-07", True),
        ("o1", True),
        ("gpt-5-chat-latest", False),
        ("qwen2.5vl:7b", False),
        ("Qwen/Qwen2.5-VL-7B-Instruct", False),
    ],
)
def test_profiles(model, reasoning):
    assert is_reasoning_model(model) is reasoning
    assert (profile_for(model).temperature is None) is reasoning


def test_config_validation():
    with pytest.raises(ConfigError, match="accepts no temperature"):
        VLMConfig(model="gpt-5-mini", temperature=0.0)
    with pytest.raises(ConfigError, match="reasoning_effort"):
        VLMConfig(model="gpt-4.1", reasoning_effort="low")
    with pytest.raises(ConfigError, match="cache_mode"):
        VLMConfig(cache_mode="sometimes")
    assert VLMConfig(model="gpt-5-mini", reasoning_effort="low").profile.reasoning_effort == "low"


def test_429_then_success_is_retried(server):
    server.push(Reply(status=429, error="slow down"), Reply('{"n": 3}'))
    reply = _client(server).complete([Turn.user("q")], schema=SCHEMA)
    assert reply.text == '{"n": 3}'
    assert len(server.chat_requests) == 2
    assert "429" in reply.call.error


def test_500_gives_up_after_bounded_retries(server):
    server.push(*[Reply(status=500)] * 10)
    with pytest.raises(BackendUnavailableError, match=r"HTTP 500 \(scripted error\) after 3 attempt"):
        _client(server, max_retries=2).complete([Turn.user("q")])
    assert len(server.chat_requests) == 3


def test_reply_slower_than_timeout(server):
    server.push(Reply("late", delay_s=2.0), Reply("late", delay_s=2.0))
    with pytest.raises(BackendUnavailableError, match=r"no answer within 0\.2 s"):
        _client(server, timeout_s=0.2, max_retries=1).complete([Turn.user("q")])
    assert len(server.chat_requests) == 2


def test_unreachable_server_says_what_to_check():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cfg = VLMConfig(model="gpt-4.1", base_url=f"http://127.0.0.1:{port}/v1", max_retries=1, backoff_s=0.001)
    with pytest.raises(BackendUnavailableError, match="base-url"):
        VLMClient(cfg).complete([Turn.user("q")])


def test_body_that_is_not_json_is_not_retried(server):
    server.push(Reply(raw_body="{this is not json"), Reply('{"n": 1}'))
    with pytest.raises(BackendUnavailableError, match="not JSON"):
        _client(server).complete([Turn.user("q")])
    assert len(server.chat_requests) == 1


def test_rejected_response_format_falls_back_to_json_in_text(server):
    def no_structured_output(body):
        if "response_format" in body:
            return Reply(status=400, error="response_format json_schema is not supported")
        return Reply('Here you go: {"n": 4}')

    server.push(no_structured_output, no_structured_output, no_structured_output)
    client = _client(server)
    reply = client.complete([Turn.user("q", _image())], schema=SCHEMA)
    assert reply.text.endswith('{"n": 4}')
    first, second = server.chat_requests
    assert "response_format" in first.body and "response_format" not in second.body
    last_text = second.body["messages"][-1]["content"][-1]["text"]
    assert "JSON schema" in last_text and '"required": ["n"]' in last_text
    assert "response_format" in reply.call.error
    assert "JSON schema" in reply.call.prompt  # the prompt actually sent is recorded
    # remembered: the next request goes straight to JSON-in-text
    client.complete([Turn.user("again")], schema=SCHEMA)
    assert len(server.chat_requests) == 3
    assert "response_format" not in server.chat_requests[2].body


def test_strict_json_schema_mode_does_not_fall_back(server):
    server.push(Reply(status=400, error="response_format unsupported"))
    with pytest.raises(BackendUnavailableError, match="rejected the request"):
        _client(server, structured_output="json_schema").complete([Turn.user("q")], schema=SCHEMA)
    assert len(server.chat_requests) == 1


def test_empty_content_is_returned_and_noted(server):
    server.push(Reply(None, finish_reason="length"))
    reply = _client(server, model="gpt-5-mini").complete([Turn.user("q")], schema=SCHEMA)
    assert reply.text == ""
    assert "finish_reason=length" in reply.call.error


def test_bad_key_names_the_variable_not_the_key(server):
    server.push(Reply(status=401, error="Incorrect API key provided"))
    with pytest.raises(BackendUnavailableError) as info:
        _client(server).complete([Turn.user("q")])
    assert KEY_ENV in str(info.value) and SECRET not in str(info.value)
    assert len(server.chat_requests) == 1


def test_missing_key_for_openai_is_a_config_error(monkeypatch):
    monkeypatch.delenv(KEY_ENV)
    monkeypatch.delenv("OPENAI_BASE_URL", raising=False)
    client = VLMClient(VLMConfig(model="gpt-4.1", api_key_env=KEY_ENV))
    with pytest.raises(ConfigError, match=KEY_ENV):
        client.complete([Turn.user("q")])


def test_local_server_needs_no_key(server, monkeypatch):
    monkeypatch.delenv(KEY_ENV)
    server.push(Reply("ok"))
    assert _client(server).complete([Turn.user("q")]).text == "ok"


def test_conversation_must_end_with_user():
    client = VLMClient(VLMConfig(model="gpt-4.1", base_url="http://127.0.0.1:1/v1"))
    with pytest.raises(ValueError, match="user turn"):
        client.complete([Turn.user("q"), Turn.assistant("a")])


def test_cache_hit_makes_zero_requests(server, tmp_path):
    server.push(Reply('{"n": 5}'), Reply('{"n": 6}'), Reply('{"n": 7}'))
    client = _client(server, cache_dir=tmp_path, cache_mode="readwrite")
    turns = [Turn.user("q", _image(0))]
    first = client.complete(turns, schema=SCHEMA)
    again = client.complete(turns, schema=SCHEMA)
    assert len(server.chat_requests) == 1
    assert (first.call.cached, again.call.cached) == (False, True)
    assert again.text == first.text and again.call.usage == first.call.usage
    # a fresh client on the same directory hits too
    assert _client(server, cache_dir=tmp_path).complete(turns, schema=SCHEMA).call.cached
    assert len(server.chat_requests) == 1
    # other image bytes, other sample index: misses
    client.complete([Turn.user("q", _image(1))], schema=SCHEMA)
    client.complete(turns, schema=SCHEMA, sample=1)
    assert len(server.chat_requests) == 3
    files = list(tmp_path.rglob("*.json"))
    assert len(files) == 3
    for f in files:
        text = f.read_text()
        assert SECRET not in text and KEY_ENV not in text
        assert "base64" not in text  # images are stored as hashes, not as data
        assert json.loads(text)["request"]["model"] == "gpt-4.1"


@pytest.mark.parametrize(
    ("config", "call", "sent"),
    [
        ({"temperature": 0.5}, {}, {"temperature": 0.5}),
        ({}, {"temperature": 0.7}, {"temperature": 0.7}),
        ({"max_output_tokens": 77}, {}, {"max_tokens": 77}),
        ({"model": "gpt-4o"}, {}, {"model": "gpt-4o"}),
        ({"model": "gpt-5-mini", "reasoning_effort": "low"}, {}, {"reasoning_effort": "low"}),
        ({}, {"schema": JsonSchema("other", {"type": "object"})}, {}),
        ({}, {"system": "You are terse."}, {}),
    ],
)
def test_other_model_parameters_miss_the_cache(server, tmp_path, config, call, sent):
    server.push(Reply('{"n": 1}'), Reply('{"n": 2}'))
    turns = [Turn.user("q", _image(0))]
    first = _client(server, cache_dir=tmp_path).complete(turns, schema=SCHEMA)
    kwargs = {"schema": SCHEMA, **call}
    other = _client(server, cache_dir=tmp_path, **config).complete(turns, **kwargs)
    assert len(server.chat_requests) == 2  # a real request reached the server
    assert (first.call.cached, other.call.cached, other.text) == (False, False, '{"n": 2}')
    assert {k: server.chat_requests[1].body[k] for k in sent} == sent
    assert len(list(tmp_path.rglob("*.json"))) == 2
    # and the same parameters again hit the entry just written
    _client(server, cache_dir=tmp_path, **config).complete(turns, **kwargs)
    assert len(server.chat_requests) == 2


def test_finish_reason_is_recorded_for_every_call_and_cache_hit(server, tmp_path):
    server.push(Reply('{"n": 1}', finish_reason="stop"))
    client = _client(server, cache_dir=tmp_path)
    fresh = client.complete([Turn.user("q")])
    hit = client.complete([Turn.user("q")])
    assert (fresh.call.finish_reason, hit.call.finish_reason) == ("stop", "stop")
    assert hit.call.cached and (fresh.call.refusal, fresh.problem) == (None, None)


def test_a_refusal_is_recorded_not_cached(server, tmp_path):
    server.push(Reply(None, refusal="I can't help with that."), Reply('{"n": 1}'))
    client = _client(server, cache_dir=tmp_path)
    reply = client.complete([Turn.user("q")], schema=SCHEMA)
    refusal = "I can't help with that."
    assert (reply.text, reply.refusal, reply.call.refusal) == ("", refusal, refusal)
    assert reply.problem == 'the model refused: "I can\'t help with that."'
    assert reply.call.error == reply.problem and reply.call.finish_reason == "stop"
    assert list(tmp_path.rglob("*.json")) == []
    assert client.complete([Turn.user("q")], schema=SCHEMA).text == '{"n": 1}'  # asked again
    assert len(server.chat_requests) == 2


@pytest.mark.parametrize(
    ("reply", "problem"),
    [
        (
            Reply('{"n": ', finish_reason="length", completion_tokens=1024),
            "the answer was cut off at the output token limit (finish_reason=length after 1024 completion "
            "tokens); raise VLMConfig.max_output_tokens (now 1024)",
        ),
        (
            Reply("partial", finish_reason="content_filter"),
            "the server's content filter stopped the answer (finish_reason=content_filter)",
        ),
        (Reply(None), "the reply is empty (finish_reason=stop)"),
        (Reply("  \n "), "the reply is empty (finish_reason=stop)"),
    ],
)
def test_unfinished_replies_say_why_and_are_never_cached(server, tmp_path, reply, problem):
    server.push(reply, reply, Reply('{"n": 1}'))
    client = _client(server, cache_dir=tmp_path)
    for _ in range(2):
        got = client.complete([Turn.user("q")])
        assert got.problem == problem and got.call.error == problem and not got.call.cached
    assert list(tmp_path.rglob("*.json")) == []
    assert _client(server, cache_dir=tmp_path).complete([Turn.user("q")]).problem is None
    assert len(server.chat_requests) == 3


def test_cut_off_reply_of_a_reasoning_model_names_both_settings(server):
    server.push(Reply("", finish_reason="length", completion_tokens=16384))
    reply = _client(server, model="gpt-5-mini").complete([Turn.user("q")])
    assert reply.problem.endswith(
        "after 16384 completion tokens); raise VLMConfig.max_output_tokens (now 16384) "
        "or lower VLMConfig.reasoning_effort"
    )


def test_an_unusable_entry_left_by_an_older_version_is_not_served(server, tmp_path):
    server.push(Reply('{"n": ', finish_reason="length"), Reply('{"n": 1}'))
    client = _client(server, cache_dir=tmp_path, cache_mode="write")
    first = client.complete([Turn.user("q")])
    # what an older version stored: the cut-off reply
    ResponseCache(tmp_path).path(first.cache_key).parent.mkdir(parents=True)
    ResponseCache(tmp_path).path(first.cache_key).write_text(
        json.dumps({"response": {"text": '{"n": ', "usage": {}, "finish_reason": "length"}})
    )
    again = _client(server, cache_dir=tmp_path).complete([Turn.user("q")])
    assert (again.call.cached, again.text) == (False, '{"n": 1}')
    assert len(server.chat_requests) == 2


def test_a_forgotten_reply_is_dropped_and_asked_again(server, tmp_path):
    server.push(Reply('{"n": "wrong"}'), Reply('{"n": 2}'))
    client = _client(server, cache_dir=tmp_path)
    rejected = client.complete([Turn.user("q")], schema=SCHEMA)
    assert ResponseCache(tmp_path).path(rejected.cache_key).exists()
    client.forget(rejected)
    assert not ResponseCache(tmp_path).path(rejected.cache_key).exists()
    again = _client(server, cache_dir=tmp_path).complete([Turn.user("q")], schema=SCHEMA)
    assert (again.call.cached, again.text) == (False, '{"n": 2}')
    assert len(server.chat_requests) == 2


def test_read_mode_keeps_the_entry_but_does_not_serve_a_forgotten_reply_again(server, tmp_path):
    server.push(Reply('{"n": "wrong"}'), Reply('{"n": 2}'))
    _client(server, cache_dir=tmp_path, cache_mode="write").complete([Turn.user("q")])
    client = _client(server, cache_dir=tmp_path, cache_mode="read")
    hit = client.complete([Turn.user("q")])
    assert hit.call.cached
    client.forget(hit)
    assert ResponseCache(tmp_path).path(hit.cache_key).exists()  # read mode writes nothing
    assert client.complete([Turn.user("q")]).text == '{"n": 2}'
    assert len(server.chat_requests) == 2


def test_forget_without_a_cache_is_a_no_op(server):
    server.push(Reply("a"))
    client = _client(server)
    reply = client.complete([Turn.user("q")])
    assert reply.cache_key == ""
    client.forget(reply)


@pytest.mark.parametrize(("mode", "requests", "stored"), [("off", 2, 0), ("read", 2, 0), ("write", 2, 1)])
def test_cache_modes(server, tmp_path, mode, requests, stored):
    server.push(Reply("a"), Reply("b"))
    client = _client(server, cache_dir=tmp_path, cache_mode=mode)
    client.complete([Turn.user("q")])
    client.complete([Turn.user("q")])
    assert len(server.chat_requests) == requests
    assert len(list(tmp_path.rglob("*.json"))) == stored


def test_read_mode_serves_entries_written_before(server, tmp_path):
    server.push(Reply("stored"))
    _client(server, cache_dir=tmp_path, cache_mode="write").complete([Turn.user("q")])
    hit = _client(server, cache_dir=tmp_path, cache_mode="read").complete([Turn.user("q")])
    assert hit.call.cached and hit.text == "stored"
    assert len(server.chat_requests) == 1


def test_the_configured_key_is_scrubbed_even_when_it_has_no_key_shape(server, monkeypatch):
    local_key = "local.proxy.token.7f3a"  # no Bearer, no sk-: only its value can find it
    monkeypatch.setenv(KEY_ENV, local_key)
    server.push(*[Reply(status=500, error=f"upstream rejected token {local_key}")] * 2)
    with pytest.raises(BackendUnavailableError) as info:
        _client(server, max_retries=1).complete([Turn.user("q")])
    assert str(info.value) == (
        f"{server.base_url} (gpt-4.1): HTTP 500 (upstream rejected token [redacted]) after 2 attempt(s); "
        "the server keeps failing: check its logs, or try again later"
    )


def test_notes_on_a_recorded_call_are_scrubbed(server, monkeypatch):
    local_key = "local.proxy.token.7f3a"
    monkeypatch.setenv(KEY_ENV, local_key)
    server.push(Reply(status=503, error=f"token {local_key} throttled"), Reply("ok"))
    reply = _client(server).complete([Turn.user("q")])
    assert reply.call.error == "attempt 1: HTTP 503 (token [redacted] throttled); retried after 0.00 s"
