import json

import pytest
import torch

from skillpoint.errors import CheckpointError
from skillpoint.policy import DiffusionPolicy, load_policy
from skillpoint.policy.checkpoint import save_policy


@pytest.fixture
def saved(tmp_path, policy_config, reaching_store, store_stats):
    torch.manual_seed(0)
    policy = DiffusionPolicy(policy_config(), store_stats(reaching_store)).eval()
    with torch.no_grad():  # move off the adaLN-Zero start so the weights matter
        for p in policy.parameters():
            p.add_(0.05 * torch.randn_like(p))
    save_policy(policy, tmp_path / "ckpt")
    return policy, tmp_path / "ckpt"


def test_save_load_gives_identical_actions_for_fixed_noise(saved, reaching_store, make_obs):
    policy, path = saved
    assert sorted(p.name for p in path.iterdir()) == ["config.json", "model.safetensors"]
    loaded = load_policy(path)
    assert not loaded.training
    assert loaded.config == policy.config
    obs = make_obs(reaching_store)
    noise = torch.randn(2, policy.config.horizon, 5, generator=torch.Generator().manual_seed(3))
    expected = policy.predict_action_chunk(obs, noise=noise)
    assert expected.abs().sum() > 0
    torch.testing.assert_close(loaded.predict_action_chunk(obs, noise=noise), expected, rtol=0, atol=0)
    meta = json.loads((path / "config.json").read_text())
    assert set(meta["normalizer"]) == {"ee_pose", "gripper", "wrench", "action"}


def test_loading_leaves_the_global_rng_alone(saved):
    _, path = saved
    torch.manual_seed(7)
    expected = torch.rand(4)
    torch.manual_seed(7)
    load_policy(path)  # building the module draws initial weights; the caller's RNG must not see it
    torch.testing.assert_close(torch.rand(4), expected, rtol=0, atol=0)


def test_missing_checkpoint(tmp_path):
    with pytest.raises(CheckpointError, match="skillpoint train"):
        load_policy(tmp_path / "nothing")


def test_corrupt_weights(saved):
    _, path = saved
    data = (path / "model.safetensors").read_bytes()
    (path / "model.safetensors").write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="corrupt"):
        load_policy(path)


def test_corrupt_config(saved):
    _, path = saved
    (path / "config.json").write_text('{"format": "skillpoint.diffusion_policy", ')
    with pytest.raises(CheckpointError, match="not valid JSON"):
        load_policy(path)


def test_config_that_does_not_match_the_weights(saved):
    _, path = saved
    meta = json.loads((path / "config.json").read_text())
    meta["policy"]["d_model"] = 64
    (path / "config.json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="does not match"):
        load_policy(path)
    meta["policy"]["n_heads"] = 5
    (path / "config.json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="invalid policy config"):
        load_policy(path)
    meta["version"] = 99
    (path / "config.json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="version"):
        load_policy(path)
