"""Depth fusion (`skillpoint.perception.fusion`): the per-pixel median of the valid frames."""

import numpy as np

from skillpoint.geometry import CameraModel
from skillpoint.perception.fusion import capture, fuse_depth
from skillpoint.types import CameraView, SceneImages

W, H = 32, 24


def _const(value, shape=(2, 3)):
    return np.full(shape, value, np.float32)


def test_fuse_depth_takes_the_middle_frame():
    fused = fuse_depth([_const(1.0), _const(3.0), _const(2.0)])
    assert fused.shape == (2, 3) and fused.dtype == np.float32
    np.testing.assert_array_equal(fused, 2.0)


def test_fuse_depth_of_an_even_count_takes_the_mean_of_the_middle_two():
    np.testing.assert_allclose(fuse_depth([_const(4.0), _const(1.0), _const(3.0), _const(2.0)]), 2.5)


def test_fuse_depth_is_per_pixel():
    a = np.array([[1.0, 5.0]], np.float32)
    b = np.array([[2.0, 4.0]], np.float32)
    c = np.array([[3.0, 6.0]], np.float32)
    np.testing.assert_array_equal(fuse_depth([a, b, c]), [[2.0, 5.0]])


def test_fuse_depth_ignores_holes_and_keeps_a_mostly_missing_pixel_a_hole():
    a = np.array([[0.70, 0.70, 0.0]], np.float32)
    b = np.array([[0.0, 0.0, 0.0]], np.float32)
    c = np.array([[0.72, 0.0, 0.0]], np.float32)
    fused = fuse_depth([a, b, c])
    np.testing.assert_allclose(fused[0, 0], 0.71, rtol=1e-6)  # valid in 2 of 3: their median
    assert fused[0, 1] == 0.0  # valid in 1 of 3: stays a hole
    assert fused[0, 2] == 0.0


def test_fuse_depth_treats_nan_inf_and_negative_depth_as_holes():
    a = np.array([[np.nan, 0.70, 0.70, 0.70]], np.float32)
    b = np.array([[0.80, np.inf, -1.0, np.nan]], np.float32)
    c = np.array([[0.90, 0.72, 0.72, np.nan]], np.float32)
    fused = fuse_depth([a, b, c])
    assert np.isfinite(fused).all()
    np.testing.assert_allclose(fused[0], [0.85, 0.71, 0.71, 0.0], rtol=1e-6)


def test_fuse_depth_of_one_frame_only_clears_its_invalid_pixels():
    frame = np.array([[0.7, np.nan, -0.1, 0.0, np.inf]], np.float64)
    fused = fuse_depth([frame])
    assert fused.dtype == np.float32
    np.testing.assert_allclose(fused, [[0.7, 0.0, 0.0, 0.0, 0.0]], rtol=1e-6)


def test_fuse_depth_of_two_frames_needs_both():
    a = np.array([[0.7, 0.7]], np.float32)
    b = np.array([[0.8, 0.0]], np.float32)
    np.testing.assert_allclose(fuse_depth([a, b]), [[0.75, 0.0]], rtol=1e-6)


def test_fusing_nine_noisy_frames_at_least_halves_the_noise():
    rng = np.random.default_rng(0)
    frames = [0.7 + rng.normal(0.0, 0.002, (32, 32)).astype(np.float32) for _ in range(9)]
    one = (frames[0] - 0.7).std()
    fused = fuse_depth(frames)
    assert (fused - 0.7).std() < one / 2
    assert abs(fused.mean() - 0.7) < 0.0005


def _scene(depth, camera):
    img = np.zeros((H, W, 3), np.uint8)
    return SceneImages({"object": img, "current": img, "goal": img}, depth=depth, camera=camera)


class FakeRobot:
    def __init__(self, depth=None, camera=True, views=(0.72, 0.71, 0.69, 0.70), view_shape=(H, W)):
        self.camera = CameraModel("scene", W, H, 45.0, np.zeros(3), np.eye(3)) if camera else None
        self.images = _scene(depth, self.camera)
        self.views = list(views)
        self.view_shape = view_shape
        self.calls = []

    def scene_images(self):
        return self.images

    def camera_view(self, name, size):
        self.calls.append((name, size))
        value = self.views[len(self.calls) - 1]
        depth = None if value is None else np.full(self.view_shape, value, np.float32)
        return CameraView(self.images.images["current"], depth, self.camera)


def test_capture_fuses_new_frames_of_the_scene_camera():
    robot = FakeRobot(depth=np.full((H, W), 0.70, np.float32))
    images = capture(robot, 3)
    assert robot.calls == [("scene", (W, H))] * 2
    assert images.depth_frames == 3
    np.testing.assert_allclose(images.depth, 0.71, rtol=1e-6)  # median of 0.70, 0.72, 0.71
    assert images.depth.dtype == np.float32
    assert images.camera is robot.camera
    assert images.images is robot.images.images
    assert robot.images.depth_frames == 1  # the robot's own images are not changed
    np.testing.assert_array_equal(robot.images.depth, np.float32(0.70))


def test_capture_of_five_frames_calls_the_camera_four_times():
    robot = FakeRobot(depth=np.full((H, W), 0.70, np.float32))
    images = capture(robot, 5)
    assert len(robot.calls) == 4 and images.depth_frames == 5
    np.testing.assert_allclose(images.depth, 0.70, rtol=1e-6)


def test_capture_of_one_frame_returns_the_images_unchanged():
    robot = FakeRobot(depth=np.full((H, W), 0.70, np.float32))
    assert capture(robot, 1) is robot.images
    assert capture(robot, 0) is robot.images
    assert robot.calls == []


def test_capture_without_depth_or_camera_returns_the_images_unchanged():
    robot = FakeRobot(depth=None)
    assert capture(robot, 3) is robot.images
    no_camera = FakeRobot(depth=np.full((H, W), 0.70, np.float32), camera=False)
    assert capture(no_camera, 3) is no_camera.images
    assert robot.calls == [] and no_camera.calls == []


def test_capture_skips_frames_without_depth_or_of_another_size():
    robot = FakeRobot(depth=np.full((H, W), 0.70, np.float32), views=(None, 0.72, 0.71))
    images = capture(robot, 4)
    assert len(robot.calls) == 3 and images.depth_frames == 3
    np.testing.assert_allclose(images.depth, 0.71, rtol=1e-6)
    small = FakeRobot(depth=np.full((H, W), 0.70, np.float32), view_shape=(H // 2, W // 2))
    images = capture(small, 3)
    assert images.depth_frames == 1
    np.testing.assert_allclose(images.depth, 0.70, rtol=1e-6)
