# ruff: noqa: E501  (the failure table below is Markdown for the README: one row per line)
"""The simulator and the skills fail too: each failure ends its episode with a named error, and a bench
records the episode as failed and goes on; a Ctrl-C inside a learned-skill episode loses nothing.

| failure | raised by | what the loop and `bench execute` do |
|---|---|---|
| an action with a NaN or Inf | `GearAssemblyEnv.step`: `SimulationError` "step N: the action [...] holds a NaN or Inf; nothing was applied ..." (the state is untouched) | the iteration is `failed` with ``"SimulationError: ..."``, the episode `ended_by: "error"`; the bench logs the episode with its ``error`` and runs the next |
| a MuJoCo warning during a step (bad qpos / qvel / qacc / ctrl: a NaN forced into the state, a velocity kick that blows the physics up) | `GearAssemblyEnv.step`: `SimulationError` "the simulation went unstable during step N (t=T s): MuJoCo warned mjWARN_BADQPOS at gear_medium_free (1 time(s)); reset the env ..." | as above |
| a NaN or Inf left in qpos / qvel after a step | `GearAssemblyEnv.step`: `SimulationError` "... qvel is not finite at <joint>; ..." | as above |
| a policy that outputs NaN | `LearnedSkill.run`: `PolicyError` "the pick policy (CKPT) output the non-finite action [...] at step K of 32; it was not sent to the robot ..." | as above |
| a checkpoint trained at another camera size | `LearnedSkill.run`, before the first action: `CheckpointError` "the pick checkpoint CKPT was trained on 32x32 camera images, but the robot's wrist camera gives 48x48; ..." | as above |
| Ctrl-C inside an episode of `bench execute` | the skill's step | exit 130; the interrupted episode is not logged; a rerun runs exactly the missing (row, seed) pairs |
"""

import json
import re
import shutil

import mujoco
import numpy as np
import pytest

from mocks.policies import ScriptedPolicy, nan_from, write_toy_store
from skillpoint.agent import AgentConfig, AssemblyAgent
from skillpoint.bench.execute import ExecuteConfig, run_execute
from skillpoint.control import CLOSE, OPEN, hold
from skillpoint.errors import CheckpointError, SimulationError
from skillpoint.report.trace import TraceWriter
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv
from skillpoint.sim.oracle import SimTruth
from skillpoint.skills.base import execute
from skillpoint.skills.learned import LearnedSkill
from skillpoint.stages import build_stages

FIRST = 100_000  # the benches' first held-out seed
RESET_HINT = (
    "reset the env to go on (MuJoCo may have reset the state already). If it recurs, check the actions "
    "sent and the timestep and contact settings in the physics block of sim/scene.py"
)
NAN_ACTION = "holds a NaN or Inf; nothing was applied (the policy or controller that sent it is at fault)"
STILL = np.array([0.0, 0.0, 0.0, 0.0, OPEN], np.float32)


def _env(policy_px=32, cameras=True, scene_px=96):
    return GearAssemblyEnv(
        EnvConfig(
            task="gear-1",
            scene_size=(scene_px, scene_px),
            policy_size=(policy_px, policy_px),
            render_policy_cameras=cameras,
        )
    )


@pytest.fixture
def blind():
    env = _env(cameras=False, scene_px=64)
    env.reset(seed=0)
    yield env
    env.close()


def _free_qpos(env, gear="medium"):
    return env.model.joint(f"gear_{gear}_free").qposadr[0]


# --- the env's own check -----------------------------------------------------------------------


def test_a_nan_action_is_refused_before_it_touches_the_physics(blind):
    blind.step(STILL)
    blind.step(STILL)
    qpos, target = blind.data.qpos.copy(), blind.target_pose()
    with pytest.raises(SimulationError) as info:
        blind.step(np.array([np.nan, 0, 0, 0, OPEN]))
    assert str(info.value) == f"step 3: the action [nan, 0.0, 0.0, 0.0, -1.0] {NAN_ACTION}"
    np.testing.assert_array_equal(blind.data.qpos, qpos)  # nothing was simulated
    np.testing.assert_array_equal(blind.target_pose(), target)  # nor integrated into the target
    with pytest.raises(SimulationError, match=r"^step 4: the action \[0\.0, 0\.0, 0\.0, 0\.0, inf\]"):
        blind.step(np.array([0, 0, 0, 0, np.inf]))
    blind.step(STILL)  # the env goes on: the refused actions left nothing behind


