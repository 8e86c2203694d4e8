"""`ObservedJudge`'s verdicts, from depth images of a toy cell rendered by ray casting.

The scenes are the ray-cast cell of `tests/mocks/cell_robot.py` (no simulator), seen by a 128 px
camera nearly straight above the plate, and read by the judge's real depth pipeline
(`skillpoint.perception.cellview`). The numbers the verdicts turn on, from the toy cell's constants:

- the plate (the base the shafts stand on) is at 12 mm, the shaft tips at 32 mm, 20 mm above it;
- every part is 24 mm tall; the gears' radii are 16/23/30 mm;
- the level tolerance is half the smallest height step, kept to [2, 5] mm: the steps are 24 mm (a
  part's height) and 20 mm (tip above plate), half of 20 mm is 10 mm, so 5 mm;
- the fingers are closed on something between 2 mm and 43 mm of opening (`Cell`'s default);
- a placed part must lie within `CellViewConfig.place_tolerance_m` = 20 mm of its spot.

The goal-level tolerance is also tested on hand-built sightings (`test_the_goal_level_...`): a depth
map cannot show a part seated off its level, since the view reads the level with the same tolerance.
"""

from dataclasses import replace

import numpy as np
import pytest

from mocks.cell_robot import Gear, ToyCell, look_at
from skillpoint.perception.cellview import CellView, Sighting
from skillpoint.skills import observed
from skillpoint.skills.base import Evidence, SkillOutcome
from skillpoint.skills.observed import ObservedJudge
from skillpoint.types import SceneImages

SIZE = 128
CAMERA = look_at((0.0, -0.1, 0.6), (0.0, 0.0, 0.0), SIZE)  # 0.6 m up, about 10 degrees off straight down
CELL = ToyCell({k: Gear(k, (0.0, 0.0)) for k in ("small gear", "medium gear", "large gear")}, {}).cell()
MIDDLE = (0.0, 0.10)  # the middle shaft's axis
PLATE_Z, TIP_Z = 0.012, 0.032
MET, ON_A_HUB, OPEN = 0.0, 0.0038, 0.045  # finger openings: jaws met, closed on a 9 mm hub, open


def scene(*gears: Gear) -> SceneImages:
    """The toy cell with ``gears`` on it, as the camera's depth shows it."""
    world = ToyCell({g.label: g for g in gears}, {}, size=SIZE)
    world.camera = CAMERA
    blank = np.zeros((SIZE, SIZE, 3), np.uint8)
    return SceneImages({"object": blank, "current": blank, "goal": blank}, world.depth(), CAMERA)


def judge(skill, intended, held_before, before, after, opening, target=None, spot=None, cell=CELL):
    evidence = Evidence(before, after, opening, np.zeros(6), None if target is None else np.asarray(target))
    return ObservedJudge(cell).skill_outcome(skill, intended, held_before, spot, evidence)


SMALL_ON_TABLE = Gear("small gear", (-0.10, -0.10))
LARGE_ON_TABLE = Gear("large gear", (0.08, -0.08))


# --- pick --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("opening", [MET, 0.0019, 0.0431, OPEN], ids=["met", "1.9mm", "43.1mm", "open"])
def test_a_pick_whose_fingers_met_or_stayed_open_closed_on_nothing(opening):
    """1.9 mm is below the 2 mm the jaws meet at, 43.1 mm above the 43 mm of an open gripper: nothing is
    held, even though the small gear has left the map (the opening decides)."""
    outcome = judge("pick", "small gear", None, scene(SMALL_ON_TABLE), scene(), opening)
    assert outcome == SkillOutcome(False, "the gripper closed on nothing: no part is held", None)


@pytest.mark.parametrize("opening", [0.0021, ON_A_HUB, 0.0429], ids=["2.1mm", "on-a-hub", "42.9mm"])
def test_a_pick_whose_fingers_stopped_on_the_part_that_left_the_map_holds_it(opening):
    """2.1 mm and 42.9 mm are just inside (2 mm, 43 mm): closed on something; the small gear left."""
    outcome = judge(
        "pick", "small gear", None, scene(SMALL_ON_TABLE, LARGE_ON_TABLE), scene(LARGE_ON_TABLE), opening
    )
    assert outcome == SkillOutcome(True, "holding the small gear", "small gear")


