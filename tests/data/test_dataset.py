import numpy as np
import pytest
import torch

from skillpoint.data.dataset import SequenceDataset, split_episodes
from skillpoint.data.store import DemoStore
from skillpoint.errors import DatasetError


def make_store(path, lengths):
    """Episodes whose every value encodes (episode, step), so windows can be checked exactly."""
    store = DemoStore.create(path, task="t", skill="pick", cameras={"wrist": {}}, control_hz=10.0)
    for e, n in enumerate(lengths):
        t = np.arange(n, dtype=np.float32)
        code = 100 * e + t  # (n,)
        store.add_episode(
            {
                "wrist": np.broadcast_to(
                    (code % 256).astype(np.uint8)[:, None, None, None], (n, 4, 6, 3)
                ).copy(),
                "ee_pose": np.stack([code] * 4, axis=1),
                "action": np.stack([code / 1000.0] * 5, axis=1).astype(np.float32),
            }
        )
    return store


def test_windows_match_diffusion_policy_sequence_sampler(tmp_path):
    store = make_store(tmp_path / "s.zarr", [20, 12])
    ds = SequenceDataset(store, ["wrist"], ["ee_pose"], n_obs_steps=2, horizon=16, n_action_steps=8)
    # Per episode the window starts run from -(n_obs - 1) to L - horizon + n_action - 1.
    assert len(ds) == (20 - 16 + 8 + 1) + (12 - 16 + 8 + 1)

    first = ds[0]
    assert first["wrist"].shape == (2, 3, 4, 6) and first["wrist"].dtype == torch.uint8
    assert first["ee_pose"].shape == (2, 4) and first["action"].shape == (16, 5)
    # The first window starts one step before the episode: its first frame repeats step 0.
    assert first["ee_pose"][:, 0].tolist() == [0.0, 0.0]
    assert (first["action"][:, 0] * 1000).round().tolist() == [0, *range(15)]

    last_of_first_episode = ds[(20 - 16 + 8 + 1) - 1]
    steps = (last_of_first_episode["action"][:, 0] * 1000).round().long().tolist()
    assert steps[:9] == list(range(11, 20))  # the executed part (positions 1..8) is real data
    assert steps[9:] == [19] * 7  # the tail repeats the last step
    assert last_of_first_episode["ee_pose"][:, 0].tolist() == [11.0, 12.0]

    second_episode = ds[len(ds) - 1]
    assert second_episode["ee_pose"][0, 0].item() >= 100  # windows never cross episodes
    batch = ds.get_batch(torch.tensor([0, 3, 5]))
    assert batch["wrist"].shape == (3, 2, 3, 4, 6)
    torch.testing.assert_close(batch["action"][1], ds[3]["action"])


def test_episode_subset_and_stats(tmp_path):
    store = make_store(tmp_path / "s.zarr", [10, 10, 10])
    ds = SequenceDataset(store, ["wrist"], ["ee_pose"], episodes=[2])
    values = ds.get_batch(torch.arange(len(ds)))["ee_pose"]
    assert values.min() >= 200 and values.max() < 300
    stats = ds.frame_stats()
    assert stats["ee_pose"]["min"].tolist() == [200.0] * 4 and stats["ee_pose"]["max"].tolist() == [209.0] * 4
    assert set(stats) == {"ee_pose", "action"}


def test_split_episodes_is_disjoint_and_seeded():
    train, val = split_episodes(10, 0.2, seed=3)
    assert len(val) == 2 and not set(train) & set(val) and sorted(train + val) == list(range(10))
    assert split_episodes(10, 0.2, seed=3) == (train, val)
    assert split_episodes(1, 0.5) == ([0], [])
    assert split_episodes(5, 0.0) == ([0, 1, 2, 3, 4], [])


def test_dataset_errors(tmp_path):
    store = make_store(tmp_path / "s.zarr", [5])
    with pytest.raises(DatasetError, match="lacks keys"):
        SequenceDataset(store, ["front"], ["ee_pose"])
    with pytest.raises(DatasetError, match="shorter than"):
        SequenceDataset(store, ["wrist"], ["ee_pose"], horizon=16, n_action_steps=8)
    empty = DemoStore.create(
        tmp_path / "e.zarr", task="t", skill="pick", cameras={"wrist": {}}, control_hz=1.0
    )
    with pytest.raises(DatasetError, match="no finished episode"):
        SequenceDataset(empty, ["wrist"], [])
