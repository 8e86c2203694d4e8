import pytest

from skillpoint.sim.env import EnvConfig, GearAssemblyEnv


@pytest.fixture
def small_env():
    """A 3-gear env with tiny images, closed after the test."""
    env = GearAssemblyEnv(EnvConfig(task="gear-3-shuffled", scene_size=(160, 160), policy_size=(32, 32)))
    yield env
    env.close()


@pytest.fixture
def gear1_env():
    """The loop tests' one-gear env: reset on seed 3, no policy images, closed after the test."""
    env = GearAssemblyEnv(EnvConfig(task="gear-1", scene_size=(160, 160), render_policy_cameras=False))
    env.reset(seed=3)
    yield env
    env.close()


@pytest.fixture
def blind_env():
    """A 3-gear env that renders no policy images (fast scripted rollouts)."""
    env = GearAssemblyEnv(EnvConfig(task="gear-3", render_policy_cameras=False, scene_size=(64, 64)))
    yield env
    env.close()


@pytest.fixture
def policy_renders(monkeypatch):
    """Counts the policy-camera images the simulator renders (``{"wrist": n, ...}``) while the test runs."""
    from skillpoint.sim import constants as C

    counts = dict.fromkeys(C.POLICY_CAMERAS, 0)
    real = GearAssemblyEnv.render_camera

    def counting(self, camera, *args, **kwargs):
        if camera in counts:
            counts[camera] += 1
        return real(self, camera, *args, **kwargs)

    monkeypatch.setattr(GearAssemblyEnv, "render_camera", counting)
    return counts


@pytest.fixture
def train_tiny():
    """Train a tiny policy for 2 steps on a store: ``train_tiny(data_path, out_dir) -> checkpoint``.

    Uses the low-dim inputs the learned skills feed (``ee_pose_rel``, ``gripper``, ``wrench``).
    """
    from skillpoint.policy import DiffusionPolicyConfig, TrainConfig, train_policy

    policy = DiffusionPolicyConfig(
        encoder="resnet18",  # tiny and trained: fast
        lowdim_keys=("ee_pose_rel", "gripper", "wrench"),
        lowdim_dims=(4, 1, 6),
        resnet_width=8,
        num_keypoints=4,
        d_model=32,
        n_layers=1,
        n_heads=2,
        num_inference_steps=2,
    )

    def train(data, out):
        config = TrainConfig(policy=policy, steps=2, batch_size=4, num_threads=1)
        return train_policy(data, out, config, progress=False)

    return train
