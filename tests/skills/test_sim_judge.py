"""`SimJudge`'s verdicts, read from the simulator's truth.

The picks grasp for real in a small gear-3 simulator (the scripted expert's pick, `blind_env`), so
what is held is what the finger pads touch. The verdicts that turn on a height or a distance are set
up by hand on `Truth`, which answers what `SimJudge` reads of `SimTruth` (the gear held, the gear
poses, the true point of a name), so that both sides of each threshold are exact. The numbers:

- the plate top is at 12 mm (twice the plate's 6 mm half height), the shaft tips 20 mm above it, at
  32 mm; a gear is seated when its bottom face is within 1.5 mm of the plate (`predicates.Z_TOL_M`),
  centred within 2.5 mm and upright;
- the left shaft's axis is at (-80, 100) mm;
- a placed gear must lie within `PLACE_TOL_M` = 20 mm of its spot.
"""

import numpy as np
import pytest

from skillpoint.control import CLOSE, OPEN, drive
from skillpoint.sim import constants as C
from skillpoint.sim import predicates as P
from skillpoint.sim.expert import ScriptedExpert
from skillpoint.sim.oracle import SimTruth
from skillpoint.skills.base import SkillOutcome
from skillpoint.skills.outcome import SimJudge

UP = np.array([0.0, 0.0, 1.0])
LEFT = (-0.08, 0.10)
PLATE_Z, TIP_Z = 0.012, 0.032


class Truth:
    """What `SimJudge` reads of the simulator, set by hand: the gear held, the gear poses, named points."""

    def __init__(self, gears, held=None, points=None):
        self.gears, self.held, self.points = gears, held, points or {}

    def held_part(self):
        return self.held

    def gear_states(self):
        return self.gears

    def true_point(self, label):
        return self.points[label]  # a KeyError for an unknown name, as SimTruth's


def small_gear_at(x, y, z):
    return {"small": P.GearState(np.array([x, y, z]), UP)}


def pick(env, gear):
    """The scripted expert's pick of ``gear`` (key) from a fresh gear-3 episode; returns the judge."""
    expert = ScriptedExpert(env)
    drive(env, expert.move_to(expert.pick_hover(gear), grip=OPEN))
    drive(env, expert.pick(gear))
    return SimJudge(SimTruth(env))


# --- pick --------------------------------------------------------------------------------------------


def test_a_pick_that_grasps_the_intended_gear_succeeds(blind_env):
    blind_env.reset(seed=0)
    outcome = pick(blind_env, "small").skill_outcome("pick", "small gear", None)
    assert outcome == SkillOutcome(True, "holding the small gear", "small gear")


def test_a_grasp_of_the_wrong_gear_is_a_failed_pick_naming_the_gear_held(blind_env):
    """The pick was meant for the large gear; the fingers closed on the small gear's hub."""
    blind_env.reset(seed=0)
    outcome = pick(blind_env, "small").skill_outcome("pick", "large gear", None)
    note = "grasped the small gear instead of the large gear: the small gear is held"
    assert outcome == SkillOutcome(False, note, "small gear")


def test_a_pick_that_holds_nothing_fails(blind_env):
    """The fingers close 16 mm above the table at (220, -200) mm, over 50 mm from every gear: they meet."""
    blind_env.reset(seed=0)
    empty = np.array([0.22, -0.20])
    assert all(np.linalg.norm(st.pos[:2] - empty) > 0.05 for st in blind_env.gear_states().values())
    expert = ScriptedExpert(blind_env)
    drive(blind_env, expert.move_to(np.array([*empty, 0.016, 0.0]), grip=OPEN))
    drive(blind_env, expert.hold(10, CLOSE))
    outcome = SimJudge(SimTruth(blind_env)).skill_outcome("pick", "small gear", None)
    assert outcome == SkillOutcome(False, "the gripper closed on nothing: no part is held", None)


# --- insert ------------------------------------------------------------------------------------------


def test_an_insert_that_leaves_the_gear_in_the_gripper_fails(blind_env):
    """Right after the pick the small gear is still between the pads, lifted off the table."""
    blind_env.reset(seed=0)
    outcome = pick(blind_env, "small").skill_outcome("insert", None, "small gear")
    assert outcome == SkillOutcome(False, "the small gear is still in the gripper", "small gear")


def test_an_insert_that_seats_the_gear_succeeds(blind_env):
    """The small gear set down on the left shaft, its bottom face on the 12 mm plate, the gripper open."""
    blind_env.reset(seed=0)
    blind_env.set_gear_pose("small", (*LEFT, C.PLATE_TOP_Z), 0.0)
    outcome = SimJudge(SimTruth(blind_env)).skill_outcome("insert", None, "small gear")
    assert outcome == SkillOutcome(True, "the small gear is seated on the left shaft", None, "left shaft")


def test_a_gear_within_the_height_tolerance_of_the_plate_is_seated():
    """Its bottom 1.4 mm above the 12 mm plate: within 1.5 mm."""
    truth = Truth(small_gear_at(*LEFT, PLATE_Z + 0.0014))
    outcome = SimJudge(truth).skill_outcome("insert", None, "small gear")
    assert outcome == SkillOutcome(True, "the small gear is seated on the left shaft", None, "left shaft")


@pytest.mark.parametrize("bottom_z", [TIP_Z, PLATE_Z + 0.0016], ids=["on-the-tip", "1.6mm-above"])
def test_a_gear_on_the_tip_is_not_a_successful_insert(bottom_z):
    """Upright over the left shaft, its bottom on the 32 mm tip (20 mm above the plate), or 1.6 mm above
    the plate (just outside the 1.5 mm): resting on the shaft, not seated."""
    outcome = SimJudge(Truth(small_gear_at(*LEFT, bottom_z))).skill_outcome("insert", None, "small gear")
    note = "the small gear rests on the left shaft but is not seated"
    assert outcome == SkillOutcome(False, note, None, "left shaft")


def test_an_insert_that_leaves_the_gear_on_the_table_is_not_on_a_shaft(blind_env):
    """Fresh from reset the small gear lies on the table in front of the plate (spawned at y <= 0): at
    least 100 mm from the shafts' axes (y = 100 mm), beyond the 30 mm a gear resting on a shaft is within."""
    blind_env.reset(seed=0)
    assert blind_env.gear_states()["small"].pos[1] <= 0.0
    outcome = SimJudge(SimTruth(blind_env)).skill_outcome("insert", None, "small gear")
    assert outcome == SkillOutcome(False, "the small gear is not on a shaft", None)


# --- place -------------------------------------------------------------------------------------------

SPOT = np.array([0.05, -0.08, 0.0])


def test_a_place_within_2_cm_of_its_spot_succeeds():
    """Flat on the table, 19 mm from the spot along x: inside 20 mm."""
    truth = Truth(small_gear_at(SPOT[0] + 0.019, SPOT[1], 0.0), points={"table spot A": SPOT})
    outcome = SimJudge(truth).skill_outcome("place", None, "small gear", "table spot A")
    assert outcome == SkillOutcome(True, "the small gear was put down on the table spot A", None)


def test_a_place_off_its_spot_fails():
    """Flat on the table, 21 mm from the spot along x: outside 20 mm; the note rounds it to 2 cm."""
    truth = Truth(small_gear_at(SPOT[0] + 0.021, SPOT[1], 0.0), points={"table spot A": SPOT})
    outcome = SimJudge(truth).skill_outcome("place", None, "small gear", "table spot A")
    assert outcome == SkillOutcome(False, "the small gear was put down 2 cm from the table spot A", None)
