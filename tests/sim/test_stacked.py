"""gear-3-stacked: a spacer ring under one gear. Predicates and the planner on hand-built states, the
layout, and the scripted expert (which acts through the env's actions) on a few seeds."""

import numpy as np
import pytest

from skillpoint.control import drive
from skillpoint.sim import constants as C
from skillpoint.sim import predicates as P
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv
from skillpoint.sim.expert import CLOSE, OPEN, ScriptedExpert
from skillpoint.sim.oracle import PlannedStep, plan_next_step, sensible_picks
from skillpoint.sim.tasks import get_task, sample_layout

UP = np.array([0.0, 0.0, 1.0])
ASSIGN = {"small": "left", "medium": "middle", "large": "right", "spacer": "middle"}
UNDER = {"spacer": "medium"}
SPOTS = {"table spot A": (-0.15, -0.15), "table spot B": (0.15, -0.15)}


def on(shaft, z=C.PLATE_TOP_Z, held=False):
    x, y = P.shaft_xy(shaft)
    return P.GearState(np.array([x, y, z]), UP, held, held)


def table(x, y=-0.1):
    return P.GearState(np.array([x, y, 0.0]), UP)


SPACER_TOP = C.PLATE_TOP_Z + C.SPACER_HEIGHT  # 12 mm + 10 mm


def assembled():
    return {
        "small": on("left"),
        "medium": on("middle", SPACER_TOP),
        "large": on("right"),
        "spacer": on("middle"),
    }


def test_goal_levels_put_the_gear_on_top_of_the_spacer():
    levels = P.goal_levels(ASSIGN, UNDER)
    assert levels == {"small": 0.012, "medium": pytest.approx(0.022), "large": 0.012, "spacer": 0.012}


def test_success_needs_the_spacer_under_its_gear():
    assert P.task_success(assembled(), ASSIGN, UNDER)
    # the medium gear seated on the plate, the spacer still on the table: not assembled
    no_spacer = {**assembled(), "medium": on("middle"), "spacer": table(0.1)}
    assert not P.task_success(no_spacer, ASSIGN, UNDER)
    assert P.seated_on_goal(no_spacer, ASSIGN, UNDER) == {
        "small": True,
        "medium": False,
        "large": True,
        "spacer": False,
    }
    # the wrong order: spacer on top of the gear
    flipped = {**assembled(), "medium": on("middle"), "spacer": on("middle", C.PLATE_TOP_Z + C.GEAR_HEIGHT)}
    assert not P.task_success(flipped, ASSIGN, UNDER)
    # without the order (a plain task), a gear at the spacer's height is not seated on the plate
    assert not P.task_success(assembled(), ASSIGN)


def test_a_gear_on_a_wrong_shaft_and_a_knocked_off_gear_fail():
    wrong = {**assembled(), "small": on("right", SPACER_TOP + 0.0), "large": table(0.0)}
    assert P.wrong_shafts(wrong, ASSIGN) == {"small": "right"}
    assert not P.task_success(wrong, ASSIGN, UNDER)
    knocked = {**assembled(), "large": table(0.1)}
    assert not P.task_success(knocked, ASSIGN, UNDER)


def test_seated_on_and_covered_read_the_stack():
    state = assembled()
    assert P.seated_on(state, "medium") == "middle"  # fully down on the spacer
    assert P.seated_on(state, "spacer") == "middle"
    assert P.covered(state) == {"spacer"}
    hovering = {**state, "medium": on("middle", SPACER_TOP + 0.004)}  # resting 4 mm above the spacer
    assert P.seated_on(hovering, "medium") is None
    assert P.covered({**state, "medium": on("middle", SPACER_TOP, held=True)}) == set()
    # a gear on top of another gear rests on it: not seated (an insert onto a taken shaft fails)
    on_gear = {**state, "small": on("middle", SPACER_TOP + C.GEAR_HEIGHT)}
    assert P.seated_on(on_gear, "small") is None


def test_the_plan_puts_the_spacer_on_before_its_gear_and_takes_a_gear_off_that_went_first():
    start = {"small": on("left"), "large": on("right"), "medium": table(0.05), "spacer": table(-0.05)}
    assert plan_next_step(start, ASSIGN, None, SPOTS, UNDER) == PlannedStep("pick", "spacer")
    assert sensible_picks(start, ASSIGN, UNDER) == ["spacer"]  # not the medium gear: it waits
    assert plan_next_step(start, ASSIGN, "medium", SPOTS, UNDER) == PlannedStep(
        "place", "medium", "table spot A"
    )
    assert plan_next_step(start, ASSIGN, "spacer", SPOTS, UNDER) == PlannedStep("insert", "spacer", "middle")
    spacer_on = {**start, "spacer": on("middle")}
    assert plan_next_step(spacer_on, ASSIGN, None, SPOTS, UNDER) == PlannedStep("pick", "medium")
    assert plan_next_step(spacer_on, ASSIGN, "medium", SPOTS, UNDER) == PlannedStep(
        "insert", "medium", "middle"
    )
    assert plan_next_step(assembled(), ASSIGN, None, SPOTS, UNDER) == PlannedStep("done")
    # the medium gear went onto its shaft first: it comes off (to a spot), then the spacer goes on
    gear_first = {**start, "medium": on("middle")}
    assert plan_next_step(gear_first, ASSIGN, None, SPOTS, UNDER) == PlannedStep("pick", "medium")
    assert plan_next_step(gear_first, ASSIGN, "medium", SPOTS, UNDER).skill == "place"


