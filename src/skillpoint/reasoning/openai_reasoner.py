"""The ``openai`` reasoner: an OpenAI-compatible VLM chooses the skill from the three marked images.

One decision is one conversation per sample: the three marked images and the rendered prompt, asked
with the strict decision schema. An answer that is not valid JSON or fails `check_decision` is sent
back with the exact error and asked again, at most ``max_reasks`` times; its response-cache entry is
dropped (`VLMClient.forget`), so a re-run asks the server again instead of replaying the failure. An
answer cut off at the output token limit is re-asked with a request to be brief, and if every attempt
is cut off the error names the setting to raise. A refusal (or a content filter's stop) ends that
sample without a re-ask: the same question would be refused again, and the refusal is quoted in the
error. With ``votes`` > 1, that many independent samples are drawn (concurrently) and the most frequent
(skill, object_id, target_id) wins (ties: the earliest sample). When no sample yields a valid
decision, `DecisionError` carries every raw reply (``attempts``) and every `ModelCall` (``calls``:
text, finish reason, refusal, latency, tokens). Transport failures (`BackendUnavailableError`)
propagate as they are.
"""

from __future__ import annotations

from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

from skillpoint.errors import BackendUnavailableError, ConfigError, DecisionError, ModelOutputError
from skillpoint.reasoning.prompt import PromptConfig, decision_schema, render_prompt, render_reask
from skillpoint.reasoning.validation import parse_decision
from skillpoint.types import Decision, DecisionContext, MarkedScene, ModelCall
from skillpoint.vlm import EncodedImage, Turn, VLMClient, VLMConfig, encode_png

_CUT_OFF_REASK = (
    "your answer was cut off at the output token limit before it was complete; answer again with only "
    "the JSON object, and keep its reasoning to one short sentence"
)
_CAPTIONS = {"object": "Image 1 (object):", "current": "Image 2 (current):", "goal": "Image 3 (goal):"}


@dataclass(frozen=True)
class OpenAIReasonerConfig:
    """Settings of the VLM reasoner.

    Attributes:
        vlm: the server and model (default gpt-5-mini, the paper's stronger model).
        votes: independent samples per decision (self-consistency); 1 asks once.
        max_reasks: follow-ups per sample after an invalid answer.
        vote_temperature: the temperature of the samples when ``votes`` > 1 (chat models only;
            reasoning models sample at their fixed default).
        prompt: what the prompt shows.
    """

    vlm: VLMConfig = field(default_factory=lambda: VLMConfig(model="gpt-5-mini"))
    votes: int = 1
    max_reasks: int = 2
    vote_temperature: float = 0.7
    prompt: PromptConfig = field(default_factory=PromptConfig)

    def __post_init__(self) -> None:
        if self.votes < 1:
            raise ConfigError(f"votes must be >= 1, got {self.votes}")
        if self.max_reasks < 0:
            raise ConfigError(f"max_reasks must be >= 0, got {self.max_reasks}")
        if not 0.0 <= self.vote_temperature <= 2.0:
            raise ConfigError(f"vote_temperature must be in [0, 2], got {self.vote_temperature}")


@dataclass
class _Sample:
    decision: Decision | None = None
    calls: list[ModelCall] = field(default_factory=list)
    raws: list[str] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)


class OpenAIReasoner:
    """Stage 2 with a VLM.

    Args:
        config: model, votes, re-asks and prompt settings.
        client: an existing client to share (its config wins over ``config.vlm``).
        sample: the response-cache sample index of the first vote (vote ``i`` is ``sample + i``), so
            repeated trials of one request are distinct cache entries (a bench passes trial x votes).
    """

    name = "openai"

    def __init__(
        self, config: OpenAIReasonerConfig | None = None, client: VLMClient | None = None, sample: int = 0
    ) -> None:
        self.config = config or OpenAIReasonerConfig()
        self.client = client or VLMClient(self.config.vlm, backend="openai")
        self.sample = sample

    def first_turn(self, scene: MarkedScene, context: DecisionContext) -> Turn:
        """The question: the three marked images, captioned, then the prompt."""
        parts: list[str | EncodedImage] = []
        for name, caption in _CAPTIONS.items():
            parts += [caption, encode_png(name, scene.images[name])]
        parts.append(render_prompt(scene, context, self.config.prompt))
        return Turn.user(*parts)

    def _sample(self, first: Turn, scene: MarkedScene, context: DecisionContext, index: int) -> _Sample:
        votes = self.config.votes
        temperature = (
            self.config.vote_temperature if votes > 1 and self.client.profile.kind == "chat" else None
        )
        out = _Sample()
        turns = [first]
        schema = decision_schema()
        for _ in range(self.config.max_reasks + 1):
            try:
                reply = self.client.complete(
                    turns, schema=schema, temperature=temperature, sample=self.sample + index
                )
            except BackendUnavailableError as exc:
                exc.calls = (*exc.calls, *out.calls)  # the replies this sample already had
                raise
            out.calls.append(reply.call)
            out.raws.append(reply.text)
            if reply.refusal is not None or reply.finish_reason == "content_filter":
                out.errors.append(reply.problem or f"the model refused: {reply.refusal!r}")
                return out
            try:
                out.decision = parse_decision(reply.text, scene, context.holding, spots=context.spots)
                return out
            except ModelOutputError as exc:
                self.client.forget(reply)
                cut_off = reply.finish_reason == "length"
                out.errors.append(reply.problem if cut_off and reply.problem else str(exc))
                reask = _CUT_OFF_REASK if cut_off else str(exc)
                turns = [
                    *turns,
                    Turn.assistant(reply.text or "(no answer)"),
                    Turn.user(render_reask(reask, self.config.prompt)),
                ]
        return out

    def decide(self, scene: MarkedScene, context: DecisionContext) -> Decision:
        """Choose the next skill (see `skillpoint.reasoning.Reasoner`).

        Raises:
            DecisionError: no valid decision within the re-ask budget of any sample; ``attempts``
                holds every raw reply and ``calls`` every model call.
            BackendUnavailableError: the server could not be reached or kept failing.
        """
        first = self.first_turn(scene, context)
        n = self.config.votes
        if n == 1:
            samples = [self._sample(first, scene, context, 0)]
        else:
            with ThreadPoolExecutor(max_workers=n, thread_name_prefix="vote") as pool:
                samples = list(pool.map(lambda i: self._sample(first, scene, context, i), range(n)))
        calls = tuple(c for s in samples for c in s.calls)
        valid = [s.decision for s in samples if s.decision is not None]
        if not valid:
            attempts = tuple(r for s in samples for r in s.raws)
            last = samples[-1].errors[-1] if samples[-1].errors else "no answer"
            raise DecisionError(
                self.client.scrub(
                    f"{self.client.config.model} gave no valid decision in {len(attempts)} attempt(s); "
                    f"last error: {last}"
                ),
                attempts=attempts,
                calls=calls,
            )
        counts = Counter((d.skill, d.object_id, d.target_id) for d in valid)
        top = max(counts.values())
        winner = next(d for d in valid if counts[(d.skill, d.object_id, d.target_id)] == top)
        rationale = winner.rationale if n == 1 else f"[{top}/{n} votes] {winner.rationale}"
        return Decision(
            skill=winner.skill,
            object_id=winner.object_id,
            target_id=winner.target_id,
            rationale=rationale,
            raw=winner.raw,
            calls=calls,
        )
