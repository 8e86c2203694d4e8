import math

import numpy as np
import pytest

from skillpoint.sim import constants as C
from skillpoint.sim import predicates as P

UP = np.array([0.0, 0.0, 1.0])


def gear_at(x, y, z, axis=UP, held=False):
    return P.GearState(np.array([x, y, z]), np.asarray(axis, float), held, held)


def shaft(key):
    return P.shaft_xy(key)


def test_seated_on_its_shaft():
    x, y = shaft("left")
    g = gear_at(x + 0.0005, y, C.PLATE_TOP_Z - 0.0001)
    assert P.is_seated(g, "left")
    assert P.on_shaft(g) == "left"
    assert P.task_success({"small": g}, {"small": "left"})


def test_seated_on_the_wrong_shaft_is_not_success():
    x, y = shaft("right")
    g = gear_at(x, y, C.PLATE_TOP_Z)
    assert P.is_seated(g, "right")
    assert not P.is_seated(g, "left")
    assert not P.task_success({"small": g}, {"small": "left"})


def test_resting_on_the_tip_is_not_seated():
    x, y = shaft("middle")
    g = gear_at(x + 0.006, y, C.PLATE_TOP_Z + C.SHAFT_HEIGHT)
    assert not P.is_seated(g, "middle")
    assert P.rests_on_top(g, "middle")
    half_way = gear_at(x, y, C.PLATE_TOP_Z + 0.004)
    assert not P.is_seated(half_way, "middle") and P.rests_on_top(half_way, "middle")


def test_tilted_or_off_centre_is_not_seated():
    x, y = shaft("middle")
    tilt = math.radians(8)
    assert not P.is_seated(gear_at(x, y, C.PLATE_TOP_Z, axis=[math.sin(tilt), 0, math.cos(tilt)]), "middle")
    assert not P.is_seated(gear_at(x + 0.004, y, C.PLATE_TOP_Z), "middle")


def test_on_the_table_and_held():
    g = gear_at(0.05, -0.1, 0.0)
    assert P.on_table(g) and P.on_shaft(g) is None and not P.is_held(g)
    assert P.is_held(gear_at(0.05, -0.1, 0.05, held=True))


def test_a_held_gear_does_not_count_until_released():
    x, y = shaft("left")
    held = gear_at(x, y, C.PLATE_TOP_Z, held=True)
    assert not P.task_success({"small": held}, {"small": "left"})


# Hand-computed edges. The middle shaft's axis is at (0.0, 0.1) m and the plate top at z = 0.012 m
# (constants.py: SHAFT_X[1] = 0.0, SHAFT_Y = PLATE_CENTER_XY[1] = 0.1, PLATE_TOP_Z = 2 * 0.006), so a
# gear at (0.0024, 0.1, 0.012) is 2.4 mm off centre and exactly down. The numbers below are written
# out rather than computed from the code under test.
MIDDLE_X, MIDDLE_Y, PLATE_Z = 0.0, 0.1, 0.012


def test_the_hand_computed_geometry_matches_the_cell():
    assert tuple(P.shaft_xy("middle")) == (MIDDLE_X, MIDDLE_Y)
    assert C.PLATE_TOP_Z == PLATE_Z
    assert (P.XY_TOL_M, P.Z_TOL_M) == (0.0025, 0.0015)


@pytest.mark.parametrize(
    ("dx", "dy", "seated"),
    [
        (0.0024, 0.0, True),  # 2.4 mm off in x: inside 2.5 mm
        (0.0026, 0.0, False),  # 2.6 mm: outside
        (0.0, -0.0024, True),
        (0.0, -0.0026, False),
        (0.0015, 0.0019, True),  # |(1.5, 1.9)| = sqrt(5.86) = 2.42 mm: the distance, not each axis
        (0.0015, 0.0021, False),  # |(1.5, 2.1)| = sqrt(6.66) = 2.58 mm, though each axis is < 2.5 mm
    ],
)
def test_centred_within_2_5_mm(dx, dy, seated):
    assert P.is_seated(gear_at(MIDDLE_X + dx, MIDDLE_Y + dy, PLATE_Z), "middle") is seated


@pytest.mark.parametrize(
    ("z", "seated"),
    [
        (0.0134, True),  # 1.4 mm above the plate top: inside 1.5 mm
        (0.0136, False),  # 1.6 mm above: jammed part-way, not down
        (0.0106, True),  # 1.4 mm below (contact penetration): still seated
        (0.0104, False),  # 1.6 mm below: sunk through the plate, not a seated gear
        (0.0, False),  # at table height under the shaft, 12 mm below the plate top
    ],
)
def test_down_within_1_5_mm_above_or_below_the_plate(z, seated):
    assert P.is_seated(gear_at(MIDDLE_X, MIDDLE_Y, z), "middle") is seated


def test_a_gear_sunk_below_the_plate_is_neither_seated_nor_success():
    sunk = gear_at(MIDDLE_X, MIDDLE_Y, PLATE_Z - 0.005)  # 5 mm below the plate top
    assert not P.is_seated(sunk, "middle")
    assert not P.task_success({"small": sunk}, {"small": "middle"})


def _seated(key):
    x, y = shaft(key)
    return gear_at(x, y, C.PLATE_TOP_Z)


