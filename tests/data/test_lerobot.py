"""LeRobotDataset v3.0 export and import: layout, round trip, key maps, training from lerobot:DIR."""

import json
from fractions import Fraction
from pathlib import Path

import av
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from skillpoint.data.dataset import SequenceDataset
from skillpoint.data.lerobot import KeySource, export_lerobot, open_lerobot, parse_key_map
from skillpoint.data.store import DemoStore
from skillpoint.errors import ConfigError, DatasetError

SIZE = 32
FPS = 10
LENGTHS = (12, 9, 10)
CAMERAS = ("wrist", "front", "side")
LOWDIM = {"ee_pose": 4, "ee_pose_rel": 4, "gripper": 1, "wrench": 6}
MAE_LIMIT = 4.0
"""Mean absolute error allowed between a decoded frame and the stored one, in levels of 255: the README's
"within 4 grey levels", held by every frame of every camera. h264 crf 18, yuv420p: 3.2-3.3 for the worst
frame of these 32x32 frames with a sharp moving bar (2.8-2.9 pooled; 1.3-2.0 pooled on the 96x96 demo
store); a frame one step off is 25-28 levels away, so the check below also catches misaligned frames."""
PIXEL_LIMIT = 64
"""Largest error allowed at any one pixel and channel, levels of 255. yuv420p halves the colour
resolution, so a pixel on the bar's coloured edge is off by up to 40-47 levels (measured), and lossy
coding leaves up to 16-19 elsewhere: no pixel is within 4 levels by construction (see the xfail below)."""


def scene(t: int, camera: int) -> np.ndarray:
    """A smooth colour gradient with a bright bar that moves 4 px per step: frames differ in time."""
    y, x = np.mgrid[0:SIZE, 0:SIZE]
    image = np.stack([4 * x + 20 * camera, 4 * y, np.full_like(x, 128)], axis=-1).astype(np.uint8)
    c = (4 * t) % (SIZE - 8)
    image[4:28, c : c + 8] = (250, 240, 60)
    return image


def write_store(path, lengths=LENGTHS, fps=FPS, size=SIZE) -> DemoStore:
    rng = np.random.default_rng(0)
    store = DemoStore.create(
        path,
        task="gear-3",
        skill="pick",
        cameras={k: {"height": size, "width": size} for k in CAMERAS},
        control_hz=fps,
        config={"seed": 0},
    )
    t0 = 0
    for e, n in enumerate(lengths):
        steps = {
            cam: np.stack([scene(t0 + t, i)[:size, :size] for t in range(n)]) for i, cam in enumerate(CAMERAS)
        }
        steps.update({k: rng.normal(size=(n, d)).astype(np.float32) for k, d in LOWDIM.items()})
        steps["action"] = rng.uniform(-1, 1, (n, 5)).astype(np.float32)
        store.add_episode(steps, seed=100 + e)
        t0 += n
    return store


@pytest.fixture
def exported(tmp_path):
    store = write_store(tmp_path / "pick.zarr")
    return store, export_lerobot(store.path, tmp_path / "pick_lerobot")


def test_round_trip_gives_the_stores_training_arrays(exported):
    store, root = exported
    source = open_lerobot(root)  # no map: info.json records it
    assert source.keys == tuple(sorted(store.keys))
    assert source.episode_ends.tolist() == [12, 21, 31] and source.control_hz == FPS
    assert source.skill == "pick"
    for key in (*LOWDIM, "action"):  # float32 through parquet: bit for bit
        np.testing.assert_array_equal(source.read(key), store.read(key))
        assert source.shape(key) == store.shape(key)
    for key in CAMERAS:
        decoded, original = source.read(key).astype(int), store.read(key).astype(int)
        assert decoded.shape == original.shape == (31, SIZE, SIZE, 3)
        assert source.shape(key) == (SIZE, SIZE, 3)
        error = np.abs(decoded - original)  # (31, H, W, 3), pixel by pixel
        per_frame = error.reshape(len(error), -1).mean(axis=1)  # (31,)
        assert per_frame.max() < MAE_LIMIT, (key, per_frame.round(2).tolist())  # every frame, not a pool
        assert error.max() <= PIXEL_LIMIT, (key, error.max())
        # Each frame is its own step's, not a neighbour's: every one is far from both neighbours' images.
        for shift in (1, -1):
            off = np.abs(np.roll(decoded, shift, axis=0) - original)[1:-1]  # (29, H, W, 3)
            assert off.reshape(len(off), -1).mean(axis=1).min() > 4 * MAE_LIMIT, (key, shift)

    # The training dataset reads lerobot:DIR through the same seam and gets the same windows.
    kw = dict(image_keys=["wrist"], lowdim_keys=["ee_pose", "gripper"], horizon=8, n_action_steps=4)
    a, b = SequenceDataset(f"lerobot:{root}", **kw), SequenceDataset(store, **kw)
    assert len(a) == len(b)
    batch_a, batch_b = a.get_batch(range(len(a))), b.get_batch(range(len(b)))
    for key in ("ee_pose", "gripper", "action"):
        assert batch_a[key].equal(batch_b[key])