def test_a_nan_forced_into_qpos_is_named_by_mujocos_warning_and_the_step(blind):
    blind.step(STILL)
    blind.data.qpos[_free_qpos(blind) + 2] = np.nan  # the gear's z
    with pytest.raises(SimulationError) as info:
        blind.step(STILL)
    # MuJoCo resets the data at the first substep (time 0) and runs on: 50 substeps of 2 ms = 0.10 s
    assert str(info.value) == (
        "the simulation went unstable during step 2 (t=0.10 s): MuJoCo warned mjWARN_BADQPOS at "
        f"gear_medium_free (1 time(s)); {RESET_HINT}"
    )
    blind.reset(seed=0)  # a reset clears the warnings: the next episode runs
    blind.step(STILL)


def test_a_velocity_kick_that_blows_the_physics_up_is_a_bad_qacc(blind):
    finger_dof = blind.model.joint("finger_right").dofadr[0]
    blind.data.qvel[finger_dof] = 1e9  # 1e9 m/s: finite, so only the acceleration check can tell
    with pytest.raises(SimulationError) as info:
        blind.step(STILL)
    assert str(info.value) == (
        "the simulation went unstable during step 1 (t=0.10 s): MuJoCo warned mjWARN_BADQACC at "
        f"finger_right (1 time(s)); {RESET_HINT}"
    )


def test_a_nan_left_in_the_state_by_the_last_substep_is_caught_after_the_step(blind, monkeypatch):
    # MuJoCo checks the state at the start of each substep, so a NaN made by the last one is only
    # seen by the env's own check after the loop.
    real, calls = mujoco.mj_step, []

    def last_substep_goes_nan(m, d):
        real(m, d)
        calls.append(1)
        if len(calls) == 50:  # the last of the step's 50 substeps
            d.qvel[0] = np.nan

    monkeypatch.setattr(mujoco, "mj_step", last_substep_goes_nan)
    with pytest.raises(SimulationError) as info:
        blind.step(STILL)
    assert str(info.value) == (
        "the simulation went unstable during step 1 (t=0.20 s): qvel is not finite at gear_medium_free; "
        f"{RESET_HINT}"
    )


def test_a_healthy_episode_raises_nothing(blind):
    rng = np.random.default_rng(0)
    for _ in range(30):  # random actions at full scale, the gripper slamming open and shut
        blind.step(rng.uniform(-1, 1, 5))
    assert blind.data.warning.number.tolist() == [0] * 7


# --- through the loop ----------------------------------------------------------------------------


class NaNActionPick:
    """A pick whose third action is NaN in x (a controller bug)."""

    name = "pick"

    def run(self, robot, on_step=None):
        return execute(robot, [STILL, STILL, np.array([np.nan, 0, 0, 0, CLOSE], np.float32)], on_step)


class NaNStatePick:
    """A pick that finds a NaN in the gear's pose (as a corrupted state would leave it), then steps."""

    name = "pick"

    def run(self, robot, on_step=None):
        robot.data.qpos[_free_qpos(robot) + 2] = np.nan
        return execute(robot, hold(2, CLOSE), on_step)


def _count_steps(env, monkeypatch):
    """Record every action the env is asked to step with (the env's own counter is under test)."""
    sent, step = [], env.step

    def counting(action):
        sent.append(np.asarray(action, np.float64).copy())
        return step(action)

    monkeypatch.setattr(env, "step", counting)
    return sent


def _run_loop(env, skill, out):
    """One iteration of the loop (oracle points, rule reasoner: pick the medium gear) traced into out."""
    env.reset(seed=3)
    stages = build_stages(None, SimTruth(env))
    writer = TraceWriter(out, {"test": "failure"}, video_size=None)
    config = AgentConfig(max_iterations=2)  # it ends in the first; a second would show it did not
    agent = AssemblyAgent(
        env, stages.pointer, stages.reasoner, {"pick": skill}, config, locate=stages.locate, recorder=writer
    )
    return agent.run()


