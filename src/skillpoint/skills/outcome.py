"""Post-conditions that decide whether a skill worked (what the loop reports to the reasoner)."""

from __future__ import annotations

from skillpoint.sim import constants as C
from skillpoint.sim import predicates as P
from skillpoint.sim.env import GearAssemblyEnv

HOLDING_MIN_OPENING_M = 0.002
"""Fingers commanded closed but held apart by at least this much: something is in the gripper (a
hub held in the V-jaws leaves 3.8 mm; closed on nothing, the jaws meet)."""


def gripper_holds_something(env: GearAssemblyEnv) -> bool:
    """Robot-side check (no simulator privilege): closed fingers stopped on an object."""
    return env.gripper_opening() > HOLDING_MIN_OPENING_M and env.held_gear() is not None


def nearest_shaft(xy: tuple[float, float]) -> str:
    """The shaft closest to a point on the plate."""
    return min(C.SHAFT_KEYS, key=lambda k: float(((P.shaft_xy(k) - xy) ** 2).sum()))


def skill_outcome(env: GearAssemblyEnv, skill: str, gear: str | None) -> tuple[bool, str]:
    """Whether ``skill`` achieved its post-condition, and a sentence saying what happened.

    Args:
        env: the env after the skill ran.
        skill: ``pick``, ``place`` or ``insert``.
        gear: the gear the skill acted on (the one held before place/insert), if known.
    """
    states = env.gear_states()
    held = env.held_gear()
    if skill == "pick":
        if held is not None and gripper_holds_something(env):
            return True, f"holding the {C.GEARS[held].label}"
        return False, "the gripper closed on nothing: no part is held"
    if gear is None:
        return False, f"{skill} started with nothing in the gripper"
    label = C.GEARS[gear].label
    st = states[gear]
    if skill == "insert":
        shaft = nearest_shaft(st.pos[:2])
        if P.is_seated(st, shaft) and held != gear:
            return True, f"the {label} is seated on the {C.shaft_label(shaft)}"
        if held == gear:
            return False, f"the {label} is still in the gripper"
        if P.rests_on_top(st, shaft):
            return False, f"the {label} rests on the {C.shaft_label(shaft)} but is not seated"
        return False, f"the {label} is not on a shaft"
    if skill == "place":
        if held != gear and P.tilt_rad(st) < 0.2:
            return True, f"the {label} was put down"
        return False, f"the {label} was not released upright"
    raise ValueError(f"no outcome check for skill {skill!r}")
