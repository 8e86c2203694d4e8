import numpy as np
import pytest
import torch

from mocks.policies import FakePolicyConfig
from skillpoint.data.collect import CollectConfig, collect
from skillpoint.errors import CheckpointError
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv
from skillpoint.skills.handover import HandoverNoise, start_skill
from skillpoint.skills.learned import LearnedSkill, learned_skills
from skillpoint.skills.spec import SKILL_SPECS


def test_missing_checkpoint_names_the_commands_that_make_it(tmp_path):
    with pytest.raises(CheckpointError, match=r"skillpoint train --data data/pick\.zarr"):
        learned_skills(tmp_path)


class RecordingPolicy:
    """Wraps a policy and keeps every action it chose, to compare with what the arm was sent."""

    def __init__(self, policy):
        self.policy, self.actions = policy, []

    def reset(self):
        self.policy.reset()

    def select_action(self, obs):
        action = self.policy.select_action(obs)
        self.actions.append(np.asarray(action, np.float32).copy())
        return action


def _run_pick(skill, env):
    """The pick skill from seed 5's handover; (result, steps seen, pose before, pose after)."""
    env.reset(seed=5)
    start_skill(env, "pick", np.random.default_rng(0), HandoverNoise())
    before = env.tcp_pose().copy()
    torch.manual_seed(0)  # the policy's sampling noise
    seen = []
    result = skill.run(env, on_step=seen.append)
    return result, seen, before, env.tcp_pose().copy()


@pytest.mark.slow
def test_a_trained_checkpoint_drives_the_gripper_for_its_fixed_steps(tmp_path, train_tiny):
    from skillpoint.policy import load_policy

    data = collect(tmp_path / "pick.zarr", CollectConfig(skill="pick", episodes=1, image_size=32)).path
    ckpt = train_tiny(data, tmp_path / "ckpt" / "pick")
    skill = learned_skills(tmp_path / "ckpt", names=("pick",))["pick"]
    assert isinstance(skill, LearnedSkill) and skill.checkpoint == ckpt
    recording = RecordingPolicy(load_policy(ckpt))
    skill = LearnedSkill("pick", ckpt, _policy=recording)
    env = GearAssemblyEnv(EnvConfig(task="gear-3", policy_size=(32, 32), scene_size=(64, 64)))
    try:
        result, seen, before, after = _run_pick(skill, env)
        chosen = list(recording.actions)
        again = _run_pick(skill, env)[0]
    finally:
        env.close()
    assert SKILL_SPECS["pick"].steps == 32
    assert result.steps == len(seen) == len(chosen) == 32 and result.trajectory.shape == (32, 4)
    # The arm was sent the policy's own actions, clipped to the action space, one per step.
    for step, action in zip(seen, chosen, strict=True):
        np.testing.assert_array_equal(np.clip(step["action"], -1, 1), np.clip(action, -1, 1))
    np.testing.assert_array_equal(result.trajectory[-1], after)  # the path is the gripper's own
    # They moved it (two training steps give a policy that still acts): > 5 mm from the handover.
    assert np.linalg.norm(after[:3] - before[:3]) > 0.005
    np.testing.assert_array_equal(again.trajectory, result.trajectory)  # same seeds, same run


class ChunkedPolicy:
    """Reads the wrist camera only where a 4-step chunk is planned from 2 frames (calls 1, 4-5, 8-9, ...)."""

    config = FakePolicyConfig(image_shape=(32, 32), image_keys=("wrist",))

    def __init__(self):
        self.calls, self.carried = 0, []

    def reset(self):
        self.calls, self.carried = 0, []

    def images_needed_next(self):
        return self.calls % 4 in (0, 3)

    def select_action(self, obs):
        carried = tuple(k for k in ("wrist", "front", "side") if k in obs)
        self.carried.append((self.images_needed_next(), carried))
        self.calls += 1
        return np.array([0.0, 0.0, 0.0, 0.0, -1.0], np.float32)


def test_a_learned_skill_has_the_robot_render_its_cameras_only_for_the_steps_its_policy_reads(small_env):
    env = small_env
    env.reset(seed=100000)
    policy = ChunkedPolicy()
    env.select_cameras(("front",))  # what the caller had selected
    LearnedSkill("pick", "unused", _policy=policy).run(env)
    assert len(policy.carried) == SKILL_SPECS["pick"].steps
    assert policy.carried[0] == (True, ("wrist", "front", "side"))  # the first frame: policy_observation
    for needed, carried in policy.carried[1:]:
        assert carried == (("wrist",) if needed else ())  # never the cameras it does not read
    assert sum(needed for needed, _ in policy.carried) == 16  # half the frames: 2 of every 4
    assert env.select_cameras(None) == ("front",)  # the caller's selection is back