def _assert_ended_by_error(result, out, message):
    """The episode ended by error with ``message`` in the result, the step's trace and episode.json."""
    assert result.ended_by == "error" and result.success is False
    assert [(s.outcome, s.error) for s in result.steps] == [("failed", message)]
    step = json.loads((out / "steps" / "000" / "decision.json").read_text())
    assert (step["outcome"], step["error"], step["decision"]["skill"]) == ("failed", message, "pick")
    episode = json.loads((out / "episode.json").read_text())
    assert (episode["ended_by"], episode["iterations"], episode["steps"][-1]["error"]) == (
        "error",
        1,
        message,
    )
    for name in ("trajectory.json", "responses.json", "marked_current.png", "prompt.txt"):
        assert (out / "steps" / "000" / name).is_file(), name
    assert (out / "report.html").is_file()


def test_a_nan_action_ends_the_episode_with_the_simulation_error(tmp_path, monkeypatch):
    env = _env(cameras=False)
    sent = _count_steps(env, monkeypatch)
    try:
        result = _run_loop(env, NaNActionPick(), tmp_path)
    finally:
        env.close()
    # the NaN action is the last one sent; the env names it by its index since reset
    assert np.isnan(sent[-1][0]) and all(np.isfinite(a).all() for a in sent[:-1])
    message = f"SimulationError: step {len(sent)}: the action [nan, 0.0, 0.0, 0.0, 1.0] {NAN_ACTION}"
    _assert_ended_by_error(result, tmp_path, message)


def test_a_nan_state_ends_the_episode_with_mujocos_warning(tmp_path, monkeypatch):
    env = _env(cameras=False)
    sent = _count_steps(env, monkeypatch)
    try:
        result = _run_loop(env, NaNStatePick(), tmp_path)
    finally:
        env.close()
    message = (
        f"SimulationError: the simulation went unstable during step {len(sent)} (t=0.10 s): MuJoCo warned "
        f"mjWARN_BADQPOS at gear_medium_free (1 time(s)); {RESET_HINT}"
    )
    _assert_ended_by_error(result, tmp_path, message)


def test_a_policy_that_outputs_nan_is_stopped_before_the_robot_gets_it(tmp_path, monkeypatch):
    env = _env()
    sent = _count_steps(env, monkeypatch)
    policy = ScriptedPolicy(nan_from(3))
    ckpt = tmp_path / "ckpt" / "pick"
    try:
        result = _run_loop(env, LearnedSkill("pick", ckpt, _policy=policy), tmp_path / "run")
    finally:
        env.close()
    assert policy.calls == 3  # it was asked three times ...
    assert all(np.isfinite(a).all() for a in sent)  # ... and the robot never saw the NaN
    assert [a.tolist() for a in sent[-2:]] == [STILL.tolist()] * 2  # its two good actions ran
    message = (
        f"PolicyError: the pick policy ({ckpt}) output the non-finite action [nan, nan, nan, nan, nan] "
        "at step 3 of 32; it was not sent to the robot. Its weights or normalisation statistics hold a "
        "NaN or Inf (e.g. a diverged training: look for a NaN loss in its metrics.jsonl); retrain it"
    )
    _assert_ended_by_error(result, tmp_path / "run", message)


def _size_message(ckpt, trained, got):
    return (
        f"CheckpointError: the pick checkpoint {ckpt} was trained on {trained}x{trained} camera images, "
        f"but the robot's wrist camera gives {got}x{got}; render the policy cameras at {trained}x{trained} "
        "(EnvConfig.policy_size; `skillpoint run` and the benches take the size from the pick checkpoint, "
        "so every skill's checkpoint must share it), or retrain this skill on "
        f"{got}-px demonstrations (skillpoint collect --image-size {got})"
    )


@pytest.fixture
def tiny_ckpt(tmp_path, train_tiny):
    """A real 2-step checkpoint trained on 32-px toy data: ``root/pick`` and a copy as ``root/insert``."""
    store = write_toy_store(tmp_path / "toy.zarr", image_size=32)
    root = tmp_path / "ckpt"
    train_tiny(store.path, root / "pick")
    shutil.copytree(root / "pick", root / "insert")
    return root


def test_a_checkpoint_trained_at_32_px_on_a_48_px_env_is_refused_before_it_acts(
    tmp_path, tiny_ckpt, monkeypatch
):
    env = _env(policy_px=48)
    sent = _count_steps(env, monkeypatch)
    skill = LearnedSkill("pick", tiny_ckpt / "pick")
    try:
        result = _run_loop(env, skill, tmp_path / "run")
        moved = len(sent)
        with pytest.raises(CheckpointError):  # the skill alone: it took no step
            skill.run(env)
        assert len(sent) == moved
    finally:
        env.close()
    _assert_ended_by_error(result, tmp_path / "run", _size_message(tiny_ckpt / "pick", 32, 48))


