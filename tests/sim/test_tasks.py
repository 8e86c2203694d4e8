import math

import numpy as np
import pytest

from skillpoint.sim import constants as C
from skillpoint.sim.tasks import TASKS, TaskSpec, get_task, sample_layout, spot_area


def _footprint(key):
    """Radius a thing on the table keeps clear: its `footprint`, or the distractor block's half-diagonal."""
    return C.PARTS[key].footprint if key in C.PARTS else math.hypot(*C.DISTRACTOR_HALF[:2])


@pytest.mark.parametrize("name", list(TASKS))
def test_layouts_are_valid_for_every_task(name):
    task = get_task(name)
    for seed in range(20):
        layout = sample_layout(task, np.random.default_rng(seed))
        assert set(layout.gear_poses) == set(task.gears)
        assert set(layout.assignment) == set(task.gears)
        gears = task.gear_keys  # one gear per shaft (a spacer shares its gear's)
        assert len({layout.assignment[g] for g in gears}) == len(gears)
        assert all(layout.assignment[lo] == layout.assignment[up] for lo, up in layout.under.items())
        for key, shaft in layout.initial_shafts.items():  # a gear starting on a shaft is centred on it
            assert layout.gear_poses[key][:2] == (C.SHAFT_X[C.SHAFT_KEYS.index(shaft)], C.SHAFT_Y)
        assert (layout.distractor_pose is not None) == task.distractor
        items = [(k, pose) for k, pose in layout.gear_poses.items() if k not in layout.initial_shafts]
        if layout.distractor_pose is not None:
            items.append(("distractor", layout.distractor_pose))
        for i, (a, (xa, ya, _)) in enumerate(items):
            r = _footprint(a)
            assert C.SPAWN_LOW[0] + r <= xa <= C.SPAWN_HIGH[0] - r
            assert C.SPAWN_LOW[1] + r <= ya <= C.SPAWN_HIGH[1] - r
            for b, (xb, yb, _) in items[i + 1 :]:
                # the promise of sim/tasks.py: at least 15 mm apart rim to rim (the fingers fit between)
                gap = math.hypot(xa - xb, ya - yb) - r - _footprint(b)
                assert gap >= 0.015, (name, seed, a, b, gap)


def test_assignment_is_fixed_or_drawn():
    fixed = {
        tuple(sorted(sample_layout(get_task("gear-3"), np.random.default_rng(s)).assignment.items()))
        for s in range(10)
    }
    drawn = {
        tuple(sorted(sample_layout(get_task("gear-3-shuffled"), np.random.default_rng(s)).assignment.items()))
        for s in range(30)
    }
    assert fixed == {(("large", "right"), ("medium", "middle"), ("small", "left"))}
    assert len(drawn) > 3


def test_unknown_task_lists_valid_names():
    with pytest.raises(KeyError, match="gear-3-shuffled"):
        get_task("gear-7")


def test_existing_layouts_are_those_of_the_code_before_the_misplaced_variant():
    # Values printed by the tasks.py of commit 20a8032 (before the misplaced variant) for seed 7.
    layout = sample_layout(get_task("gear-3-distractor"), np.random.default_rng(7))
    assert layout.gear_poses["small"] == (0.04603513171051746, -0.0301844954661986, 1.7321842783482628)
    assert layout.assignment == {"small": "right", "medium": "middle", "large": "left"}
    assert layout.distractor_pose == (-0.0115563077746485, -0.11068496946720112, -1.3921929384957314)
    assert layout.light_scale == 0.9802110870949796
    assert layout.object_order == ("small", "medium", "large")
    for name in ("gear-1", "gear-2", "gear-3", "gear-3-shuffled", "gear-3-distractor"):
        layout = sample_layout(get_task(name), np.random.default_rng(7))
        assert (layout.initial_shafts, layout.table_spots) == ({}, {}), name


def _misplaced_layouts(n):
    task = get_task("gear-3-misplaced")
    return [sample_layout(task, np.random.default_rng(seed)) for seed in range(n)]


