"""Success predicates as pure functions of part poses and contacts.

A gear is *seated* on a shaft when its bore axis is within ``xy_tol_m`` of the shaft axis, its bottom
face is within ``z_tol_m`` of the plate top (fully down), and it is not tilted. A gear resting on a shaft's
tip, or on the wrong shaft, is not seated on its goal. Thresholds follow Isaac Lab Factory (xy error
< 2.5 mm) and allow 1.5 mm in height, about three times the contact penetration.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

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


def is_seated(gear: GearState, shaft: str, xy_tol_m: float = XY_TOL_M, z_tol_m: float = Z_TOL_M) -> bool:
    """The gear is fully down on ``shaft``: centred, bottom face on the plate, upright."""
    centred = np.linalg.norm(gear.pos[:2] - shaft_xy(shaft)) <= xy_tol_m
    down = abs(gear.pos[2] - C.PLATE_TOP_Z) <= z_tol_m
    return bool(centred and down and tilt_rad(gear) <= TILT_TOL_RAD)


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


def task_success(gears: Mapping[str, GearState], assignment: Mapping[str, str]) -> bool:
    """Every assigned gear is seated on its goal shaft and released."""
    return all(is_seated(gears[g], s) and not is_held(gears[g]) for g, s in assignment.items())
