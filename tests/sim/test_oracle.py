"""The ground-truth next step (`plan_next_step`) on hand-built states."""

import numpy as np

from skillpoint.sim import constants as C
from skillpoint.sim import predicates as P
from skillpoint.sim.oracle import PlannedStep, plan_next_step

ASSIGNMENT = {"small": "left", "medium": "middle", "large": "right"}
SPOTS = {"table spot A": (0.0, -0.1), "table spot B": (0.12, -0.1)}


def seated(shaft):
    return P.GearState(np.array([*P.shaft_xy(shaft), C.PLATE_TOP_Z]), np.array([0.0, 0.0, 1.0]))


def table(x, y=-0.05, held=False):
    return P.GearState(np.array([x, y, 0.08 if held else 0.0]), np.array([0.0, 0.0, 1.0]), held, held)


def test_a_fresh_scene_goes_largest_first_then_inserts_on_the_goal():
    gears = {"small": table(-0.15), "medium": table(-0.05), "large": table(0.1)}
    assert plan_next_step(gears, ASSIGNMENT, None) == PlannedStep("pick", "large")
    held = {**gears, "large": table(0.1, held=True)}
    assert plan_next_step(held, ASSIGNMENT, "large") == PlannedStep("insert", "large", "right")
    done = {"small": seated("left"), "medium": seated("middle"), "large": seated("right")}
    assert plan_next_step(done, ASSIGNMENT, None) == PlannedStep("done")


def test_one_misplaced_gear_is_taken_off_first_and_goes_straight_home():
    # The small gear sits on the middle shaft (the medium's goal); its own left shaft is free.
    gears = {"small": seated("middle"), "medium": table(-0.05), "large": table(0.1)}
    assert plan_next_step(gears, ASSIGNMENT, None, SPOTS) == PlannedStep("pick", "small")
    held = {**gears, "small": table(0.0, held=True)}
    assert plan_next_step(held, ASSIGNMENT, "small", SPOTS) == PlannedStep("insert", "small", "left")


def test_a_swapped_pair_puts_the_larger_down_on_the_first_free_spot_then_the_other_goes_home():
    gears = {"small": table(-0.15), "medium": seated("right"), "large": seated("middle")}
    assert plan_next_step(gears, ASSIGNMENT, None, SPOTS) == PlannedStep("pick", "large")
    held = {**gears, "large": table(0.0, held=True)}
    assert plan_next_step(held, ASSIGNMENT, "large", SPOTS) == PlannedStep("place", "large", "table spot A")
    # Put down on spot A: the medium gear's goal (middle) is free now, the large one's (right) is not.
    down = {**gears, "large": table(0.0, -0.1)}
    assert plan_next_step(down, ASSIGNMENT, None, SPOTS) == PlannedStep("pick", "medium")
    # A gear on spot A takes it: the next place would go to spot B.
    held_small = {**down, "small": table(-0.15, held=True), "medium": seated("right")}
    assert plan_next_step(held_small, {"small": "right"}, "small", SPOTS) == PlannedStep(
        "place", "small", "table spot B"
    )


def test_without_a_free_spot_a_blocked_gear_has_nowhere_to_go():
    gears = {"small": table(-0.15), "medium": seated("right"), "large": table(0.0, held=True)}
    assert plan_next_step(gears, ASSIGNMENT, "large") == PlannedStep("place", "large", None)
