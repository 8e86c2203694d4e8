"""The identity check: a Stage-1 point on another part or shaft than the name it was asked for."""

import dataclasses

import numpy as np
import pytest

from skillpoint.agent import AgentConfig, AssemblyAgent
from skillpoint.perception.cellview import view_cell
from skillpoint.perception.identity import check_identity
from skillpoint.perception.oracle import OraclePointer
from skillpoint.reasoning.rule import RuleReasoner
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv
from skillpoint.sim.oracle import SimTruth
from skillpoint.skills import load_skills
from skillpoint.stages import build_stages
from skillpoint.types import Point, PointingResult


@pytest.fixture(scope="module")
def cell_env():
    env = GearAssemblyEnv(
        EnvConfig(task="gear-3-misplaced", scene_size=(256, 256), render_policy_cameras=False)
    )
    env.reset(seed=5)
    yield env
    env.close()


def _points(env, swaps=()):
    """The oracle's current-image points, with the named pairs' pixels swapped (a confused pointer)."""
    gt = dict(SimTruth(env).ground_truth_points()["current"])
    for a, b in swaps:
        gt[a], gt[b] = gt[b], gt[a]
    return PointingResult(tuple(Point("current", k, u, v) for k, (u, v) in gt.items()))


def _check(env, points):
    images = env.scene_images()
    view = view_cell(images.depth, images.camera, env.cell())
    return check_identity(points, {"current": view}, images.camera, env.cell())


def test_swapped_part_points_are_moved_onto_the_parts_they_name(cell_env):
    truth = SimTruth(cell_env).ground_truth_points()["current"]
    checked, checks = _check(cell_env, _points(cell_env, [("small gear", "large gear")]))
    moved = {c.label: c for c in checks}
    assert set(moved) == {"small gear", "large gear"} and {c.action for c in checks} == {"moved"}
    assert "it lands on the large gear" in moved["small gear"].reason
    for p in checked.points:
        if p.label in ("small gear", "large gear"):  # back on the named part's hub top
            assert np.hypot(p.u - truth[p.label][0], p.v - truth[p.label][1]) < 3.0, p


def test_a_shaft_point_on_another_shaft_goes_to_the_named_fixture(cell_env):
    truth = SimTruth(cell_env).ground_truth_points()["current"]
    checked, checks = _check(cell_env, _points(cell_env, [("left shaft", "right shaft")]))
    assert {c.label for c in checks} == {"left shaft", "right shaft"}
    assert all("not the" in c.reason and "(the cell's fixture)" in c.reason for c in checks)
    for p in checked.points:
        if p.label in ("left shaft", "right shaft"):
            assert np.hypot(p.u - truth[p.label][0], p.v - truth[p.label][1]) < 4.0, p


def test_a_spot_point_off_its_marking_is_moved_onto_it_and_correct_points_are_kept(cell_env):
    truth = SimTruth(cell_env).ground_truth_points()["current"]
    points = _points(cell_env)
    spot = next(k for k in truth if k.startswith("table spot"))
    off = [dataclasses.replace(p, u=p.u + 25) if p.label == spot else p for p in points.points]
    checked, checks = _check(cell_env, PointingResult(tuple(off)))
    assert [(c.label, c.action) for c in checks] == [(spot, "moved")]
    fixed = next(p for p in checked.points if p.label == spot)
    assert np.hypot(fixed.u - truth[spot][0], fixed.v - truth[spot][1]) < 1.5
    assert _check(cell_env, points)[1] == ()  # the oracle's own points: nothing to correct


def test_a_point_on_a_part_when_the_named_part_is_not_seen_is_dropped(cell_env):
    """The medium gear's point lands on the small gear, and no object of the medium gear's size is
    on the cell (here: it is left out of the depth map, as if the gripper held it)."""
    images = cell_env.scene_images()
    view = view_cell(images.depth, images.camera, cell_env.cell())
    no_medium = dataclasses.replace(view, sightings=tuple(s for s in view if s.part != "medium gear"))
    points = _points(cell_env, [("medium gear", "small gear")])
    kept = PointingResult(tuple(p for p in points.points if p.label != "small gear"))
    checked, checks = check_identity(kept, {"current": no_medium}, images.camera, cell_env.cell())
    assert [(c.label, c.action) for c in checks] == [("medium gear", "dropped")]
    assert "no object of the medium gear's size is seen: pointing again" in checks[0].reason
    assert ("current", "medium gear") in checked.missing
    assert "medium gear" not in {p.label for p in checked.points if p.image == "current"}


def test_a_point_dropped_on_the_current_image_leaves_the_goal_image_to_be_checked(cell_env):
    """Found by a bench under mask + miss + confusion: a drop on the current image, then the goal
    image's points checked, raised AttributeError on the dropped slot."""
    images = cell_env.scene_images()
    view = view_cell(images.depth, images.camera, cell_env.cell())
    no_medium = dataclasses.replace(view, sightings=tuple(s for s in view if s.part != "medium gear"))
    current = _points(cell_env, [("medium gear", "small gear")])
    current = tuple(p for p in current.points if p.label != "small gear")
    goal = tuple(dataclasses.replace(p, image="goal") for p in _points(cell_env).points)
    checked, checks = check_identity(
        PointingResult(current + goal), {"current": no_medium, "goal": view}, images.camera, cell_env.cell()
    )
    assert [(c.image, c.label, c.action) for c in checks] == [("current", "medium gear", "dropped")]
    assert {p.label for p in checked.points if p.image == "goal"} == {p.label for p in goal}


class SwappingPointer:
    """The oracle, with the small and the large gear's current-image points swapped every time."""

    def __init__(self, env):
        self.truth = SimTruth(env)

    def point(self, images, objects, locations):
        def table():
            t = {k: dict(v) for k, v in self.truth.ground_truth_points().items()}
            cur = t["current"]
            if "small gear" in cur and "large gear" in cur:
                cur["small gear"], cur["large gear"] = cur["large gear"], cur["small gear"]
            return t

        return OraclePointer(table).point(images, objects, locations)


@pytest.mark.parametrize("check", [True, False])
def test_a_confused_label_in_front_of_the_loop_is_caught(check):
    """Stage 1 names the large gear 'small gear' and the small one 'large gear'. With the check the
    loop's first pick (of one of the two) takes the gear it meant and the trace says which points it
    moved; without it, Move goes to the other gear and the pick grasps the wrong one."""
    env = GearAssemblyEnv(EnvConfig(task="gear-3", scene_size=(256, 256), render_policy_cameras=False))
    try:
        env.reset(seed=100000)
        stages = build_stages(truth=SimTruth(env), cell=env.cell())
        agent = AssemblyAgent(
            env,
            SwappingPointer(env),
            RuleReasoner(),
            load_skills("scripted"),
            AgentConfig(max_iterations=1, check_identity=check),
            locate=stages.locate,
        )
        first = agent.run().steps[0]
    finally:
        env.close()
    meant = first.object_label
    assert first.decision.skill == "pick" and meant in ("small gear", "large gear")
    other = ({"small gear", "large gear"} - {meant}).pop()
    if check:
        assert {c["label"] for c in first.identity} == {"small gear", "large gear"}
        assert first.outcome == "success" and first.judges["observed"]["holding"] == meant
    else:
        assert first.identity == ()
        assert first.outcome == "failed"
        assert first.error == f"grasped the {other} instead of the {meant}: the {other} is held"
