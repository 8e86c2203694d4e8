"""Scripted skills: the expert acting locally from wherever Move left the gripper (a baseline).

Like a learned policy, a scripted skill only acts near the gripper: pick grasps the gear nearest the
tool centre point (within `REACH_M`), insert aligns the held gear to the nearest shaft (within
`REACH_M`), place lowers the held gear where it is. It reads the simulator's true poses to do so,
which makes it the upper bound on execution, never a stand-in for a learned skill.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from itertools import chain, repeat

import numpy as np

from skillpoint.control import StepCallback
from skillpoint.errors import ConfigError
from skillpoint.robot import Robot
from skillpoint.sim import constants as C
from skillpoint.sim import predicates as P
from skillpoint.sim.env import GearAssemblyEnv
from skillpoint.sim.expert import CLOSE, OPEN, ScriptedExpert
from skillpoint.skills.base import SkillRun, execute
from skillpoint.skills.outcome import nearest_shaft
from skillpoint.skills.spec import get_skill_spec

REACH_M = 0.035
"""How far from the gripper a scripted skill will look for its gear or shaft (a few cm of Move error)."""


def expert_actions(
    env: GearAssemblyEnv, skill: str, aim_offset_m: np.ndarray | tuple[float, float] = (0.0, 0.0)
) -> Iterator[np.ndarray]:
    """The expert's actions for ``skill`` from the current state, acting on what is nearest.

    ``aim_offset_m``: an insert aims the bore this far off the shaft (it is then blocked on the tip
    and searches for the shaft; `skillpoint.sim.expert.ScriptedExpert.insert`).
    """
    expert = ScriptedExpert(env)
    tcp = env.tcp_pose()
    held = env.held_gear()
    if skill == "pick":
        states = env.gear_states()
        hidden = P.covered(states)  # a spacer ring under its gear cannot be grasped
        near = [
            k
            for k, st in states.items()
            if k not in hidden and np.linalg.norm(st.pos[:2] - tcp[:2]) < REACH_M
        ]
        if not near:
            return expert.hold(8, CLOSE)
        gear = min(near, key=lambda k: np.linalg.norm(states[k].pos[:2] - tcp[:2]))
        return expert.pick(gear)
    if skill == "insert":
        shaft = nearest_shaft(tcp[:2])
        if held is None or np.linalg.norm(P.shaft_xy(shaft) - tcp[:2]) > REACH_M:
            return chain(expert.hold(2, CLOSE if held else OPEN), expert.hold(6, OPEN))
        return expert.insert(held, shaft, tuple(aim_offset_m))
    if skill == "place":
        if held is None:
            return expert.hold(6, OPEN)
        on_plate = abs(tcp[1] - C.PLATE_CENTER_XY[1]) < C.PLATE_HALF[1] and abs(tcp[0]) < C.PLATE_HALF[0]
        return expert.place(held, tcp[:2], surface_z=C.PLATE_TOP_Z if on_plate else 0.0)
    raise ValueError(f"no scripted skill {skill!r}")


def padded(actions: Iterator[np.ndarray], steps: int, env: GearAssemblyEnv) -> Iterator[np.ndarray]:
    """Exactly ``steps`` actions: the skill's, then holding still with the last gripper command."""
    last = np.zeros(5, np.float32)
    last[4] = CLOSE if env.held_gear() is not None else OPEN
    n = 0
    for a in actions:
        if n == steps:
            return
        last = a
        n += 1
        yield a
    hold = np.zeros(5, np.float32)
    hold[4] = last[4]
    yield from (hold.copy() for _ in repeat(None, steps - n))


@dataclass
class ScriptedSkill:
    """A primitive executed by the scripted expert for the primitive's fixed number of steps.

    It needs the simulator itself (it reads true part poses): a baseline, never a learned skill.
    """

    name: str

    def run(self, robot: Robot, on_step: StepCallback | None = None) -> SkillRun:
        """Run the expert locally, padded to the skill's step count.

        Raises:
            ConfigError: ``robot`` is not the simulator.
        """
        sim = getattr(robot, "unwrapped", robot)  # the env behind a wrapper (a cell file, photos)
        if not isinstance(sim, GearAssemblyEnv):
            raise ConfigError("scripted skills read the simulator's true state: they run in simulation only")
        spec = get_skill_spec(self.name)
        return execute(sim, padded(expert_actions(sim, self.name), spec.steps, sim), on_step)
