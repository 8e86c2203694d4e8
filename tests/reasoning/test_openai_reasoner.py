import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mocks.chat_server import Reply, ScriptedChatServer
from skillpoint.errors import BackendUnavailableError, DecisionError, SkillpointError
from skillpoint.primitives import PRIMITIVES
from skillpoint.reasoning import (
    OpenAIReasoner,
    OpenAIReasonerConfig,
    check_decision,
    decision_schema,
    parse_decision,
    render_prompt,
)
from skillpoint.reasoning.prompt import describe_primitives
from skillpoint.types import HistoryEntry
from skillpoint.vlm import VLMConfig

from .test_rule_and_validation import ON_TABLE, ctx, marker_id, scene

SECRET = "sk-leak-check-reasoner-key-0042"


@pytest.fixture
def server(monkeypatch):
    monkeypatch.setenv("SKILLPOINT_TEST_KEY", SECRET)
    with ScriptedChatServer() as s:
        yield s


def reasoner(server, model="gpt-5-mini", **kw):
    vlm = VLMConfig(
        model=model,
        base_url=server.base_url,
        api_key_env="SKILLPOINT_TEST_KEY",
        backoff_s=0.001,
        timeout_s=kw.pop("timeout_s", 5.0),
        max_retries=kw.pop("max_retries", 2),
        cache_dir=kw.pop("cache_dir", None),
    )
    return OpenAIReasoner(OpenAIReasonerConfig(vlm=vlm, **kw))


SC = scene(ON_TABLE)
SMALL = marker_id(SC, "current", "small gear")
GOAL_SMALL = marker_id(SC, "goal", "small gear")


def answer(skill="pick", object_id=SMALL, target_id=None, reasoning="small gear first"):
    return json.dumps(
        {"reasoning": reasoning, "skill": skill, "object_id": object_id, "target_id": target_id}
    )


def test_prompt_has_the_five_parts_history_and_every_primitive():
    history = (HistoryEntry(0, "pick", "large gear", None, "failed", "slipped"),)
    context = ctx()
    context = type(context)(context.instruction, context.objects, context.locations, None, history)
    text = render_prompt(SC, context)
    for header in (
        "## 1. Task context",
        "## 2. Current visual state",
        "## 3. Available primitive",
        "## 4. Decision logic",
        "## 5. Output format",
    ):
        assert header in text
    for p in PRIMITIVES.values():
        assert p.signature in text
    assert f"[{SMALL}] small gear (object)" in text
    assert "step 0: pick(large gear) -> failed (slipped)" in text
    assert "Gripper: empty." in text
    extra = {
        **PRIMITIVES,
        "screw": type(PRIMITIVES["done"])(
            "screw",
            "screw()",
            "Turn it.",
            "unused",
            "unused",
            loop="skill",
            moves_to="object",
            locate="object",
            part="held",
            z_offset_m=0.02,
            steps=20,
        ),
    }
    assert "screw(): Turn it." in describe_primitives(extra)


def test_schema_is_strict_and_generated_from_the_registry():
    s = decision_schema().schema
    assert s["additionalProperties"] is False
    assert (
        sorted(s["required"]) == sorted(s["properties"]) == ["object_id", "reasoning", "skill", "target_id"]
    )
    assert s["properties"]["skill"]["enum"] == list(PRIMITIVES)
    assert s["properties"]["object_id"]["type"] == ["integer", "null"]


def test_request_has_three_marked_images_schema_and_no_temperature(server):
    server.push(Reply(answer()))
    d = reasoner(server).decide(SC, ctx())
    assert (d.skill, d.object_id) == ("pick", SMALL)
    (req,) = server.chat_requests
    body = req.body
    assert "temperature" not in body and body["reasoning_effort"] == "medium"
    assert body["response_format"]["json_schema"]["schema"] == decision_schema().schema
    content = body["messages"][0]["content"]
    kinds = [p["type"] for p in content]
    assert kinds == ["text", "image_url"] * 3 + ["text"]
    assert [content[i]["text"] for i in (0, 2, 4)] == [
        "Image 1 (object):",
        "Image 2 (current):",
        "Image 3 (goal):",
    ]
    assert all(content[i]["image_url"]["url"].startswith("data:image/png;base64,") for i in (1, 3, 5))
    assert "## 5. Output format" in content[6]["text"]
    assert len(d.calls) == 1 and d.calls[0].usage["total_tokens"] > 0
    assert SECRET not in repr(d) and SECRET not in d.calls[0].prompt


