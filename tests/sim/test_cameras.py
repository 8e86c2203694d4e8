import numpy as np
import pytest

from skillpoint.geometry import surface_depth
from skillpoint.sim import constants as C


def test_ground_truth_points_land_on_the_parts(small_env):
    small_env.reset(seed=5)
    scene = small_env.scene_images()
    points = small_env.ground_truth_points()
    for name in ("object", "current", "goal"):
        img = scene.images[name].astype(int)
        for key, gear in C.GEARS.items():
            u, v = points[name][gear.label]
            assert 0 <= u < img.shape[1] and 0 <= v < img.shape[0]
            # The hub top around the point has the gear's dominant colour channel.
            patch = img[round(v) - 2 : round(v) + 3, round(u) - 2 : round(u) + 3].reshape(-1, 3).mean(0)
            assert int(np.argmax(patch)) == int(np.argmax(gear.rgba[:3])), (name, key, patch)


def test_depth_back_projection_recovers_the_table_and_shaft_tips(small_env):
    small_env.reset(seed=5)
    scene = small_env.scene_images()
    cam = scene.camera
    # A table point with nothing on it (front-left corner of the work area).
    world = np.array([-0.22, -0.19, 0.0])
    (uv,), _ = cam.world_to_pixel(world)
    d = scene.depth[round(uv[1]), round(uv[0])]
    back = cam.pixel_to_world(uv, d)[0]
    np.testing.assert_allclose(back, world, atol=0.004)
    # Shaft tips: the nearest surface under the marker is the tip.
    for key in C.SHAFT_KEYS:
        u, v = small_env.ground_truth_points()["current"][C.shaft_label(key)]
        tip = cam.pixel_to_world((u, v), surface_depth(scene.depth, u, v, window=1, percentile=0))[0]
        np.testing.assert_allclose(tip, small_env.shaft_tip(key), atol=0.004)


def test_camera_model_round_trip_on_env_cameras(small_env):
    small_env.reset(seed=1)
    rng = np.random.default_rng(0)
    pts = rng.uniform([-0.2, -0.15, 0], [0.2, 0.15, 0.1], (20, 3))
    for cam_name in ("scene", "front", "side", "wrist"):
        cam = small_env.camera_model(cam_name)
        uv, depth = cam.world_to_pixel(pts)
        front = depth > 0
        np.testing.assert_allclose(cam.pixel_to_world(uv[front], depth[front]), pts[front], atol=1e-9)


def test_three_vlm_images_have_the_configured_size_and_differ(small_env):
    small_env.reset(seed=2)
    scene = small_env.scene_images()
    for img in scene.images.values():
        assert img.shape == (160, 160, 3)
    assert scene.depth.shape == (160, 160)
    cur, goal, obj = (scene.images[n].astype(int) for n in ("current", "goal", "object"))
    assert np.abs(cur - goal).mean() > 1.0
    assert np.abs(cur - obj).mean() > 5.0


def test_a_step_renders_only_the_selected_policy_cameras_and_the_selection_is_restorable(small_env):
    env = small_env
    env.reset(seed=100000)
    still = np.zeros(5, np.float32)
    assert set(C.POLICY_CAMERAS) <= set(env.step(still)[0])  # by default every camera
    assert env.select_cameras(["side", "wrist"]) is None  # the previous selection: all
    obs = env.step(still)[0]
    assert [k for k in C.POLICY_CAMERAS if k in obs] == ["wrist", "side"]
    assert obs["wrist"].any() and obs["side"].any()  # rendered, not blank
    assert env.select_cameras(()) == ("wrist", "side")
    obs = env.step(still)[0]
    assert not set(C.POLICY_CAMERAS) & set(obs) and {"ee_pose", "gripper", "wrench"} <= set(obs)
    full = env.policy_observation()  # asked for explicitly: every camera, whatever is selected
    assert all(full[k].any() for k in C.POLICY_CAMERAS)
    with pytest.raises(ValueError, match=r"no policy camera \['scene'\]"):
        env.select_cameras(["scene"])
    assert env.select_cameras(None) == ()
    assert set(C.POLICY_CAMERAS) <= set(env.step(still)[0])


def test_the_scene_views_read_the_env_through_its_public_methods_only():
    """`SceneViews` owns its scratch states and cache; it reaches into no private of the env."""
    import ast
    import inspect

    from skillpoint.sim import views

    tree = ast.parse(inspect.getsource(views))
    private = sorted(
        {
            node.attr
            for node in ast.walk(tree)
            if isinstance(node, ast.Attribute)
            and node.attr.startswith("_")
            and ast.unparse(node.value) in ("env", "self.env")
        }
    )
    assert private == []