ASSIGNMENT = {"small": "left", "medium": "middle", "large": "right"}


def test_task_success_needs_every_assigned_gear_seated():
    gears = {"small": _seated("left"), "medium": _seated("middle"), "large": _seated("right")}
    assert P.task_success(gears, ASSIGNMENT)
    on_table = gear_at(0.05, -0.1, 0.0)
    for missing in ASSIGNMENT:  # two of three seated is not assembled, whichever one is missing
        assert not P.task_success({**gears, missing: on_table}, ASSIGNMENT), missing
    one_seated = {"small": _seated("left"), "medium": on_table, "large": on_table}
    assert not P.task_success(one_seated, ASSIGNMENT)


def test_task_success_fails_on_one_wrong_shaft_one_tip_or_one_held_gear():
    gears = {"small": _seated("left"), "medium": _seated("middle"), "large": _seated("right")}
    swapped = {**gears, "medium": _seated("right"), "large": _seated("middle")}
    assert not P.task_success(swapped, ASSIGNMENT)
    x, y = shaft("right")
    on_tip = {**gears, "large": gear_at(x + 0.006, y, C.PLATE_TOP_Z + C.SHAFT_HEIGHT)}
    assert not P.task_success(on_tip, ASSIGNMENT)
    still_held = {**gears, "small": gear_at(*shaft("left"), C.PLATE_TOP_Z, held=True)}
    assert not P.task_success(still_held, ASSIGNMENT)


# --- where a gear is, wrong shafts, free spots (hand-built states) ------------------------------


def test_gear_location_says_shaft_table_held_or_loose():
    assert P.gear_location(_seated("left")) == P.GearLocation("shaft", "left", seated=True)
    x, y = shaft("middle")
    on_tip = gear_at(x + 0.006, y, C.PLATE_TOP_Z + C.SHAFT_HEIGHT)
    assert P.gear_location(on_tip) == P.GearLocation("shaft", "middle", seated=False)
    assert P.gear_location(gear_at(0.05, -0.1, 0.0)) == P.GearLocation("table")
    assert P.gear_location(gear_at(*shaft("left"), C.PLATE_TOP_Z, held=True)) == P.GearLocation("held")
    # Flat on the plate 20 mm beside the middle shaft: neither on a shaft nor on the table.
    assert P.gear_location(gear_at(x + 0.02, y, C.PLATE_TOP_Z)) == P.GearLocation("loose")


def test_a_gear_on_a_wrong_shaft_is_named_and_fails_the_task():
    gears = {"small": _seated("left"), "medium": _seated("right"), "large": gear_at(0.05, -0.1, 0.0)}
    assert P.wrong_shafts(gears, ASSIGNMENT) == {"medium": "right"}
    assert not P.task_success(gears, ASSIGNMENT)


def test_a_gear_knocked_off_its_shaft_is_on_the_table_and_fails_the_task():
    gears = {"small": _seated("left"), "medium": _seated("middle"), "large": gear_at(-0.1, -0.08, 0.0)}
    assert P.gear_location(gears["large"]).place == "table"
    assert P.wrong_shafts(gears, ASSIGNMENT) == {}
    assert not P.task_success(gears, ASSIGNMENT)


def test_a_swapped_pair_is_two_wrong_shafts():
    gears = {"small": _seated("left"), "medium": _seated("right"), "large": _seated("middle")}
    assert P.wrong_shafts(gears, ASSIGNMENT) == {"medium": "right", "large": "middle"}
    assert not P.task_success(gears, ASSIGNMENT)
    resting = {**gears, "large": gear_at(*shaft("middle"), C.PLATE_TOP_Z + 0.005)}  # jammed part-way
    assert P.wrong_shafts(resting, ASSIGNMENT) == {"medium": "right", "large": "middle"}


def test_a_gear_without_a_goal_left_on_a_shaft_fails_the_task():
    gears = {"small": _seated("left"), "medium": _seated("middle")}
    assert P.task_success(gears, {"small": "left"}) is False
    assert P.task_success({"small": _seated("left")}, {"small": "left"}) is True


# A spot at (0.0, -0.1): free when every gear's centre is at least its tip radius + 45 mm away
# (SPOT_CLEARANCE_M = large tip 30 mm + 15 mm). Small gear tip 16 mm: 61 mm.
SPOT = {"table spot A": (0.0, -0.1), "table spot B": (0.15, -0.1)}


@pytest.mark.parametrize(
    ("dx", "free"), [(0.0611, ("table spot A", "table spot B")), (0.0609, ("table spot B",))]
)
def test_a_spot_is_free_beyond_the_gear_radius_plus_45_mm(dx, free):
    assert abs(C.SPOT_CLEARANCE_M - 0.045) < 1e-12
    gears = {"small": gear_at(-dx, -0.1, 0.0)}
    assert P.free_spots(SPOT, gears) == free


def test_held_and_ignored_gears_do_not_take_a_spot():
    assert P.free_spots(SPOT, {"small": gear_at(0.0, -0.1, 0.05, held=True)}) == tuple(SPOT)
    assert P.free_spots(SPOT, {"small": gear_at(0.0, -0.1, 0.0)}, ignore="small") == tuple(SPOT)
    assert P.free_spots(SPOT, {"small": gear_at(0.0, -0.1, 0.0)}) == ("table spot B",)
