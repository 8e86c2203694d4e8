"""`SimTruth`: what the simulator knows and a robot does not, behind one door.

True part poses, which gear the finger pads touch, the true 3-D point of a named thing, the
ground-truth next step, ground-truth pixels and masks. Only oracles (the ``oracle`` pointer and
reasoner), benches, success checks and the scripted expert's set-ups use it; the agent and a learned
skill see the world only through `skillpoint.robot.Robot`.

What the gripper holds has one definition, `SimTruth.held_part`: the gear both finger pads touch while
the fingers are closed on something (`skillpoint.control.closed_on_part`, the robot-side reading).
Skill outcomes, the agent's ``holding`` (which it takes from the outcome) and the ground-truth
reasoner all go through it, so they cannot disagree.

The ground-truth next step has one definition too, the pure `plan_next_step`: the ``oracle`` reasoner
(`SimTruth.next_step_answer`) and the scripted expert's whole task (`ScriptedExpert.task`) follow it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from skillpoint.control import closed_on_part
from skillpoint.sim import constants as C
from skillpoint.sim import predicates as P
from skillpoint.sim.env import GearAssemblyEnv
from skillpoint.types import DecisionContext, ImageName


def gear_key(label: str) -> str | None:
    """The gear key of a part label (``"large gear"`` -> ``"large"``), or None."""
    return next((k for k, g in C.PARTS.items() if g.label == label), None)


@dataclass(frozen=True)
class PlannedStep:
    """One ground-truth step (`plan_next_step`).

    Attributes:
        skill: pick, place, insert or done.
        gear: the gear key it acts on (None for done).
        target: insert: the shaft key; place: the table spot's label, or None when no spot is free.
    """

    skill: Literal["pick", "place", "insert", "done"]
    gear: str | None = None
    target: str | None = None


def plan_next_step(
    gears: Mapping[str, P.GearState],
    assignment: Mapping[str, str],
    held: str | None,
    spots: Mapping[str, Sequence[float]] | None = None,
    under: Mapping[str, str] | None = None,
) -> PlannedStep:
    """The next step towards every part seated on its goal, from where the parts are now (pure).

    A part's goal is *ready* when what is on its goal shaft now is exactly the parts that go under it
    (``under``: lower part -> the part on top of it), each seated at its goal level: a gear waits for
    its spacer ring, and a shaft with anything else on it is taken. Holding a part: insert it on its
    goal shaft when that is ready, else put it down on the first free table spot
    (`predicates.free_spots`). Holding nothing, pick, largest first within the first non-empty group
    of the parts not seated on their goal at their goal level, leaving out any part another part covers:

    1. parts on a wrong shaft whose own goal is ready (taken off, they go straight home);
    2. parts on a wrong shaft, or on their own while it is not ready (a swapped pair, a gear put on
       before its spacer, a spacer on top of its gear: they go to the table);
    3. parts whose goal is ready;
    4. the rest.

    Nothing left to do: done. On a scene where nothing is on a wrong shaft and nothing stacks, this is
    the order the scripted expert always used: the largest gear not seated, then its insert.

    Args:
        gears: part key -> state.
        assignment: part key -> goal shaft key.
        held: the part key in the gripper (the caller's definition of holding), or None.
        spots: table spot label -> (x, y[, z]); None or empty: the task has none.
        under: lower part -> the part that goes on top of it (None: nothing stacks).
    """
    state = _Stacks(gears, assignment, under)
    if held is not None:
        if state.goal_ready(held):
            return PlannedStep("insert", held, assignment[held])
        free = P.free_spots(spots or {}, gears, ignore=held)
        return PlannedStep("place", held, free[0] if free else None)
    todo, on_shafts = state.todo(), state.on_shafts()
    groups = (
        [k for k in on_shafts if state.goal_ready(k)],
        on_shafts,
        [k for k in todo if state.goal_ready(k)],
        todo,
    )
    for group in groups:
        if group:
            return PlannedStep("pick", max(group, key=lambda k: C.PARTS[k].tip_radius))
    return PlannedStep("done")


def sensible_picks(
    gears: Mapping[str, P.GearState], assignment: Mapping[str, str], under: Mapping[str, str] | None = None
) -> list[str]:
    """The parts a pick may sensibly take now (the accepted answers of a pick question).

    Every part not seated on its goal at its goal level and not covered by another part, that sits on
    a shaft it must come off (groups 1-2 of `plan_next_step`) or whose goal is ready (group 3); not a
    part on the table whose goal is taken or waits for a part under it (it would only go down again).
    """
    state = _Stacks(gears, assignment, under)
    on_shafts = state.on_shafts()
    return [k for k in state.todo() if k in on_shafts or state.goal_ready(k)]


class _Stacks:
    """Where the parts are, which are done, and whose goal shaft is ready (`plan_next_step`)."""

    def __init__(
        self,
        gears: Mapping[str, P.GearState],
        assignment: Mapping[str, str],
        under: Mapping[str, str] | None,
    ) -> None:
        self.gears, self.assignment = gears, assignment
        self.under = dict(under or {})
        self.where = {k: P.gear_location(st) for k, st in gears.items()}
        self.done = P.seated_on_goal(gears, assignment, self.under)
        self.below = {upper: lower for lower, upper in self.under.items()}
        hidden = P.covered(gears)
        self._todo = [k for k in assignment if not self.done[k] and k not in hidden]

    def stack_below(self, key: str) -> set[str]:
        """Every part that goes under ``key`` on its goal shaft."""
        out, lower = set(), self.below.get(key)
        while lower is not None and lower not in out:
            out.add(lower)
            lower = self.below.get(lower)
        return out

    def goal_ready(self, key: str) -> bool:
        """On ``key``'s goal shaft are exactly the parts that go under it, each done."""
        goal, needed = self.assignment[key], self.stack_below(key)
        there = {k for k, w in self.where.items() if k != key and w.place == "shaft" and w.shaft == goal}
        return there == needed and all(self.done[k] for k in needed)

    def todo(self) -> list[str]:
        """Parts not seated on their goal at their goal level, and not covered by another part."""
        return list(self._todo)

    def on_shafts(self) -> list[str]:
        """Of `todo`, those on a wrong shaft, or on their own while it is not ready (a stack out of order)."""
        where, goal = self.where, self.assignment
        return [
            k
            for k in self.todo()
            if where[k].place == "shaft" and (where[k].shaft != goal[k] or not self.goal_ready(k))
        ]


class SimTruth:
    """Privileged knowledge of one simulated cell (see the module docstring).

    Args:
        env: the environment; its state is read afresh at every call.
    """

    def __init__(self, env: GearAssemblyEnv) -> None:
        self.env = env

    # ------------------------------------------------------------------ state
    def gear_states(self) -> dict[str, P.GearState]:
        """Pose and finger contacts of every gear."""
        return self.env.gear_states()

    def held_part(self) -> str | None:
        """The gear key held: both pads touch it and the fingers are closed on something."""
        if not closed_on_part(self.env):
            return None
        return self.env.held_gear()

    def held_label(self) -> str | None:
        """The label of the held gear (see `held_part`), or None."""
        key = self.held_part()
        return None if key is None else C.PARTS[key].label

    def task_info(self) -> dict[str, Any]:
        """``is_success`` and per gear: goal shaft, shaft it is on, seated, held, position."""
        return self.env.task_info()

    def task_status(self) -> tuple[bool, dict[str, bool]]:
        """(task success, part label -> seated on its goal) of the current state."""
        info = self.env.task_info()
        return bool(info["is_success"]), {g["label"]: bool(g["seated"]) for g in info["gears"].values()}

    # ------------------------------------------------------------------ oracles
    def ground_truth_points(self) -> dict[ImageName, dict[str, tuple[float, float]]]:
        """Pixel of every part and shaft in each Stage-1 image (the ``oracle`` pointer's table)."""
        return self.env.views.ground_truth_points()

    def part_masks(self, image: str, labels: Sequence[str] = ()) -> dict[str, np.ndarray]:
        """Label -> (H, W) bool visible mask of each part and shaft in a Stage-1 image."""
        return self.env.views.part_masks(image, tuple(labels) or None)

    def true_point(self, label: str) -> np.ndarray:
        """(3,) where a named thing really is now: a part's top, a shaft's tip, a table spot (z = 0)."""
        key = gear_key(label)
        if key is not None and key in self.env.task.gears:
            st = self.env.gear_states()[key]
            return st.pos + st.axis * C.PARTS[key].height
        for shaft in C.SHAFT_KEYS:
            if C.shaft_label(shaft) == label:
                return self.env.shaft_tip(shaft)
        spots = self.env.table_spots()
        if label in spots:
            return spots[label]
        raise KeyError(f"nothing called {label!r} in this scene")

    def answer(self, context: DecisionContext) -> tuple[str, str | None, str | None]:
        """The ground-truth next decision for the agent's context (what it holds, as it knows it)."""
        return self.next_step_answer(context.holding)

    def next_step_answer(self, holding: str | None) -> tuple[str, str | None, str | None]:
        """The ground-truth next decision in labels (the ``oracle`` reasoner's answer).

        Args:
            holding: the label of the part in the gripper, as the agent knows it (`held_label`).

        `plan_next_step` on the true gear states: holding a gear, insert it on its goal shaft, or put
        it down on a free table spot while another gear is on that shaft (without a free spot: insert,
        which fails and says so). Otherwise pick the largest gear not seated on its goal, gears on a
        wrong shaft first (the order the scripted expert uses); when all are seated: done.
        """
        env = self.env
        assert env.layout is not None, "call reset() first"
        held = gear_key(holding) if holding is not None else None
        step = plan_next_step(
            env.gear_states(), env.layout.assignment, held, env.table_spots(), env.layout.under
        )
        if step.skill == "done" or step.gear is None:
            return "done", None, None
        label = C.PARTS[step.gear].label
        if step.skill == "pick":
            return "pick", label, None
        if step.skill == "place" and step.target is not None:
            return "place", label, step.target
        return "insert", label, C.shaft_label(env.layout.assignment[step.gear])
