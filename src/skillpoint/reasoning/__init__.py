"""Stage 2: choose the next primitive skill and the marker IDs it acts on.

Reasoners by name (`REASONERS`); `make_reasoner` builds one and names the valid choices otherwise:

- ``openai``: `OpenAIReasoner(OpenAIReasonerConfig(vlm=VLMConfig(model="gpt-5-mini"), votes=1))`,
  any OpenAI-compatible VLM (extra ``vlm``).
- ``rule``: `RuleReasoner(RuleConfig())`, a geometric baseline on the marker table (no model).
- ``oracle``: `OracleReasoner(answer)` with ``answer(context) -> LabelAnswer``, or
  `OracleReasoner.from_accept(accept)` for a scene pack; the upper bound.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Protocol, runtime_checkable

from skillpoint.errors import ConfigError
from skillpoint.reasoning.openai_reasoner import OpenAIReasoner, OpenAIReasonerConfig
from skillpoint.reasoning.oracle import AnswerFn, LabelAnswer, OracleReasoner
from skillpoint.reasoning.prompt import PromptConfig, decision_schema, render_prompt
from skillpoint.reasoning.rule import RuleConfig, RuleReasoner
from skillpoint.reasoning.validation import check_decision, parse_decision
from skillpoint.types import Decision, DecisionContext, MarkedScene
from skillpoint.vlm.client import VLMConfig


@runtime_checkable
class Reasoner(Protocol):
    """Stage 2: the next skill and marker IDs for a marked scene."""

    def decide(self, scene: MarkedScene, context: DecisionContext) -> Decision:
        """Choose the next primitive.

        Args:
            scene: the marked images and the marker table.
            context: instruction, names, what the gripper holds, and the history.

        Raises:
            DecisionError: no valid decision could be made (the loop records it).
        """
        ...


REASONERS: dict[str, type] = {
    "openai": OpenAIReasoner,
    "rule": RuleReasoner,
    "oracle": OracleReasoner,
}


def make_reasoner(name: str, **kwargs: Any) -> Reasoner:
    """Build a registered reasoner; its keyword arguments are the class's (see the module docstring).

    Raises:
        ConfigError: an unknown name (the message lists the valid ones).
    """
    try:
        cls = REASONERS[name]
    except KeyError:
        raise ConfigError(f"unknown reasoner {name!r}; valid: {', '.join(REASONERS)}") from None
    return cls(**kwargs)


def build_reasoner(
    name: str,
    *,
    vlm: VLMConfig | None = None,
    votes: int = 1,
    max_reasks: int = 2,
    answer: AnswerFn | None = None,
    accept: Mapping[str, Sequence[str] | None] | None = None,
) -> Reasoner:
    """Build a reasoner from command-line style options (what `skillpoint decide` and the loop use).

    Args:
        name: a key of `REASONERS`.
        vlm: server and model for ``openai``.
        votes: self-consistency samples for ``openai``.
        max_reasks: follow-ups after an invalid answer for ``openai``.
        answer: the ground-truth callable for ``oracle`` (the simulator's).
        accept: a scene pack's ``accept``, for ``oracle`` without ``answer``.

    Raises:
        ConfigError: an unknown name, or an option the reasoner needs is missing.
    """
    if name == "openai":
        config = OpenAIReasonerConfig(votes=votes, max_reasks=max_reasks, **({"vlm": vlm} if vlm else {}))
        return make_reasoner(name, config=config)
    if name == "oracle":
        if answer is not None:
            return make_reasoner(name, answer=answer)
        if accept is None:
            raise ConfigError(
                "the oracle reasoner needs the ground truth: an answer callable or a scene's accept"
            )
        return OracleReasoner.from_accept(accept)
    return make_reasoner(name)


__all__ = [
    "REASONERS",
    "LabelAnswer",
    "OpenAIReasoner",
    "OpenAIReasonerConfig",
    "OracleReasoner",
    "PromptConfig",
    "Reasoner",
    "RuleConfig",
    "RuleReasoner",
    "build_reasoner",
    "check_decision",
    "decision_schema",
    "make_reasoner",
    "parse_decision",
    "render_prompt",
]
