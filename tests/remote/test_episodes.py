"""The loop on a served simulator: the same episode as in process, no MuJoCo in the client, and the
decision path of model stages and learned skills with the privileged channel closed.

Every server here is ``skillpoint robot serve --sim`` in a subprocess, on free ports of 127.0.0.1.
"""

import json
import os
import re
import subprocess
import sys
import textwrap

import pytest

from mocks.cell_robot import ProtocolOnly
from mocks.chat_server import Reply, ScriptedChatServer
from remote.serving import sim_server
from skillpoint.agent import AgentConfig
from skillpoint.errors import ConfigError
from skillpoint.remote.link import RobotLink
from skillpoint.remote.loop import RemoteSession
from skillpoint.runs import RunConfig, run_episode
from skillpoint.session import SimSession, session_agent
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv
from skillpoint.sim.oracle import SimTruth
from skillpoint.stages import StageOptions

SCENE = 128


def _episode(out):
    """What an episode did, per iteration, and its end (the trace's own files)."""
    episode = json.loads((out / "episode.json").read_text())
    steps = [
        (s["skill"], s["object_label"], s["target_label"], s["outcome"], s["error"], s["judges"])
        for s in episode["steps"]
    ]
    trajectories = [
        (out / "steps" / f"{i:03d}" / "trajectory.json").read_text() for i in range(len(episode["steps"]))
    ]
    return (
        steps,
        (episode["success"], episode["ended_by"], episode["part_status"], episode["judged"]),
        trajectories,
    )


def _same_episode(here, wire):
    steps, end, trajectories = _episode(here)
    steps_w, end_w, trajectories_w = _episode(wire)
    assert steps_w == steps
    assert end_w == end
    assert trajectories_w == trajectories  # every pose of Move and the skills, to the last digit


@pytest.fixture(scope="module")
def gear1():
    with sim_server(task="gear-1", seed=3, scene_size=SCENE) as server:
        yield server


@pytest.mark.parametrize("seed", [3, pytest.param(5, marks=pytest.mark.slow)])
def test_scripted_skills_through_the_wire_run_the_same_episode_as_in_process(gear1, seed, tmp_path):
    config = RunConfig(task="gear-1", seed=seed, scene_size=SCENE, video_size=0)
    here = run_episode(config, tmp_path / "here")
    wire = run_episode(RunConfig(**{**vars(config), "link": RobotLink(gear1.address)}), tmp_path / "wire")
    assert here.success and here.ended_by == "done"
    assert [s.decision.skill for s in wire.steps] == ["pick", "insert", "done"]
    _same_episode(tmp_path / "here", tmp_path / "wire")
    meta = json.loads((tmp_path / "wire" / "run.json").read_text())
    assert (meta["seed"], meta["robot"]["address"], meta["robot"]["privileged_channel"]) == (
        seed,
        gear1.address,
        "open",
    )
    status = gear1.status()
    assert status["served"]["seed"] == seed  # the served simulator was reset to the seed
    assert status["policy_cameras"] is False  # the scripted expert reads none: none rendered


@pytest.fixture(scope="module")
def gear1_32px():
    with sim_server(task="gear-1", seed=0, scene_size=SCENE, policy_size=32) as server:
        yield server


@pytest.mark.slow
def test_learned_skills_through_the_wire_run_the_same_episode_as_in_process(
    gear1_32px, tiny_skills, tmp_path
):
    config = RunConfig(
        task="gear-1",
        seed=3,
        skills=tiny_skills,
        scene_size=SCENE,
        video_size=0,
        agent=AgentConfig(max_iterations=2),
    )
    run_episode(config, tmp_path / "here")
    run_episode(RunConfig(**{**vars(config), "link": RobotLink(gear1_32px.address)}), tmp_path / "wire")
    steps, _, trajectories = _episode(tmp_path / "wire")
    assert steps[0][0] == "pick" and len(json.loads(trajectories[0])) > 32  # Move, then the policy's 32 steps
    _same_episode(tmp_path / "here", tmp_path / "wire")
    assert gear1_32px.status()["policy_cameras"] is True  # the learned skills read them


