"""Where a primitive's episode starts: the state the loop hands over to the skill after Move.

Demonstrations, skill evaluation and the benchmarks start each primitive the same way: a scene with
0-2 gears already assembled (by the expert, through the actions), the gripper holding what the skill
needs, then Move to the true target point plus the skill's z-offset plus noise. The noise stands for
the error of locating a marker from a VLM's point and depth, and is what the policy must correct.

A start *kind* says what the loop left the part in (`START_KINDS`), the situations the loop meets
besides a gear lying on the table:

- ``handover`` (every skill): the part as the task's scene draws it (a pick: on the table).
- ``seated`` (pick): the gear seated on another gear's shaft (what a misplaced scene or a confused
  insert leaves).
- ``tip`` (pick): the gear dropped on a shaft's tip off its axis, resting on the tip or tilted
  against it (a misaligned insert that let go).
- ``beside`` (pick): the gear put down a few millimetres from something: on the base plate beside
  a shaft, or on the table beside another part.
- ``offcentre`` (insert): the held gear grasped with the fingers aimed up to 3 mm off its hub's axis.
- ``crowded`` (place): the spot to put the gear down on lies a few millimetres from another part.

The set-ups of ``seated``, ``tip`` and ``beside`` put the gear there directly
(`GearAssemblyEnv.set_gear_pose`, a privileged set-up that is never recorded); the rest go through
the expert's actions.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np

from skillpoint.control import drive, hold
from skillpoint.errors import ConfigError
from skillpoint.sim import constants as C
from skillpoint.sim import predicates as P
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

    @classmethod
    def parse(cls, text: str) -> HandoverNoise:
        """``"MM,DEG"`` (e.g. ``"20,10"``: +-20 mm in x and y, +-10 deg yaw; z keeps its +-1 cm).

        Raises:
            ValueError: not two numbers, or out of range.
        """
        parts = text.split(",")
        try:
            mm, deg = (float(p) for p in parts)
        except ValueError:
            raise ValueError(f"noise is MM,DEG (e.g. 20,10), got {text!r}") from None
        return cls(xy_m=mm / 1000.0, yaw_rad=math.radians(deg))

    def label(self) -> str:
        """``+-20 mm / +-10 deg``."""
        return f"+-{self.xy_m * 1000:g} mm / +-{math.degrees(self.yaw_rad):g} deg"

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
        kind: the start kind (`START_KINDS`).
    """

    skill: str
    gear: str
    target: np.ndarray
    pose: np.ndarray
    pre_assembled: tuple[str, ...]
    kind: str = "handover"


GRASP_JITTER_M = (0.002, 0.006)
"""A held gear's grasp height in a place/insert episode varies from 2 mm lower to 6 mm higher than the
expert's nominal grasp (learned picks close within about that range)."""


StartKind = Literal["handover", "seated", "tip", "beside", "offcentre", "crowded"]
START_KINDS: dict[str, tuple[str, ...]] = {
    "pick": ("handover", "seated", "tip", "beside"),
    "insert": ("handover", "offcentre"),
    "place": ("handover", "crowded"),
}
"""Primitive -> the start kinds it is demonstrated and evaluated from (the module docstring)."""

OFFCENTRE_M = 0.003
"""``offcentre``: the fingers close aimed up to this far off the hub's axis."""
TIP_OFFSET_M = (0.005, 0.009)
"""``tip``: the bore is dropped this far (min, max) off the shaft's axis, beyond what its chamfer
guides down."""
TIP_MAX_TILT_RAD = math.radians(60.0)
"""``tip``: a gear tilted more than this has fallen over, not come to rest leaning on the tip (a gear
leaning on a tip, its rim on the plate, is tilted 30-50 deg)."""
NEAR_GAP_M = (0.005, 0.012)
"""``beside`` and ``crowded``: rim-to-rim gap (min, max) to the neighbouring part or plate edge (a
``crowded`` spot keeps `PLACE_SLACK_M` more: the gear may sit that far off-centre in the fingers)."""
PLACE_SLACK_M = 0.004
FINGER_CLEAR_M = C.FINGER_MAX + 2 * C.FINGER_HALF[1] + 0.008
"""How far from a part's axis a shaft or the base plate's edge must stay for the open fingers to
reach down beside it (a finger reaches `constants.FINGER_MAX` out and is 4 mm thick; 8 mm for the
grasp's own error)."""


def check_start_kind(skill: str, kind: str) -> None:
    """Raise `ConfigError` unless ``kind`` is a start kind of ``skill`` (`START_KINDS`)."""
    if kind not in get_args(StartKind):
        raise ConfigError(f"unknown start kind {kind!r}; valid: {', '.join(get_args(StartKind))}")
    if kind not in START_KINDS.get(skill, ("handover",)):
        valid = ", ".join(START_KINDS.get(skill, ("handover",)))
        raise ConfigError(f"{skill} has no {kind!r} start; its kinds: {valid}")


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


