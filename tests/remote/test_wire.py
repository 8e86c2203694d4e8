"""What crosses the wire arrives bit for bit: images (PNG), depth (zlib), poses, the project's dataclasses."""

import numpy as np
import pytest

from skillpoint.cell import Cell, PartGeometry, Shaft
from skillpoint.errors import ConfigError
from skillpoint.geometry import CameraModel
from skillpoint.remote.link import RobotLink, next_port, parse_address
from skillpoint.remote.wire import decode_array, encode_array, pack, unpack
from skillpoint.sensor import D435
from skillpoint.skills.base import SkillOutcome
from skillpoint.types import SceneImages

rng = np.random.default_rng(7)


def _same(a: np.ndarray, b: np.ndarray) -> None:
    assert a.dtype == b.dtype and a.shape == b.shape
    assert a.tobytes() == b.tobytes()  # bit for bit (NaN included)


@pytest.mark.parametrize(
    ("array", "codec"),
    [
        (rng.integers(0, 256, (96, 96, 3), dtype=np.uint8), "png"),  # noise: no compression hides loss
        (rng.integers(0, 256, (512, 384, 3), dtype=np.uint8), "png"),
        (np.where(rng.random((128, 128)) < 0.01, np.nan, rng.random((128, 128))).astype(np.float32), "zlib"),
        (np.array([0.1, -0.2, 0.123456789012345, 3.0]), "raw"),  # a float64 pose
        (np.array([1.5, 2.5, np.inf], dtype=">f8"), "raw"),  # byte order kept
        (rng.random((64, 64)) < 0.5, "zlib"),  # a part mask
        (np.zeros((0, 3), np.float32), "raw"),
    ],
)
def test_every_array_comes_back_bit_for_bit_with_its_codec(array, codec):
    encoded = encode_array(array)
    assert encoded[0] == codec
    _same(decode_array(*encoded), array)
    _same(unpack(pack({"x": array}))["x"], array)


def test_png_and_zlib_compress_what_they_carry():
    smooth = np.tile(np.arange(256, dtype=np.uint8)[:, None, None], (2, 256, 3))  # (512, 256, 3)
    depth = np.full((256, 256), 0.83, np.float32)
    assert len(encode_array(smooth)[3]) < smooth.nbytes / 10
    assert len(encode_array(depth)[3]) < depth.nbytes / 50


def test_an_object_array_is_refused():
    with pytest.raises(TypeError, match="object array"):
        pack(np.array([object()], dtype=object))


def test_the_projects_dataclasses_cross_whole():
    camera = CameraModel("scene", 128, 96, 45.0, np.array([0.0, -0.5, 0.6]), np.eye(3))
    cell = Cell(
        "lab-2",
        {"large gear": PartGeometry("large gear", 0.03, 0.024, 0.009, rim_height_m=0.008)},
        {"left shaft": Shaft("left shaft", (-0.08, 0.1), 0.0045, 0.032)},
        spots={"table spot A": (0.1, -0.1)},
        home_pose=(0.2, 0.06, 0.16, 0.5),
        stack_levels={},
        camera=camera,
        camera_noise=D435,
    )
    back = unpack(pack(cell))
    assert isinstance(back, Cell) and back.to_dict() == cell.to_dict()
    assert back.camera_noise == D435  # the stated noise crosses: a served cell's perception reads it
    assert back.parts["large gear"].rim_height_m == 0.008 and back.parts["large gear"].stepped
    assert back.home_pose == (0.2, 0.06, 0.16, 0.5) and isinstance(back.home_pose, tuple)
    _same(back.camera.rotation, camera.rotation)
    assert back.camera.intrinsics.tolist() == camera.intrinsics.tolist()

    images = {n: rng.integers(0, 256, (96, 128, 3), dtype=np.uint8) for n in ("object", "current", "goal")}
    scene = SceneImages(
        images,
        depth=rng.random((96, 128)).astype(np.float32),
        camera=camera,
        depth_frames=5,
        goal_depth_frames=3,
    )
    got = unpack(pack(scene))
    assert (got.depth_frames, got.goal_depth_frames) == (5, 3)
    for n in images:
        _same(got.images[n], images[n])
    _same(got.depth, scene.depth)
    assert got.goal_depth is None

    outcome = SkillOutcome(
        False, "the medium gear rests on the middle shaft but is not seated", None, "middle shaft"
    )
    assert unpack(pack(outcome)) == outcome


def test_a_dataclass_the_protocol_does_not_carry_is_refused():
    with pytest.raises(TypeError, match="not a dataclass the robot protocol carries"):
        pack(RobotLink())


def test_sequences_come_back_as_tuples_and_maps_as_dicts():
    assert unpack(
        pack({"order": [["spacer ring", "large gear"]], "n": np.int64(3), "ok": np.bool_(True)})
    ) == {
        "order": (("spacer ring", "large gear"),),
        "n": 3,
        "ok": True,
    }


@pytest.mark.parametrize(
    "bad", ["127.0.0.1:5555", "tcp://127.0.0.1", "tcp://:5555", "tcp://host:0", "http://h:1"]
)
def test_a_malformed_address_is_refused_with_the_form(bad):
    with pytest.raises(ConfigError, match=r"tcp://HOST:PORT \(e\.g\. tcp://127\.0\.0\.1:5555\)"):
        RobotLink(bad)


def test_addresses_parse_and_the_privileged_channel_defaults_to_the_next_port():
    assert parse_address("tcp://10.0.0.7:5555") == ("10.0.0.7", 5555)
    assert next_port("tcp://robot-pc:5555") == "tcp://robot-pc:5556"
    with pytest.raises(ConfigError, match="robot_timeout_s"):
        RobotLink("tcp://h:1", robot_timeout_s=0)
