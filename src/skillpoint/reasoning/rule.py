"""The ``rule`` reasoner: a geometric baseline with no VLM, deciding from the marker table alone.

The current and goal images come from the same camera, so their pixel coordinates compare directly.
For each part with a marker on both images, it is finished when its current marker lies within a
tolerance (a fraction of the image diagonal) of its goal marker. Then:

1. Holding a part: insert (or place) it at the current-image location marker nearest the part's goal
   position.
2. Gripper empty, every part finished: ``done``. A part whose latest insert (or place) failed, as the
   history says, is not finished whatever the markers show: a gear resting on a shaft tip or jammed
   half-way lies close to its goal pixel, so the failure report is trusted over the 2-D positions.
3. Otherwise pick an unfinished part: first one that sits on another part's goal position (it blocks
   that part, e.g. a gear on the wrong shaft), else the first unfinished part in the task's order.

It cannot judge what it cannot see: a part marked on the goal image but not on the current one, or no
location marker to put a held part on, is a `DecisionError`. Every rationale starts with
``[rule baseline]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from skillpoint.errors import ConfigError, DecisionError
from skillpoint.types import Decision, DecisionContext, MarkedScene, Marker

TAG = "[rule baseline]"


@dataclass(frozen=True)
class RuleConfig:
    """Settings of the rule baseline.

    Attributes:
        tolerance_frac: a part is at its goal when its current and goal markers are closer than this
            fraction of the image diagonal: 0.01 is 7 px on a 512x512 image, about half the shift of a
            gear resting on a shaft tip instead of seated, as the default simulated scene camera sees it.
        held_skill: what to do with a held part (``insert`` for parts that go onto shafts).
    """

    tolerance_frac: float = 0.01
    held_skill: Literal["insert", "place"] = "insert"

    def __post_init__(self) -> None:
        if not 0.0 < self.tolerance_frac < 1.0:
            raise ConfigError(f"tolerance_frac must be in (0, 1), got {self.tolerance_frac}")
        if self.held_skill not in ("insert", "place"):
            raise ConfigError(f"held_skill must be insert|place, got {self.held_skill!r}")


def _dist(a: Marker, b: Marker) -> float:
    return math.hypot(a.u - b.u, a.v - b.v)


def _last_put_failed(context: DecisionContext) -> set[str]:
    """Parts whose most recent insert or place in the history failed."""
    last: dict[str, bool] = {}
    for entry in context.history:
        if entry.skill in ("insert", "place") and entry.object_label is not None:
            last[entry.object_label] = entry.outcome == "failed"
    return {part for part, failed in last.items() if failed}


def _first_by_label(markers: tuple[Marker, ...], kind: str) -> dict[str, Marker]:
    table: dict[str, Marker] = {}
    for m in markers:
        if m.kind == kind:
            table.setdefault(m.label, m)
    return table


class RuleReasoner:
    """Stage 2 without a model (see the module docstring).

    Args:
        config: tolerance and the skill for held parts.
    """

    name = "rule"

    def __init__(self, config: RuleConfig | None = None) -> None:
        self.config = config or RuleConfig()

    def tolerance_px(self, scene: MarkedScene) -> float:
        """The at-goal tolerance for this scene's current image, pixels."""
        height, width = scene.images["current"].shape[:2]
        return self.config.tolerance_frac * math.hypot(width, height)

    def decide(self, scene: MarkedScene, context: DecisionContext) -> Decision:
        """Choose the next skill from the marker table (see `skillpoint.reasoning.Reasoner`).

        Raises:
            DecisionError: the markers do not allow a decision (a needed marker is missing).
        """
        current = _first_by_label(scene.in_image("current"), "object")
        goal = _first_by_label(scene.in_image("goal"), "object")
        places = [m for m in scene.in_image("current") if m.kind == "location"]
        tol = self.tolerance_px(scene)

        if context.holding is not None:
            held = context.holding
            target = goal.get(held)
            if target is None:
                raise DecisionError(f"{TAG} holding the {held}, but it has no marker on the goal image")
            if not places:
                raise DecisionError(f"{TAG} holding the {held}, but the current image has no location marker")
            place = min(places, key=lambda m: (_dist(m, target), m.id))
            part = current.get(held)
            return Decision(
                skill=self.config.held_skill,
                object_id=part.id if part is not None else None,
                target_id=place.id,
                rationale=(
                    f"{TAG} holding the {held}; its goal position ({target.u:.0f}, {target.v:.0f}) "
                    f"is nearest to location [{place.id}] {place.label} ({_dist(place, target):.0f} px): "
                    f"{self.config.held_skill} there."
                ),
            )

        parts = [o for o in context.objects if o in goal]
        if not parts:
            raise DecisionError(f"{TAG} no part has a marker on the goal image; nothing to compare")
        unseen = [o for o in parts if o not in current]
        if unseen:
            raise DecisionError(
                f"{TAG} {', '.join(unseen)} marked on the goal image but not on the current image"
            )
        failed = _last_put_failed(context)
        pending = [o for o in parts if _dist(current[o], goal[o]) > tol or o in failed]
        if not pending:
            return Decision(
                skill="done",
                object_id=None,
                target_id=None,
                rationale=f"{TAG} every part is within {tol:.0f} px of its goal position: done.",
            )
        # a part on another part's goal position blocks that part: move it first
        occupies = {
            o: next((p for p in parts if p != o and _dist(current[o], goal[p]) <= tol), None) for o in pending
        }
        choice = next((o for o in pending if occupies[o] is not None), pending[0])
        if occupies[choice] is not None:
            why = f"it sits on the goal position of the {occupies[choice]}"
        elif choice in failed:
            why = "its last insert failed, so it is not seated, however close it looks"
        else:
            why = f"it is {_dist(current[choice], goal[choice]):.0f} px from its goal position"
        return Decision(
            skill="pick",
            object_id=current[choice].id,
            target_id=None,
            rationale=f"{TAG} the {choice} [{current[choice].id}] is not at its goal ({why}): pick it.",
        )
