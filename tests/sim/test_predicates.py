import math

import numpy as np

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
