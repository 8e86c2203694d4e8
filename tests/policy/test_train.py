import json

import pytest
import torch
import typer
from typer.testing import CliRunner

from skillpoint.cli import app
from skillpoint.errors import CheckpointError
from skillpoint.policy import load_policy, train_policy


def losses(out):
    return [json.loads(line)["loss"] for line in (out / "metrics.jsonl").read_text().splitlines()]


def test_cli_trains_two_steps_and_the_output_loads(tmp_path, reaching_store, make_obs):
    out = tmp_path / "ckpt"
    result = CliRunner().invoke(
        app,
        [
            "train",
            "--data",
            str(reaching_store.path),
            "--out",
            str(out),
            "--steps",
            "2",
            "--batch-size",
            "4",
            "--device",
            "cpu",
            "--threads",
            "1",
            "--lowdim-keys",
            "ee_pose,gripper,wrench",  # the synthetic store has no ee_pose_rel
            "--n-layers",
            "1",
            "--no-progress",
        ],
    )
    assert result.exit_code == 0, result.output + repr(result.exception)
    assert (out / "model.safetensors").is_file() and (out / "checkpoints" / "step_000002").is_dir()
    assert [json.loads(line)["step"] for line in (out / "metrics.jsonl").read_text().splitlines()] == [2]
    policy = load_policy(out)
    # Data-dependent fields were resolved from the store (32x32 images here, not the 96x96 default).
    assert policy.config.image_shape == (32, 32) and policy.config.lowdim_dims == (4, 1, 6)
    assert policy.config.n_layers == 1  # a policy option reached the config
    meta = json.loads((out / "config.json").read_text())
    assert meta["extra"]["step"] == 2 and meta["extra"]["data"]["episodes"] == 3


def test_training_is_repeatable_and_resume_continues_the_same_curve(tmp_path, reaching_store, train_config):
    cfg = train_config(steps=4, save_every=2, val_fraction=0.34)
    train_policy(reaching_store.path, tmp_path / "a", cfg, progress=False)
    train_policy(reaching_store.path, tmp_path / "b", cfg, progress=False)
    assert losses(tmp_path / "a") == losses(tmp_path / "b")
    assert len(set(losses(tmp_path / "a"))) == 4  # not a constant

    # Interrupted after step 2 (the step-4 checkpoint never written), then resumed.
    train_policy(
        reaching_store.path,
        tmp_path / "c",
        train_config(steps=2, save_every=2, val_fraction=0.34),
        progress=False,
    )
    train_policy(reaching_store.path, tmp_path / "c", cfg, progress=False)
    assert losses(tmp_path / "c") == losses(tmp_path / "a")
    a, c = load_policy(tmp_path / "a"), load_policy(tmp_path / "c")
    for (name, pa), pc in zip(a.state_dict().items(), c.state_dict().values(), strict=True):
        torch.testing.assert_close(pa, pc, rtol=0, atol=0, msg=name)
    meta = json.loads((tmp_path / "c" / "config.json").read_text())
    assert meta["extra"]["step"] == 4 and meta["extra"]["val_loss"] > 0


def test_a_finished_run_restores_its_top_level_checkpoint(tmp_path, reaching_store, train_config):
    out = train_policy(reaching_store.path, tmp_path / "run", train_config(), progress=False)
    expected = load_policy(out).state_dict()
    (out / "model.safetensors").unlink()  # as if interrupted between the periodic and the top-level save
    assert train_policy(reaching_store.path, out, train_config(), progress=False) == out
    for name, value in load_policy(out).state_dict().items():
        torch.testing.assert_close(value, expected[name], rtol=0, atol=0)


def test_resume_refuses_another_policy_config(tmp_path, reaching_store, train_config, policy_config):
    train_policy(reaching_store.path, tmp_path / "run", train_config(), progress=False)
    other = train_config(steps=4, policy=policy_config(d_model=64))
    with pytest.raises(CheckpointError, match="d_model"):
        train_policy(reaching_store.path, tmp_path / "run", other, progress=False)
    with pytest.raises(CheckpointError, match="already holds a run"):
        train_policy(reaching_store.path, tmp_path / "run", train_config(resume=False), progress=False)


def test_train_command_defaults_are_the_configs_defaults():
    """`skillpoint train` declares its options from TrainConfig/DiffusionPolicyConfig: same defaults."""
    from skillpoint.policy.config import DiffusionPolicyConfig, TrainConfig

    command = typer.main.get_command(app).commands["train"]
    defaults = {p.name: p.default for p in command.params}
    policy, train = DiffusionPolicyConfig(), TrainConfig()
    assert defaults["__policy__lowdim_keys"] == ",".join(policy.lowdim_keys)
    assert defaults["__policy__image_keys"] == ",".join(policy.image_keys)
    assert defaults["__policy__n_action_steps"] == policy.n_action_steps
    assert defaults["__steps"] == train.steps and defaults["__lr"] == train.lr
    assert defaults["__num_threads"] == train.num_threads