def test_misplaced_starts_with_one_gear_on_another_goal_or_a_swapped_pair_about_half_each():
    single = swapped = 0
    for layout in _misplaced_layouts(40):
        starts = layout.initial_shafts
        goal_of = {shaft: gear for gear, shaft in layout.assignment.items()}
        for gear, shaft in starts.items():
            assert shaft != layout.assignment[gear]  # every starting gear is on a wrong shaft
        if len(starts) == 1:
            ((gear, shaft),) = starts.items()
            assert layout.assignment[gear] not in starts.values()  # its own goal is free
            assert goal_of[shaft] != gear
            single += 1
        else:
            assert len(starts) == 2
            a, b = starts
            assert (starts[a], starts[b]) == (layout.assignment[b], layout.assignment[a])  # a cycle
            swapped += 1
    # 40 fair draws: 20 +- 3.2 (one sd); 12..28 is 2.5 sd either side.
    assert single + swapped == 40
    assert 12 <= single <= 28, (single, swapped)


def test_table_spots_are_named_free_and_in_front_of_the_plate():
    lo, hi = spot_area()
    assert tuple(lo) == pytest.approx((-0.17, -0.14)) and tuple(hi) == pytest.approx((0.17, -0.03))
    for layout in _misplaced_layouts(30):
        assert list(layout.table_spots) == ["table spot A", "table spot B", "table spot C"]
        spots = list(layout.table_spots.values())
        for i, (x, y) in enumerate(spots):
            assert -0.17 <= x <= 0.17 and -0.14 <= y <= -0.03  # plate front edge: y = 0.055
            for gear, (gx, gy, _) in layout.gear_poses.items():
                if gear not in layout.initial_shafts:  # >= 2 cm from the rim (drawn: 4.5 cm)
                    assert math.hypot(x - gx, y - gy) >= C.GEARS[gear].tip_radius + 0.045
            for sx, sy in spots[i + 1 :]:
                assert math.hypot(x - sx, y - sy) >= 0.075  # two large gears (r 30 mm) 15 mm apart


def test_task_spec_rejects_bad_variants():
    with pytest.raises(ValueError, match="table_spots"):
        TaskSpec("x", "x", ("small",), table_spots=4)
    with pytest.raises(ValueError, match="two gears"):
        TaskSpec("x", "x", ("small",), misplaced=True)


def test_golden_layouts_of_the_misplaced_and_stacked_variants():
    # Values printed by sim/tasks.py at commit ad1f62e for seed 7: a change of the draws shows here.
    layout = sample_layout(get_task("gear-3-misplaced"), np.random.default_rng(7))
    assert layout.gear_poses == {
        "small": (0.04603513171051746, -0.0301844954661986, 1.7321842783482628),
        "medium": (0.0, 0.1, 2.3471055195601043),
        "large": (0.08, 0.1, 1.8665422699470895),
    }
    assert layout.assignment == {"small": "left", "medium": "right", "large": "middle"}
    assert layout.initial_shafts == {"large": "right", "medium": "middle"}  # a swapped pair
    assert layout.table_spots == {
        "table spot A": (-0.0010630319662085497, -0.11277335857699361),
        "table spot B": (-0.16599003131554801, -0.11883576416161584),
        "table spot C": (0.11221622813259349, -0.12300928108324163),
    }
    assert layout.under == {} and layout.object_order == ("small", "medium", "large")
    assert layout.light_scale == 1.0143888614955607

    layout = sample_layout(get_task("gear-3-stacked"), np.random.default_rng(7))
    assert layout.gear_poses == {
        "small": (0.04603513171051746, -0.0301844954661986, 1.7321842783482628),
        "medium": (-0.09727665474333048, -0.10977938067100806, 2.3471055195601043),
        "large": (-0.16820979644770462, -0.04966487397789571, 1.8665422699470895),
        "spacer": (-0.010902116033134929, -0.10666643304987553, -1.3921929384957314),
    }
    assert layout.assignment == {"small": "right", "medium": "middle", "large": "left", "spacer": "middle"}
    assert layout.under == {"spacer": "medium"} and layout.initial_shafts == {}
    assert layout.table_spots == {
        "table spot A": (0.12931293235348176, -0.08392301091447346),
        "table spot B": (-0.04098830167289377, -0.032337732714765616),
    }
    assert layout.object_order == ("spacer", "medium", "large", "small")
    assert layout.light_scale == 1.0202291890718536
