"""Disturbances (`skillpoint.sim.disturb`): what `disturb` says happened is what happened."""

import dataclasses
import re

import mujoco
import numpy as np
import pytest

from skillpoint.control import drive
from skillpoint.sim import constants as C
from skillpoint.sim import predicates as P
from skillpoint.sim.disturb import DisturbSchedule, disturb
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv
from skillpoint.sim.expert import OPEN, ScriptedExpert
from skillpoint.sim.tasks import sample_layout

AT = r"\((-?\d\.\d{3}), (-?\d\.\d{3})\) m$"


@pytest.fixture
def one_gear_env():
    env = GearAssemblyEnv(EnvConfig(task="gear-1", scene_size=(64, 64), render_policy_cameras=False))
    yield env
    env.close()


def _seated_medium(env, seed=0):
    """Reset gear-1 with its medium gear already seated on its goal (the middle shaft)."""
    layout = sample_layout(env.task, np.random.default_rng(seed))
    poses = {"medium": (*P.shaft_xy("middle"), 0.3)}
    seated = dataclasses.replace(layout, gear_poses=poses, initial_shafts={"medium": "middle"})
    _, info = env.reset(seed=seed, options={"layout": seated})
    assert info["is_success"]


def test_a_seated_gear_is_knocked_off_onto_the_table_where_the_note_says(one_gear_env):
    _seated_medium(one_gear_env)
    note = disturb(one_gear_env, np.random.default_rng(0))
    match = re.fullmatch(r"the medium gear was knocked off the middle shaft onto the table at " + AT, note)
    assert match, note
    state = one_gear_env.gear_states()["medium"]
    np.testing.assert_allclose(state.pos[:2], [float(match[1]), float(match[2])], atol=0.001)
    assert P.gear_location(state) == P.GearLocation("table")
    assert one_gear_env.task_info()["is_success"] is False
    lo, hi = np.asarray(C.SPAWN_LOW) + 0.023, np.asarray(C.SPAWN_HIGH) - 0.023  # medium tip radius 23 mm
    assert np.all(lo <= state.pos[:2]) and np.all(state.pos[:2] <= hi)


def test_a_table_gear_is_moved_to_another_free_place_on_the_table(one_gear_env):
    one_gear_env.reset(seed=3)
    before = one_gear_env.gear_states()["medium"].pos.copy()
    note = disturb(one_gear_env, np.random.default_rng(1))
    match = re.fullmatch(r"the medium gear was moved on the table from " + AT[:-3] + " to " + AT, note)
    assert match, note
    assert (float(match[1]), float(match[2])) == pytest.approx(tuple(before[:2]), abs=0.0006)
    after = one_gear_env.gear_states()["medium"]
    np.testing.assert_allclose(after.pos[:2], [float(match[3]), float(match[4])], atol=0.001)
    assert np.linalg.norm(after.pos[:2] - before[:2]) >= 0.03
    assert P.gear_location(after) == P.GearLocation("table")


def test_a_held_gear_is_never_disturbed(one_gear_env):
    one_gear_env.reset(seed=0)
    expert = ScriptedExpert(one_gear_env)
    drive(one_gear_env, expert.move_to(expert.pick_hover("medium"), grip=OPEN))
    drive(one_gear_env, expert.pick("medium"))
    assert one_gear_env.held_gear() == "medium"
    held_at = one_gear_env.gear_states()["medium"].pos.copy()
    assert disturb(one_gear_env, np.random.default_rng(0)) == ""
    np.testing.assert_allclose(one_gear_env.gear_states()["medium"].pos, held_at, atol=0.0005)


NOTE = re.compile(
    r"the (small|medium|large) gear was (?:knocked off the (?:left|middle|right) shaft onto the table at "
    r"|moved on the table from \(-?\d\.\d{3}, -?\d\.\d{3}\) to )" + AT
)
"""Either note `disturb` writes, with the gear and where it went."""


def _check_note(env, note):
    """The note names a gear and the place it is at now, on the table."""
    match = NOTE.fullmatch(note)
    assert match, note
    state = env.gear_states()[match[1]]
    np.testing.assert_allclose(state.pos[:2], [float(match[2]), float(match[3])], atol=0.001)
    assert P.gear_location(state) == P.GearLocation("table")
    return match[1]


def test_disturbing_the_misplaced_variant_keeps_its_spots_free():
    env = GearAssemblyEnv(
        EnvConfig(task="gear-3-misplaced", scene_size=(64, 64), render_policy_cameras=False)
    )
    try:
        for seed in (0, 2):
            env.reset(seed=seed)
            _check_note(env, disturb(env, np.random.default_rng(seed)))
            assert P.free_spots(env.table_spots(), env.gear_states()) == tuple(env.table_spots())
    finally:
        env.close()