def _on_table(st: P.GearState) -> bool:
    return bool(st.pos[2] < 0.005)


def _clear_of_parts(states: Mapping[str, P.GearState], gear: str, point: np.ndarray, gap_m: float) -> bool:
    """Whether ``gear`` put down with its bottom face at ``point`` is clear of the cell.

    Clear: ``gap_m`` rim to rim from every other part and from every shaft, and wholly on the surface
    under it (the base plate, or the table in front of it within a few centimetres of where parts
    start).
    """
    r, xy = C.PARTS[gear].tip_radius, np.asarray(point[:2], float)
    plate = np.asarray(C.PLATE_CENTER_XY)
    if point[2] > 0.5 * C.PLATE_TOP_Z:  # on the plate: wholly on its top
        if np.any(np.abs(xy - plate) + r > np.asarray(C.PLATE_HALF[:2])):
            return False
    else:
        lo, hi = np.asarray(C.SPAWN_LOW) - 0.03 + r, np.asarray(C.SPAWN_HIGH) + 0.06 - r
        if np.any(xy < lo) or np.any(xy > hi):
            return False
        reach = max(r, FINGER_CLEAR_M)  # the plate's edge stands above the grasp too
        if xy[1] + reach > plate[1] - C.PLATE_HALF[1] and abs(xy[0] - plate[0]) < C.PLATE_HALF[0] + reach:
            return False
    shaft_clear = max(r + C.SHAFT_RADIUS + gap_m, FINGER_CLEAR_M)  # the shaft stands above the grasp
    if any(np.linalg.norm(P.shaft_xy(s) - xy) < shaft_clear for s in C.SHAFT_KEYS):
        return False
    return all(
        np.linalg.norm(st.pos[:2] - xy) >= r + C.PARTS[k].tip_radius + gap_m
        for k, st in states.items()
        if k != gear
    )


def _near_point(
    env: GearAssemblyEnv, gear: str, rng: np.random.Generator, plate: bool, slack_m: float = 0.0
) -> np.ndarray:
    """Where ``gear`` is put down a few millimetres (`NEAR_GAP_M`) from something.

    With ``plate``, on the base plate beside a shaft (where there is room); else on the table beside
    another part on the table, or beside the plate's front edge when no part is on the table.
    """
    r = C.PARTS[gear].tip_radius
    states = env.gear_states()
    neighbours = [k for k, st in states.items() if k != gear and _on_table(st)]
    for attempt in range(300):
        on_plate = plate and attempt < 150  # no room on the plate: beside a part on the table
        gap, angle = rng.uniform(*NEAR_GAP_M) + slack_m, rng.uniform(0, 2 * np.pi)
        towards = np.array([np.cos(angle), np.sin(angle)])
        if on_plate:
            shaft = C.SHAFT_KEYS[int(rng.integers(len(C.SHAFT_KEYS)))]
            point = np.array([*(P.shaft_xy(shaft) + (r + C.SHAFT_RADIUS + gap) * towards), C.PLATE_TOP_Z])
        elif neighbours:
            other = neighbours[int(rng.integers(len(neighbours)))]
            point = np.array(
                [*(states[other].pos[:2] + (r + C.PARTS[other].tip_radius + gap) * towards), 0.0]
            )
        else:
            x = rng.uniform(-C.PLATE_HALF[0], C.PLATE_HALF[0])
            point = np.array([x, C.PLATE_CENTER_XY[1] - C.PLATE_HALF[1] - max(r, FINGER_CLEAR_M) - gap, 0.0])
        if _clear_of_parts(states, gear, point, NEAR_GAP_M[0] + slack_m - 1e-4):
            return point
    raise HandoverError(f"no room for the {gear} gear beside another part")


def _free_shafts(env: GearAssemblyEnv, gear: str) -> list[str]:
    """Shafts no other part is on or over."""
    taken = {P.on_shaft(st, C.GEARS["large"].tip_radius) for k, st in env.gear_states().items() if k != gear}
    return [s for s in C.SHAFT_KEYS if s not in taken]


