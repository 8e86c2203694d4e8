"""Start kinds: each sets up the situation it names, and the scripted expert demonstrates it."""

import math

import numpy as np
import pytest

from skillpoint.control import drive
from skillpoint.data.collect import CollectConfig
from skillpoint.errors import ConfigError
from skillpoint.sim import constants as C
from skillpoint.sim import predicates as P
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv
from skillpoint.sim.oracle import SimTruth
from skillpoint.skills.handover import (
    FINGER_CLEAR_M,
    NEAR_GAP_M,
    PLACE_SLACK_M,
    START_KINDS,
    HandoverError,
    HandoverNoise,
    check_start_kind,
    start_skill,
)
from skillpoint.skills.outcome import skill_outcome
from skillpoint.skills.scripted import expert_actions, padded
from skillpoint.skills.spec import get_skill_spec

SEEDS = range(100_000, 100_004)


@pytest.fixture(scope="module")
def env():
    e = GearAssemblyEnv(
        EnvConfig(
            task="gear-3-shuffled", scene_size=(64, 64), policy_size=(32, 32), render_policy_cameras=False
        )
    )
    yield e
    e.close()


def _starts(env, skill, kind):
    """Yield (start, gear states, goal assignment) on each seed whose set-up works (at least two)."""
    done = 0
    for seed in SEEDS:
        env.reset(seed=seed)
        try:
            start = start_skill(env, skill, np.random.default_rng([7, seed]), HandoverNoise(), kind=kind)
        except HandoverError:
            continue
        yield start, env.gear_states(), dict(env.layout.assignment)  # the env is at this start meanwhile
        done += 1
    assert done >= 2, f"{skill} {kind}: the set-up failed on almost every seed"


def _rim_gap(states, gear, point):
    """The least rim-to-rim gap from ``gear`` at ``point`` to any other part, m."""
    r = C.PARTS[gear].tip_radius
    return min(
        np.linalg.norm(st.pos[:2] - point[:2]) - r - C.PARTS[k].tip_radius
        for k, st in states.items()
        if k != gear
    )


def test_a_seated_start_has_the_gear_seated_on_a_shaft_other_than_its_own(env):
    for start, states, goal in _starts(env, "pick", "seated"):
        shaft = P.seated_on(states, start.gear)
        assert shaft is not None and shaft != goal[start.gear]
        assert start.kind == "seated"
        # the target is the hub top of the seated gear: plate top + its height
        assert start.target[2] == pytest.approx(C.PLATE_TOP_Z + C.PARTS[start.gear].height, abs=1e-3)


def test_a_tip_start_leaves_the_gear_on_a_shafts_tip_not_seated_and_off_the_table(env):
    for start, states, _ in _starts(env, "pick", "tip"):
        st = states[start.gear]
        assert P.seated_on(states, start.gear) is None
        assert st.pos[2] > 0.005  # on the tip or leaning on the shaft, not lying on the table
        assert P.tilt_rad(st) < math.radians(60)  # leaning on the shaft at most, not fallen over
        nearest = min(np.linalg.norm(st.pos[:2] - P.shaft_xy(s)) for s in C.SHAFT_KEYS)
        assert nearest < C.PARTS[start.gear].tip_radius + C.SHAFT_RADIUS


def test_a_beside_start_puts_the_gear_down_a_few_millimetres_from_another_part_or_a_shaft(env):
    for start, states, _ in _starts(env, "pick", "beside"):
        st = states[start.gear]
        assert P.tilt_rad(st) <= P.TILT_TOL_RAD
        r = C.PARTS[start.gear].tip_radius
        to_shafts = [np.linalg.norm(st.pos[:2] - P.shaft_xy(s)) - r - C.SHAFT_RADIUS for s in C.SHAFT_KEYS]
        gaps = [_rim_gap(states, start.gear, st.pos), *to_shafts]
        plate_front = C.PLATE_CENTER_XY[1] - C.PLATE_HALF[1]
        gaps.append(plate_front - st.pos[1] - r)  # beside the plate's front edge
        # near something (the gap plus the fingers' room at a fixture), touching nothing
        assert min(g for g in gaps if g > -1e-3) < NEAR_GAP_M[1] + 0.03
        assert _rim_gap(states, start.gear, st.pos) > 0.002


