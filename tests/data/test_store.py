import numpy as np
import pytest
import zarr

from skillpoint.data.store import DemoStore
from skillpoint.errors import DatasetError

CAMERAS = {"wrist": {"height": 8, "width": 10}, "front": {"height": 8, "width": 10}}


def episode(length: int, seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {
        "wrist": rng.integers(0, 256, (length, 8, 10, 3), dtype=np.uint8),
        "front": rng.integers(0, 256, (length, 8, 10, 3), dtype=np.uint8),
        "ee_pose": rng.normal(size=(length, 4)).astype(np.float32),
        "gripper": rng.uniform(0, 0.08, (length, 1)).astype(np.float32),
        "wrench": rng.normal(size=(length, 6)).astype(np.float32),
        "action": rng.uniform(-1, 1, (length, 5)).astype(np.float32),
    }


def new_store(path, **kw):
    return DemoStore.create(
        path, task="gears", skill="pick", cameras=CAMERAS, control_hz=10.0, config={"noise_m": 0.03}, **kw
    )


def test_round_trip_layout_and_attributes(tmp_path):
    path = tmp_path / "pick.zarr"
    store = new_store(path)
    eps = [episode(7, 0), episode(5, 1), episode(9, 2)]
    for i, ep in enumerate(eps):
        assert store.add_episode(ep, seed=100 + i) == i

    again = DemoStore.open(path)
    assert again.n_episodes == 3 and again.n_steps == 21
    assert again.episode_ends.tolist() == [7, 12, 21]
    assert again.episode_seeds.tolist() == [100, 101, 102]
    assert (again.task, again.skill, again.control_hz) == ("gears", "pick", 10.0)
    assert again.cameras == CAMERAS and again.config == {"noise_m": 0.03}
    for i, ep in enumerate(eps):
        got = again.episode(i)
        assert set(got) == set(ep)
        for key in ep:
            np.testing.assert_array_equal(got[key], ep[key])
            assert got[key].dtype == ep[key].dtype

    # The raw zarr layout is Diffusion Policy's: data/<key> concatenated, meta/episode_ends cumulative.
    root = zarr.open_group(str(path), mode="r")
    assert root["meta/episode_ends"].dtype == np.int64
    assert root["data/wrist"].shape == (21, 8, 10, 3)
    assert root["data/wrist"].chunks[0] == 100


def test_episode_writer_buffers_steps_and_casts_lowdim(tmp_path):
    store = new_store(tmp_path / "s.zarr")
    ep = episode(4, 0)
    writer = store.episode_writer(seed=7)
    for t in range(4):
        step = {k: v[t] for k, v in ep.items()}
        step["gripper"] = float(step["gripper"][0])  # a scalar, float64
        step["ee_pose"] = step["ee_pose"].astype(np.float64)
        writer.add_step(step)
    assert store.n_episodes == 0  # nothing written before commit
    assert writer.commit() == 0
    got = DemoStore.open(tmp_path / "s.zarr").episode(0)
    assert got["gripper"].shape == (4, 1) and got["gripper"].dtype == np.float32
    np.testing.assert_allclose(got["ee_pose"], ep["ee_pose"])
    with pytest.raises(DatasetError, match="already committed"):
        writer.commit()


def test_interrupted_episode_is_truncated_on_resume(tmp_path):
    path = tmp_path / "s.zarr"
    store = new_store(path)
    store.add_episode(episode(6, 0), seed=0)
    store.add_episode(episode(4, 1), seed=1)
    # Simulate a crash in the middle of the third append: some data arrays and the seed got their
    # frames, episode_ends (the commit) did not.
    half = episode(5, 2)
    root = zarr.open_group(str(path), mode="r+")
    for key in ("wrist", "ee_pose", "action"):
        root[f"data/{key}"].append(half[key])
    root["meta/episode_seeds"].append(np.array([2], dtype=np.int64))

    reader = DemoStore.open(path)  # read-only: the half episode is ignored, nothing is changed
    assert reader.n_episodes == 2 and reader.truncated_frames == 5
    assert reader.read("wrist").shape[0] == 10
    assert root["data/wrist"].shape[0] == 15

    resumed = DemoStore.open(path, mode="a")
    assert resumed.truncated_frames == 5
    assert root["data/wrist"].shape[0] == 10 and root["meta/episode_seeds"].shape[0] == 2
    third = episode(3, 3)
    resumed.add_episode(third, seed=3)
    final = DemoStore.open(path)
    assert final.episode_ends.tolist() == [6, 10, 13]
    assert final.episode_seeds.tolist() == [0, 1, 3]
    np.testing.assert_array_equal(final.episode(2)["wrench"], third["wrench"])
    np.testing.assert_array_equal(final.episode(1)["wrist"], episode(4, 1)["wrist"])


def test_crash_during_first_episode_leaves_a_clean_store(tmp_path):
    path = tmp_path / "s.zarr"
    new_store(path)
    root = zarr.open_group(str(path), mode="r+")
    root["data"].create_array("wrist", shape=(3, 8, 10, 3), dtype="uint8")  # partial, uncommitted
    store = DemoStore.open(path, mode="a")
    assert store.keys == ()
    store.add_episode(episode(2, 0))
    assert DemoStore.open(path).n_steps == 2


def test_open_or_create_resumes_only_with_same_settings(tmp_path):
    path = tmp_path / "s.zarr"
    kw = dict(task="gears", skill="pick", cameras=CAMERAS, control_hz=10.0, config={"seed": 0})
    DemoStore.open_or_create(path, **kw).add_episode(episode(3, 0))
    assert DemoStore.open_or_create(path, **kw).n_episodes == 1
    with pytest.raises(DatasetError, match="skill"):
        DemoStore.open_or_create(path, **{**kw, "skill": "insert"})


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda ep: ep.pop("front"), "lacks"),
        (lambda ep: ep.update(action=ep["action"] * 3), r"\[-1, 1\]"),
        (lambda ep: ep.update(ee_pose=ep["ee_pose"][:, :3]), "ee_pose"),
        (lambda ep: ep.update(wrist=ep["wrist"].astype(np.float32)), "wrist"),
        (lambda ep: ep.update(wrench=ep["wrench"][:-1]), "same, non-zero number"),
        (lambda ep: ep["gripper"].__setitem__((0, 0), np.nan), "NaN"),
    ],
)
def test_invalid_episodes_are_refused_and_write_nothing(tmp_path, change, message):
    store = new_store(tmp_path / "s.zarr")
    ep = episode(4, 0)
    change(ep)
    with pytest.raises(DatasetError, match=message):
        store.add_episode(ep)
    assert DemoStore.open(tmp_path / "s.zarr").n_steps == 0


def test_schema_is_fixed_by_the_first_episode(tmp_path):
    store = new_store(tmp_path / "s.zarr")
    store.add_episode(episode(3, 0))
    ep = episode(3, 1)
    ep["ee_pose_rel"] = np.zeros((3, 4), np.float32)
    with pytest.raises(DatasetError, match="same keys"):
        store.add_episode(ep)


def test_open_errors_are_dataset_errors(tmp_path):
    with pytest.raises(DatasetError, match="no demonstration store"):
        DemoStore.open(tmp_path / "missing.zarr")
    zarr.open_group(str(tmp_path / "other.zarr"), mode="w")
    with pytest.raises(DatasetError, match="not a skillpoint"):
        DemoStore.open(tmp_path / "other.zarr")
    new_store(tmp_path / "s.zarr")
    with pytest.raises(DatasetError, match="already exists"):
        new_store(tmp_path / "s.zarr")
    with pytest.raises(DatasetError, match="read-only"):
        DemoStore.open(tmp_path / "s.zarr").add_episode(episode(2, 0))