def test_prose_around_json_is_accepted(server):
    server.push(Reply(f"Looking at marker {SMALL}... final answer:\n{answer()}\nHope that helps!"))
    assert reasoner(server).decide(SC, ctx()).object_id == SMALL


@pytest.mark.parametrize(
    ("bad", "error_text"),
    [
        ('{"skill": "pick", "object_id": ', "holds no JSON object"),
        (answer(skill="grab"), "not a primitive"),
        (answer(object_id=GOAL_SMALL), "not a marker on the current image"),
        (answer(object_id=999), "not a marker on the current image"),
        ("", "empty"),
    ],
)
def test_invalid_answer_is_reasked_with_the_exact_error(server, bad, error_text):
    server.push(Reply(bad), Reply(answer()))
    d = reasoner(server).decide(SC, ctx())
    assert d.object_id == SMALL
    _first, second = server.chat_requests
    messages = second.body["messages"]
    assert messages[1]["role"] == "assistant" and messages[1]["content"] == (bad or "(no answer)")
    assert messages[2]["role"] == "user" and error_text in messages[2]["content"]
    assert len(d.calls) == 2


def test_reasks_are_bounded_then_a_decision_error_carries_every_attempt(server):
    server.push(*[Reply(answer(skill="fly"))] * 10)
    with pytest.raises(DecisionError) as info:
        reasoner(server, max_reasks=2).decide(SC, ctx())
    assert len(server.chat_requests) == 3
    assert info.value.attempts == (answer(skill="fly"),) * 3
    assert "not a primitive" in str(info.value)


def test_429_then_success(server):
    server.push(Reply(status=429), Reply(answer()))
    assert reasoner(server).decide(SC, ctx()).object_id == SMALL
    assert len(server.chat_requests) == 2


def test_500s_end_in_backend_unavailable_not_a_loop(server):
    server.push(*[Reply(status=500)] * 10)
    with pytest.raises(BackendUnavailableError):
        reasoner(server, max_retries=2).decide(SC, ctx())
    assert len(server.chat_requests) == 3


def test_reply_slower_than_the_timeout(server):
    server.push(*[Reply(answer(), delay_s=2.0)] * 2)
    with pytest.raises(BackendUnavailableError, match="no answer within"):
        reasoner(server, timeout_s=0.2, max_retries=1).decide(SC, ctx())
    assert len(server.chat_requests) == 2


def test_server_without_structured_output(server):
    def reply(body):
        if "response_format" in body:
            return Reply(status=400, error="Unsupported parameter: response_format")
        return Reply(f"```json\n{answer()}\n```")

    server.push(reply, reply)
    d = reasoner(server, model="qwen2.5vl:7b").decide(SC, ctx())
    assert d.object_id == SMALL
    assert "temperature" in server.chat_requests[1].body  # a chat model: temperature 0
    assert "JSON schema" in server.chat_requests[1].body["messages"][0]["content"][-1]["text"]


def test_votes_take_the_majority(server):
    server.push(
        Reply(answer()), Reply(answer(object_id=marker_id(SC, "current", "large gear"))), Reply(answer())
    )
    d = reasoner(server, model="gpt-4.1", votes=3).decide(SC, ctx())
    assert d.object_id == SMALL and d.rationale.startswith("[2/3 votes]")
    assert len(server.chat_requests) == 3 and len(d.calls) == 3
    assert all(r.body["temperature"] == 0.7 for r in server.chat_requests)