def test_an_offcentre_insert_starts_holding_the_gear(env):
    for start, _, _ in _starts(env, "insert", "offcentre"):
        assert SimTruth(env).held_part() == start.gear


def test_a_crowded_place_aims_a_few_millimetres_from_another_part_or_the_plate(env):
    for start, states, _ in _starts(env, "place", "crowded"):
        gap = _rim_gap(states, start.gear, start.target)
        # with no other part on the table, the plate's front edge is the neighbour (the fingers' reach)
        reach = max(C.PARTS[start.gear].tip_radius, FINGER_CLEAR_M)
        edge = C.PLATE_CENTER_XY[1] - C.PLATE_HALF[1] - start.target[1] - reach
        assert gap + 1e-4 >= NEAR_GAP_M[0] + PLACE_SLACK_M
        assert min(gap, edge) < NEAR_GAP_M[1] + PLACE_SLACK_M + 1e-4


@pytest.mark.parametrize(
    ("skill", "kind"), [(s, k) for s, kinds in START_KINDS.items() for k in kinds if k != "handover"]
)
def test_the_scripted_expert_demonstrates_every_start_kind(env, skill, kind):
    start, _, _ = next(_starts(env, skill, kind))  # the first seed whose set-up works
    drive(env, padded(expert_actions(env, skill), get_skill_spec(skill).steps, env))
    part = C.PARTS[start.gear].label
    assert skill_outcome(SimTruth(env), skill, intended=part, held_before=part).success, kind


def test_a_handover_start_draws_the_scene_it_drew_before_start_kinds_existed(env):
    env.reset(seed=100_000)
    a = start_skill(env, "pick", np.random.default_rng([7, 100_000]), HandoverNoise())
    env.reset(seed=100_000)
    b = start_skill(env, "pick", np.random.default_rng([7, 100_000]), HandoverNoise(), kind="handover")
    assert a.gear == b.gear and np.allclose(a.pose, b.pose) and a.kind == b.kind == "handover"


def test_unknown_or_mismatched_kinds_are_refused_with_the_valid_ones():
    with pytest.raises(ConfigError, match="seated"):
        check_start_kind("insert", "seated")
    with pytest.raises(ConfigError, match="valid"):
        check_start_kind("pick", "upside-down")
    with pytest.raises(ConfigError, match="start kinds"):
        CollectConfig(skill="task", starts=("seated",))


def test_the_noise_is_given_as_millimetres_and_degrees():
    noise = HandoverNoise.parse("20,10")
    assert noise.xy_m == pytest.approx(0.02) and noise.yaw_rad == pytest.approx(math.radians(10))
    assert noise.label() == "+-20 mm / +-10 deg"
    for bad in ("20", "a,b", "20,10,3"):
        with pytest.raises(ValueError, match="MM,DEG"):
            HandoverNoise.parse(bad)
    with pytest.raises(ValueError, match="out of range"):
        HandoverNoise.parse("80,10")


def test_a_collection_draws_one_kind_per_seed_from_its_own_stream_and_keeps_old_stores_resumable():
    mixed = CollectConfig(skill="pick", starts=("handover", "seated", "tip"))
    kinds = [mixed.start_kind(s) for s in range(40)]
    assert set(kinds) == {"handover", "seated", "tip"}
    assert kinds == [mixed.start_kind(s) for s in range(40)]  # the same seed, the same kind
    assert mixed.to_json()["starts"] == ["handover", "seated", "tip"]
    assert "starts" not in CollectConfig(skill="pick").to_json()  # a store recorded before resumes
