"""Locate: a marker on the current image -> the 3-D point Move goes to, from the depth image alone."""

import numpy as np
import pytest

from skillpoint.control import drive
from skillpoint.perception.locate import depth_locate, find_objects, segment_locate
from skillpoint.sim import constants as C
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv
from skillpoint.sim.expert import CLOSE, OPEN, ScriptedExpert
from skillpoint.sim.oracle import SimTruth
from skillpoint.types import MarkedScene, Marker

PARTS = ("small gear", "medium gear", "large gear")
SHAFTS = ("left shaft", "middle shaft", "right shaft")


@pytest.fixture(scope="module")
def cell():
    env = GearAssemblyEnv(EnvConfig(task="gear-3", render_policy_cameras=False))
    env.reset(seed=2)
    yield env, SimTruth(env)
    env.close()


def scene_with(images, truth, offsets=None, extra=()):
    """A marked scene whose current-image markers sit at the true pixels plus ``offsets``."""
    offsets = offsets or {}
    gt = truth.ground_truth_points()["current"]
    markers = [
        Marker(
            i + 1,
            "current",
            label,
            gt[label][0] + offsets.get(label, (0, 0))[0],
            gt[label][1] + offsets.get(label, (0, 0))[1],
            "object" if "gear" in label else "location",
        )
        for i, label in enumerate((*PARTS, *SHAFTS))
    ]
    return MarkedScene(images.images, (*markers, *extra), source=images)


def by_label(scene, label):
    return next(m for m in scene.markers if m.label == label)


@pytest.mark.parametrize("label", ["small gear", "large gear", "left shaft", "right shaft"])
@pytest.mark.parametrize("offset", [(0, 0), (9, -6), (-12, 10)])
def test_segment_finds_the_centre_and_top_of_the_part_a_pixel_lands_on_or_beside(cell, label, offset):
    """A pixel up to ~15 px off (off a 9-px shaft, onto the plate behind it) still locates the part
    within 1.5 mm; back-projecting the pixel itself is centimetres off, and 2 cm low off a shaft."""
    env, truth = cell
    scene = scene_with(env.scene_images(), truth, {label: offset})
    true = truth.true_point(label)
    got = segment_locate()(by_label(scene, label), scene)
    assert np.linalg.norm(got[:2] - true[:2]) < 0.0015 and abs(got[2] - true[2]) < 0.0015
    if offset != (0, 0):
        naive = depth_locate()(by_label(scene, label), scene)
        assert np.linalg.norm(naive - true) > 0.005  # the lever is what makes the difference


def test_a_marker_that_strayed_towards_a_neighbours_shaft_does_not_take_it(cell):
    """The left shaft's marker lands right beside the middle shaft (a 16-px pointer's bad draw): the
    middle shaft's own marker keeps the middle shaft, and the left marker gets the left shaft."""
    env, truth = cell
    gt = truth.ground_truth_points()["current"]
    stray = (
        gt["middle shaft"][0] - gt["left shaft"][0] - 12,
        gt["middle shaft"][1] - gt["left shaft"][1] + 4,
    )
    scene = scene_with(env.scene_images(), truth, {"left shaft": stray})
    locate = segment_locate()
    left = locate(by_label(scene, "left shaft"), scene)
    middle = locate(by_label(scene, "middle shaft"), scene)
    assert np.linalg.norm(left[:2] - truth.true_point("left shaft")[:2]) < 0.0015
    assert np.linalg.norm(middle[:2] - truth.true_point("middle shaft")[:2]) < 0.0015
    # alone, the stray marker would be matched to the nearest object: the middle shaft
    alone = MarkedScene(scene.images, (by_label(scene, "left shaft"),), source=scene.source)
    assert np.linalg.norm(locate(alone.markers[0], alone)[:2] - truth.true_point("middle shaft")[:2]) < 0.0015


def test_a_free_table_spot_is_located_by_its_depth(cell):
    env, truth = cell
    images = env.scene_images()
    spot = np.array([[0.17, -0.15, 0.0]])
    uv, _ = images.camera.world_to_pixel(spot)
    marker = Marker(9, "current", "table spot A", float(uv[0, 0]), float(uv[0, 1]), "location")
    scene = scene_with(images, truth, extra=(marker,))
    assert all(np.linalg.norm(st.pos[:2] - spot[0, :2]) > 0.08 for st in env.gear_states().values())
    got = segment_locate()(marker, scene)
    np.testing.assert_allclose(got, depth_locate()(marker, scene))
    # (the window's nearest depths, on the camera's slant view of the table: a few mm high)
    assert abs(got[2]) < 0.004 and np.linalg.norm(got[:2] - spot[0, :2]) < 0.004


def test_the_objects_of_a_scene_are_the_parts_and_shafts(cell):
    """Exactly the three gears and the three shafts, one object each, centred on it: no spurious object
    (the plate's edge, the parked gripper, a gear's teeth found apart from its hub) and none found twice."""
    env, truth = cell
    images = env.scene_images()
    objects = find_objects(images.depth, images.camera)
    truths = np.array([truth.true_point(label) for label in (*PARTS, *SHAFTS)])  # (6, 3)
    found = np.asarray(objects.points).reshape(-1, 3)  # (K, 3)
    assert len(found) == len(truths), found
    distance = np.linalg.norm(found[:, None, :] - truths[None, :, :], axis=-1)  # (K, 6)
    nearest = distance.argmin(axis=1)
    assert sorted(nearest.tolist()) == list(range(len(truths)))  # each object is a different thing
    assert (distance.min(axis=1) < 0.0015).all(), distance.min(axis=1)


@pytest.mark.parametrize("gear", ["medium", "large"])
def test_a_gear_seated_on_a_shaft_is_one_object_with_the_hub_on_top(gear):
    """The large gear goes on the right shaft, under the gripper's home pose: the parked robot (left
    out of the height map) neither hides it nor joins it, and no other object (the plate's front
    face) is found beside the parts and shafts."""
    env = GearAssemblyEnv(EnvConfig(task="gear-3", render_policy_cameras=False))
    try:
        env.reset(seed=2)
        expert = ScriptedExpert(env)
        shaft = env.layout.assignment[gear]
        drive(env, expert.move_to(expert.pick_hover(gear), grip=OPEN))
        drive(env, expert.pick(gear))
        drive(env, expert.move_to(expert.insert_hover(shaft), grip=CLOSE))
        drive(env, expert.insert(gear, shaft))
        drive(env, expert.init())
        np.testing.assert_allclose(env.tcp_pose()[:3], C.HOME_POSE[:3], atol=0.005)
        truth = SimTruth(env)
        images = env.scene_images()
        scene = scene_with(images, truth, {f"{gear} gear": (7, 5)})
        got = segment_locate()(by_label(scene, f"{gear} gear"), scene)
        hub_top = np.array([*env.shaft_tip(shaft)[:2], C.PLATE_TOP_Z + C.GEAR_HEIGHT])
        assert np.linalg.norm(got - hub_top) < 0.0015
        # the three gears and the two free shafts, nothing else
        assert len(find_objects(images.depth, images.camera).points) == 5
    finally:
        env.close()