def test_the_same_seed_gives_the_same_disturbances_note_for_note():
    """Two runs of one seed: the same iterations, the same notes, character for character; another
    seed, other notes."""
    env = GearAssemblyEnv(EnvConfig(task="gear-3", scene_size=(64, 64), render_policy_cameras=False))

    def run(seed):
        env.reset(seed=seed)
        schedule = DisturbSchedule(seed, max_events=2)
        for it in range(8):
            schedule.maybe(env, it)
        return [(e.iteration, e.note) for e in schedule.events]

    try:
        first, again, other = run(4), run(4), run(5)
    finally:
        env.close()
    assert len(first) == 2 and first == again
    assert [note for _, note in first] != [note for _, note in other]


def test_the_schedule_draws_its_iteration_from_the_seed_in_2_to_6():
    drawn = {DisturbSchedule(seed).iterations for seed in range(30)}
    assert drawn == {(2,), (3,), (4,), (5,), (6,)}  # 30 draws from 5 values: each comes up
    assert DisturbSchedule(7).iterations == DisturbSchedule(7).iterations
    two = DisturbSchedule(7, max_events=2).iterations
    assert len(set(two)) == 2 and all(2 <= i <= 6 for i in two)
    assert DisturbSchedule(7, max_events=0).iterations == ()


def test_the_schedule_fires_once_at_its_iteration(one_gear_env):
    one_gear_env.reset(seed=0)
    schedule = DisturbSchedule(seed=0)
    (due,) = schedule.iterations
    notes = [schedule.maybe(one_gear_env, it) for it in range(8)]
    assert [it for it, n in enumerate(notes) if n is not None] == [due]
    assert notes[due].startswith("the medium gear was moved on the table")
    assert [(e.iteration, e.note) for e in schedule.events] == [(due, notes[due])]


def test_a_due_event_with_nothing_to_disturb_waits_for_the_next_iteration(one_gear_env):
    one_gear_env.reset(seed=0)
    expert = ScriptedExpert(one_gear_env)
    drive(one_gear_env, expert.move_to(expert.pick_hover("medium"), grip=OPEN))
    drive(one_gear_env, expert.pick("medium"))
    schedule = DisturbSchedule(seed=0)
    (due,) = schedule.iterations
    assert schedule.maybe(one_gear_env, due) is None  # the only gear is held
    drive(one_gear_env, expert.init())  # opens: the gear drops to the table
    note = schedule.maybe(one_gear_env, due + 1)
    assert _check_note(one_gear_env, note) == "medium" and "moved on the table" in note
    assert [(e.iteration, e.note) for e in schedule.events] == [(due + 1, note)]
    assert schedule.maybe(one_gear_env, due + 2) is None  # its one event has happened


def test_the_schedule_rejects_impossible_settings():
    with pytest.raises(ValueError, match="first_iteration"):
        DisturbSchedule(0, first_iteration=5, last_iteration=4)
    with pytest.raises(ValueError, match=r"disturbances per episode must be in \[0, 2\]"):
        DisturbSchedule(0, max_events=3, first_iteration=2, last_iteration=3)


@pytest.mark.slow
def test_a_spacer_under_its_gear_is_never_knocked_out_from_under_it():
    """gear-3-stacked with every part assembled: only the uncovered parts can be knocked off."""
    env = GearAssemblyEnv(EnvConfig(task="gear-3-stacked", scene_size=(64, 64), render_policy_cameras=False))
    try:
        env.reset(seed=1)
        drive(env, ScriptedExpert(env).task())
        assert env.task_info()["is_success"]
        qpos, qvel = env.data.qpos.copy(), env.data.qvel.copy()
        spacer_at = env.gear_states()["spacer"].pos.copy()
        knocked = set()
        for draw in range(16):  # each draw from the assembled state
            env.data.qpos[:], env.data.qvel[:] = qpos, qvel
            mujoco.mj_forward(env.model, env.data)
            note = disturb(env, np.random.default_rng(draw))
            knocked.add(note.split(" was ")[0])
            np.testing.assert_allclose(env.gear_states()["spacer"].pos, spacer_at, atol=0.0005)
        assert knocked == {"the small gear", "the medium gear", "the large gear"}
    finally:
        env.close()


@pytest.mark.parametrize("events", [6, 9, -1])
def test_a_schedule_with_more_than_5_or_negative_events_is_a_config_error_naming_the_range(events):
    from skillpoint.errors import ConfigError

    with pytest.raises(ConfigError, match=r"disturbances per episode must be in \[0, 5\]"):
        DisturbSchedule(0, max_events=events)
