"""Stage 2: choose the next primitive skill and the marker IDs it acts on.

The reasoners (built by name through `skillpoint.stages.REASONERS`):

- ``openai``: `OpenAIReasoner(OpenAIReasonerConfig(vlm=VLMConfig(model="gpt-5-mini"), votes=1))`,
  any OpenAI-compatible VLM (extra ``vlm``).
- ``rule``: `RuleReasoner(RuleConfig())`, a geometric baseline on the marker table (no model).
- ``oracle``: `OracleReasoner(answer)` with ``answer(context) -> LabelAnswer`` (the simulator's
  `SimTruth.answer`, or a scene pack's `PackTruth.answer`); the upper bound.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from skillpoint.reasoning.openai_reasoner import OpenAIReasoner, OpenAIReasonerConfig
from skillpoint.reasoning.oracle import LabelAnswer, OracleReasoner
from skillpoint.reasoning.prompt import PromptConfig, decision_schema, render_prompt
from skillpoint.reasoning.rule import RuleConfig, RuleReasoner
from skillpoint.reasoning.validation import check_decision, parse_decision
from skillpoint.types import Decision, DecisionContext, MarkedScene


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


__all__ = [
    "LabelAnswer",
    "OpenAIReasoner",
    "OpenAIReasonerConfig",
    "OracleReasoner",
    "PromptConfig",
    "Reasoner",
    "RuleConfig",
    "RuleReasoner",
    "check_decision",
    "decision_schema",
    "parse_decision",
    "render_prompt",
]
