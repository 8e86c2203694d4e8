"""The ``gear-3-misplaced`` variant in the env: its reset, its named table spots and their views."""

import dataclasses

import numpy as np
import pytest

from skillpoint.sim import constants as C
from skillpoint.sim import predicates as P
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv
from skillpoint.sim.oracle import SimTruth

SPOTS = ("table spot A", "table spot B", "table spot C")


@pytest.fixture
def misplaced_env():
    env = GearAssemblyEnv(
        EnvConfig(task="gear-3-misplaced", scene_size=(128, 128), render_policy_cameras=False)
    )
    yield env
    env.close()


@pytest.mark.parametrize("seed", [0, 2])  # seed 0: one misplaced gear; seed 2: a swapped pair
def test_reset_seats_the_misplaced_gears_where_the_layout_says_and_the_rest_lie_on_the_table(
    misplaced_env, seed
):
    _, info = misplaced_env.reset(seed=seed)
    layout = misplaced_env.layout
    assert len(layout.initial_shafts) == (1 if seed == 0 else 2)
    states = misplaced_env.gear_states()
    for gear, state in states.items():
        where = P.gear_location(state)
        if gear in layout.initial_shafts:
            assert where == P.GearLocation("shaft", layout.initial_shafts[gear], seated=True)
            assert abs(state.pos[2] - C.PLATE_TOP_Z) < 0.0005  # bottom on the plate top
        else:
            assert where == P.GearLocation("table")
    assert P.wrong_shafts(states, layout.assignment) == layout.initial_shafts
    assert info["is_success"] is False
    assert misplaced_env.location_labels() == ("left shaft", "middle shaft", "right shaft", *SPOTS)


def test_spots_are_free_in_view_and_points_on_the_table(misplaced_env):
    misplaced_env.reset(seed=1)
    truth = SimTruth(misplaced_env)
    states = misplaced_env.gear_states()
    assert P.free_spots(misplaced_env.table_spots(), states) == SPOTS
    points = misplaced_env.ground_truth_points()
    cam = misplaced_env.camera_model(C.SCENE_CAMERA)
    for label, (x, y) in misplaced_env.layout.table_spots.items():
        np.testing.assert_array_equal(truth.true_point(label), [x, y, 0.0])
        for image in ("current", "goal"):
            u, v = points[image][label]
            assert cam.contains(u, v)
            (uv,), _ = cam.world_to_pixel(np.array([x, y, 0.0]))
            assert (u, v) == pytest.approx(tuple(uv))
        assert label not in points["object"]
        for gear, st in states.items():  # >= 2 cm from every gear's rim
            assert np.linalg.norm(st.pos[:2] - (x, y)) >= C.GEARS[gear].tip_radius + 0.02


def test_a_spot_mask_is_its_tape_square_on_the_table(misplaced_env):
    misplaced_env.reset(seed=1)
    scene = misplaced_env.scene_images()
    cam = scene.camera
    masks = misplaced_env.views.part_masks("current")
    assert set(SPOTS) <= set(masks)
    assert set(misplaced_env.views.part_masks("goal", ("table spot B",))) == {"table spot B"}
    assert not set(SPOTS) & set(misplaced_env.views.part_masks("object"))
    for label, point in misplaced_env.table_spots().items():
        rows, cols = np.nonzero(masks[label])
        # At 128 px the table is ~4 mm a pixel: a 30 mm square covers a few tens of pixels.
        assert 20 <= rows.size <= 120, rows.size
        # The rendered depth (the renderer's, not the mask's ray maths) puts every mask pixel on the
        # table inside the square, give or take one pixel (4 mm).
        uv = np.stack([cols, rows], axis=1).astype(float)
        world = cam.pixel_to_world(uv, scene.depth[rows, cols])
        assert np.abs(world[:, 2]).max() < 0.002
        assert np.abs(world[:, :2] - point[:2]).max() < C.SPOT_SQUARE_M / 2 + 0.004
        u, v = misplaced_env.ground_truth_points()["current"][label]
        assert masks[label][round(v), round(u)]


