import numpy as np
import pytest

from skillpoint.geometry import CameraModel, surface_depth


def _look_at(eye, target):
    # MuJoCo camera: looks along -z, +y up.
    fwd = np.asarray(target, float) - np.asarray(eye, float)
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, [0, 0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    return np.stack([right, up, -fwd], axis=1)


@pytest.fixture
def cam():
    eye = [0.1, -0.6, 0.5]
    return CameraModel("scene", 320, 240, 45.0, eye, _look_at(eye, [0, 0, 0]))


def test_round_trip(cam):
    rng = np.random.default_rng(0)
    pts = rng.uniform([-0.2, -0.2, 0.0], [0.2, 0.2, 0.1], size=(50, 3))
    uv, depth = cam.world_to_pixel(pts)
    assert np.all(depth > 0)
    back = cam.pixel_to_world(uv, depth)
    np.testing.assert_allclose(back, pts, atol=1e-9)


def test_target_projects_to_principal_point(cam):
    uv, depth = cam.world_to_pixel(np.zeros(3))
    np.testing.assert_allclose(uv[0], cam.principal_point, atol=1e-9)
    assert depth[0] == pytest.approx(np.linalg.norm([0.1, -0.6, 0.5]))


def test_up_is_smaller_row(cam):
    uv, _ = cam.world_to_pixel(np.array([[0, 0, 0], [0, 0, 0.05]]))
    v0, v1 = uv[0, 1], uv[1, 1]
    assert v1 < v0  # higher in the world is higher in the image


def test_dict_round_trip(cam):
    again = CameraModel.from_dict(cam.to_dict())
    np.testing.assert_allclose(again.rotation, cam.rotation)
    assert again.intrinsics[0, 0] == pytest.approx(cam.focal_px)


def test_surface_depth_ignores_the_hole():
    depth = np.full((40, 40), 0.5, np.float32)
    depth[18:23, 18:23] = 0.6  # a bore: looking through it sees something farther away
    assert surface_depth(depth, 20, 20, window=6) == pytest.approx(0.5)
    with pytest.raises(ValueError):
        surface_depth(depth, 50, 20)


def test_a_calibrated_camera_with_distortion_projects_and_back_projects_consistently():
    """fx != fy, an off-centre principal point and OpenCV distortion: a world point goes to a pixel
    and back to itself through its planar depth; distortion moves the pixel by a few pixels."""
    import math

    import numpy as np

    from skillpoint.geometry import CameraModel

    rotation = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])  # looks along +y
    plain = CameraModel.pinhole("c", 640, 480, 600.0, 590.0, 331.5, 236.0, [0, -0.5, 0.2], rotation)
    bent = CameraModel.pinhole(
        "c", 640, 480, 600.0, 590.0, 331.5, 236.0, [0, -0.5, 0.2], rotation, (-0.2, 0.05, 0.001, -0.002)
    )
    assert plain.intrinsics.tolist() == [[600.0, 0.0, 331.5], [0.0, 590.0, 236.0], [0.0, 0.0, 1.0]]
    assert math.isclose(plain.fovy_deg, 2 * math.degrees(math.atan(240 / 590)))
    points = np.array([[0.0, 0.0, 0.2], [0.15, 0.1, 0.05], [-0.2, 0.3, 0.0]])
    for cam in (plain, bent):
        uv, depth = cam.world_to_pixel(points)
        np.testing.assert_allclose(cam.pixel_to_world(uv, depth), points, atol=1e-6)
    uv0, _ = plain.world_to_pixel(points[:1])
    np.testing.assert_allclose(uv0[0], (331.5, 236.0))  # the optical axis hits the principal point
    shift = np.abs(bent.world_to_pixel(points[2:])[0] - plain.world_to_pixel(points[2:])[0]).max()
    assert 1.0 < shift < 60.0
    back = CameraModel.from_dict(bent.to_dict())
    np.testing.assert_allclose(back.world_to_pixel(points)[0], bent.world_to_pixel(points)[0])
    half = bent.resized(320, 240)
    np.testing.assert_allclose(
        half.world_to_pixel(points)[0], (bent.world_to_pixel(points)[0] + 0.5) / 2 - 0.5
    )