@pytest.mark.slow
def test_the_loop_with_learned_skills_touches_only_the_robot_protocol_of_the_simulator(tiny_skills):
    """The guard (`ProtocolOnly`) around the env itself: the loop path asks for nothing else of it."""
    session = SimSession("gear-1", SCENE, tiny_skills)
    try:
        seed = session.start(seed=3)
        robot = ProtocolOnly(session.robot)
        skills = session.skills(tiny_skills)
        agent = session_agent(
            session, StageOptions(), skills, AgentConfig(max_iterations=2), seed=seed, robot=robot
        )
        result = agent.run()
    finally:
        session.close()
    assert result.ended_by != "error", result.steps[-1].error
    assert robot.refused == []  # nothing outside the protocol was asked for, even by a probe
    assert {
        "step",
        "policy_observation",
        "scene_images",
        "cell",
        "tcp_pose",
        "gripper_opening",
    } <= robot.touched


CLIENT = textwrap.dedent(
    """
    import sys
    from skillpoint.cli import main
    try:
        main(sys.argv[1:])
    except SystemExit as exc:
        code = exc.code
    # MuJoCo, and what of the simulator needs it (the env, its views, the oracle); the command line
    # itself may read the task names (skillpoint.sim.tasks: no MuJoCo)
    heavy = ("mujoco", "skillpoint.sim.env", "skillpoint.sim.views", "skillpoint.sim.oracle")
    loaded = sorted(m for m in sys.modules if m in heavy or m.startswith("mujoco."))
    print("LOADED", loaded)
    sys.exit(code)
    """
)


def _client(args, env=None):
    """``skillpoint ARGS`` in a fresh interpreter; (exit code, output, the simulator modules it loaded)."""
    done = subprocess.run(
        [sys.executable, "-c", CLIENT, *args],
        capture_output=True,
        text=True,
        env={**os.environ, **(env or {})},
        timeout=600,
    )
    out = done.stdout + done.stderr
    line = next(x for x in done.stdout.splitlines() if x.startswith("LOADED "))
    return done.returncode, out, line.removeprefix("LOADED ")


