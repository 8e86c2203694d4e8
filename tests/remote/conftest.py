import shutil

import pytest

from mocks.policies import write_toy_store


@pytest.fixture(scope="session")
def tiny_skills(tmp_path_factory):
    """``learned:DIR`` with a real 2-step checkpoint on 32-px toy data as ``pick`` and (a copy) ``insert``."""
    from skillpoint.policy import DiffusionPolicyConfig, TrainConfig, train_policy

    root = tmp_path_factory.mktemp("skills")
    store = write_toy_store(root / "toy.zarr", image_size=32)
    policy = DiffusionPolicyConfig(
        lowdim_keys=("ee_pose_rel", "gripper", "wrench"),
        lowdim_dims=(4, 1, 6),
        resnet_width=8,
        num_keypoints=4,
        d_model=32,
        n_layers=1,
        n_heads=2,
        num_inference_steps=2,
    )
    config = TrainConfig(policy=policy, steps=2, batch_size=4, num_threads=1)
    train_policy(store.path, root / "ckpt" / "pick", config, progress=False)
    shutil.copytree(root / "ckpt" / "pick", root / "ckpt" / "insert")
    return f"learned:{root / 'ckpt'}"