# --- through bench execute: the episode is failed with its error, the bench goes on ----------------


def _logged(out):
    return [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]


def test_bench_execute_records_an_unstable_episode_and_runs_the_next(tmp_path, monkeypatch):
    from skillpoint.skills.scripted import ScriptedSkill

    real, runs = ScriptedSkill.run, []

    def run(self, robot, on_step=None):  # the first skill of the first episode meets a NaN state
        runs.append(self.name)
        if len(runs) == 1:
            robot.data.qpos[_free_qpos(robot) + 2] = np.nan
        return real(self, robot, on_step)

    monkeypatch.setattr(ScriptedSkill, "run", run)
    config = ExecuteConfig(task="gear-1", episodes=2, scene_size=128, agent=AgentConfig(max_iterations=1))
    rows = run_execute(config, tmp_path)
    first, second = _logged(tmp_path)
    assert (first["seed"], first["success"], first["ended_by"], first["iterations"]) == (
        FIRST,
        False,
        "error",
        1,
    )
    assert re.fullmatch(
        r"SimulationError: the simulation went unstable during step \d+ \(t=0\.10 s\): MuJoCo warned "
        rf"mjWARN_BADQPOS at gear_medium_free \(1 time\(s\)\); {re.escape(RESET_HINT)}",
        first["error"],
    ), first["error"]
    # the next episode ran its one iteration: a scripted pick that took the gear
    got = (second["seed"], second["ended_by"], second["iterations"], second["failed_skills"])
    assert got == (FIRST + 1, "budget", 1, 0)
    assert "error" not in second and runs == ["pick", "pick"]
    summary = json.loads((tmp_path / "results.json").read_text())["rows"][0]
    assert (summary["n"], summary["errors"], summary["unstable"], rows[0].n) == (2, 1, 1, 2)


@pytest.mark.parametrize(
    ("case", "policy", "message"),
    [
        (
            "nan",
            lambda: ScriptedPolicy(nan_from(3)),
            "PolicyError: the pick policy ({ckpt}) output the non-finite action [nan, nan, nan, nan, nan] "
            "at step 3 of 32; it was not sent to the robot.",
        ),
        ("image size", lambda: ScriptedPolicy(image_shape=(48, 48)), None),
    ],
)
def test_bench_execute_records_a_failing_learned_skill_and_runs_the_next(
    tmp_path, monkeypatch, case, policy, message
):
    root = tmp_path / "ckpt"
    for name in ("pick", "insert"):  # what the bench reads of a checkpoint before loading it
        (root / name).mkdir(parents=True)
        (root / name / "config.json").write_text(json.dumps({"policy": {"image_shape": [32, 32]}}))
    loaded = []
    monkeypatch.setattr("skillpoint.policy.load_policy", lambda path: loaded.append(path) or policy())
    config = ExecuteConfig(
        task="gear-1",
        episodes=2,
        skills=f"learned:{root}",
        scripted=False,
        scene_size=96,
        agent=AgentConfig(max_iterations=1),
    )
    run_execute(config, tmp_path / "bench")
    records = _logged(tmp_path / "bench")
    assert [(r["seed"], r["success"], r["ended_by"], r["failed_skills"]) for r in records] == [
        (FIRST, False, "error", 1),
        (FIRST + 1, False, "error", 1),
    ]
    ckpt = root / "pick"
    expected = _size_message(ckpt, 48, 32) if message is None else message.format(ckpt=ckpt)
    for r in records:
        assert r["error"].startswith(expected), r["error"]
    assert loaded == [ckpt]  # loaded once, kept by the runner for the second episode
    summary = json.loads((tmp_path / "bench" / "results.json").read_text())
    assert summary["complete"] is True and summary["rows"][0]["errors"] == 2


# --- Ctrl-C inside a learned-skill episode -------------------------------------------------------


