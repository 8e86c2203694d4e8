import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from skillpoint.sim import ENV_ID
from skillpoint.sim import constants as C
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv


def test_passes_gymnasium_env_checker():
    env = GearAssemblyEnv(EnvConfig(task="gear-1", scene_size=(64, 64), policy_size=(24, 24)))
    try:
        check_env(env, skip_render_check=True)
    finally:
        env.close()


def test_registered_id_makes_the_env_with_a_time_limit():
    env = gym.make(ENV_ID, task="gear-1", policy_size=(24, 24), scene_size=(64, 64))
    try:
        assert env.spec.max_episode_steps == 600
        obs, info = env.reset(seed=0)
        assert set(info["gears"]) == {"medium"}
        assert env.observation_space.contains(obs)
    finally:
        env.close()


def test_observation_matches_its_space_and_configured_sizes(small_env):
    obs, info = small_env.reset(seed=3)
    assert small_env.observation_space.contains(obs)
    for cam in C.POLICY_CAMERAS:
        assert obs[cam].shape == (32, 32, 3)
        assert obs[cam].std() > 1.0  # a real picture, not a blank
    obs, *_ = small_env.step(small_env.action_space.sample())
    assert small_env.observation_space.contains(obs)
    assert not info["is_success"]


def test_same_seed_same_rollout(small_env):
    def rollout(seed):
        obs, _ = small_env.reset(seed=seed)
        rng = np.random.default_rng(7)
        frames = [obs]
        for _ in range(8):
            obs, *_ = small_env.step(rng.uniform(-1, 1, 5).astype(np.float32))
            frames.append(obs)
        return frames

    a, b = rollout(11), rollout(11)
    for fa, fb in zip(a, b, strict=True):
        for key in fa:
            np.testing.assert_array_equal(fa[key], fb[key])
    c = rollout(12)
    assert not np.array_equal(a[0]["front"], c[0]["front"])  # another seed, another layout


def test_actions_move_the_gripper_by_the_documented_scale(blind_env):
    blind_env.reset(seed=0)
    start = blind_env.tcp_pose()
    for _ in range(3):
        blind_env.step(np.array([1.0, 0, 0, 0, -1], np.float32))
    for _ in range(5):
        blind_env.step(np.array([0.0, 0, 0, 0, -1], np.float32))
    moved = blind_env.tcp_pose() - start
    assert moved[0] == pytest.approx(3 * blind_env.config.max_delta_m, abs=0.002)
    assert abs(moved[1]) < 0.002 and abs(moved[2]) < 0.002


def test_workspace_clips_the_target(blind_env):
    blind_env.reset(seed=0)
    for _ in range(60):
        blind_env.step(np.array([0, 0, 1.0, 0, -1], np.float32))
    assert blind_env.target_pose()[2] <= C.WORKSPACE_HIGH[2] + 1e-9
    assert blind_env.tcp_pose()[2] == pytest.approx(C.WORKSPACE_HIGH[2], abs=0.003)


def test_config_rejects_bad_values():
    with pytest.raises(KeyError, match="valid"):
        EnvConfig(task="gear-9")
    with pytest.raises(ValueError):
        EnvConfig(control_hz=0.1)
