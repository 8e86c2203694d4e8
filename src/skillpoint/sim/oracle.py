"""`SimTruth`: what the simulator knows and a robot does not, behind one door.

True part poses, which gear the finger pads touch, the true 3-D point of a named thing, the
ground-truth next step, ground-truth pixels and masks. Only oracles (the ``oracle`` pointer and
reasoner), benches, success checks and the scripted expert's set-ups use it; the agent and a learned
skill see the world only through `skillpoint.types.Robot`.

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
from skillpoint.sim.views import ground_truth_points, part_masks
from skillpoint.types import DecisionContext, ImageName


def gear_key(label: str) -> str | None:
    """The gear key of a part label (``"large gear"`` -> ``"large"``), or None."""
    return next((k for k, g in C.GEARS.items() if g.label == label), None)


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
) -> PlannedStep:
    """The next step towards every gear seated on its goal, from where the gears are now (pure).

    Holding a gear: insert it on its goal shaft if no other gear is on that shaft, else put it down on
    the first free table spot (`predicates.free_spots`). Holding nothing, pick, largest first within
    the first non-empty group of the gears not seated on their goal:

    1. gears on a wrong shaft whose own goal is free (taken off, they go straight home);
    2. gears on a wrong shaft (their goal is taken, as in a swapped pair: they go to the table);
    3. gears whose goal shaft is free (no other gear on it);
    4. the rest.

    Nothing left to do: done. On a scene where nothing is on a wrong shaft this is the order the
    scripted expert always used: the largest gear not seated, then its insert.

    Args:
        gears: gear key -> state.
        assignment: gear key -> goal shaft key.
        held: the gear key in the gripper (the caller's definition of holding), or None.
        spots: table spot label -> (x, y[, z]); None or empty: the task has none.
    """
    where = {k: P.gear_location(st) for k, st in gears.items()}

    def goal_free(key: str) -> bool:
        goal = assignment[key]
        return not any(w.place == "shaft" and w.shaft == goal for k, w in where.items() if k != key)

    if held is not None:
        if goal_free(held):
            return PlannedStep("insert", held, assignment[held])
        free = P.free_spots(spots or {}, gears, ignore=held)
        return PlannedStep("place", held, free[0] if free else None)
    todo = [k for k in assignment if not P.is_seated(gears[k], assignment[k])]
    wrong = [k for k in todo if where[k].place == "shaft" and where[k].shaft != assignment[k]]
    groups = ([k for k in wrong if goal_free(k)], wrong, [k for k in todo if goal_free(k)], todo)
    for group in groups:
        if group:
            return PlannedStep("pick", max(group, key=lambda k: C.GEARS[k].tip_radius))
    return PlannedStep("done")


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
        return None if key is None else C.GEARS[key].label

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
        return ground_truth_points(self.env)

    def part_masks(self, image: str, labels: Sequence[str] = ()) -> dict[str, np.ndarray]:
        """Label -> (H, W) bool visible mask of each part and shaft in a Stage-1 image."""
        return part_masks(self.env, image, tuple(labels) or None)

    def true_point(self, label: str) -> np.ndarray:
        """(3,) where a named thing really is now: a gear's hub top, a shaft's tip, a table spot (z = 0)."""
        key = gear_key(label)
        if key is not None and key in self.env.task.gears:
            st = self.env.gear_states()[key]
            return st.pos + st.axis * C.GEAR_HEIGHT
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
        step = plan_next_step(env.gear_states(), env.layout.assignment, held, env.table_spots())
        if step.skill == "done" or step.gear is None:
            return "done", None, None
        label = C.GEARS[step.gear].label
        if step.skill == "pick":
            return "pick", label, None
        if step.skill == "place" and step.target is not None:
            return "place", label, step.target
        return "insert", label, C.shaft_label(env.layout.assignment[step.gear])
