"""The simulated RGB-D camera (`skillpoint.sim.rgbd`): the errors it adds are the profile's."""

import math

import numpy as np
import pytest

from skillpoint.geometry import CameraModel
from skillpoint.sensor import D435, IDEAL, CalibrationError, CameraSetup, DepthNoise
from skillpoint.sim.rgbd import RGBDCamera, _blobs, _flying_pixels, _occlusion_shadow

H, W = 120, 160


def _camera(fovy=60.0, rotation=None):
    rotation = np.eye(3) if rotation is None else rotation
    return CameraModel("scene", W, H, fovy, np.array([0.1, -0.2, 0.9]), rotation)


def _plane(z=0.7):
    return np.full((H, W), z, np.float32)


def _grey(level=128):
    return np.full((H, W, 3), level, np.uint8)


def _turned():
    a, b = math.radians(30), math.radians(120)
    rz = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    rx = np.array([[1, 0, 0], [0, math.cos(b), -math.sin(b)], [0, math.sin(b), math.cos(b)]])
    return rz @ rx


def _angle_deg(r):
    return math.degrees(math.acos(np.clip((np.trace(r) - 1) / 2, -1.0, 1.0)))


def test_ideal_camera_returns_the_very_same_arrays_and_camera():
    cam = RGBDCamera(CameraSetup(), seed=3)
    depth, rgb, true = _plane(), _grey(), _camera()
    assert cam.ideal
    assert cam.depth(depth, rgb, true) is depth
    assert cam.rgb(rgb) is rgb
    assert cam.camera(true) is true


def test_d435_on_a_flat_plane_has_the_stated_noise_unit_and_holes():
    cam = RGBDCamera(CameraSetup(D435), seed=1)
    assert not cam.ideal
    out = cam.depth(_plane(0.7), _grey(), _camera())
    assert out.shape == (H, W) and out.dtype == np.float32
    assert not np.isnan(out).any()
    valid = out > 0
    sigma = D435.sigma_at(0.7)
    assert sigma / 1.5 < out[valid].std() < sigma * 1.5
    assert abs(out[valid].mean() - 0.7) < 0.001
    steps = out[valid].astype(np.float64) / D435.unit_m
    np.testing.assert_allclose(steps, np.rint(steps), atol=1e-3)
    hole_share = 1.0 - valid.mean()
    assert 0.3 * D435.hole_fraction < hole_share < 5 * D435.hole_fraction
    assert set(np.unique(out[~valid])) == {0.0}


def test_same_seed_repeats_and_another_seed_differs():
    args = (_plane(0.7), _grey(), _camera())
    a = RGBDCamera(CameraSetup(D435), seed=7).depth(*args)
    b = RGBDCamera(CameraSetup(D435), seed=7).depth(*args)
    c = RGBDCamera(CameraSetup(D435), seed=8).depth(*args)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_successive_frames_draw_new_noise():
    cam = RGBDCamera(CameraSetup(D435), seed=7)
    args = (_plane(0.7), _grey(), _camera())
    first, second = cam.depth(*args), cam.depth(*args)
    both = (first > 0) & (second > 0)
    assert (first[both] != second[both]).mean() > 0.5


