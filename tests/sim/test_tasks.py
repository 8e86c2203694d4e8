import math

import numpy as np
import pytest

from skillpoint.sim import constants as C
from skillpoint.sim.tasks import TASKS, get_task, sample_layout


@pytest.mark.parametrize("name", list(TASKS))
def test_layouts_are_valid_for_every_task(name):
    task = get_task(name)
    for seed in range(20):
        layout = sample_layout(task, np.random.default_rng(seed))
        assert set(layout.gear_poses) == set(task.gears)
        assert set(layout.assignment) == set(task.gears)
        assert len(set(layout.assignment.values())) == len(task.gears)  # one gear per shaft
        items = list(layout.gear_poses.items())
        for i, (a, (xa, ya, _)) in enumerate(items):
            r = C.GEARS[a].tip_radius
            assert C.SPAWN_LOW[0] + r <= xa <= C.SPAWN_HIGH[0] - r
            assert C.SPAWN_LOW[1] + r <= ya <= C.SPAWN_HIGH[1] - r
            for b, (xb, yb, _) in items[i + 1 :]:
                assert math.hypot(xa - xb, ya - yb) > r + C.GEARS[b].tip_radius
        assert (layout.distractor_pose is not None) == task.distractor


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