def test_layouts_put_the_spacer_on_its_gears_goal_shaft():
    task = get_task("gear-3-stacked")
    for seed in range(20):
        layout = sample_layout(task, np.random.default_rng(seed))
        (upper,) = layout.under.values()
        assert list(layout.under) == ["spacer"] and upper in ("small", "medium", "large")
        assert layout.assignment["spacer"] == layout.assignment[upper]
        assert sorted(layout.assignment[g] for g in task.gear_keys) == ["left", "middle", "right"]
        assert len(layout.table_spots) == 2
        # the open fingers reach 38 mm from the spacer's axis: every other part stays clear of that
        sx, sy, _ = layout.gear_poses["spacer"]
        for key in task.gear_keys:
            x, y, _ = layout.gear_poses[key]
            assert np.hypot(x - sx, y - sy) > 0.030 + C.GEARS[key].tip_radius + 0.015


@pytest.fixture(scope="module")
def stacked_env():
    env = GearAssemblyEnv(
        EnvConfig(task="gear-3-stacked", scene_size=(128, 128), render_policy_cameras=False)
    )
    yield env
    env.close()


@pytest.mark.slow
def test_the_expert_assembles_the_stack_through_the_actions(stacked_env):
    env = stacked_env
    env.reset(seed=3)
    assert "spacer ring goes onto the shaft of the" in env.instruction()
    drive(env, ScriptedExpert(env).task())
    info = env.task_info()
    assert info["is_success"], info
    upper = env.layout.under["spacer"]
    assert info["gears"][upper]["pos"][2] == pytest.approx(C.PLATE_TOP_Z + C.SPACER_HEIGHT, abs=0.0015)
    # the spacer is hidden under its gear: no ground-truth point for it on the current or goal image
    points = env.ground_truth_points()
    assert "spacer ring" not in points["current"] and "spacer ring" not in points["goal"]
    assert "spacer ring" in points["object"]


@pytest.mark.slow
def test_the_expert_recovers_a_gear_that_went_on_before_its_spacer(stacked_env):
    env = stacked_env
    env.reset(seed=5)
    upper = env.layout.under["spacer"]
    x, y = P.shaft_xy(env.layout.assignment[upper])
    env.set_gear_pose(upper, (x, y, C.PLATE_TOP_Z), 0.0)
    assert not env.task_info()["is_success"]
    expert = ScriptedExpert(env)
    assert expert.plan() == PlannedStep("pick", upper)
    drive(env, expert.task())
    assert env.task_info()["is_success"]


def test_a_gear_put_on_first_blocks_the_spacer_in_the_physics(stacked_env):
    """Not a teleport: the expert inserts the spacer's gear onto their shaft first, through the
    actions, then tries to insert the spacer there too. The spacer comes to rest on the gear, not on
    the plate: it is not seated and the task is not assembled."""
    env = stacked_env
    env.reset(seed=3)
    upper = env.layout.under["spacer"]
    shaft = env.layout.assignment[upper]
    expert = ScriptedExpert(env)
    for part in (upper, "spacer"):
        drive(env, expert.move_to(expert.pick_hover(part), grip=OPEN))
        drive(env, expert.pick(part))
        assert env.held_gear() == part
        drive(env, expert.move_to(expert.insert_hover(shaft), grip=CLOSE))
        drive(env, expert.insert(part, shaft))
        drive(env, expert.init())  # let go and step back
        if part == upper:  # the gear is down on the plate, where the spacer should have been
            assert P.seated_on(env.gear_states(), upper) == shaft
            assert env.gear_states()[upper].pos[2] == pytest.approx(C.PLATE_TOP_Z, abs=0.0015)
    states = env.gear_states()
    assert P.seated_on(states, "spacer") is None
    spacer = states["spacer"].pos
    assert np.hypot(*(spacer[:2] - P.shaft_xy(shaft))) < 0.003  # on the shaft ...
    assert spacer[2] == pytest.approx(C.PLATE_TOP_Z + C.GEAR_HEIGHT, abs=0.002)  # ... on top of the gear
    info = env.task_info()
    assert not info["is_success"] and not info["gears"]["spacer"]["seated"]
    assert not info["gears"][upper]["seated"]  # its goal is on the spacer: down on the plate is wrong
