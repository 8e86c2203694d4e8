import numpy as np
import pytest
import torch

from skillpoint.data.dataset import SequenceDataset
from skillpoint.policy.diffusion import DiffusionPolicy
from skillpoint.types import Observation


def make_policy(cfg, store, store_stats):
    torch.manual_seed(0)
    return DiffusionPolicy(cfg, store_stats(store))


def test_loss_falls_when_overfitting_one_batch(policy_config, reaching_store, store_stats):
    cfg = policy_config()
    policy = make_policy(cfg, reaching_store, store_stats).train()
    ds = SequenceDataset(reaching_store, cfg.image_keys, cfg.lowdim_keys, horizon=8, n_action_steps=4)
    batch = ds.get_batch(torch.arange(8))
    opt = torch.optim.AdamW(policy.parameters(), lr=3e-3)
    torch.manual_seed(1)
    losses = []
    for _ in range(60):
        loss, metrics = policy(batch)
        assert metrics["loss"] == pytest.approx(loss.item())
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    first, last = np.mean(losses[:10]), np.mean(losses[-10:])
    assert last < 0.5 * first, (first, last)


def test_predict_action_chunk_shape_and_fixed_noise(policy_config, reaching_store, store_stats, make_obs):
    cfg = policy_config()
    policy = make_policy(cfg, reaching_store, store_stats).eval()
    obs = make_obs(reaching_store)
    noise = torch.randn(2, cfg.horizon, cfg.action_dim, generator=torch.Generator().manual_seed(0))
    chunk = policy.predict_action_chunk(obs, noise=noise)
    assert chunk.shape == (2, cfg.n_action_steps, cfg.action_dim)
    torch.testing.assert_close(policy.predict_action_chunk(obs, noise=noise), chunk, rtol=0, atol=0)
    full = policy.sample_chunk(obs, noise=noise)
    torch.testing.assert_close(full[:, 1 : 1 + cfg.n_action_steps], chunk)  # skips the past frame
    with pytest.raises(ValueError, match="noise must be"):
        policy.predict_action_chunk(obs, noise=noise[:, :3])


def raw_step(store, t):
    return {k: store.read(k)[t] for k in ("wrist", "front", "side", "ee_pose", "gripper", "wrench")}


def test_select_action_replans_every_n_action_steps(policy_config, reaching_store, store_stats):
    cfg = policy_config()
    policy = make_policy(cfg, reaching_store, store_stats).eval()
    calls = []
    original = policy.predict_action_chunk

    def spy(obs, noise=None):
        calls.append({k: v.clone() for k, v in obs.items()})
        return original(obs, noise)

    policy.predict_action_chunk = spy
    policy.reset()
    actions = [policy.select_action(raw_step(reaching_store, t)) for t in range(9)]
    assert all(a.shape == (5,) and a.dtype == np.float32 for a in actions)
    assert len(calls) == 3  # steps 0, 4 and 8 with n_action_steps = 4
    first = calls[0]
    assert first["wrist"].shape == (1, 2, 3, 32, 32) and first["wrist"].dtype == torch.uint8
    assert torch.equal(first["ee_pose"][0, 0], first["ee_pose"][0, 1])  # the first obs, repeated
    # At step 4 the queue holds steps 3 and 4.
    ee = torch.from_numpy(reaching_store.read("ee_pose"))
    torch.testing.assert_close(calls[1]["ee_pose"][0], ee[3:5])
    policy.reset()
    policy.select_action(raw_step(reaching_store, 5))
    assert len(calls) == 4  # reset empties the action queue


def test_images_are_needed_only_where_they_feed_a_prediction_and_leaving_the_rest_out_changes_nothing(
    policy_config, reaching_store, store_stats
):
    cfg = policy_config()  # n_obs_steps 2, n_action_steps 4: predictions at calls 0, 4, 8
    policy = make_policy(cfg, reaching_store, store_stats).eval()
    cameras = ("wrist", "front", "side")

    def run(skip_unneeded):
        policy.reset()
        torch.manual_seed(3)
        needed, actions = [], []
        for t in range(10):
            needed.append(policy.images_needed_next())
            step = raw_step(reaching_store, t)
            if skip_unneeded and not needed[-1]:
                step = {k: v for k, v in step.items() if k not in cameras}
            actions.append(policy.select_action(step))
        return needed, np.stack(actions)

    needed, full = run(skip_unneeded=False)
    # the images of calls 0, 3-4 and 7-8 feed the predictions at 0, 4 and 8
    assert needed == [True, False, False, True, True, False, False, True, True, False]
    needed_again, lean = run(skip_unneeded=True)
    assert needed_again == needed
    np.testing.assert_array_equal(lean, full)  # the same actions from 5 of the 10 frames' images
    policy.reset()
    policy.select_action(raw_step(reaching_store, 0))
    policy.select_action(raw_step(reaching_store, 1))
    policy.select_action(raw_step(reaching_store, 2))
    lacking = {k: v for k, v in raw_step(reaching_store, 3).items() if k != "front"}
    with pytest.raises(KeyError, match=r"lacks the \['front'\] camera images this prediction reads"):
        policy.select_action(lacking)  # call 3 is fine, the prediction at call 4 reads it
        policy.select_action(raw_step(reaching_store, 4))


def test_select_action_takes_an_observation_and_checks_inputs(policy_config, reaching_store, store_stats):
    cfg = policy_config()
    policy = make_policy(cfg, reaching_store, store_stats).eval()
    step = raw_step(reaching_store, 0)
    obs = Observation(
        images={k: step[k] for k in ("wrist", "front", "side")},
        depth={},
        cameras={},
        ee_pose=step["ee_pose"].astype(np.float64),
        gripper=float(step["gripper"][0]),
        wrench=step["wrench"],
    )
    assert policy.select_action(obs).shape == (5,)
    policy.reset()
    with pytest.raises(ValueError, match=r"uint8 \(32, 32, 3\)"):
        policy.select_action({**step, "wrist": np.zeros((48, 48, 3), np.uint8)})
    with pytest.raises(KeyError, match="lacks"):
        policy.select_action({k: v for k, v in step.items() if k != "wrench"})


def test_stats_must_cover_the_inputs(policy_config, reaching_store, store_stats):
    with pytest.raises(ValueError, match="lack"):
        DiffusionPolicy(policy_config(), store_stats(reaching_store, keys=("ee_pose", "action")))


def test_noise_samples_denoise_several_noised_copies_per_observation(
    policy_config, reaching_store, store_stats
):
    cfg = policy_config(noise_samples=3)
    policy = make_policy(cfg, reaching_store, store_stats).train()
    ds = SequenceDataset(reaching_store, cfg.image_keys, cfg.lowdim_keys, horizon=8, n_action_steps=4)
    batch = ds.get_batch(torch.arange(4))
    seen = []
    encoder_calls = []
    policy.denoiser.register_forward_hook(lambda mod, args, out: seen.append(args[0].shape[0]))
    policy.obs_encoder.register_forward_hook(lambda mod, args, out: encoder_calls.append(out.shape[0]))
    loss, _ = policy(batch)
    assert loss.ndim == 0 and torch.isfinite(loss)
    assert seen == [12] and encoder_calls == [4]  # 3 noised chunks per sample, one encoding each