def test_the_loop_path_on_a_served_robot_imports_nothing_of_the_simulator():
    code = (
        "import sys; import skillpoint.runs, skillpoint.remote.loop, skillpoint.remote.client; "
        "print(sorted(m for m in sys.modules if m.startswith(('mujoco', 'skillpoint.sim', 'gymnasium'))))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]", done.stdout + done.stderr


@pytest.mark.slow
def test_a_client_of_the_served_simulator_never_imports_mujoco(tmp_path):
    """``skillpoint run --robot`` with the defaults (oracle pointer, scripted skills: privileged) on a
    fresh server: the episode as served, the same as seed 3 in process, and no MuJoCo in the client."""
    with sim_server(task="gear-1", seed=3, scene_size=SCENE) as server:
        out = tmp_path / "wire"
        args = [
            "run",
            "--robot",
            server.address,
            "--scene-size",
            str(SCENE),
            "--video-size",
            "64",
            "--out",
            str(out),
        ]
        code, text, loaded = _client(args)
    assert code == 0, text
    assert loaded == "[]", text
    assert "assembled (ended by done)" in text
    assert (out / "episode.mp4").stat().st_size > 0 and (out / "report.html").is_file()
    run_episode(RunConfig(task="gear-1", seed=3, scene_size=SCENE, video_size=0), tmp_path / "here")
    _same_episode(tmp_path / "here", out)


def _points_from(table, size):
    """A pointing model's answers: the test's own knowledge of the cell (not the loop's), 0-1000 scale."""
    describe = {
        "object": "parts alone on a neutral background",
        "current": "work cell as it is now",
        "goal": "work cell as it should look",
    }

    def reply(body):
        text = json.dumps(body["messages"])
        image = next(name for name, words in describe.items() if words in text)
        names = body["response_format"]["json_schema"]["schema"]["properties"]["points"]["items"][
            "properties"
        ]["label"]["enum"]
        points = [
            {"label": n, "x": table[image][n][0] * 1000 / size, "y": table[image][n][1] * 1000 / size}
            for n in names
            if n in table[image]
        ]
        return Reply(json.dumps({"points": points}))

    return reply


@pytest.mark.slow
def test_model_stages_and_learned_skills_run_with_the_privileged_channel_closed(tiny_skills, tmp_path):
    """An OpenAI-compatible pointer, the rule reasoner, learned skills, the observed judge, against a
    server that serves no privileged channel at all: the episode runs to its budget, scored by what the
    robot observed; the client loads no MuJoCo. Asking for what reads the truth is refused up front."""
    env = GearAssemblyEnv(EnvConfig(task="gear-1", scene_size=(SCENE, SCENE), policy_size=(32, 32)))
    env.reset(seed=3)
    table = SimTruth(env).ground_truth_points()  # what a good pointing model would answer
    env.close()
    with (
        sim_server(task="gear-1", seed=3, scene_size=SCENE, policy_size=32, privileged=False) as server,
        ScriptedChatServer([_points_from(table, SCENE)] * 64) as chat,
    ):
        out = tmp_path / "run"
        args = ["run", "--robot", server.address, "--pointer", "openai", "--reasoner", "rule"]
        args += ["--base-url", chat.base_url, "--api-key-env", "SKILLPOINT_TEST_KEY", "--model", "gpt-4.1"]
        args += ["--skills", tiny_skills, "--max-iterations", "2", "--scene-size", str(SCENE)]
        args += ["--video-size", "0", "--out", str(out)]
        code, text, loaded = _client(args, env={"SKILLPOINT_TEST_KEY": "sk-test"})
        status = server.status()
        with pytest.raises(
            ConfigError, match="the oracle pointer, scripted skills read the simulator's truth"
        ):
            RemoteSession(RobotLink(server.address)).start(needs=["the oracle pointer", "scripted skills"])
        pointed = len(chat.chat_requests)
    assert code == 0, text
    assert loaded == "[]", text
    episode = json.loads((out / "episode.json").read_text())
    meta = json.loads((out / "run.json").read_text())
    assert meta["robot"]["privileged"] is None and meta["robot"]["privileged_channel"] == "closed"
    assert status["privileged"] is None and status["privileged_requests"] == 0
    assert episode["scored_by"] == "observed" and episode["ended_by"] == "budget", episode
    first = episode["steps"][0]
    assert (first["skill"], first["object_label"]) == ("pick", "medium gear")  # from the model's points
    assert list(first["judges"]) == ["observed"]  # no simulator witness without the channel
    assert len(json.loads((out / "steps" / "000" / "trajectory.json").read_text())) > 32  # the policy ran
    assert status["steps"] > 64 and pointed >= 3


def test_what_the_servers_safety_layer_limited_is_in_the_trace(tmp_path, capsys):
    """A server that limits every step to 5 mm: each iteration's ``robot.json`` and ``episode.json`` say
    which steps were limited and how; the server's log says it too."""
    from skillpoint.cli import main

    with sim_server(task="gear-1", seed=3, scene_size=SCENE, extra=("--max-step-m", "0.005")) as server:
        out = tmp_path / "run"
        args = ["run", "--robot", server.address, "--max-iterations", "1", "--scene-size", str(SCENE)]
        with pytest.raises(SystemExit):
            main([*args, "--video-size", "0", "--out", str(out)])
        status = server.status()
        log = server.log_text()
    episode = json.loads((out / "episode.json").read_text())
    per_iteration = json.loads((out / "steps" / "000" / "robot.json").read_text())["safety"]
    assert per_iteration and per_iteration == [e for e in episode["robot"]["safety"] if e["iteration"] == 0]
    first = per_iteration[0]
    assert first["iteration"] == 0 and first["step"] >= 1
    assert re.fullmatch(r"step translation \d+\.\d mm limited to 5\.0 mm \(max_step_m\)", first["notes"][0])
    assert len(per_iteration) == status["limited"] > 0  # every limited step, once
    assert f"step {first['step']}: {first['notes'][0]}" in log
