"""The ``oracle`` reasoner: the ground-truth answer, mapped onto this scene's marker ids.

The answer comes as labels (skill, object label, target label) from a callable: the simulator's task
state (`skillpoint.sim.oracle.SimTruth.answer`), or a scene pack's ``accept``
(`skillpoint.scenepack.PackTruth.answer`). It is the upper bound of Stage 2: with perfect reasoning, what is
left to fail is pointing and execution. Every rationale starts with ``[oracle baseline]``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

from skillpoint.errors import DecisionError
from skillpoint.primitives import PRIMITIVES
from skillpoint.reasoning.validation import check_decision
from skillpoint.types import Decision, DecisionContext, MarkedScene

TAG = "[oracle baseline]"


class LabelAnswer(NamedTuple):
    """A ground-truth decision in labels (marker ids change every step; labels do not)."""

    skill: str
    object_label: str | None = None
    target_label: str | None = None


AnswerFn = Callable[[DecisionContext], LabelAnswer | tuple[str, str | None, str | None]]


class OracleReasoner:
    """Stage 2 from ground truth.

    Args:
        answer: called with each decision's context; returns the right answer as labels.
    """

    name = "oracle"

    def __init__(self, answer: AnswerFn) -> None:
        self.answer = answer

    def decide(self, scene: MarkedScene, context: DecisionContext) -> Decision:
        """The ground-truth answer with marker ids (see `skillpoint.reasoning.Reasoner`).

        Raises:
            DecisionError: the answer names a part or place with no marker of the right kind on the
                current image (the pointer missed it), or is not a valid decision.
        """
        skill, obj_label, tgt_label = LabelAnswer(*self.answer(context))
        primitive = PRIMITIVES.get(skill)
        if primitive is None:
            raise DecisionError(f"{TAG} ground truth names unknown skill {skill!r}")
        current = scene.in_image("current")

        def find(label: str | None, kind: str | None, use: str) -> int | None:
            if label is None or use == "unused":
                return None
            hit = next((m.id for m in current if m.label == label and m.kind == kind), None)
            if hit is None and use == "required":
                raise DecisionError(f"{TAG} no {kind} marker for the {label} on the current image")
            return hit

        object_id = find(obj_label, primitive.object_kind, primitive.object_id)
        target_id = find(tgt_label, primitive.target_kind, primitive.target_id)
        errors = check_decision(skill, object_id, target_id, scene, context.holding, context.spots)
        if errors:
            raise DecisionError(f"{TAG} ground truth is not a valid decision here: {'; '.join(errors)}")
        args = ", ".join(a for a in (obj_label, tgt_label) if a)
        return Decision(skill, object_id, target_id, rationale=f"{TAG} ground truth: {skill}({args})")
