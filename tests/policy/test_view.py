"""The policy's view is one definition: what a demonstration stores is what a running skill sees."""

import numpy as np
import pytest

from skillpoint.data.collect import CollectConfig, collect
from skillpoint.data.store import DemoStore
from skillpoint.errors import CheckpointError
from skillpoint.policy.view import checkpoint_image_size, policy_frame, relative_pose
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv
from skillpoint.skills.handover import start_skill
from skillpoint.skills.learned import LearnedSkill
from skillpoint.skills.spec import get_skill_spec


def test_relative_pose_wraps_yaw():
    rel = relative_pose(np.array([0.1, 0.2, 0.3, -3.1]), np.array([0.0, 0.2, 0.1, 3.1]))
    assert rel.dtype == np.float32
    np.testing.assert_allclose(rel, [0.1, 0.0, 0.2, 2 * np.pi - 6.2], atol=1e-5)


def test_collect_time_and_run_time_inputs_are_the_same_for_the_same_state(tmp_path):
    """Record one pick demonstration, then replay its actions from the same start through a
    LearnedSkill whose policy is a probe: every observation the skill hands to the policy equals
    the stored demonstration step, key by key and bit for bit."""
    config = CollectConfig(skill="pick", episodes=1, image_size=32, seed=3)
    store = DemoStore.open(collect(tmp_path / "pick.zarr", config).path)
    seed = int(store.episode_seeds[0])
    stored = {k: store.read(k) for k in store.keys}
    actions = stored["action"]

    class Probe:
        """Records the policy inputs and answers with the demonstration's actions."""

        def __init__(self):
            self.seen = []

        def reset(self):
            self.seen.clear()

        def select_action(self, obs):
            self.seen.append({k: np.array(v) for k, v in obs.items()})
            return actions[len(self.seen) - 1]

    env = GearAssemblyEnv(EnvConfig(task=config.task, policy_size=(32, 32), scene_size=(64, 64)))
    try:
        env.reset(seed=seed)
        start_skill(env, "pick", np.random.default_rng([config.seed, seed]), config.noise)
        probe = Probe()
        skill = LearnedSkill("pick", tmp_path / "unused", _policy=probe)
        skill.run(env)
    finally:
        env.close()
    assert len(probe.seen) == len(actions) == get_skill_spec("pick").steps
    for t, seen in enumerate(probe.seen):
        assert set(seen) == {"wrist", "front", "side", "ee_pose", "ee_pose_rel", "gripper", "wrench"}
        for key, value in seen.items():
            np.testing.assert_array_equal(value, stored[key][t], err_msg=f"step {t} key {key}")


def test_policy_frame_holds_exactly_the_stored_keys():
    obs = {
        "wrist": np.zeros((4, 4, 3), np.uint8),
        "front": np.ones((4, 4, 3), np.uint8),
        "side": np.full((4, 4, 3), 2, np.uint8),
        "ee_pose": np.array([0.1, 0.0, 0.2, 0.5], np.float32),
        "gripper": np.array([0.01], np.float32),
        "wrench": np.zeros(6, np.float32),
        "extra": np.zeros(1),
    }
    frame = policy_frame(obs, np.array([0.0, 0.0, 0.2, 0.0]))
    assert list(frame) == ["wrist", "front", "side", "ee_pose", "gripper", "wrench", "ee_pose_rel"]
    np.testing.assert_allclose(frame["ee_pose_rel"], [0.1, 0.0, 0.0, 0.5], atol=1e-7)


def test_checkpoint_image_size_reads_the_config_and_names_a_missing_checkpoint(tmp_path):
    (tmp_path / "config.json").write_text('{"policy": {"image_shape": [64, 64]}}')
    assert checkpoint_image_size(tmp_path) == 64
    with pytest.raises(CheckpointError, match="no policy checkpoint"):
        checkpoint_image_size(tmp_path / "missing")
    (tmp_path / "config.json").write_text("{not json")
    with pytest.raises(CheckpointError, match="corrupt"):
        checkpoint_image_size(tmp_path)