def _leave_gear(env: GearAssemblyEnv, gear: str, kind: str, rng: np.random.Generator) -> None:
    """Put ``gear`` where a ``seated``, ``tip`` or ``beside`` pick starts (the module docstring)."""
    assert env.layout is not None
    own = env.layout.assignment[gear]
    yaw = float(rng.uniform(-np.pi, np.pi))
    if kind == "seated":
        shafts = [s for s in _free_shafts(env, gear) if s != own]
        if not shafts:
            raise HandoverError(f"no free shaft other than the {gear} gear's own to seat it on")
        shaft = shafts[int(rng.integers(len(shafts)))]
        env.set_gear_pose(gear, (*P.shaft_xy(shaft), C.PLATE_TOP_Z), yaw)
        if P.seated_on(env.gear_states(), gear) != shaft:
            raise HandoverError(f"the {gear} gear did not seat on the {shaft} shaft")
        return
    if kind == "tip":
        shafts = _free_shafts(env, gear)
        if not shafts:
            raise HandoverError(f"no free shaft to drop the {gear} gear on")
        shaft = shafts[int(rng.integers(len(shafts)))]
        angle, off = rng.uniform(0, 2 * np.pi), rng.uniform(*TIP_OFFSET_M)
        xy = P.shaft_xy(shaft) + off * np.array([np.cos(angle), np.sin(angle)])
        env.set_gear_pose(gear, (*xy, C.PLATE_TOP_Z + C.SHAFT_HEIGHT + 0.001), yaw)
        drive(env, hold(10, OPEN))  # let it come to rest on the tip or against the shaft
        st = env.gear_states()[gear]
        if P.seated_on(env.gear_states(), gear) is not None or _on_table(st):
            raise HandoverError(f"the {gear} gear dropped off the {shaft} shaft's tip")
        if P.tilt_rad(st) > TIP_MAX_TILT_RAD:
            raise HandoverError(f"the {gear} gear fell over on the {shaft} shaft's tip")
        return
    if kind == "beside":
        point = _near_point(env, gear, rng, plate=bool(rng.random() < 0.5))
        env.set_gear_pose(gear, tuple(point), yaw)
        if P.tilt_rad(env.gear_states()[gear]) > P.TILT_TOL_RAD:
            raise HandoverError(f"the {gear} gear did not come to rest flat beside the other part")
        return
    raise ValueError(f"no pick set-up for start kind {kind!r}")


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
    kind: str = "handover",
) -> SkillStart:
    """Set up a ``skill`` episode in a freshly reset ``env`` (see the module docstring).

    Rendering is switched off while setting up (nothing of it is recorded); take the skill's first
    observation afterwards with ``env.policy_observation()``. A ``handover`` start draws from ``rng``
    exactly as it did before start kinds existed, so its seeds keep their scenes.

    Raises:
        HandoverError: the set-up could not be done on this scene (the seed is skipped).
        ConfigError: ``kind`` is not one of ``skill``'s start kinds.
    """
    assert env.layout is not None, "reset the env first"
    if skill in START_KINDS:
        check_start_kind(skill, kind)
    expert = ScriptedExpert(env)
    gears = list(env.layout.assignment)
    rendering = env.render_policy_cameras
    env.render_policy_cameras = False
    try:
        order = list(rng.permutation(gears))
        gear = order[0]
        n_pre = int(rng.integers(0, min(max_pre_assembled, len(gears) - 1) + 1))
        if kind == "seated":  # a shaft other than its own must stay free
            n_pre = min(n_pre, len(gears) - 2)
        pre = tuple(order[1 : 1 + n_pre])
        for other in pre:
            _assemble(env, expert, other)
        drive(env, expert.init())
        yaw = env.tcp_pose()[3]
        if skill == "pick":
            if kind != "handover":
                _leave_gear(env, gear, kind, rng)
            st = env.gear_states()[gear]
            target = st.pos + st.axis * C.PARTS[gear].height
        else:
            # Grasp a little high or low on the hub, as a learned pick does, so that place and insert
            # demonstrations show how to handle the gear wherever it sits in the fingers.
            grasp_dz = float(rng.uniform(-GRASP_JITTER_M[0], GRASP_JITTER_M[1]))
            grasp_dxy = (0.0, 0.0)
            if kind == "offcentre":
                angle, off = rng.uniform(0, 2 * np.pi), rng.uniform(0, OFFCENTRE_M)
                grasp_dxy = (off * np.cos(angle), off * np.sin(angle))
            drive(env, expert.move_to(expert.pick_hover(gear), grip=OPEN))
            drive(env, expert.pick(gear, grasp_dz, grasp_dxy))
            if SimTruth(env).held_part() is None:
                raise HandoverError(f"expert failed to pick the {gear} gear")
            if skill == "insert":
                target = env.shaft_tip(env.layout.assignment[gear])
            elif skill == "place":
                if kind == "crowded":
                    target = _near_point(env, gear, rng, plate=False, slack_m=PLACE_SLACK_M)
                else:
                    target = _free_table_point(env, rng, C.PARTS[gear].tip_radius)
            else:
                raise ValueError(f"no handover for skill {skill!r}; valid: pick, place, insert")
        pose = approach_pose(skill, target, yaw) + noise.sample(rng)
        move(env, pose, grip=CLOSE if env.held_gear() is not None else OPEN)
        return SkillStart(skill, gear, np.asarray(target, float), pose, pre, kind)
    finally:
        env.render_policy_cameras = rendering