def test_fingers_stopped_on_something_but_no_part_left_the_map_hold_nothing_known():
    outcome = judge("pick", "small gear", None, scene(SMALL_ON_TABLE), scene(SMALL_ON_TABLE), ON_A_HUB)
    note = "the fingers closed on something, but no part left where it was: nothing known held"
    assert outcome == SkillOutcome(False, note, None, certain=False)  # the loop looks again


def test_a_grasp_of_another_part_is_a_failed_pick_that_names_the_part_held():
    """Asked for the large gear, the small gear left the map: the small gear is held."""
    outcome = judge(
        "pick", "large gear", None, scene(SMALL_ON_TABLE, LARGE_ON_TABLE), scene(LARGE_ON_TABLE), ON_A_HUB
    )
    note = "grasped the small gear instead of the large gear: the small gear is held"
    assert outcome == SkillOutcome(False, note, "small gear")


@pytest.mark.parametrize(
    ("target", "held"),
    [((-0.09, -0.10, 0.024), "small gear"), ((0.07, -0.08, 0.024), "large gear")],
)
def test_when_two_parts_left_the_map_the_one_nearest_where_move_went_is_held(target, held):
    """Move went 10 mm from one gear's axis and over 150 mm from the other's: that one is held
    (alphabetically the large gear comes first, so the small-gear case needs the distance)."""
    outcome = judge("pick", None, None, scene(SMALL_ON_TABLE, LARGE_ON_TABLE), scene(), ON_A_HUB, target)
    assert outcome == SkillOutcome(True, f"holding the {held}", held)


# --- insert ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("skill", ["insert", "place"])
def test_a_part_still_in_the_gripper_after_an_insert_or_place_is_still_held(skill):
    """The fingers are still on the hub (3.8 mm, inside (2 mm, 43 mm)): the part was not let go."""
    outcome = judge(skill, None, "medium gear", scene(), scene(), ON_A_HUB, spot="table spot A")
    assert outcome == SkillOutcome(False, "the medium gear is still in the gripper", "medium gear")


def test_an_insert_that_left_the_part_on_the_table_is_not_on_a_shaft():
    """(50, -80) mm is 200 mm from the nearest shaft axis, beyond the 12 mm a part at a shaft is within."""
    outcome = judge("insert", None, "medium gear", scene(), scene(Gear("medium gear", (0.05, -0.08))), OPEN)
    assert outcome == SkillOutcome(False, "the medium gear is not on a shaft", None)


@pytest.mark.parametrize("skill", ["insert", "place"])
def test_a_part_let_go_but_seen_nowhere_is_a_reading_that_cannot_tell(skill):
    """The fingers open, the cell empty (the part hidden or lost in the depth's holes): not a verdict
    on the skill, a reading that is not certain, which the loop reads again on a noisy camera."""
    outcome = judge(skill, None, "medium gear", scene(), scene(), OPEN, spot="table spot A")
    note = f"the medium gear is not seen on the cell after the {skill}"
    assert outcome == SkillOutcome(False, note, None, certain=False)


@pytest.mark.parametrize("bottom_z", [TIP_Z, TIP_Z - 0.0045], ids=["on-the-tip", "4.5mm-below"])
def test_a_part_left_on_a_shaft_tip_is_not_inserted(bottom_z):
    """Its bottom on the 32 mm tip, or 4.5 mm below it (within the 5 mm level tolerance): resting on the
    tip, not gone down the shaft."""
    after = scene(Gear("medium gear", MIDDLE, bottom_z))
    outcome = judge("insert", None, "medium gear", scene(), after, OPEN)
    note = "the medium gear rests on the middle shaft but is not seated"
    assert outcome == SkillOutcome(False, note, None, "middle shaft")


@pytest.mark.parametrize(
    "bottom_z", [TIP_Z - 0.0055, PLATE_Z + 0.0055], ids=["5.5mm-below-the-tip", "5.5mm-above-the-plate"]
)
def test_a_part_on_a_shaft_between_the_levels_is_not_at_its_level(bottom_z):
    """5.5 mm below the tip, or 5.5 mm above the plate: outside the 5 mm tolerance of both (and 14.5 or
    5.5 mm above the plate is no part's 24 mm height): on the shaft, neither seated nor on the tip."""
    after = scene(Gear("medium gear", MIDDLE, bottom_z))
    outcome = judge("insert", None, "medium gear", scene(), after, OPEN)
    note = "the medium gear is on the middle shaft but not at its level"
    assert outcome == SkillOutcome(False, note, None, "middle shaft", certain=False)  # a level no part fits