@pytest.mark.xfail(
    strict=True,
    reason="the README's 'images within 4 grey levels' holds as each frame's mean absolute error only: "
    "lossy yuv420p video puts single pixels 40-47 levels off on these frames (113-128 on the demo store)",
)
def test_every_pixel_is_within_4_grey_levels(exported):
    store, root = exported
    source = open_lerobot(root)
    for key in CAMERAS:
        error = np.abs(source.read(key).astype(int) - store.read(key).astype(int))
        assert error.max() <= MAE_LIMIT, (key, error.max())


def test_files_read_with_plain_pyarrow_and_av(exported):
    store, root = exported
    data = pq.read_table(root / "data/chunk-000/file-000.parquet")
    assert data.column_names == [
        "observation.state",
        "action",
        "timestamp",
        "frame_index",
        "episode_index",
        "index",
        "task_index",
    ]
    assert data.schema.field("observation.state").type == pa.list_(pa.float32(), 15)
    assert data.schema.field("action").type == pa.list_(pa.float32(), 5)
    assert data.schema.field("timestamp").type == pa.float32()
    assert data.column("index").to_pylist() == list(range(31))
    assert data.column("episode_index").to_pylist() == [0] * 12 + [1] * 9 + [2] * 10
    assert data.column("frame_index").to_pylist() == [*range(12), *range(9), *range(10)]
    np.testing.assert_array_equal(
        data.column("timestamp").to_numpy(), (data.column("frame_index").to_numpy() / FPS).astype(np.float32)
    )
    state = np.stack(data.column("observation.state").to_numpy(zero_copy_only=False))  # (31, 15)
    np.testing.assert_array_equal(state[:, :4], store.read("ee_pose"))
    np.testing.assert_array_equal(state[:, 8:9], store.read("gripper"))
    np.testing.assert_array_equal(state[:, 9:], store.read("wrench"))

    episodes = pq.read_table(root / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    assert [e["episode_index"] for e in episodes] == [0, 1, 2]
    assert [e["length"] for e in episodes] == [12, 9, 10]
    assert [(e["dataset_from_index"], e["dataset_to_index"]) for e in episodes] == [
        (0, 12),
        (12, 21),
        (21, 31),
    ]
    assert all(e["tasks"] == ["pick (gear-3)"] for e in episodes)
    assert all(e["data/chunk_index"] == 0 and e["data/file_index"] == 0 for e in episodes)
    wrist = "videos/observation.images.wrist/"
    spans = [(e[wrist + "from_timestamp"], e[wrist + "to_timestamp"]) for e in episodes]
    assert spans == [(0.0, 1.2), (1.2, 2.1), (2.1, 3.1)]
    assert episodes[1]["stats/observation.state/count"] == [9]
    assert episodes[1]["stats/action/max"] == store.episode(1)["action"].max(0).tolist()
    assert np.array(episodes[0]["stats/observation.images.wrist/mean"]).shape == (3, 1, 1)

    tasks = pq.read_table(root / "meta/tasks.parquet")
    assert tasks.to_pydict() == {"task_index": [0], "task": ["pick (gear-3)"]}
    assert json.loads(tasks.schema.metadata[b"pandas"])["index_columns"] == ["task"]

    for camera in CAMERAS:
        with av.open(str(root / f"videos/observation.images.{camera}/chunk-000/file-000.mp4")) as container:
            stream = container.streams.video[0]
            frames = list(container.decode(stream))
            times = [frame.pts * stream.time_base for frame in frames]
        assert len(frames) == 31 and (frames[0].height, frames[0].width) == (SIZE, SIZE)
        assert times == [Fraction(i, FPS) for i in range(31)]


def test_info_and_stats_hold_the_v3_fields(exported):
    store, root = exported
    info = json.loads((root / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0"
    assert info["fps"] == FPS and isinstance(info["fps"], int)
    assert (info["total_episodes"], info["total_frames"], info["total_tasks"]) == (3, 31, 1)
    assert (info["chunks_size"], info["data_files_size_in_mb"], info["video_files_size_in_mb"]) == (
        1000,
        100,
        200,
    )
    assert info["splits"] == {"train": "0:3"}
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["video_path"] == "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    features = info["features"]
    assert set(features) == {
        "observation.state",
        "action",
        *(f"observation.images.{c}" for c in CAMERAS),
        "timestamp",
        "frame_index",
        "episode_index",
        "index",
        "task_index",
    }
    assert (
        features["observation.state"]["shape"] == [15] and features["observation.state"]["dtype"] == "float32"
    )
    assert features["observation.state"]["names"][:4] == ["ee_x", "ee_y", "ee_z", "ee_yaw"]
    assert features["action"] == {
        "dtype": "float32",
        "shape": [5],
        "names": ["dx", "dy", "dz", "dyaw", "gripper"],
    }
    assert features["index"] == {"dtype": "int64", "shape": [1], "names": None}
    assert features["timestamp"]["dtype"] == "float32"
    camera = features["observation.images.wrist"]
    assert camera["dtype"] == "video" and camera["shape"] == [SIZE, SIZE, 3]
    assert camera["names"] == ["height", "width", "channels"]
    assert camera["info"] == {
        "video.height": SIZE,
        "video.width": SIZE,
        "video.codec": "h264",
        "video.pix_fmt": "yuv420p",
        "video.is_depth_map": False,
        "video.fps": FPS,
        "video.channels": 3,
        "has_audio": False,
    }
    assert info["skillpoint"]["key_map"] == {
        "observation.state[0:4]": "ee_pose",
        "observation.state[4:8]": "ee_pose_rel",
        "observation.state[8:9]": "gripper",
        "observation.state[9:15]": "wrench",
        "action": "action",
        "observation.images.wrist": "wrist",
        "observation.images.front": "front",
        "observation.images.side": "side",
    }
    assert info["skillpoint"]["store_attrs"]["skill"] == "pick"
    assert info["skillpoint"]["episode_seeds"] == [100, 101, 102]

    stats = json.loads((root / "meta/stats.json").read_text())
    assert set(stats) == set(features)
    assert set(stats["action"]) == {"min", "max", "mean", "std", "count"}
    assert stats["action"]["count"] == [31]
    assert stats["action"]["min"] == store.read("action").min(0).tolist()
    assert stats["index"] == {
        "min": [0.0],
        "max": [30.0],
        "mean": [15.0],
        "std": [np.arange(31).std()],
        "count": [31],
    }
    pixels = store.read("front").reshape(-1, 3) / 255.0
    np.testing.assert_allclose(np.array(stats["observation.images.front"]["mean"]).ravel(), pixels.mean(0))
    np.testing.assert_allclose(np.array(stats["observation.images.front"]["std"]).ravel(), pixels.std(0))
    assert np.array(stats["observation.images.front"]["max"]).ravel().tolist() == (pixels.max(0)).tolist()


def test_missing_or_wrong_keys_fail_naming_them(exported):
    _, root = exported
    with pytest.raises(DatasetError, match=r"nothing for \['force'\].*observation\.state \(float32 \[15\]\)"):
        open_lerobot(root, required=("wrist", "force", "action"))
    with pytest.raises(
        DatasetError, match=r"no LeRobot feature 'observation\.images\.top' \(mapped to 'wrist'\)"
    ):
        open_lerobot(root, {"observation.images.top": "wrist"})
    with pytest.raises(DatasetError, match=r"observation\.state\[10:20\].*has 15 values"):
        open_lerobot(root, {"observation.state[10:20]": "ee_pose"})
    with pytest.raises(ConfigError, match="slices a camera"):
        open_lerobot(root, {"observation.images.wrist[0:2]": "wrist"})
    with pytest.raises(DatasetError, match="no LeRobot dataset"):
        open_lerobot(root / "meta")
    with pytest.raises(DatasetError, match="already exists"):
        export_lerobot(root.parent / "pick.zarr", root)
    assert (root / "meta/info.json").is_file()  # a refused export leaves the old dataset alone


def test_key_map_syntax():
    assert parse_key_map(
        " observation.images.top=front, observation.state[0:4]=ee_pose,observation.state[4]=gripper "
    ) == {
        "observation.images.top": "front",
        "observation.state[0:4]": "ee_pose",
        "observation.state[4]": "gripper",
    }
    assert KeySource.parse("observation.state[4]") == KeySource("observation.state", 4, 5)
    assert KeySource.parse("observation.state[2:]") == KeySource("observation.state", 2, None)
    assert str(KeySource.parse("observation.state[:3]")) == "observation.state[:3]"
    for bad in ("observation.state", "=ee_pose", "observation.state[a:b]=x", "observation.state[]=x"):
        with pytest.raises(ConfigError):
            parse_key_map(bad)


def write_foreign_dataset(root, lengths=(6, 8)) -> dict:
    """A dataset as a real robot's LeRobot recording lays it out (not skillpoint's export): a 7-D joint
    state, one video camera whose episodes sit in two files (the second starting at t = 0), and one camera
    stored as PNG images in the data table. No "skillpoint" entry in info.json."""
    rng = np.random.default_rng(1)
    n = sum(lengths)
    state = rng.normal(size=(n, 7)).astype(np.float32)
    action = rng.normal(size=(n, 5)).astype(np.float32)
    top = np.stack([scene(t, 0) for t in range(n)])
    grip = np.stack([scene(t, 2)[::-1] for t in range(n)])
    episode = np.repeat(np.arange(len(lengths)), lengths)
    frame = np.concatenate([np.arange(k) for k in lengths])

    png = av.CodecContext.create("png", "w")
    png.width, png.height, png.pix_fmt = SIZE, SIZE, "rgb24"
    pngs = [bytes(png.encode(av.VideoFrame.from_ndarray(g, format="rgb24"))[0]) for g in grip]
    image_type = pa.struct([("bytes", pa.binary()), ("path", pa.string())])
    data = pa.table(
        {
            "observation.state": pa.FixedSizeListArray.from_arrays(pa.array(state.ravel()), 7),
            "action": pa.FixedSizeListArray.from_arrays(pa.array(action.ravel()), 5),
            "observation.images.gripper": pa.array([{"bytes": b, "path": None} for b in pngs], image_type),
            "timestamp": pa.array((frame / FPS).astype(np.float32)),
            "frame_index": pa.array(frame),
            "episode_index": pa.array(episode),
            "index": pa.array(np.arange(n)),
            "task_index": pa.array(np.zeros(n, np.int64)),
        }
    )
    (root / "data/chunk-000").mkdir(parents=True)
    pq.write_table(data.slice(0, lengths[0]), root / "data/chunk-000/file-000.parquet")
    pq.write_table(data.slice(lengths[0]), root / "data/chunk-000/file-001.parquet")

    key = "observation.images.top"
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    for e, (start, length) in enumerate(zip(starts, lengths, strict=True)):
        path = root / f"videos/{key}/chunk-000/file-{e:03d}.mp4"
        path.parent.mkdir(parents=True, exist_ok=True)
        with av.open(str(path), "w") as container:
            stream = container.add_stream("libx264", rate=FPS, options={"crf": "18"})
            stream.width, stream.height, stream.pix_fmt = SIZE, SIZE, "yuv420p"
            for i, image in enumerate(top[start : start + length]):
                video_frame = av.VideoFrame.from_ndarray(image, format="rgb24")
                video_frame.pts, video_frame.time_base = i, Fraction(1, FPS)
                container.mux(stream.encode(video_frame))
            container.mux(stream.encode())
    episodes = pa.Table.from_pylist(
        [
            {
                "episode_index": e,
                "tasks": ["stack the gears"],
                "length": int(length),
                f"videos/{key}/chunk_index": 0,
                f"videos/{key}/file_index": e,
                f"videos/{key}/from_timestamp": 0.0,
                f"videos/{key}/to_timestamp": length / FPS,
            }
            for e, length in enumerate(lengths)
        ]
    )
    (root / "meta/episodes/chunk-000").mkdir(parents=True)
    pq.write_table(episodes, root / "meta/episodes/chunk-000/file-000.parquet")
    camera = {"dtype": "video", "shape": [SIZE, SIZE, 3], "names": ["height", "width", "channels"]}
    features = {
        "observation.state": {"dtype": "float32", "shape": [7], "names": [f"joint_{i}" for i in range(7)]},
        "action": {"dtype": "float32", "shape": [5], "names": None},
        key: camera,
        "observation.images.gripper": {**camera, "dtype": "image"},
        **{
            k: {"dtype": "int64", "shape": [1], "names": None}
            for k in ("frame_index", "episode_index", "index")
        },
        "timestamp": {"dtype": "float32", "shape": [1], "names": None},
        "task_index": {"dtype": "int64", "shape": [1], "names": None},
    }
    info = {
        "codebase_version": "v3.0",
        "robot_type": "so101",
        "fps": FPS,
        "total_episodes": len(lengths),
        "total_frames": n,
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4",
        "features": features,
    }
    (root / "meta/info.json").write_text(json.dumps(info))
    return {"state": state, "action": action, "top": top, "gripper": grip}


def test_a_real_robot_dataset_reads_with_a_map(tmp_path):
    arrays = write_foreign_dataset(tmp_path / "so101")
    plain = open_lerobot(tmp_path / "so101")  # conventional names, no map
    assert plain.keys == ("action", "gripper", "state", "top") and plain.skill == "lerobot"
    np.testing.assert_array_equal(plain.read("state"), arrays["state"])

    source = open_lerobot(
        tmp_path / "so101",
        parse_key_map(
            "observation.images.top=front,observation.images.gripper=wrist,observation.state[0:4]=ee_pose,observation.state[6]=gripper"
        ),
        required=("front", "wrist", "ee_pose", "gripper", "action"),
    )
    assert source.episode_ends.tolist() == [6, 14]
    np.testing.assert_array_equal(source.read("ee_pose"), arrays["state"][:, :4])
    np.testing.assert_array_equal(source.read("gripper"), arrays["state"][:, 6:7])
    np.testing.assert_array_equal(source.read("action"), arrays["action"])
    np.testing.assert_array_equal(source.read("wrist"), arrays["gripper"])  # PNG: lossless
    front = source.read("front").astype(int)
    assert source.shape("front") == (SIZE, SIZE, 3) and front.shape == (14, SIZE, SIZE, 3)
    assert np.abs(front - arrays["top"]).mean() < MAE_LIMIT
    with pytest.raises(DatasetError, match=r"nothing for \['wrench'\]"):
        open_lerobot(tmp_path / "so101", required=("top", "wrench"))


def test_training_two_steps_from_lerobot_dir_gives_a_loadable_checkpoint(exported, tmp_path):
    from skillpoint.policy import DiffusionPolicyConfig, TrainConfig, load_policy, train_policy

    _, root = exported
    policy = DiffusionPolicyConfig(
        encoder="resnet18",  # tiny and trained: fast
        image_keys=("wrist", "front"),
        lowdim_keys=("ee_pose_rel", "gripper", "wrench"),
        lowdim_dims=(1, 1, 1),  # resolved from the data
        resnet_width=8,
        num_keypoints=4,
        d_model=32,
        n_layers=1,
        n_heads=2,
        horizon=8,
        n_action_steps=4,
        num_inference_steps=2,
    )
    config = TrainConfig(policy=policy, steps=2, batch_size=4, save_every=2, device="cpu", num_threads=1)
    out = train_policy(f"lerobot:{root}", tmp_path / "ckpt", config, progress=False)
    loaded = load_policy(out)
    assert loaded.config.image_shape == (SIZE, SIZE) and loaded.config.lowdim_dims == (4, 1, 6)
    meta = json.loads((out / "config.json").read_text())
    assert meta["extra"]["step"] == 2
    assert meta["extra"]["data"] == {"path": str(root.resolve()), "episodes": 3, "steps": 31}


# --- overwrite: the old dataset stays until the new one is in place -------------------------------


def _robot_type(root):
    return json.loads((root / "meta/info.json").read_text())["robot_type"]


@pytest.fixture
def old_export(tmp_path):
    store = write_store(tmp_path / "pick.zarr", lengths=(4, 4))
    return store, export_lerobot(store.path, tmp_path / "ds", robot_type="old")


def test_an_overwrite_interrupted_before_the_new_dataset_moved_in_keeps_the_old_one(old_export, monkeypatch):
    from skillpoint.data.lerobot import export

    store, root = old_export
    real = export.os.replace

    def interrupted(src, dst):
        if Path(src).name.endswith(".partial"):  # the finished new dataset is about to move in
            raise KeyboardInterrupt
        real(src, dst)

    monkeypatch.setattr(export.os, "replace", interrupted)
    with pytest.raises(KeyboardInterrupt):
        export_lerobot(store.path, root, robot_type="new", overwrite=True)
    assert _robot_type(root) == "old" and open_lerobot(root).n_episodes == 2
    assert sorted(p.name for p in root.parent.iterdir()) == ["ds", "pick.zarr"]  # nothing left beside it


def test_an_overwrite_interrupted_while_deleting_the_old_dataset_has_the_new_one_in_place(
    old_export, monkeypatch
):
    from skillpoint.data.lerobot import export

    store, root = old_export
    real = export.shutil.rmtree

    def interrupted(path, *args, **kwargs):
        if Path(path).name.endswith(".old"):
            raise KeyboardInterrupt
        real(path, *args, **kwargs)

    monkeypatch.setattr(export.shutil, "rmtree", interrupted)
    with pytest.raises(KeyboardInterrupt):
        export_lerobot(store.path, root, robot_type="new", overwrite=True)
    assert _robot_type(root) == "new"
    monkeypatch.undo()
    # the old copy left aside is cleared by the next export into the same place
    export_lerobot(store.path, root, robot_type="newer", overwrite=True)
    assert _robot_type(root) == "newer"
    assert sorted(p.name for p in root.parent.iterdir()) == ["ds", "pick.zarr"]


def test_an_export_killed_between_its_two_moves_is_undone_by_the_next_one(old_export):
    """A kill (no clean-up) after the old dataset moved aside, before the new one moved in."""
    store, root = old_export
    aside = root.with_name(f".{root.name}.old")
    root.rename(aside)
    with pytest.raises(DatasetError, match="already exists"):  # the old one is back: refused as before
        export_lerobot(store.path, root, robot_type="new")
    assert _robot_type(root) == "old" and not aside.exists()


# --- what an export or a read refuses, and that a refused export writes nothing ---------------------


@pytest.mark.parametrize(
    ("case", "error", "message"),
    [
        ("empty store", DatasetError, r"has no finished episode; record some with skillpoint collect"),
        ("7.5 Hz", DatasetError, r"was recorded at 7\.5 Hz; LeRobot datasets need an integer fps"),
        ("31 px", DatasetError, r"yuv420p video needs even image sizes; the cameras are 31x31"),
        ("mpeg9", ConfigError, r"codec must be one of 'h264', 'libsvtav1'; got 'mpeg9'"),
    ],
)
def test_an_export_the_format_cannot_hold_is_refused_and_writes_nothing(tmp_path, case, error, message):
    store_path, codec = tmp_path / "s.zarr", "h264"
    if case == "empty store":
        write_store(store_path, lengths=())
    elif case == "7.5 Hz":
        write_store(store_path, lengths=(4,), fps=7.5)
    elif case == "31 px":
        write_store(store_path, lengths=(4,), size=31)
    else:
        write_store(store_path, lengths=(4,))
        codec = "mpeg9"
    with pytest.raises(error, match=message):
        export_lerobot(store_path, tmp_path / "ds", codec=codec)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.zarr"]  # no dataset, no partial one


def test_a_v2_dataset_is_refused_with_the_command_that_converts_it(tmp_path):
    root = tmp_path / "old"
    (root / "meta").mkdir(parents=True)
    (root / "meta/info.json").write_text(json.dumps({"codebase_version": "v2.1", "fps": 10, "features": {}}))
    with pytest.raises(DatasetError) as refused:
        open_lerobot(root)
    assert str(refused.value) == (
        f"{root} is LeRobotDataset v2.1; skillpoint reads v3.x. Convert it with LeRobot's "
        "`python -m lerobot.datasets.v30.convert_dataset_v21_to_v30`"
    )


# --- through the command line -----------------------------------------------------------------------


def _cli(argv, capsys):
    from skillpoint.cli import main

    with pytest.raises(SystemExit) as stop:
        main(argv)
    captured = capsys.readouterr()
    return stop.value.code, captured.out, captured.err.strip().splitlines()


def test_data_export_through_the_cli_writes_refuses_and_overwrites(tmp_path, capsys):
    store = write_store(tmp_path / "pick.zarr", lengths=(4, 3))
    out = tmp_path / "ds"
    args = ["data", "export", "--data", str(store.path), "--out", str(out), "--robot-type", "cli"]
    code, stdout, _ = _cli(args, capsys)
    assert code == 0 and f"wrote a LeRobotDataset v3.0 at {out}" in stdout
    assert _robot_type(out) == "cli" and open_lerobot(out).episode_ends.tolist() == [4, 7]
    code, _, err = _cli(args, capsys)
    assert code == 2 and err == [
        f"error: {out} already exists; choose another output directory or overwrite it"
    ]
    code, _, _ = _cli([*args[:-1], "again", "--overwrite", "--task", "pick the gear"], capsys)
    assert code == 0 and _robot_type(out) == "again"
    tasks = pq.read_table(out / "meta/tasks.parquet").to_pydict()["task"]
    assert tasks == ["pick the gear"]
    code, _, err = _cli([*args, "--format", "hdf5"], capsys)
    assert code == 2 and err == ["error: unknown format 'hdf5'; valid: lerobot"]


def test_train_with_a_map_through_the_cli_trains_on_a_foreign_dataset(tmp_path, capsys):
    from skillpoint.policy import load_policy

    write_foreign_dataset(tmp_path / "so101")
    key_map = (
        "observation.images.top=front,observation.images.gripper=wrist,"
        "observation.state[0:4]=ee_pose,observation.state[6]=gripper"
    )
    tiny = [
        "--image-keys", "wrist,front", "--lowdim-keys", "ee_pose,gripper", "--resnet-width", "8",
        "--num-keypoints", "4", "--d-model", "32", "--n-layers", "1", "--n-heads", "2", "--horizon", "8",
        "--n-action-steps", "4", "--num-inference-steps", "2", "--steps", "2", "--batch-size", "4",
        "--save-every", "2", "--device", "cpu", "--threads", "1", "--no-progress",
    ]  # fmt: skip
    out = tmp_path / "ckpt"
    argv = ["train", "--data", f"lerobot:{tmp_path / 'so101'}", "--map", key_map, "--out", str(out), *tiny]
    code, _, err = _cli(argv, capsys)
    assert code == 0, err
    loaded = load_policy(out)
    assert loaded.config.image_keys == ("wrist", "front") and loaded.config.lowdim_dims == (4, 1)
    meta = json.loads((out / "config.json").read_text())
    assert meta["extra"]["step"] == 2 and meta["extra"]["data"]["episodes"] == 2
    # without the map the dataset has no wrist camera: one line naming what is missing
    code, _, err = _cli([a for a in argv if a != key_map and a != "--map"], capsys)
    assert code == 2 and len(err) == 1 and "wrist" in err[0], err
