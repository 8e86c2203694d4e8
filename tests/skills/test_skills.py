from types import SimpleNamespace

import numpy as np
import pytest

from skillpoint.control import drive
from skillpoint.errors import WorkspaceError
from skillpoint.sim import constants as C
from skillpoint.sim.expert import OPEN, ScriptedExpert
from skillpoint.sim.oracle import SimTruth
from skillpoint.skills.base import SkillOutcome
from skillpoint.skills.handover import HandoverNoise, start_skill
from skillpoint.skills.move import approach_pose, move
from skillpoint.skills.outcome import skill_outcome
from skillpoint.skills.scripted import ScriptedSkill
from skillpoint.skills.spec import SKILL_SPECS


def test_approach_pose_adds_the_skill_z_offset():
    pose = approach_pose("pick", np.array([0.05, -0.1, 0.024]), yaw=0.3)
    np.testing.assert_allclose(pose, [0.05, -0.1, 0.024 + SKILL_SPECS["pick"].z_offset_m, 0.3])


@pytest.mark.parametrize("point", [[0.5, 0.0, 0.02], [0.0, -0.4, 0.02], [0.0, 0.0, 0.5], [np.nan, 0, 0]])
def test_targets_outside_the_workspace_are_refused_before_moving(blind_env, point):
    blind_env.reset(seed=0)
    before = blind_env.tcp_pose()
    with pytest.raises(WorkspaceError, match="outside the workspace"):
        pose = approach_pose("pick", np.array(point), yaw=0.0)
        move(blind_env, pose, OPEN)
    np.testing.assert_allclose(blind_env.tcp_pose(), before)


def test_handover_puts_the_gripper_near_the_target_within_the_noise(blind_env):
    noise = HandoverNoise(xy_m=0.02, z_m=0.01)
    for seed in range(3):
        blind_env.reset(seed=seed)
        start = start_skill(blind_env, "pick", np.random.default_rng(seed), noise)
        tcp = blind_env.tcp_pose()
        ideal = start.target[:3] + np.array([0, 0, SKILL_SPECS["pick"].z_offset_m])
        err = tcp[:3] - ideal
        assert np.all(np.abs(err[:2]) <= noise.xy_m + 0.003)
        assert abs(err[2]) <= noise.z_m + 0.003
        np.testing.assert_allclose(tcp[:3], start.pose[:3], atol=0.003)


def test_insert_handover_holds_the_gear_over_its_shaft(blind_env):
    blind_env.reset(seed=2)
    start = start_skill(blind_env, "insert", np.random.default_rng(0), HandoverNoise())
    assert blind_env.held_gear() == start.gear
    shaft = blind_env.layout.assignment[start.gear]
    np.testing.assert_allclose(start.target, blind_env.shaft_tip(shaft))


def test_scripted_skills_run_their_fixed_length_and_report_outcomes(blind_env):
    blind_env.reset(seed=1)
    start = start_skill(blind_env, "pick", np.random.default_rng(1), HandoverNoise())
    run = ScriptedSkill("pick").run(blind_env)
    assert run.steps == SKILL_SPECS["pick"].steps
    assert run.trajectory.shape == (SKILL_SPECS["pick"].steps, 4)
    label = C.GEARS[start.gear].label
    outcome = skill_outcome(SimTruth(blind_env), "pick", intended=label)
    assert outcome == SkillOutcome(True, f"holding the {label}", label)

    shaft = blind_env.layout.assignment[start.gear]
    expert = ScriptedExpert(blind_env)
    drive(blind_env, expert.move_to(expert.insert_hover(shaft)))
    ScriptedSkill("insert").run(blind_env)
    outcome = skill_outcome(SimTruth(blind_env), "insert", held_before=label)
    where = C.shaft_label(shaft)
    assert outcome == SkillOutcome(True, f"the {label} is seated on the {where}", None, where)


def test_scripted_pick_far_from_any_gear_fails_with_a_note(blind_env):
    blind_env.reset(seed=0)
    empty = np.array([0.22, -0.2, 0.0])
    assert all(np.linalg.norm(st.pos[:2] - empty[:2]) > 0.05 for st in blind_env.gear_states().values())
    move(blind_env, approach_pose("pick", empty, 0.0), OPEN)
    ScriptedSkill("pick").run(blind_env)
    outcome = skill_outcome(SimTruth(blind_env), "pick")
    assert outcome == SkillOutcome(False, "the gripper closed on nothing: no part is held", None)
    assert blind_env.held_gear() is None
    assert blind_env.tcp_pose()[2] > C.GEAR_HEIGHT  # it did not crash into the table


