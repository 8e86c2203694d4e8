"""`SimTruth`: what the simulator knows and a robot does not, behind one door.

True part poses, which gear the finger pads touch, the true 3-D point of a named thing, the
ground-truth next step, ground-truth pixels and masks. Only oracles (the ``oracle`` pointer and
reasoner), benches, success checks and the scripted expert's set-ups use it; the agent and a learned
skill see the world only through `skillpoint.types.Robot`.

What the gripper holds has one definition, `SimTruth.held_part`: the gear both finger pads touch while
the fingers are closed on something (`skillpoint.control.closed_on_part`, the robot-side reading).
Skill outcomes, the agent's ``holding`` (which it takes from the outcome) and the ground-truth
reasoner all go through it, so they cannot disagree.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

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
        """(3,) where a named thing really is now: a gear's hub top or a shaft's tip."""
        key = gear_key(label)
        if key is not None and key in self.env.task.gears:
            st = self.env.gear_states()[key]
            return st.pos + st.axis * C.GEAR_HEIGHT
        for shaft in C.SHAFT_KEYS:
            if C.shaft_label(shaft) == label:
                return self.env.shaft_tip(shaft)
        raise KeyError(f"nothing called {label!r} in this scene")

    def answer(self, context: DecisionContext) -> tuple[str, str | None, str | None]:
        """The ground-truth next decision for the agent's context (what it holds, as it knows it)."""
        return self.next_step_answer(context.holding)

    def next_step_answer(self, holding: str | None) -> tuple[str, str | None, str | None]:
        """The ground-truth next decision in labels (the ``oracle`` reasoner's answer).

        Args:
            holding: the label of the part in the gripper, as the agent knows it (`held_label`).

        Holding a gear: insert it on its goal shaft. Otherwise pick the largest gear not yet seated on
        its goal shaft (the order the scripted expert uses); when all are seated: done.
        """
        env = self.env
        assert env.layout is not None, "call reset() first"
        held = gear_key(holding) if holding is not None else None
        if held is not None:
            return "insert", C.GEARS[held].label, C.shaft_label(env.layout.assignment[held])
        info = env.task_info()
        todo = [k for k, g in info["gears"].items() if not g["seated"]]
        if not todo:
            return "done", None, None
        gear = max(todo, key=lambda k: C.GEARS[k].tip_radius)
        return "pick", C.GEARS[gear].label, None
