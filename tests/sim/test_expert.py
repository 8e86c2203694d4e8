import numpy as np
import pytest

from skillpoint.control import drive
from skillpoint.sim import constants as C
from skillpoint.sim.disturb import disturb
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv
from skillpoint.sim.expert import CLOSE, OPEN, ScriptedExpert


@pytest.mark.parametrize("seed", [0, 1])
def test_expert_picks_each_gear(blind_env, seed):
    for gear in ("small", "large"):
        blind_env.reset(seed=seed)
        expert = ScriptedExpert(blind_env)
        drive(blind_env, expert.move_to(expert.pick_hover(gear), grip=OPEN))
        start_z = blind_env.gear_states()[gear].pos[2]
        drive(blind_env, expert.pick(gear))
        assert blind_env.held_gear() == gear
        assert blind_env.gear_states()[gear].pos[2] > start_z + 0.05


@pytest.mark.parametrize("seed", [0, 3])
def test_expert_inserts_the_held_gear(blind_env, seed):
    blind_env.reset(seed=seed)
    expert = ScriptedExpert(blind_env)
    gear = "medium"
    shaft = blind_env.layout.assignment[gear]
    drive(blind_env, expert.move_to(expert.pick_hover(gear), grip=OPEN))
    drive(blind_env, expert.pick(gear))
    drive(blind_env, expert.move_to(expert.insert_hover(shaft), grip=CLOSE))
    drive(blind_env, expert.insert(gear, shaft))
    info = blind_env.task_info()
    assert info["gears"][gear]["seated"]
    assert not info["gears"][gear]["held"]


def test_misaligned_insertion_does_not_seat(blind_env):
    """Physics check: 12 mm off the shaft axis the bore lands on the tip and stays up."""
    blind_env.reset(seed=1)
    expert = ScriptedExpert(blind_env)
    drive(blind_env, expert.move_to(expert.pick_hover("large"), grip=OPEN))
    drive(blind_env, expert.pick("large"))
    hover = expert.insert_hover("right")
    hover[0] += 0.012
    drive(blind_env, expert.move_to(hover, grip=CLOSE))
    down = blind_env.tcp_pose()
    down[2] -= 0.04  # push straight down, well past the seated height
    drive(blind_env, expert._reach(down, CLOSE, max_steps=30, max_step_m=0.004))
    info = blind_env.task_info()
    assert not info["gears"]["large"]["seated"]
    assert info["gears"]["large"]["pos"][2] > C.PLATE_TOP_Z + 0.01  # it did not tunnel through


def test_expert_solves_the_full_task(blind_env):
    blind_env.reset(seed=4)
    drive(blind_env, ScriptedExpert(blind_env).task(), max_steps=600)
    info = blind_env.task_info()
    assert info["is_success"]
    assert np.all([g["seated"] for g in info["gears"].values()])


@pytest.mark.parametrize(
    ("seed", "skills"),
    [
        # seed 0: the small gear starts on the right shaft (the medium's goal); its own goal is free.
        (0, ["pick", "insert", "pick", "insert", "pick", "insert", "done"]),
        # seed 2: large and small swapped; the large is put down on a table spot first.
        (2, ["pick", "place", "pick", "insert", "pick", "insert", "pick", "insert", "done"]),
    ],
)
def test_expert_solves_both_misplaced_cases_through_the_actions(seed, skills):
    env = GearAssemblyEnv(
        EnvConfig(task="gear-3-misplaced", scene_size=(64, 64), render_policy_cameras=False)
    )
    try:
        env.reset(seed=seed)
        assert len(env.layout.initial_shafts) == (1 if seed == 0 else 2)
        expert = ScriptedExpert(env)
        plans = []
        drive(env, expert.task(between=lambda _: plans.append(expert.plan())), max_steps=1200)
        assert [p.skill for p in plans] == skills
        if seed == 2:
            assert plans[1].target == "table spot A"
        assert env.task_info()["is_success"]
    finally:
        env.close()


def test_expert_redoes_the_work_after_a_gear_is_knocked_off(blind_env):
    blind_env.reset(seed=4)
    expert = ScriptedExpert(blind_env)
    notes = []

    def knock_after_first_insert(index):
        if index == 2:  # the large gear has just been inserted on the right shaft
            assert blind_env.task_info()["gears"]["large"]["seated"]
            notes.append(disturb(blind_env, np.random.default_rng(1)))  # draws "knock" first
            assert not blind_env.task_info()["gears"]["large"]["seated"]

    drive(blind_env, expert.task(between=knock_after_first_insert), max_steps=1200)
    assert notes[0].startswith("the large gear was knocked off the right shaft")
    assert blind_env.task_info()["is_success"]