class _NoiseRecorder:
    """A stand-in skill that draws from torch's global RNG, as a policy's sampler does."""

    def __init__(self) -> None:
        self.draws: list[float] = []

    def run(self, env, on_step=None):
        import torch

        from skillpoint.skills.base import SkillRun

        self.draws.append(float(torch.rand(())))
        return SkillRun(steps=0)


def test_evaluation_noise_does_not_depend_on_the_rows_before(monkeypatch):
    import skillpoint.skills.evaluate as evaluate

    start = SimpleNamespace(gear="small")
    monkeypatch.setattr(evaluate, "start_skill", lambda *args, **kwargs: start)  # no physics needed
    monkeypatch.setattr(evaluate, "skill_outcome", lambda *args, **kwargs: SkillOutcome(True, "ok"))
    a, b = _NoiseRecorder(), _NoiseRecorder()
    evaluate.evaluate_skill("pick", {"a": a}, episodes=2)
    evaluate.evaluate_skill("pick", {"b0": _NoiseRecorder(), "b": b}, episodes=2)
    assert a.draws == b.draws  # same seeds -> same sampling noise, whatever ran first
    assert a.draws[0] != a.draws[1]  # and each seed has its own


class _Explodes:
    """A stand-in skill that raises on the calls numbered in ``on`` (1-based)."""

    def __init__(self, on: set[int]) -> None:
        self.on, self.calls = on, 0

    def run(self, env, on_step=None):
        from skillpoint.skills.base import SkillRun

        self.calls += 1
        if self.calls in self.on:
            raise RuntimeError("the policy gave NaN")
        return SkillRun(steps=0)


def test_a_trial_that_raises_is_a_failed_trial_and_a_row_of_only_errors_is_an_error(monkeypatch):
    import skillpoint.skills.evaluate as evaluate
    from skillpoint.errors import SkillpointError

    monkeypatch.setattr(evaluate, "start_skill", lambda *args, **kwargs: SimpleNamespace(gear="small"))
    monkeypatch.setattr(evaluate, "skill_outcome", lambda *args, **kwargs: SkillOutcome(True, "ok"))
    results = evaluate.evaluate_skill("pick", {"flaky": _Explodes(on={2})}, episodes=3)
    assert vars(results["flaky"]) == {
        "name": "flaky",
        "start": "handover",
        "seeds": [100_000, 100_001, 100_002],
        "success": [True, False, True],
        "notes": ["ok", "error: RuntimeError: the policy gave NaN", "ok"],
        "skipped": [],
        "errors": [100_001],
    }
    with pytest.raises(SkillpointError) as raised:
        evaluate.evaluate_skill(
            "pick", {"ok": _Explodes(on=set()), "broken": _Explodes(on={1, 2})}, episodes=2
        )
    assert str(raised.value) == (
        "every trial of 'broken' failed with an error; the first (seed 100000): "
        "RuntimeError: the policy gave NaN"
    )


def test_eval_skill_cli_passes_workers_and_ray(tmp_path, monkeypatch):
    import json

    import skillpoint.skills.evaluate as evaluate
    from skillpoint.cli import main

    ckpt = tmp_path / "ckpt"
    ckpt.mkdir()
    (ckpt / "config.json").write_text(json.dumps({"policy": {"image_shape": [32, 32, 3]}}))
    calls = []

    def fake_evaluate(skill_name, skills, episodes, **kwargs):
        calls.append((kwargs["image_size"], kwargs["workers"], kwargs["ray"]))
        return {}

    monkeypatch.setattr(evaluate, "evaluate_skill", fake_evaluate)
    args = ["eval-skill", "--skill", "pick", "--ckpt", str(ckpt), "--episodes", "1"]
    with pytest.raises(SystemExit) as stop:
        main([*args, "--workers", "2", "--ray", "10.0.0.1:6379"])
    assert stop.value.code == 0 and calls == [(32, 2, "10.0.0.1:6379")]


def test_evaluate_skill_refuses_zero_workers():
    from skillpoint.errors import ConfigError
    from skillpoint.skills.evaluate import evaluate_skill

    with pytest.raises(ConfigError, match=r"^workers must be >= 1, got 0$"):
        evaluate_skill("pick", {}, episodes=1, workers=0)