def test_cache_hit_makes_no_request(server, tmp_path):
    server.push(Reply(answer()), Reply(answer(skill="done", object_id=None)))
    first = reasoner(server, cache_dir=tmp_path).decide(SC, ctx())
    again = reasoner(server, cache_dir=tmp_path).decide(SC, ctx())
    assert len(server.chat_requests) == 1
    assert (again.skill, again.object_id) == (first.skill, first.object_id)
    assert again.calls[0].cached
    for f in tmp_path.rglob("*"):
        if f.is_file():
            assert SECRET not in f.read_text()


def test_a_refusal_is_quoted_not_reasked_and_recorded(server):
    server.push(Reply(None, refusal="I can't help with that."), Reply(answer()))
    with pytest.raises(DecisionError) as info:
        reasoner(server).decide(SC, ctx())
    assert len(server.chat_requests) == 1  # the same question would be refused again
    message = str(info.value)
    assert message == (
        "gpt-5-mini gave no valid decision in 1 attempt(s); last error: "
        'the model refused: "I can\'t help with that."'
    )
    assert "empty" not in message
    (call,) = info.value.calls
    assert (call.refusal, call.finish_reason, call.response) == ("I can't help with that.", "stop", "")
    assert info.value.attempts == ("",)


def test_a_refusing_vote_does_not_sink_the_others(server):
    server.push(Reply(answer()), Reply(None, refusal="no"), Reply(answer()))
    d = reasoner(server, model="gpt-4.1", votes=3).decide(SC, ctx())
    assert d.object_id == SMALL and d.rationale.startswith("[2/3 votes]")
    assert len(d.calls) == 3 and sum(c.refusal == "no" for c in d.calls) == 1


def test_a_failed_decision_carries_every_call_with_text_finish_latency_and_tokens(server):
    bad = [answer(skill="fly"), "no json here", answer(object_id=999)]
    server.push(*[Reply(b, delay_s=0.05) for b in bad])
    with pytest.raises(DecisionError) as info:
        reasoner(server, max_reasks=2).decide(SC, ctx())
    calls = info.value.calls
    assert [c.response for c in calls] == bad
    assert [c.finish_reason for c in calls] == ["stop"] * 3
    assert all(c.latency_s >= 0.05 and not c.cached for c in calls)
    assert [c.usage["completion_tokens"] for c in calls] == [len(b.split()) for b in bad]
    assert [c.usage["prompt_tokens"] for c in calls] == [100] * 3
    assert calls[0].prompt.count("<image:") == 3 and "Your answer cannot be used" in calls[1].prompt


def test_cut_off_every_time_names_the_setting_to_raise(server):
    cut = answer()[:40]
    server.push(*[Reply(cut, finish_reason="length", completion_tokens=16384)] * 3)
    with pytest.raises(DecisionError) as info:
        reasoner(server, max_reasks=2).decide(SC, ctx())
    message = str(info.value)
    assert message.endswith(
        "last error: the answer was cut off at the output token limit (finish_reason=length after 16384 "
        "completion tokens); raise VLMConfig.max_output_tokens (now 16384) "
        "or lower VLMConfig.reasoning_effort"
    )
    assert "holds no JSON object" not in message
    assert [c.finish_reason for c in info.value.calls] == ["length"] * 3
    reask = server.chat_requests[1].body["messages"][2]["content"]
    assert "cut off at the output token limit" in reask and "short" in reask


def test_a_cut_off_answer_that_is_still_whole_is_taken(server):
    server.push(Reply(f"{answer()}\nLet me also expl", finish_reason="length"))
    d = reasoner(server).decide(SC, ctx())
    assert d.object_id == SMALL and d.calls[0].finish_reason == "length"