def test_calibration_error_moves_and_turns_the_given_camera_by_its_size():
    setup = CameraSetup(IDEAL, CalibrationError(0.002, 0.3))
    true = _camera(rotation=_turned())
    given = RGBDCamera(setup, seed=4).camera(true)
    assert not RGBDCamera(setup, seed=4).ideal
    assert np.linalg.norm(given.position - true.position) == pytest.approx(0.002, rel=1e-9)
    assert _angle_deg(given.rotation @ true.rotation.T) == pytest.approx(0.3, rel=1e-6)
    np.testing.assert_allclose(given.rotation @ given.rotation.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(given.rotation) == pytest.approx(1.0)
    assert (given.name, given.width, given.height, given.fovy_deg) == ("scene", W, H, true.fovy_deg)
    np.testing.assert_array_equal(true.position, [0.1, -0.2, 0.9])  # the true camera is untouched
    np.testing.assert_array_equal(true.rotation, _turned())


def test_calibration_error_is_repeatable_per_seed_and_fixed_per_episode():
    setup = CameraSetup(IDEAL, CalibrationError(0.002, 0.3))
    true = _camera(rotation=_turned())
    cam = RGBDCamera(setup, seed=4)
    a, again = cam.camera(true), cam.camera(true)
    b = RGBDCamera(setup, seed=4).camera(true)
    c = RGBDCamera(setup, seed=5).camera(true)
    np.testing.assert_array_equal(a.position, again.position)
    np.testing.assert_array_equal(a.position, b.position)
    np.testing.assert_array_equal(a.rotation, b.rotation)
    assert not np.allclose(a.position, c.position)
    assert not np.allclose(a.rotation, c.rotation)


def test_no_calibration_error_gives_the_true_camera_and_ideal_noise_the_true_depth():
    true = _camera()
    assert RGBDCamera(CameraSetup(D435), seed=1).camera(true) is true
    depth = _plane()
    calibrated_only = RGBDCamera(CameraSetup(IDEAL, CalibrationError(0.002, 0.3)), seed=1)
    assert calibrated_only.depth(depth, _grey(), true) is depth


def _box_scene():
    depth = _plane(0.7)
    depth[40:80, 50:90] = 0.6  # a nearer box, columns 50..89
    return depth


def test_occlusion_shadow_is_beside_the_near_box_at_larger_u_only():
    shadow_only = DepthNoise(name="shadow", baseline_m=0.05)
    camera = _camera(fovy=30.0)
    fb = camera.focal_xy[0] * shadow_only.baseline_m
    width = math.floor(fb * (1 / 0.6 - 1 / 0.7))
    assert width >= 2
    out = RGBDCamera(CameraSetup(shadow_only), seed=0).depth(_box_scene(), _grey(), camera)
    holes = out == 0
    assert holes[40:80, 90 : 90 + width].all()  # the background just right of the box
    assert holes.sum() == 40 * width  # and nothing else: not left of it, not above or below it
    assert not holes[:, :90].any() and not holes[:, 90 + width :].any()
    np.testing.assert_array_equal(out[~holes], _box_scene()[~holes])


def test_occlusion_shadow_helper_follows_its_disparity_rule():
    z = np.array([[0.7, 0.7, 0.5, 0.5, 0.7, 0.7, 0.7, 0.7, 0.7, 0.7]])
    fb = 10.0  # disparity 14.3 px at 0.7 m, 20 px at 0.5 m: 5.7 px larger on the box
    hidden = _occlusion_shadow(z, fb)
    np.testing.assert_array_equal(hidden[0], [False] * 4 + [True] * 5 + [False])
    assert not _occlusion_shadow(np.full((3, 8), 0.7), fb).any()


def test_d435_shadow_is_a_hole_beside_the_box():
    camera = _camera(fovy=30.0)
    out = RGBDCamera(CameraSetup(D435), seed=2).depth(_box_scene(), _grey(), camera)
    assert (out[40:80, 90:92] == 0).all()


def test_dark_pixels_lose_depth_at_their_rate_and_bright_grey_ones_do_not():
    rgb = _grey(128)
    rgb[:, : W // 2] = 0
    out = RGBDCamera(CameraSetup(D435), seed=5).depth(_plane(0.7), rgb, _camera())
    dark_holes = (out[:, : W // 2] == 0).mean()
    grey_holes = (out[:, W // 2 :] == 0).mean()
    assert abs(dark_holes - D435.dark_hole_p) < 0.06
    assert grey_holes < 0.05


def test_specular_highlights_lose_depth():
    rgb = _grey(128)
    rgb[:, : W // 2] = 255
    out = RGBDCamera(CameraSetup(D435), seed=5).depth(_plane(0.7), rgb, _camera())
    assert abs((out[:, : W // 2] == 0).mean() - D435.specular_hole_p) < 0.06


def test_depth_outside_the_cameras_range_is_a_hole():
    cam = RGBDCamera(CameraSetup(D435), seed=0)
    assert (cam.depth(_plane(0.2), _grey(), _camera()) == 0).all()
    assert (cam.depth(_plane(3.5), _grey(), _camera()) == 0).all()


def test_rgb_gets_a_gain_per_episode_and_noise_per_frame():
    image = _grey(128)
    for seed in range(5):
        cam = RGBDCamera(CameraSetup(D435), seed=seed)
        first, second = cam.rgb(image), cam.rgb(image)
        assert first.dtype == np.uint8 and first.shape == image.shape
        gain = first.astype(float).mean() / 128
        assert 1 - D435.exposure_spread - 0.01 < gain < 1 + D435.exposure_spread + 0.01
        assert second.astype(float).mean() / 128 == pytest.approx(gain, abs=0.005)
        assert 1.0 < (first.astype(float) - second).std() < 4.0  # two frames' read noise, 2 levels each
    assert image.min() == image.max() == 128  # the input is untouched


def test_rgb_clips_to_the_8_bit_range():
    image = np.zeros((H, W, 3), np.uint8)
    image[:, W // 2 :] = 255
    out = RGBDCamera(CameraSetup(D435), seed=0).rgb(image)
    assert out.dtype == np.uint8
    assert out[:, : W // 2].max() < 20 and out[:, W // 2 :].min() > 200


def test_flying_pixels_land_between_the_two_sides_of_a_step():
    z = np.full((40, 40), 0.7)
    z[:, 20:] = 0.5
    rng = np.random.default_rng(0)
    out = _flying_pixels(z, 0.5, 0.001, rng)
    moved = out != z
    assert moved.any()
    assert not moved[:, :18].any() and not moved[:, 22:].any()  # only beside the step
    assert ((out[moved] >= 0.5) & (out[moved] <= 0.7)).all()
    assert ((out > 0.51) & (out < 0.69)).any()
    np.testing.assert_array_equal(_flying_pixels(np.full((10, 10), 0.7), 1.0, 0.001, rng), 0.7)


def test_blobs_cover_about_their_fraction():
    mask = _blobs((H, W), 0.05, 6.0, np.random.default_rng(0))
    assert mask.dtype == bool and mask.shape == (H, W)
    assert mask.mean() == pytest.approx(0.05, abs=0.005)