@pytest.mark.parametrize("bottom_z", [PLATE_Z, PLATE_Z + 0.0045], ids=["on-the-plate", "4.5mm-above"])
def test_a_part_gone_down_its_shaft_is_seated(bottom_z):
    """Its bottom on the 12 mm plate, or 4.5 mm above it (within the 5 mm level tolerance)."""
    after = scene(Gear("medium gear", MIDDLE, bottom_z))
    outcome = judge("insert", None, "medium gear", scene(), after, OPEN)
    assert outcome == SkillOutcome(
        True, "the medium gear is seated on the middle shaft", None, "middle shaft"
    )


# --- place -------------------------------------------------------------------------------------------

SPOT = (0.05, -0.08)
CELL_WITH_SPOT = replace(CELL, spots={"table spot A": SPOT})


def test_a_part_put_down_within_2_cm_of_its_spot_is_placed():
    """18 mm from the spot along x: inside 20 mm (the depth read puts it within 1 mm of where it lies)."""
    after = scene(Gear("medium gear", (SPOT[0] + 0.018, SPOT[1])))
    outcome = judge(
        "place", None, "medium gear", scene(), after, OPEN, spot="table spot A", cell=CELL_WITH_SPOT
    )
    assert outcome == SkillOutcome(True, "the medium gear was put down on the table spot A", None)


def test_a_part_put_down_off_its_spot_is_not_placed():
    """22 mm from the spot along x: outside 20 mm; the note rounds it to 2 cm."""
    after = scene(Gear("medium gear", (SPOT[0] + 0.022, SPOT[1])))
    outcome = judge(
        "place", None, "medium gear", scene(), after, OPEN, spot="table spot A", cell=CELL_WITH_SPOT
    )
    assert outcome == SkillOutcome(False, "the medium gear was put down 2 cm from the table spot A", None)


# --- the goal level ----------------------------------------------------------------------------------

ONE_GEAR = ToyCell({"medium gear": Gear("medium gear", (0.0, 0.0))}, {}).cell()  # only the medium gear


@pytest.mark.parametrize(("above_plate", "at_goal"), [(0.0049, True), (0.0051, False)])
def test_the_goal_level_holds_a_seated_part_to_within_5_mm(monkeypatch, above_plate, at_goal):
    """The medium gear's goal level is the plate, 12 mm (nothing stacks under it). Read (by hand) as
    seated on its goal shaft with its bottom 4.9 mm above it, |4.9| <= 5 mm: at its goal; 5.1 mm > 5 mm:
    not (a tolerance ten times too wide, 50 mm, would take it)."""
    bottom = PLATE_Z + above_plate
    seen = Sighting("medium gear", "middle shaft", "down", MIDDLE, bottom + 0.024, bottom, 0.023, 0)
    monkeypatch.setattr(observed, "view_cell", lambda *args, **kwargs: CellView((seen,)))
    images = SceneImages(scene().images, np.zeros((4, 4), np.float32), CAMERA)
    status = ObservedJudge(ONE_GEAR).task_status(images, {"medium gear": "middle shaft"})
    assert status == (at_goal, {"medium gear": at_goal})


@pytest.mark.parametrize(("above_plate", "at_goal"), [(0.0045, True), (0.0055, False)])
def test_the_goal_level_as_the_depth_shows_it(above_plate, at_goal):
    """The same through the depth images: the goal image shows the medium gear seated on the middle
    shaft; now its bottom is 4.5 mm above the plate (at its goal), or 5.5 mm (not)."""
    goal = scene(Gear("medium gear", MIDDLE, PLATE_Z))
    now = scene(Gear("medium gear", MIDDLE, PLATE_Z + above_plate))
    images = SceneImages(now.images, now.depth, CAMERA, goal_depth=goal.depth)
    assert ObservedJudge(ONE_GEAR).task_status(images) == (at_goal, {"medium gear": at_goal})
