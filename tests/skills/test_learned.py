import numpy as np
import pytest

from skillpoint.data.collect import CollectConfig, collect
from skillpoint.errors import CheckpointError
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv
from skillpoint.skills.handover import HandoverNoise, start_skill
from skillpoint.skills.learned import LearnedSkill, learned_skills, with_relative_pose
from skillpoint.skills.spec import SKILL_SPECS


def test_relative_pose_wraps_yaw():
    obs = {"ee_pose": np.array([0.1, 0.2, 0.3, -3.1], np.float32)}
    rel = with_relative_pose(obs, np.array([0.0, 0.2, 0.1, 3.1]))["ee_pose_rel"]
    np.testing.assert_allclose(rel, [0.1, 0.0, 0.2, 2 * np.pi - 6.2], atol=1e-5)


def test_missing_checkpoint_names_the_commands_that_make_it(tmp_path):
    with pytest.raises(CheckpointError, match=r"skillpoint train --data data/pick\.zarr"):
        learned_skills(tmp_path)


def test_a_trained_checkpoint_runs_as_a_skill_for_its_fixed_steps(tmp_path, train_tiny):
    data = collect(tmp_path / "pick.zarr", CollectConfig(skill="pick", episodes=1, image_size=32)).path
    ckpt = train_tiny(data, tmp_path / "ckpt" / "pick")
    skill = learned_skills(tmp_path / "ckpt", names=("pick",))["pick"]
    assert isinstance(skill, LearnedSkill) and skill.checkpoint == ckpt
    env = GearAssemblyEnv(EnvConfig(task="gear-3", policy_size=(32, 32), scene_size=(64, 64)))
    try:
        env.reset(seed=5)
        start_skill(env, "pick", np.random.default_rng(0), HandoverNoise())
        seen = []
        result = skill.run(env, on_step=seen.append)
    finally:
        env.close()
    assert result.steps == SKILL_SPECS["pick"].steps == len(seen)
    assert result.trajectory.shape == (SKILL_SPECS["pick"].steps, 4)
    assert all(np.abs(s["action"]).max() <= 1.0 + 1e-6 for s in seen)
    assert isinstance(result.success, bool) and result.note
