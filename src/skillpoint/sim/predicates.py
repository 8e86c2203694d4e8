"""Success predicates as pure functions of part poses and contacts.

A gear is *seated* on a shaft when its bore axis is within ``xy_tol_m`` of the shaft axis, its bottom
face is within ``z_tol_m`` of the plate top (fully down), and it is not tilted. A gear resting on a shaft's
tip, or on the wrong shaft, is not seated on its goal. Thresholds follow Isaac Lab Factory (xy error
< 2.5 mm) and allow 1.5 mm in height, about three times the contact penetration.

`gear_location` says where a gear is (held, on which shaft, on the table, or loose somewhere else);
`wrong_shafts` lists the gears left on a shaft that is not their goal, which `task_success` refuses.

Parts can stack (``gear-3-stacked``: a spacer ring under a gear). A part's goal *level* is the plate top
plus the heights of the parts under it in the goal (`goal_levels`); it is seated on its goal only at
that level. `seated_on` says which shaft a part is fully down on, on the plate or on the part below it,
and `covered` which parts have another part above them on a shaft.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from skillpoint.sim import constants as C

XY_TOL_M = 0.0025
Z_TOL_M = 0.0015
TILT_TOL_RAD = math.radians(4.0)


@dataclass(frozen=True, eq=False)
class GearState:
    """What the predicates need to know about one gear.

    Attributes:
        pos: (3,) position of the gear frame (centre of the bottom face).
        axis: (3,) unit vector along the bore (the gear frame's +z).
        left_contact: the left finger pad touches it.
        right_contact: the right finger pad touches it.
    """

    pos: np.ndarray
    axis: np.ndarray
    left_contact: bool = False
    right_contact: bool = False


def shaft_xy(shaft: str) -> np.ndarray:
    """(2,) position of a shaft's axis."""
    return np.array([C.SHAFT_X[C.SHAFT_KEYS.index(shaft)], C.SHAFT_Y])


def tilt_rad(gear: GearState) -> float:
    """Angle between the bore axis and world +z."""
    return float(math.acos(np.clip(gear.axis[2], -1.0, 1.0)))


def on_shaft(gear: GearState, xy_tol_m: float = XY_TOL_M) -> str | None:
    """The shaft whose axis passes through the bore (within tolerance), or None."""
    for key in C.SHAFT_KEYS:
        if np.linalg.norm(gear.pos[:2] - shaft_xy(key)) <= xy_tol_m:
            return key
    return None


def is_seated(
    gear: GearState,
    shaft: str,
    xy_tol_m: float = XY_TOL_M,
    z_tol_m: float = Z_TOL_M,
    base_z: float = C.PLATE_TOP_Z,
) -> bool:
    """The gear is fully down on ``shaft``: centred, bottom face at ``base_z`` (the plate top), upright."""
    centred = np.linalg.norm(gear.pos[:2] - shaft_xy(shaft)) <= xy_tol_m
    down = abs(gear.pos[2] - base_z) <= z_tol_m
    return bool(centred and down and tilt_rad(gear) <= TILT_TOL_RAD)


def goal_levels(assignment: Mapping[str, str], under: Mapping[str, str] | None = None) -> dict[str, float]:
    """Part key -> the height of its bottom face when seated on its goal, m.

    The plate top, plus the height of every part that goes under it (``under``: lower part -> the part
    that goes on top of it, on the same shaft).
    """
    above = {upper: lower for lower, upper in (under or {}).items()}
    levels = {}
    for key in assignment:
        z, below = C.PLATE_TOP_Z, above.get(key)
        for _ in range(len(assignment)):  # a chain is at most every part long
            if below is None:
                break
            z += C.PARTS[below].height
            below = above.get(below)
        levels[key] = z
    return levels


def seated_on_goal(
    gears: Mapping[str, GearState], assignment: Mapping[str, str], under: Mapping[str, str] | None = None
) -> dict[str, bool]:
    """Part key -> seated on its goal shaft at its goal level (`goal_levels`)."""
    levels = goal_levels(assignment, under)
    return {k: is_seated(gears[k], s, base_z=levels[k]) for k, s in assignment.items()}


def _stack_near(gear: GearState, shaft: str) -> bool:
    return bool(np.linalg.norm(gear.pos[:2] - shaft_xy(shaft)) <= C.GEARS["large"].tip_radius)


def seated_on(gears: Mapping[str, GearState], key: str) -> str | None:
    """The shaft ``key`` is fully down on: on the plate, or on the top face of a spacer seated below it.

    Centred and upright as in `is_seated`; the bottom face within the height tolerance of the plate top
    or of the top of a spacer ring (a part without teeth) that is itself seated on the same shaft. A
    gear on top of another gear is not seated: it rests on it.
    """
    shaft = on_shaft(gears[key])
    if shaft is None:
        return None
    bases = [C.PLATE_TOP_Z]
    seen = {key}
    frontier = [C.PLATE_TOP_Z]
    while frontier:  # the tops of the parts seated on this shaft, bottom up
        z = frontier.pop()
        for other, st in gears.items():
            if other not in seen and C.PARTS[other].teeth == 0 and is_seated(st, shaft, base_z=z):
                seen.add(other)
                top = z + C.PARTS[other].height
                bases.append(top)
                frontier.append(top)
    return shaft if any(is_seated(gears[key], shaft, base_z=z) for z in bases) else None


def covered(gears: Mapping[str, GearState]) -> set[str]:
    """The parts with another part above them on the same shaft (a stack's lower parts).

    A part is covered when another part that is not held sits over the same shaft (within the largest
    gear's radius of its axis) with its bottom face above this part's bottom face.
    """
    out = set()
    for key, st in gears.items():
        shaft = on_shaft(st, xy_tol_m=C.GEARS["large"].tip_radius)
        if shaft is None:
            continue
        if any(
            other != key and not is_held(o) and _stack_near(o, shaft) and o.pos[2] > st.pos[2] + Z_TOL_M
            for other, o in gears.items()
        ):
            out.add(key)
    return out


def rests_on_top(gear: GearState, shaft: str, z_tol_m: float = Z_TOL_M) -> bool:
    """The gear sits over ``shaft`` but not fully down (resting on the tip or jammed part-way)."""
    near = np.linalg.norm(gear.pos[:2] - shaft_xy(shaft)) <= C.GEARS["large"].tip_radius
    return bool(near and gear.pos[2] > C.PLATE_TOP_Z + z_tol_m)


def is_held(gear: GearState) -> bool:
    """Both finger pads touch the gear."""
    return gear.left_contact and gear.right_contact


def on_table(gear: GearState, z_tol_m: float = Z_TOL_M) -> bool:
    """Lying flat on the table top."""
    return abs(gear.pos[2]) <= z_tol_m and tilt_rad(gear) <= TILT_TOL_RAD


Place = Literal["held", "shaft", "table", "loose"]
"""Where a gear is: in the gripper, on (or resting on) a shaft, lying on the table, or anywhere else
(on the plate beside a shaft, on another part, tilted, falling)."""


@dataclass(frozen=True)
class GearLocation:
    """Where one gear is (`gear_location`).

    Attributes:
        place: held, shaft, table or loose.
        shaft: the shaft key when ``place`` is ``shaft``, else None.
        seated: fully down on that shaft (`is_seated`); False when only resting on its tip or part-way.
    """

    place: Place
    shaft: str | None = None
    seated: bool = False


def gear_location(gear: GearState) -> GearLocation:
    """Where a gear is: held (whatever it touches), seated on a shaft, resting on one, on the table, loose.

    A gear both pads touch is held, even while still on a shaft. Otherwise it is on the shaft it is
    seated on, or the nearest one it rests on (`rests_on_top`: over the shaft within the largest gear's
    radius, above the plate top), or on the table (`on_table`), or loose.
    """
    if is_held(gear):
        return GearLocation("held")
    for key in C.SHAFT_KEYS:
        if is_seated(gear, key):
            return GearLocation("shaft", key, seated=True)
    resting = [k for k in C.SHAFT_KEYS if rests_on_top(gear, k)]
    if resting:
        nearest = min(resting, key=lambda k: float(np.linalg.norm(gear.pos[:2] - shaft_xy(k))))
        return GearLocation("shaft", nearest)
    if on_table(gear):
        return GearLocation("table")
    return GearLocation("loose")


def wrong_shafts(gears: Mapping[str, GearState], assignment: Mapping[str, str]) -> dict[str, str]:
    """Gear key -> the shaft it is seated or resting on, for every gear on a shaft that is not its goal.

    A gear without a goal (not in ``assignment``) on any shaft counts too. Held gears are not on a shaft.
    """
    out = {}
    for key, state in gears.items():
        where = gear_location(state)
        if where.place == "shaft" and where.shaft != assignment.get(key):
            assert where.shaft is not None
            out[key] = where.shaft
    return out


def task_success(
    gears: Mapping[str, GearState], assignment: Mapping[str, str], under: Mapping[str, str] | None = None
) -> bool:
    """Every assigned part is seated on its goal at its goal level and released; none on a wrong shaft.

    ``under`` (lower part -> the part on top of it) sets the goal levels (`goal_levels`): a gear whose
    spacer is missing, or a spacer on top of its gear, is not seated on its goal. With every part of
    the scene assigned (all registered tasks), the second half follows from the first; it is spelled
    out so that a part without a goal left on a shaft is a failure too.
    """
    seated = seated_on_goal(gears, assignment, under)
    done = all(seated[g] and not is_held(gears[g]) for g in assignment)
    return done and not wrong_shafts(gears, assignment)


def free_spots(
    spots: Mapping[str, Sequence[float]],
    gears: Mapping[str, GearState],
    ignore: str | None = None,
    clearance_m: float = C.SPOT_CLEARANCE_M,
) -> tuple[str, ...]:
    """The table spots no gear is on or near, in the order given.

    A spot is free when its centre is at least a gear's tip radius plus ``clearance_m`` (room for the
    largest gear and the fingers) from every gear but the held ones and ``ignore``. The distractor is
    not a gear: spots are drawn clear of it at reset, and nothing moves it.

    Args:
        spots: spot label -> (x, y) or (x, y, z).
        gears: gear key -> state.
        ignore: a gear that does not count (the one about to be put down).
        clearance_m: required distance from a gear's rim, metres.
    """
    out = []
    for label, xy in spots.items():
        centre = np.asarray(xy, float)[:2]
        if all(
            np.linalg.norm(st.pos[:2] - centre) >= C.PARTS[key].footprint + clearance_m
            for key, st in gears.items()
            if key != ignore and not is_held(st)
        ):
            out.append(label)
    return tuple(out)
