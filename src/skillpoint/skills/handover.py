"""Where a primitive's episode starts: the state the loop hands over to the skill after Move.

Demonstrations, skill evaluation and the benchmarks start each primitive the same way: a scene with
0-2 gears already assembled (by the expert, through the actions), the gripper holding what the skill
needs, then Move to the true target point plus the skill's z-offset plus noise. The noise stands for
the error of locating a marker from a VLM's point and depth, and is what the policy must correct.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from skillpoint.control import drive
from skillpoint.sim import constants as C
from skillpoint.sim.env import GearAssemblyEnv
from skillpoint.sim.expert import CLOSE, OPEN, ScriptedExpert
from skillpoint.sim.oracle import SimTruth
from skillpoint.skills.move import approach_pose, move


@dataclass(frozen=True)
class HandoverNoise:
    """Uniform noise added to the Move target of a skill episode.

    Attributes:
        xy_m: +- range in x and in y.
        z_m: +- range in z.
        yaw_rad: +- range in yaw.
    """

    xy_m: float = 0.02
    z_m: float = 0.01
    yaw_rad: float = math.radians(5.0)

    def __post_init__(self) -> None:
        if not (0 <= self.xy_m <= 0.05 and 0 <= self.z_m <= 0.03 and 0 <= self.yaw_rad <= 0.5):
            raise ValueError(f"noise out of range (xy <= 5 cm, z <= 3 cm, yaw <= 0.5 rad): {self}")

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        """(4,) offset for x, y, z, yaw."""
        return rng.uniform(-1, 1, 4) * np.array([self.xy_m, self.xy_m, self.z_m, self.yaw_rad])


@dataclass(frozen=True)
class SkillStart:
    """The situation a skill episode starts from.

    Attributes:
        skill: the primitive.
        gear: the gear it acts on.
        target: (3,) the true target point (hub top, shaft tip or table point).
        pose: (4,) the noisy pose Move went to.
        pre_assembled: gears the expert assembled before the episode.
    """

    skill: str
    gear: str
    target: np.ndarray
    pose: np.ndarray
    pre_assembled: tuple[str, ...]


GRASP_JITTER_M = (0.002, 0.006)
"""A held gear's grasp height in a place/insert episode varies from 2 mm lower to 6 mm higher than the
expert's nominal grasp (learned picks close within about that range)."""


class HandoverError(RuntimeError):
    """The expert failed while setting up a skill episode (the episode is skipped, not recorded)."""


def _assemble(env: GearAssemblyEnv, expert: ScriptedExpert, gear: str) -> None:
    assert env.layout is not None
    shaft = env.layout.assignment[gear]
    # The insert hover is taken before the pick, at the nominal grasp height (as the recorded
    # demonstrations were set up; the expert's descent corrects the few millimetres).
    pick_hover, insert_hover = expert.pick_hover(gear), expert.insert_hover(shaft)
    drive(env, expert.move_to(pick_hover, grip=OPEN))
    drive(env, expert.pick(gear))
    drive(env, expert.move_to(insert_hover, grip=CLOSE))
    drive(env, expert.insert(gear, shaft))
    if not env.task_info()["gears"][gear]["seated"]:
        raise HandoverError(f"expert failed to pre-assemble the {gear} gear")


def _free_table_point(env: GearAssemblyEnv, rng: np.random.Generator, radius: float) -> np.ndarray:
    states = env.gear_states()
    lo, hi = np.asarray(C.SPAWN_LOW) + radius, np.asarray(C.SPAWN_HIGH) - radius
    for _ in range(500):
        xy = rng.uniform(lo, hi)
        if all(
            np.linalg.norm(st.pos[:2] - xy) > radius + C.PARTS[k].tip_radius + 0.01
            for k, st in states.items()
        ):
            return np.array([*xy, 0.0])
    raise HandoverError("no free table point to place on")


def start_skill(
    env: GearAssemblyEnv,
    skill: str,
    rng: np.random.Generator,
    noise: HandoverNoise,
    max_pre_assembled: int = 2,
) -> SkillStart:
    """Set up a ``skill`` episode in a freshly reset ``env`` (see the module docstring).

    Rendering is switched off while setting up (nothing of it is recorded); take the skill's first
    observation afterwards with ``env.policy_observation()``.
    """
    assert env.layout is not None, "reset the env first"
    expert = ScriptedExpert(env)
    gears = list(env.layout.assignment)
    rendering = env.render_policy_cameras
    env.render_policy_cameras = False
    try:
        order = list(rng.permutation(gears))
        gear = order[0]
        n_pre = int(rng.integers(0, min(max_pre_assembled, len(gears) - 1) + 1))
        pre = tuple(order[1 : 1 + n_pre])
        for other in pre:
            _assemble(env, expert, other)
        drive(env, expert.init())
        yaw = env.tcp_pose()[3]
        if skill == "pick":
            st = env.gear_states()[gear]
            target = st.pos + st.axis * C.GEAR_HEIGHT
        else:
            # Grasp a little high or low on the hub, as a learned pick does, so that place and insert
            # demonstrations show how to handle the gear wherever it sits in the fingers.
            grasp_dz = float(rng.uniform(-GRASP_JITTER_M[0], GRASP_JITTER_M[1]))
            drive(env, expert.move_to(expert.pick_hover(gear), grip=OPEN))
            drive(env, expert.pick(gear, grasp_dz))
            if SimTruth(env).held_part() is None:
                raise HandoverError(f"expert failed to pick the {gear} gear")
            if skill == "insert":
                target = env.shaft_tip(env.layout.assignment[gear])
            elif skill == "place":
                target = _free_table_point(env, rng, C.PARTS[gear].tip_radius)
            else:
                raise ValueError(f"no handover for skill {skill!r}; valid: pick, place, insert")
        pose = approach_pose(skill, target, yaw) + noise.sample(rng)
        move(env, pose, grip=CLOSE if env.held_gear() is not None else OPEN)
        return SkillStart(skill, gear, np.asarray(target, float), pose, pre)
    finally:
        env.render_policy_cameras = rendering
