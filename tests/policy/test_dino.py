"""The frozen-DINO encoder path, on tiny randomly initialised DINOv2 / DINOv3 configs (no download)."""

import shutil

import pytest
import torch

transformers = pytest.importorskip("transformers")

from skillpoint.policy import DiffusionPolicy, load_policy  # noqa: E402
from skillpoint.policy.checkpoint import save_policy  # noqa: E402
from skillpoint.policy.encoders import DinoTrunk  # noqa: E402

TINY = dict(
    hidden_size=32,
    num_hidden_layers=1,
    num_attention_heads=2,
    intermediate_size=64,
    patch_size=8,
    image_size=32,
)


def save_tiny(kind, path):
    config = (
        transformers.Dinov2Config(**TINY)
        if kind == "dinov2"
        else transformers.DINOv3ViTConfig(**TINY, num_register_tokens=2)
    )
    torch.manual_seed(0)
    transformers.AutoModel.from_config(config).save_pretrained(path)
    return path


@pytest.mark.parametrize("kind", ["dinov2", "dinov3"])
def test_frozen_dino_encoder_trains_saves_and_loads_without_the_source(
    kind, tmp_path, policy_config, reaching_store, store_stats, make_obs
):
    source = save_tiny(kind, tmp_path / kind)
    cfg = policy_config(encoder="dino", dino_model=str(source), dino_image_size=16)
    torch.manual_seed(0)
    policy = DiffusionPolicy(cfg, store_stats(reaching_store)).train()
    trunk = policy.obs_encoder.trunk
    assert isinstance(trunk, DinoTrunk) and not trunk.model.training
    assert trunk.grid() == (2, 2) and trunk.out_channels == 32
    assert trunk.identity["encoder"] == "dino" and "sha256=" in trunk.identity["weights"]
    frozen = {k: v.clone() for k, v in trunk.model.state_dict().items()}

    obs = make_obs(reaching_store)
    tokens = policy.obs_encoder(obs)
    assert tokens.shape == (2, 2 * (3 + 1), cfg.d_model)
    batch = {**obs, "action": torch.rand(2, cfg.horizon, 5) * 2 - 1}
    opt = torch.optim.AdamW([p for p in policy.parameters() if p.requires_grad], lr=1e-2)
    loss, _ = policy(batch)
    loss.backward()
    opt.step()
    assert all(torch.equal(frozen[k], v) for k, v in trunk.model.state_dict().items())  # frozen
    assert all(p.grad is None for p in trunk.model.parameters())

    save_policy(policy.eval(), tmp_path / "ckpt")
    shutil.rmtree(source)  # the checkpoint carries the backbone: no hub, no cache, no source dir
    loaded = load_policy(tmp_path / "ckpt")
    noise = torch.randn(2, cfg.horizon, 5, generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(
        loaded.predict_action_chunk(obs, noise=noise), policy.predict_action_chunk(obs, noise=noise)
    )


def test_dino_image_size_must_fit_the_patches(tmp_path, policy_config, reaching_store, store_stats):
    from skillpoint.errors import ConfigError

    source = save_tiny("dinov2", tmp_path / "d")
    with pytest.raises(ConfigError, match="multiple of the patch size"):
        DiffusionPolicy(
            policy_config(encoder="dino", dino_model=str(source), dino_image_size=20),
            store_stats(reaching_store),
        )
    with pytest.raises(ConfigError, match="cannot load DINO"):
        DiffusionPolicy(
            policy_config(encoder="dino", dino_model=str(tmp_path / "nope")), store_stats(reaching_store)
        )
