import pytest

from skillpoint.errors import ConfigError
from skillpoint.policy.config import DiffusionPolicyConfig, TrainConfig


def test_defaults_follow_diffusion_policy():
    cfg = DiffusionPolicyConfig()
    assert (cfg.n_obs_steps, cfg.horizon, cfg.n_action_steps) == (2, 16, 8)
    assert (cfg.num_train_timesteps, cfg.beta_schedule, cfg.prediction_type, cfg.clip_sample) == (
        100,
        "squaredcos_cap_v2",
        "sample",  # Diffusion Policy uses epsilon; clean actions fit better in 500 steps (README)
        True,
    )
    assert (cfg.sampler, cfg.num_inference_steps) == ("ddim", 10)
    train = TrainConfig()
    assert (train.steps, train.weight_decay, train.ema_power, train.lr_schedule) == (
        500,
        1e-6,
        0.75,
        "cosine",
    )


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"encoder": "vit"}, "'resnet18', 'efficientnet-lite0', 'dinov2-s14', 'dino'"),
        ({"sampler": "euler"}, "'ddim', 'ddpm'"),
        ({"n_action_steps": 16}, "n_action_steps"),
        ({"n_heads": 3}, "divide"),
        ({"crop_ratio": 1.5}, "crop_ratio"),
        ({"encoder": "dino"}, "dino_model"),
        ({"lowdim_dims": (4, 1)}, "one size per"),
        ({"image_keys": ("wrist", "wrist")}, "distinct"),
    ],
)
def test_invalid_policy_configs_say_what_is_allowed(kwargs, message):
    with pytest.raises(ConfigError, match=message):
        DiffusionPolicyConfig(**kwargs)
    assert issubclass(ConfigError, ValueError)


def test_round_trip_through_json_dicts():
    cfg = TrainConfig(policy=DiffusionPolicyConfig(lowdim_keys=("ee_pose",), lowdim_dims=(4,)), steps=7)
    again = TrainConfig.from_dict(cfg.to_dict())
    assert again == cfg
    with pytest.raises(ConfigError, match="unknown"):
        DiffusionPolicyConfig.from_dict({"horizon": 16, "widht": 3})
    with pytest.raises(ConfigError, match="lr_schedule"):
        TrainConfig(lr_schedule="step")