@pytest.mark.slow
def test_ctrl_c_inside_a_learned_episode_loses_and_duplicates_nothing(
    tmp_path, tiny_ckpt, monkeypatch, capsys
):
    from skillpoint.bench import execute
    from skillpoint.cli import main

    real_skill, skill_steps = LearnedSkill.run, []
    interrupt = {"run": 2, "step": 5}  # the second skill run (seed 100001), at its fifth step

    def run(self, robot, on_step=None):
        skill_steps.append(0)
        nth = len(skill_steps)

        def step(s):
            skill_steps[-1] += 1
            if (nth, skill_steps[-1]) == (interrupt["run"], interrupt["step"]):
                raise KeyboardInterrupt
            if on_step is not None:
                on_step(s)

        return real_skill(self, robot, step)

    real_episode, ran = execute._EpisodeRunner.run, []

    def episode(self, label, seed):
        ran.append((label, seed))
        return real_episode(self, label, seed)

    monkeypatch.setattr(LearnedSkill, "run", run)
    monkeypatch.setattr(execute._EpisodeRunner, "run", episode)
    out = tmp_path / "bench"
    args = ["bench", "execute", "--task", "gear-1", "--episodes", "3", "--skills", f"learned:{tiny_ckpt}"]
    args += ["--no-scripted", "--max-iterations", "1", "--scene-size", "96", "--out", str(out)]
    (row,) = ExecuteConfig(task="gear-1", skills=f"learned:{tiny_ckpt}", scripted=False).rows()

    with pytest.raises(SystemExit) as stop:
        main(args)
    assert stop.value.code == 130 and "Traceback" not in capsys.readouterr().err
    assert skill_steps == [32, 5]  # the first episode's pick ran out; the second stopped mid-skill
    assert ran == [(row, FIRST), (row, FIRST + 1)]
    assert [(r["row"], r["seed"]) for r in _logged(out)] == [(row, FIRST)]  # the torn episode is not logged
    results = json.loads((out / "results.json").read_text())
    assert results["complete"] is False and results["rows"][0]["n"] == 1

    interrupt["run"] = None
    with pytest.raises(SystemExit) as stop:
        main(args)
    assert stop.value.code == 0
    assert ran[2:] == [(row, FIRST + 1), (row, FIRST + 2)]  # exactly the missing episodes ran
    logged = [(r["row"], r["seed"]) for r in _logged(out)]
    assert logged == [(row, FIRST), (row, FIRST + 1), (row, FIRST + 2)]  # each once
    results = json.loads((out / "results.json").read_text())
    assert results["complete"] is True and results["rows"][0]["n"] == 3


# --- MuJoCo's own warning text, and the set-ups that step the physics outside `step` ---------------


def test_mujocos_warning_goes_to_the_log_not_to_a_file_in_the_working_directory(
    blind, tmp_path, monkeypatch, caplog
):
    """MuJoCo's default handler appends to MUJOCO_LOG.TXT in the working directory (a checkout)."""
    monkeypatch.chdir(tmp_path)
    blind.data.qpos[_free_qpos(blind) + 2] = np.nan
    with caplog.at_level("WARNING", logger="skillpoint.sim.env"), pytest.raises(SimulationError):
        blind.step(STILL)
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    assert any("Nan, Inf or huge value in QPOS" in r.getMessage() for r in caplog.records), caplog.text


def test_an_unstable_settle_after_a_teleport_is_a_simulation_error(blind):
    """`set_gear_pose` settles the world with its own substeps: a blow-up there is not silent."""
    finger_dof = blind.model.joint("finger_right").dofadr[0]
    blind.data.qvel[finger_dof] = 1e9
    with pytest.raises(SimulationError) as info:
        blind.set_gear_pose("medium", (0.05, -0.1, 0.0), 0.0)
    assert str(info.value).startswith(
        "the simulation went unstable while settling after the medium gear was set down (t="
    ), str(info.value)
    assert "MuJoCo warned mjWARN_BADQACC at finger_right" in str(info.value)


def test_an_unstable_reset_is_a_simulation_error(monkeypatch):
    """The reset's settling substeps are checked too: an episode never starts from a blown-up state."""
    env = _env(cameras=False, scene_px=64)
    real, calls = mujoco.mj_step, []

    def blow_up_once(m, d):
        calls.append(1)
        if len(calls) == 3:
            d.qvel[0] = 1e9
        real(m, d)

    monkeypatch.setattr(mujoco, "mj_step", blow_up_once)
    try:
        with pytest.raises(
            SimulationError, match=r"^the simulation went unstable while settling the reset \(t="
        ):
            env.reset(seed=0)
        monkeypatch.undo()
        env.reset(seed=0)  # the next reset is a healthy one
        env.step(STILL)
    finally:
        env.close()