def test_failures_are_not_replayed_from_the_cache(server, tmp_path):
    cut = Reply(answer()[:40], finish_reason="length")
    server.push(*[cut] * 3, *[cut] * 3)
    for _ in range(2):
        with pytest.raises(DecisionError, match="cut off"):
            reasoner(server, cache_dir=tmp_path).decide(SC, ctx())
    assert len(server.chat_requests) == 6  # the second run asked again
    assert [f for f in tmp_path.rglob("*") if f.is_file()] == []


def test_invalid_answers_are_not_replayed_from_the_cache(server, tmp_path):
    server.push(Reply(answer(skill="fly")), Reply(answer()), Reply(answer(object_id=SMALL)))
    first = reasoner(server, cache_dir=tmp_path).decide(SC, ctx())
    assert first.object_id == SMALL and len(server.chat_requests) == 2
    # the rejected first answer was dropped: a re-run asks the first question again, and takes the answer
    again = reasoner(server, cache_dir=tmp_path).decide(SC, ctx())
    assert len(server.chat_requests) == 3 and len(again.calls) == 1 and not again.calls[0].cached
    # now the first question's answer is valid and cached
    third = reasoner(server, cache_dir=tmp_path).decide(SC, ctx())
    assert len(server.chat_requests) == 3 and third.calls[0].cached


LARGE = marker_id(SC, "current", "large gear")


def test_of_two_valid_objects_the_last_is_the_answer(server):
    example = answer(object_id=LARGE, reasoning="an example")
    server.push(Reply(f"For example: {example}\nMy answer: {answer()}"))
    d = reasoner(server).decide(SC, ctx())
    assert (d.object_id, d.rationale) == (SMALL, "small gear first")
    assert len(server.chat_requests) == 1


def test_a_placeholder_example_before_the_answer_is_skipped(server):
    placeholder = answer(object_id=0, target_id=0, reasoning="<why>")
    server.push(Reply(f"Format: {placeholder}\n```json\n{answer()}\n```"))
    assert reasoner(server).decide(SC, ctx()).object_id == SMALL
    assert len(server.chat_requests) == 1


def test_an_answer_after_many_brace_groups_is_found(server):
    prose = " ".join(f"marker {{{i}}} is at {{x, y}}" for i in range(400))
    server.push(Reply(f"{prose}\n{answer()}"))
    assert reasoner(server).decide(SC, ctx()).object_id == SMALL


def test_several_invalid_objects_report_the_last(server):
    server.push(*[Reply(f"{answer(skill='fly')} {answer(object_id=999)}")] * 3)
    with pytest.raises(DecisionError) as info:
        reasoner(server, max_reasks=0).decide(SC, ctx())
    assert "none of the 2 JSON objects in the reply is a valid decision; the last one: object_id 999" in str(
        info.value
    )


_decision_texts = st.one_of(
    st.text(max_size=200),
    st.text(alphabet=st.sampled_from(list('{}[]":,0123456789.-e nulltrue#')), max_size=120),
    st.lists(
        st.one_of(
            st.fixed_dictionaries(
                {},
                optional={
                    "skill": st.sampled_from([*PRIMITIVES, "PICK", " done ", "fly", ""]) | st.integers(),
                    "object_id": st.none()
                    | st.integers(-3, 30)
                    | st.floats(allow_nan=True)
                    | st.text(alphabet="#0123456789 x", max_size=14)
                    | st.booleans(),
                    "target_id": st.none() | st.integers(-3, 30) | st.floats(allow_nan=True) | st.just([1]),
                    "reasoning": st.text(max_size=10) | st.integers(),
                },
            ).map(json.dumps),
            st.text(max_size=30),
        ),
        max_size=4,
    ).map(" ".join),
)


@pytest.mark.slow
@settings(max_examples=2000, deadline=None)
@given(text=_decision_texts, holding=st.sampled_from([None, "small gear"]))
def test_fuzz_at_scale_parse_decision_raises_only_project_errors(text, holding):
    try:
        d = parse_decision(text, SC, holding)
    except SkillpointError:
        return
    assert check_decision(d.skill, d.object_id, d.target_id, SC, holding) == []
