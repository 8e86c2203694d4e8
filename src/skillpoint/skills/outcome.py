"""Did a skill work, by the simulator's truth? Its post-condition checks (`skill_outcome`, `SimJudge`).

The checks read the true part poses and which gear the finger pads touch through
`skillpoint.sim.oracle.SimTruth`: the benches' scorer and a witness, privileged like the benches.
The loop decides with its own `skillpoint.skills.observed.ObservedJudge` (the robot's observations),
and each episode records both judges' answers per skill, so their agreement is measured.
"""

from __future__ import annotations

import numpy as np

from skillpoint.sim import constants as C
from skillpoint.sim import predicates as P
from skillpoint.sim.oracle import SimTruth, gear_key
from skillpoint.skills.base import Evidence, SkillOutcome


def nearest_shaft(xy: tuple[float, float]) -> str:
    """The shaft closest to a point on the plate."""
    return min(C.SHAFT_KEYS, key=lambda k: float(((P.shaft_xy(k) - xy) ** 2).sum()))


def _label(key: str | None) -> str | None:
    return None if key is None else C.PARTS[key].label


PLACE_TOL_M = 0.02
"""A placed part must lie within this of the place target (a table spot), horizontally."""


def skill_outcome(
    truth: SimTruth,
    skill: str,
    intended: str | None = None,
    held_before: str | None = None,
    target: str | None = None,
) -> SkillOutcome:
    """Whether ``skill`` achieved its post-condition, a sentence saying what happened, and what is held.

    Args:
        truth: the simulator after the skill ran.
        skill: ``pick``, ``place`` or ``insert``.
        intended: the label of the part a pick was meant to grasp (None: any part counts).
        held_before: the label of the part held when a place or insert started.
        target: the label of the place target (a table spot); a place must end on the table near it.
    """
    held = truth.held_part()
    holding = _label(held)
    if skill == "pick":
        if held is None:
            return SkillOutcome(False, "the gripper closed on nothing: no part is held", None)
        if intended is not None and held != gear_key(intended):
            return SkillOutcome(
                False, f"grasped the {holding} instead of the {intended}: the {holding} is held", holding
            )
        return SkillOutcome(True, f"holding the {holding}", holding)
    gear = gear_key(held_before) if held_before is not None else None
    if gear is None:
        return SkillOutcome(False, f"{skill} started with nothing in the gripper", holding)
    label = C.PARTS[gear].label
    states = truth.gear_states()
    st = states[gear]
    if skill == "insert":
        shaft = nearest_shaft(st.pos[:2])
        where = C.shaft_label(shaft)
        # fully down: on the plate, or on the part below it (a gear on its spacer ring)
        if P.seated_on(states, gear) == shaft and held != gear:
            return SkillOutcome(True, f"the {label} is seated on the {where}", holding, where)
        if held == gear:
            return SkillOutcome(False, f"the {label} is still in the gripper", holding)
        if P.rests_on_top(st, shaft):
            return SkillOutcome(False, f"the {label} rests on the {where} but is not seated", holding, where)
        return SkillOutcome(False, f"the {label} is not on a shaft", holding)
    if skill == "place":
        if held == gear or P.tilt_rad(st) >= 0.2:
            return SkillOutcome(False, f"the {label} was not released upright", holding)
        if not P.on_table(st):
            return SkillOutcome(
                False, f"the {label} was released but is not lying flat on the table", holding
            )
        if target is not None:
            try:
                aim = truth.true_point(target)
            except KeyError:
                aim = None
            if aim is not None and np.linalg.norm(st.pos[:2] - aim[:2]) > PLACE_TOL_M:
                off = np.linalg.norm(st.pos[:2] - aim[:2]) * 100
                return SkillOutcome(
                    False, f"the {label} was put down {off:.0f} cm from the {target}", holding
                )
        return SkillOutcome(
            True, f"the {label} was put down" + (f" on the {target}" if target else ""), holding
        )
    raise ValueError(f"no outcome check for skill {skill!r}")


class SimJudge:
    """The simulator as a judge: skill outcomes and task status from `SimTruth` (privileged).

    The benches' scorer, and a witness beside the loop's own `ObservedJudge`
    (`skillpoint.skills.observed`), whose answers it is compared with; a labelled baseline when it
    decides (``--judge sim``). It ignores the evidence: it reads the simulator's state.

    Args:
        truth: the simulator's privileged view.
    """

    name = "sim"

    def __init__(self, truth: SimTruth) -> None:
        self.truth = truth

    def skill_outcome(
        self,
        skill: str,
        intended: str | None,
        held_before: str | None,
        target: str | None = None,
        evidence: Evidence | None = None,
    ) -> SkillOutcome:
        """`skill_outcome` on the simulator now."""
        return skill_outcome(self.truth, skill, intended, held_before, target)

    def task_status(self, images: object = None, markers: object = None) -> tuple[bool, dict[str, bool]]:
        """(task success, part label -> seated on its goal), from the simulator's state."""
        return self.truth.task_status()


def sim_judge(robot: object) -> SimJudge:
    """The simulator's judge for ``robot``.

    Raises:
        ConfigError: ``robot`` is not the simulator.
    """
    from skillpoint.errors import ConfigError
    from skillpoint.sim.env import GearAssemblyEnv

    if not isinstance(robot, GearAssemblyEnv):
        raise ConfigError("the sim judge reads the simulator's state, and this robot is not the simulator")
    return SimJudge(SimTruth(robot))