def test_each_spot_is_marked_on_the_images_as_a_tape_square_with_its_letter():
    """At 512 px: the tape's yellow at every edge of each square, the letter's ink inside it, on the
    current and the goal image; a layout without spots shows neither."""
    env = GearAssemblyEnv(
        EnvConfig(task="gear-3-misplaced", scene_size=(512, 512), render_policy_cameras=False)
    )
    try:
        env.reset(seed=1)
        images = env.scene_images()
        cam = images.camera
        half = (C.SPOT_SQUARE_M - C.SPOT_TAPE_M) / 2  # the tape's centre line

        def pixel(image, x, y):
            uv, _ = cam.world_to_pixel(np.array([[x, y, 0.0]]))
            return image[round(uv[0, 1]), round(uv[0, 0])].astype(int)

        for name in ("current", "goal"):
            image = images.images[name]
            for label, (x, y, _) in env.table_spots().items():
                for dx, dy in ((0, half), (0, -half), (half, 0), (-half, 0)):
                    r, g, b = pixel(image, x + dx, y + dy)
                    assert r > 150 and g > 110 and b < 90, (name, label, (dx, dy), (r, g, b))  # yellow tape
                # every letter has ink in its middle row's first column (A: 11111, B: 11110, C: 10000)
                ink = pixel(image, x - 2 * C.SPOT_GLYPH_PX_M, y)
                assert ink.max() < 70, (name, label, ink)
                table = pixel(image, x + 0.02 + C.SPOT_SQUARE_M / 2, y)  # beside the square: the table
                assert table.min() > 90 and abs(table[0] - table[2]) < 30
        spots = list(env.table_spots().values())
        bare = dataclasses.replace(env.layout, table_spots={})
        env.reset(seed=1, options={"layout": bare})
        plain = env.scene_images().images["current"]
        for x, y, _ in spots:  # where the squares were: bare table now
            r, g, b = pixel(plain, x, y + half)
            assert not (r > 150 and g > 110 and b < 90)
        assert env.location_labels() == ("left shaft", "middle shaft", "right shaft")
    finally:
        env.close()


def test_variants_without_spots_have_none(small_env):
    small_env.reset(seed=0)
    assert small_env.table_spots() == {}
    assert small_env.location_labels() == ("left shaft", "middle shaft", "right shaft")
    with pytest.raises(KeyError, match="table spot A"):
        SimTruth(small_env).true_point("table spot A")


def test_the_oracle_answer_takes_a_swapped_gear_off_and_puts_it_down_on_a_spot(misplaced_env):
    misplaced_env.reset(seed=2)  # the large gear on the middle shaft, the small one on the left
    assert misplaced_env.layout.initial_shafts == {"large": "middle", "small": "left"}
    truth = SimTruth(misplaced_env)
    assert truth.next_step_answer(None) == ("pick", "large gear", None)
    # Holding either, its goal is taken by the other: put it down on the first free spot.
    assert truth.next_step_answer("large gear") == ("place", "large gear", "table spot A")
    assert truth.next_step_answer("small gear") == ("place", "small gear", "table spot A")


def test_same_seed_same_misplaced_start_and_rollout(misplaced_env):
    def rollout(seed):
        misplaced_env.reset(seed=seed)
        rng = np.random.default_rng(7)
        for _ in range(5):
            misplaced_env.step(rng.uniform(-1, 1, 5).astype(np.float32))
        return misplaced_env.layout, misplaced_env.data.qpos.copy()

    (layout_a, qpos_a), (layout_b, qpos_b) = rollout(5), rollout(5)
    assert (layout_a.initial_shafts, layout_a.table_spots) == (layout_b.initial_shafts, layout_b.table_spots)
    np.testing.assert_array_equal(qpos_a, qpos_b)
    assert rollout(6)[0].table_spots != layout_a.table_spots
