# ruff: noqa: E501  (the fault table below is Markdown for the README: one row per line)
"""The fault matrix through the commands: every fault of `tests/vlm/test_faults.py`, met by `skillpoint
decide`, `skillpoint run` (one iteration) and `skillpoint bench select` (two trials).

Each case runs `skillpoint.cli.main` (one ``error:`` line and exit 2 for a user error) against
`mocks.chat_server.ScriptedChatServer` over real HTTP, with ``--reasoner openai`` (and ``--pointer
openai`` where the fault is in the points), and checks the exit status, the message (the client's exact
message, scrubbed), the calls each writes (finish reason and tokens per call), the requests that reached
the server, that the key (a recognisable value in ``$SKILLPOINT_FAULT_KEY``) is in no output file, and
that a bench keeps the trials it finished.

| fault | `skillpoint decide` | `skillpoint run` (1 iteration) | `skillpoint bench select` (rule + openai columns, 2 trials) |
|---|---|---|---|
| refusal | exit 0, "no decision"; `decision.json` `error` "... the model refused: '<text>'", the call's `refusal` in `responses.json` | exit 0, `[1] - invalid: <error>`, ended by budget; the call in `steps/000/responses.json` | exit 0; both trials recorded wrong with the error and their call |
| every answer invalid | exit 0, no decision after 3 attempts; 3 calls (finish reason, tokens) in `responses.json`, their texts in `attempts` | exit 0, invalid, ended by budget; 3 calls | exit 0; 2 wrong trials of 3 calls each |
| cut off at the token limit | exit 0, no decision; "raise VLMConfig.max_output_tokens (now N) or lower VLMConfig.reasoning_effort"; 3 calls with `finish_reason: length` | exit 0, invalid, ended by budget | exit 0; 2 wrong trials |
| an example, then the answer | exit 0, the answer (the last valid object) | exit 0, `done`, refused by the observed judge (the gear is on the table), ended by budget | exit 0; 2 scored trials |
| a placeholder, then the answer | exit 0, the answer at the first request | as above | as above |
| many brace groups, then the answer | exit 0, the answer | as above | as above |
| NaN in a point list (`--pointer openai`) | exit 0; only the NaN point is missing (`decision.json` `missing`); 3 pointing calls + 1 reasoning call | exit 0; the NaN part missing on each image, `done` refused | exit 0; 2 trials per column |
| 400 echoing the Authorization header | exit 2, `error: ... rejected the request ... (400): ... Bearer [redacted]`; nothing written | exit 1, `[1] - invalid: model server unavailable: <message>`, ended by error, the trace kept | exit 1; the openai column "unavailable" with the message, its second trial skipped, the rule column's 2 trials kept |
| connection closed after the headers | exit 2, "the reply was cut off mid-body ... after 3 attempt(s)" | exit 1, ended by error | exit 1, column unavailable, rule trials kept |
| 401 | exit 2, "refused the credentials (401: ...); set SKILLPOINT_FAULT_KEY to a valid key", 1 request | exit 1, ended by error | exit 1, column unavailable |
| 403 | exit 2, "denied access to 'gpt-5-mini' (403: ...)", 1 request | exit 1, ended by error | exit 1, column unavailable |
| 404 model not found | exit 2, "has no model 'gpt-5-mini' ... check --model, and that --base-url ends in /v1" | exit 1, ended by error | exit 1, column unavailable |
| 429 with retry-after | exit 2, "HTTP 429 (rate limited, retry-after 0.2 s: ...) after 3 attempt(s)" | exit 1, ended by error | exit 1, column unavailable |
| 500 | exit 2, "HTTP 500 (...) after 3 attempt(s); the server keeps failing" | exit 1, ended by error | exit 1, column unavailable |
| 502 with an HTML body | exit 2, "HTTP 502 (502 Bad Gateway) after 3 attempt(s); a gateway or proxy ..." | exit 1, ended by error | exit 1, column unavailable |
| timeout | exit 2, "no answer within 0.3 s after 3 attempt(s); raise --timeout" | exit 1, ended by error | exit 1, column unavailable |
| malformed JSON body | exit 2, "sent a body that is not JSON (it starts: ...)", 1 request | exit 1, ended by error | exit 1, column unavailable |
| empty body | exit 2, "sent an empty body; is --base-url an OpenAI-compatible /v1 root?" | exit 1, ended by error | exit 1, column unavailable |
| TLS error (https to a plain-HTTP server) | exit 2, "the TLS handshake failed (SSLError: ...)", no request | exit 1, ended by error | exit 1, column unavailable |

Retries: by default (``--max-retries 2 --backoff-s 1``) a retried fault waits 1 s and 2 s per
decision through any command. These tests replace the client's ``time.sleep`` with a recorder and
check the waits it asked for, so the file runs in seconds instead of ~45 s of sleeping.

Robot faults: `skillpoint run --robot` and `skillpoint bench execute --robot` (gear-1, scripted skills,
2 episodes) against ``skillpoint robot serve --sim`` in a subprocess on a real socket; the fault comes
at the fifth step of the first skill (`remote.serving`, ``--robot-timeout 1``). Each ends the run
cleanly: trace, video and report kept, ``ended_by: "error"``, the message names the robot's address
and the fault (`skillpoint.errors.RobotError`); a bench records the episode as failed and goes on.

| robot fault | `skillpoint run --robot` | `skillpoint bench execute --robot` (2 episodes) |
|---|---|---|
| the server killed mid-skill (SIGKILL) | exit 1, `[1] pick(medium gear) failed: RobotError: robot tcp://...: the server closed the connection during 'step' (was it killed, or did it crash?)`, ended by error, no judge's verdict (nothing answers) | exit 0; episode 1 failed with that message, episode 2 failed "no answer to 'hello' within 2 s"; 2 errors counted |
| a server that stops answering (SIGSTOP) | exit 1, "... no answer to 'step' within 2 s: the server stopped answering (hung, overloaded, or the network is down) ..." | exit 0; episode 1 failed with that message, episode 2 "no answer to 'hello' within 2 s" |
| a refused action (`skillpoint robot stop` mid-skill) | exit 1, "... refused 'step': emergency stop engaged at T by skillpoint robot stop on HOST: motion is refused until 'skillpoint robot resume ADDRESS'"; the cell is still judged (reading is allowed) | exit 0; episode 1 failed refused 'step', episode 2 failed refused 'reset' ("a reset moves the robot") |
| the server restarted | mid-episode (`run`): exit 1, "... the server restarted under this session: it knew server A, this is server B ..." | between episodes: exit 0, both episodes assembled, the second on the new server (each episode starts with a handshake; `robot_server` says which) |
| Ctrl-C in the client (SIGINT) | exit 130; the server acknowledged a hold ("hold requested: interrupted (Ctrl-C) in the client"), then the release; the session may not move again (a step still on its way is refused); the last iteration says "interrupted (Ctrl-C) in the client; the server acknowledged a hold" | (as any Ctrl-C of a bench: exit 130, finished episodes kept; the robot released) |
| SIGTERM in the client (`kill`, `systemd stop`, `docker stop`) | as Ctrl-C, with "terminated (SIGTERM) in the client", and exit 143 | (as Ctrl-C, exit 143) |
"""

import json
import os
import re
import signal
import subprocess
import sys
import time
import types

import numpy as np
import pytest

from mocks.chat_server import PROMPT_TOKENS, Reply, ScriptedChatServer
from remote.serving import sim_server
from skillpoint.cli import main
from skillpoint.errors import BackendUnavailableError, DecisionError
from skillpoint.scenepack import ScenePackSpec, write_scene_pack
from skillpoint.types import SceneImages
from vlm.test_faults import FAULTS, KEY, KEY_ENV, TIMEOUT_S

MODEL = "gpt-5-mini"  # the commands' default --model (a reasoning model)
ENTRY_POINTS = ("decide", "run", "bench select")
RETRY_WAITS_S = [1.0, 2.0]  # VLMConfig.backoff_s = 1 s, doubled, for max_retries = 2


def _answer(skill, reasoning, object_id=None):
    return json.dumps({"reasoning": reasoning, "skill": skill, "object_id": object_id, "target_id": None})


DONE = _answer("done", "every part is at its goal")
INIT = _answer("init", "an example")
PLACEHOLDER = _answer("pick", "<why>", object_id=0)  # no marker is 0
ANSWERS = {
    # test_faults' answers name its own scene's marker ids; here the valid answers take none (done,
    # init), so the same reply is valid on a scene pack and in the simulator alike.
    "an example, then the answer": Reply(f"For example: {INIT}\nMy answer: {DONE}"),
    "a placeholder, then the answer": Reply(f"Format: {PLACEHOLDER}\n```json\n{DONE}\n```"),
    "many brace groups, then the answer": Reply(
        " ".join(f"marker {{{i}}} at {{x, y}}" for i in range(400)) + "\n" + DONE
    ),
    "NaN in a point list": Reply(DONE),
}


def _nan_first_point(body):
    """A pointing answer: the first name asked gets x = NaN, the others the image's centre."""
    schema = body["response_format"]["json_schema"]["schema"]
    names = schema["properties"]["points"]["items"]["properties"]["label"]["enum"]
    points = [{"label": n, "x": float("nan") if i == 0 else 500, "y": 500} for i, n in enumerate(names)]
    return Reply(json.dumps({"points": points}))


def _script(name):
    """The server's answer to each request: the fault's reply, or by stage for the point faults."""
    reply = ANSWERS.get(name, FAULTS[name].reply)
    if name != "NaN in a point list":
        return reply

    def by_stage(body):
        schema = (body.get("response_format") or {}).get("json_schema", {})
        return _nan_first_point(body) if schema.get("name") == "points" else reply

    return by_stage


@pytest.fixture(autouse=True)
def _key_and_no_waits(monkeypatch):
    """The key in the environment; the client's retry waits recorded instead of slept."""
    monkeypatch.setenv(KEY_ENV, KEY)
    waits = []
    fake_time = types.SimpleNamespace(monotonic=time.monotonic, sleep=waits.append)
    monkeypatch.setattr("skillpoint.vlm.client.time", fake_time)
    return waits


@pytest.fixture(scope="module")
def pack_root(tmp_path_factory):
    """One pick scene pack (two gears, a shaft, 64-px grey images) with ground-truth points."""
    root = tmp_path_factory.mktemp("packs")
    spec = ScenePackSpec(
        environment="sim",
        objects=["small gear", "large gear"],
        locations=["left shaft"],
        question="pick",
        accept={"skill": ["pick"], "object": ["small gear"], "target": None},
        points={
            "object": {"small gear": (10.0, 10.0), "large gear": (30.0, 10.0)},
            "current": {"small gear": (10.0, 50.0), "large gear": (30.0, 50.0), "left shaft": (50.0, 20.0)},
            "goal": {"small gear": (50.0, 20.0), "large gear": (30.0, 50.0), "left shaft": (50.0, 20.0)},
        },
    )
    grey = np.full((64, 64, 3), 128, np.uint8)
    write_scene_pack(root / "p0", spec, SceneImages({"object": grey, "current": grey, "goal": grey}))
    return root


def _message(name, server):
    """The client's exact message for the fault (test_faults' template), with what only a run knows."""
    fault = FAULTS[name]
    url = server.https_url if fault.https else server.base_url
    template = fault.message.replace("{server}", url).replace("{model}", MODEL)
    return re.escape(template).replace(r"\{size\}", r"\d+").replace(r"\{ssl\}", r".+")


def _of(rows, stage):
    return [c for c in rows if c["stage"] == stage]


def _calls(rows, stage="reasoning"):
    """(finish reason, completion tokens, refusal) of each recorded call of a stage."""
    return [(c["finish_reason"], c["usage"]["completion_tokens"], c["refusal"]) for c in _of(rows, stage)]


def _cli(argv, capsys):
    with pytest.raises(SystemExit) as stop:
        main(argv)
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return stop.value.code, out, err


def _no_secret(tmp_path, *texts):
    for text in texts:
        assert KEY not in text and KEY[:12] not in text
    for f in tmp_path.rglob("*"):
        if f.is_file() and f.suffix in (".json", ".jsonl", ".txt", ".md", ".html"):
            assert KEY not in f.read_text(encoding="utf-8"), f


def _stage_options(server, name, out):
    fault = FAULTS[name]
    url = server.https_url if fault.https else server.base_url
    opts = ["--reasoner", "openai", "--base-url", url, "--api-key-env", KEY_ENV]
    opts += ["--timeout", f"{TIMEOUT_S:g}"]
    if name == "NaN in a point list":
        opts += ["--pointer", "openai"]
    return [*opts, "--out", str(out)]


@pytest.mark.parametrize("entry", ENTRY_POINTS)
@pytest.mark.parametrize("name", list(FAULTS))
def test_fault_through_the_commands(name, entry, pack_root, tmp_path, capsys, _key_and_no_waits):
    fault = FAULTS[name]
    points = name == "NaN in a point list"
    server_down = fault.error is BackendUnavailableError
    retried = server_down and fault.requests == 3  # retried until max_retries, the waits between
    with ScriptedChatServer([_script(name)] * 64) as server:  # more than any case asks
        opts = _stage_options(server, name, tmp_path / "out")
        if entry == "decide":
            code, out, err = _cli(["decide", "--scene", str(pack_root / "p0"), *opts], capsys)
        elif entry == "run":
            args = ["run", "--task", "gear-1", "--skills", "scripted", "--max-iterations", "1"]
            code, out, err = _cli([*args, "--scene-size", "96", "--video-size", "0", *opts], capsys)
        else:
            args = ["bench", "select", "--packs", str(pack_root), "--reasoner", "rule", "--trials", "2"]
            code, out, err = _cli([*args, *opts], capsys)
        requests = len(server.chat_requests)
        message = _message(name, server)
    out_dir = tmp_path / "out"
    assert _key_and_no_waits == (RETRY_WAITS_S if retried else [])
    _no_secret(tmp_path, out, err)
    # requests per decision: the fault's own count; the openai pointer asks once per image
    per_decision = fault.requests + (3 if points else 0)
    check = {"decide": _decide, "run": _run, "bench select": _bench}[entry]
    check(name, fault, code, out, err, out_dir, message, requests, per_decision)


def _decide(name, fault, code, out, err, out_dir, message, requests, per_decision):
    assert requests == per_decision
    if fault.error is BackendUnavailableError:
        assert code == 2 and len(err.splitlines()) == 1, err
        assert re.fullmatch(f"error: {message}", err.strip()), err
        assert not out_dir.exists()  # nothing had finished: nothing is written
        return
    assert code == 0, err
    record = json.loads((out_dir / "decision.json").read_text())
    rows = json.loads((out_dir / "responses.json").read_text())
    if fault.error is DecisionError:
        assert record["decision"] is None and re.fullmatch(message, record["error"]), record["error"]
        assert "no decision" in out
        assert _calls(rows) == list(fault.calls)
        assert record["attempts"] == [r["response"] for r in rows]
    else:
        assert (record["decision"]["skill"], record["error"], record["correct"]) == ("done", None, False)
        assert _calls(rows) == [("stop", len(ANSWERS[name].content.split()), None)]
    assert all(r["usage"]["prompt_tokens"] == PROMPT_TOKENS and r["latency_s"] > 0 for r in rows)
    assert record["tokens"]["prompt_tokens"] == PROMPT_TOKENS * len(rows)
    if name == "NaN in a point list":  # the NaN point alone is dropped, on each image
        assert [r["finish_reason"] for r in rows if r["stage"] == "pointing"] == ["stop"] * 3
        assert record["missing"] == [[image, "small gear"] for image in ("object", "current", "goal")]
    else:
        assert record["missing"] == []


def _run(name, fault, code, out, err, out_dir, message, requests, per_decision):
    assert requests == per_decision
    # the run finished and its trace says how the episode ended; an episode the server ended exits 1
    assert code == (1 if fault.error is BackendUnavailableError else 0), err
    step = json.loads((out_dir / "steps" / "000" / "decision.json").read_text())
    episode = json.loads((out_dir / "episode.json").read_text())
    rows = json.loads((out_dir / "steps" / "000" / "responses.json").read_text())
    lines = out.splitlines()
    if fault.error is BackendUnavailableError:
        error = step["error"]
        assert re.fullmatch(f"model server unavailable: {message}", error), error
        assert (step["outcome"], episode["steps"][-1]["error"]) == ("invalid", error)
        assert f"[1] - invalid: {error}" in lines
        assert rows == []  # no call was answered
        ended = "error"
    elif fault.error is DecisionError:
        assert re.fullmatch(message, step["error"]) and step["outcome"] == "invalid", step["error"]
        assert f"[1] - invalid: {step['error']}" in lines
        assert _calls(rows) == list(fault.calls)
        assert step["attempts"] == [r["response"] for r in rows if r["stage"] == "reasoning"]
        ended = "budget"
    else:  # the answer is used; on this unassembled cell the observed judge refuses the done
        refused = "done refused: the observations disagree (the medium gear on the table (flat) (goal: the middle shaft))"
        assert (step["skill"], step["outcome"], step["error"]) == ("done", "invalid", refused)
        assert f"[1] done() invalid: {refused}" in lines
        assert _calls(rows) == [("stop", len(ANSWERS[name].content.split()), None)]
        ended = "budget"
    assert episode["ended_by"] == ended
    assert lines[-1].startswith(f"not assembled (ended by {ended}); report: ")
    assert step["tokens"].get("prompt_tokens", 0) == PROMPT_TOKENS * len(rows)
    if name == "NaN in a point list":
        assert step["missing"] == [[image, "medium gear"] for image in ("object", "current", "goal")]
    assert (out_dir / "report.html").is_file() and (out_dir / "run.json").is_file()


def _bench(name, fault, code, out, err, out_dir, message, requests, per_decision):
    trials = [json.loads(line) for line in (out_dir / "trials.jsonl").read_text().splitlines()]
    results = json.loads((out_dir / "results.json").read_text())
    columns = {c["id"]: c for c in results["columns"]}
    (model_column,) = [c for c in columns if c.endswith(f"+openai:{MODEL}")]
    (rule_column,) = [c for c in columns if c.endswith("+rule")]
    by_column = {c: sorted(t["trial"] for t in trials if t["column"] == c) for c in columns}
    assert by_column[rule_column] == [0, 1]  # the baseline's trials are kept whatever the server does
    points = 3 if name == "NaN in a point list" else 0  # the openai pointer serves both columns
    if fault.error is BackendUnavailableError:
        assert code == 1, out
        assert requests == per_decision  # the column stops at its first failed trial
        assert by_column[model_column] == []
        assert re.fullmatch(message, columns[model_column]["unavailable"]), columns[model_column]
        flat = " ".join(out.split())
        assert f"{model_column} unavailable, its remaining trials skipped: " in flat
        assert "rerun the same command to run the missing trials" in flat
        assert results["complete"] is False and results["trials_finished"] == 2
        return
    assert code == 0, out
    assert requests == 2 * per_decision + 2 * points  # two trials; the rule column's points too
    assert by_column[model_column] == [0, 1] and results["complete"] is True
    for t in (t for t in trials if t["column"] == model_column):
        rows = json.loads((out_dir / t["trace"] / "responses.json").read_text())
        assert t["calls"] == len(rows) and t["tokens"]["prompt_tokens"] == PROMPT_TOKENS * len(rows)
        if fault.error is DecisionError:
            assert t["decision"] is None and t["correct"] is False
            assert re.fullmatch(message, t["error"]), t["error"]
            assert _calls(rows) == list(fault.calls)
        else:
            assert (t["decision"]["skill"], t["error"], t["correct"]) == ("done", None, False)
            assert _calls(rows) == [("stop", len(ANSWERS[name].content.split()), None)]


# --- robot faults ----------------------------------------------------------------------------------

ROBOT_FAULTS = {
    "killed": (
        lambda server: server.signal(signal.SIGKILL),
        r": the server closed the connection (during|before) 'step' \(was it killed, or did it crash\?\)",
    ),
    "silent": (
        lambda server: server.signal(signal.SIGSTOP),
        r": no answer to 'step' within 2 s: the server stopped answering \(hung, overloaded, or the network is "
        r"down\); raise --robot-timeout if it is only slow",
    ),
    "e-stop": (
        lambda server: _cli_ok(["robot", "stop", server.address]),
        r" refused 'step': emergency stop engaged at \S+ by skillpoint robot stop on .+: motion is refused until "
        r"'skillpoint robot resume {address}'",
    ),
    "restarted": (
        lambda server: (
            server.restart(),
            time.sleep(0.5),
        ),  # the client's socket reconnects: it hears the new one
        r": the server restarted under this session: it knew server \w+, this is server \w+ \(started \S+\); the "
        r"robot is not in the state that session was using, reconnect to start a new episode",
    ),
}
ROBOT_ARGS = ["--task", "gear-1", "--scene-size", "128", "--robot-timeout", "2"]


def _cli_ok(argv):
    with pytest.raises(SystemExit) as stop:
        main(argv)
    assert stop.value.code == 0


@pytest.fixture
def mid_skill(monkeypatch):
    """``mid_skill(fault)``: ``fault()`` runs before the fifth step of the first skill goes to the robot."""
    from skillpoint.remote.client import RemoteRobot
    from skillpoint.remote.privileged import PrivilegedScriptedSkill

    state = {"fault": None, "in_skill": False, "steps": 0}
    real_run, real_step = PrivilegedScriptedSkill.run, RemoteRobot.step

    def run(self, robot, on_step=None):
        state["in_skill"] = True
        try:
            return real_run(self, robot, on_step)
        finally:
            state["in_skill"] = False

    def step(self, action):
        if state["in_skill"] and state["fault"] is not None:
            state["steps"] += 1
            if state["steps"] == 5:
                fault, state["fault"] = state["fault"], None
                fault()
        return real_step(self, action)

    monkeypatch.setattr(PrivilegedScriptedSkill, "run", run)
    monkeypatch.setattr(RemoteRobot, "step", step)
    return lambda fault: state.update(fault=fault)


@pytest.mark.slow
@pytest.mark.parametrize("fault", list(ROBOT_FAULTS))
def test_a_robot_fault_ends_skillpoint_run_cleanly(fault, mid_skill, tmp_path, capsys):
    act, message = ROBOT_FAULTS[fault]
    out = tmp_path / "run"
    with sim_server(task="gear-1", seed=3, scene_size=128) as server:
        mid_skill(lambda: act(server))
        address = server.address
        code, stdout, err = _cli(
            ["run", "--robot", address, *ROBOT_ARGS, "--video-size", "64", "--out", str(out)], capsys
        )
    pattern = rf"RobotError: robot {re.escape(address)}" + message.format(address=re.escape(address))
    assert code == 1, stdout + err
    episode = json.loads((out / "episode.json").read_text())
    last = episode["steps"][-1]
    assert episode["ended_by"] == "error" and episode["success"] is False
    assert (last["skill"], last["outcome"]) == ("pick", "failed")
    assert re.fullmatch(pattern, last["error"]), last["error"]
    assert f"[1] pick(medium gear) failed: {last['error']}" in stdout.splitlines()
    assert stdout.splitlines()[-1].startswith("not assembled (ended by error); report: ")
    assert (out / "report.html").is_file() and (out / "run.json").is_file()
    assert (out / "episode.mp4").stat().st_size > 0 and episode["video_frames"] > 20  # the video is kept
    assert episode["robot"]["address"] == address
    if fault == "e-stop":  # reading the robot is allowed: the cell is still judged, by both judges
        assert set(episode["judged"]) == {"observed", "sim"} and episode["scored_by"] == "sim"
    else:
        assert episode["judged"] == {}


def _records(out):
    return [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]


@pytest.mark.slow
@pytest.mark.parametrize("fault", ["killed", "silent", "e-stop"])
def test_bench_execute_records_a_robot_fault_as_a_failed_episode_and_goes_on(
    fault, mid_skill, tmp_path, capsys
):
    act, message = ROBOT_FAULTS[fault]
    out = tmp_path / "bench"
    with sim_server(task="gear-1", seed=0, scene_size=128) as server:
        mid_skill(lambda: act(server))
        address = server.address
        code, stdout, err = _cli(
            ["bench", "execute", "--robot", address, *ROBOT_ARGS, "--episodes", "2", "--out", str(out)],
            capsys,
        )
    assert code == 0, stdout + err
    first, second = _records(out)
    assert (first["seed"], second["seed"]) == (100_000, 100_001)
    assert not first["success"] and not second["success"]
    robot = re.escape(f"robot {address}")
    assert re.fullmatch(
        rf"RobotError: {robot}" + message.format(address=re.escape(address)), first["error"]
    ), first["error"]
    if fault == "e-stop":  # the next episode's reset moves the robot: refused too
        assert re.fullmatch(
            rf"RobotError: {robot} \(privileged channel tcp://\S+\) refused 'reset': emergency stop engaged at \S+ "
            rf"by skillpoint robot stop on .+: a reset moves the robot until 'skillpoint robot resume {re.escape(address)}'",
            second["error"],
        ), second["error"]
    else:  # nothing answers any more: the next episode's handshake times out
        assert re.fullmatch(
            rf"RobotError: {robot}: (no answer to 'hello' within 2 s: the server stopped answering .*|the server closed "
            r"the connection \(was it killed, or did it crash\?\) and nothing answered 'hello' within 2 s)",
            second["error"],
        ), second["error"]
    summary = json.loads((out / "results.json").read_text())["rows"][0]
    assert (summary["n"], summary["k"], summary["errors"]) == (2, 0, 2) and summary["robot"] == address


@pytest.mark.slow
def test_bench_execute_goes_on_with_a_server_restarted_between_episodes(tmp_path, capsys, monkeypatch):
    from skillpoint.bench import execute

    out = tmp_path / "bench"
    with sim_server(task="gear-1", seed=0, scene_size=128) as server:
        real, seen = execute._EpisodeRunner.run, []

        def run(self, label, seed):
            record = real(self, label, seed)
            seen.append(record)
            if len(seen) == 1:
                server.restart()  # a new server instance on the same addresses
            return record

        monkeypatch.setattr(execute._EpisodeRunner, "run", run)
        code, stdout, err = _cli(
            [
                "bench",
                "execute",
                "--robot",
                server.address,
                *ROBOT_ARGS,
                "--episodes",
                "2",
                "--out",
                str(out),
            ],
            capsys,
        )
        restarted = server.restarts[0].status()
    assert code == 0, stdout + err
    first, second = _records(out)
    assert first["success"] and second["success"], (first, second)
    assert first["robot_server"] != second["robot_server"] == restarted["server"]
    assert restarted["served"]["seed"] == 100_001  # reset to the episode's seed on the new server


def _default_sigint():
    """In the client before Python starts: SIGINT back to its default. A suite started as a background
    job (``make test > log &``) inherits SIGINT ignored, and Python then installs no Ctrl-C handler."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.fixture(scope="module")
def stopped_clients_server():
    """One served gear-1 for the stopped-client tests: each run resets it and starts a session of its own."""
    with sim_server(task="gear-1", seed=3, scene_size=128) as server:
        yield server


@pytest.mark.parametrize(
    ("sig", "code", "why"),
    [
        (signal.SIGINT, 130, "interrupted (Ctrl-C) in the client"),
        pytest.param(signal.SIGTERM, 143, "terminated (SIGTERM) in the client", marks=pytest.mark.slow),
    ],
    ids=["ctrl_c", "sigterm"],
)
def test_a_stopped_client_holds_the_robot_keeps_its_trace_and_exits(
    tmp_path, stopped_clients_server, sig, code, why
):
    """Ctrl-C or SIGTERM (kill, systemd stop, docker stop) in the first skill: a hold, the trace kept."""
    out = tmp_path / "run"
    server = stopped_clients_server
    start = server.status()["steps"]
    args = [sys.executable, "-m", "skillpoint", "run", "--robot", server.address, *ROBOT_ARGS]
    args += ["--robot-timeout", "30", "--video-size", "64", "--out", str(out)]
    client = subprocess.Popen(
        args,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ),
        preexec_fn=_default_sigint,
    )
    try:
        deadline = time.monotonic() + 300
        while server.status()["steps"] < start + 40:  # the init and Move are done: in the first skill
            assert client.poll() is None and time.monotonic() < deadline, client.communicate()
            time.sleep(0.05)
        client.send_signal(sig)
        stdout, stderr = client.communicate(timeout=120)
    finally:
        if client.poll() is None:
            client.kill()
    status = server.status()
    server_log = server.log_text().split(f"session {status['session']} started", 1)[1]  # this run's
    seen = f"client:\n{stdout}{stderr}\nserver holds: {status['hold_reasons']}\nserver log:\n{server_log}"
    assert client.returncode == code, seen
    assert "Traceback" not in stderr, seen
    assert stderr.splitlines()[-1] == ("terminated (SIGTERM)" if code == 143 else "interrupted"), seen
    assert list(status["hold_reasons"][-2:]) == [f"hold requested: {why}", "the client released the robot"], (
        seen
    )
    assert status["held"] is True and status["session_hold"]["reason"] == f"hold requested: {why}", seen
    after_hold = server_log.split(f"holding: hold requested: {why}", 1)[1]
    assert "moving again after a hold" not in after_hold, seen  # no motion served after the hold
    episode = json.loads((out / "episode.json").read_text())
    assert episode["ended_by"] == "error"
    assert episode["steps"][-1]["error"] == (
        f"RobotError: robot {server.address}: {why}; the server acknowledged a hold"
    )
    assert (out / "report.html").is_file() and (out / "episode.mp4").stat().st_size > 0


def test_a_robot_nobody_serves_is_one_error_line_and_exit_2(tmp_path, capsys):
    """Before anything runs (the handshake): a user error like an unreachable model server in `decide`."""
    from remote.serving import free_ports

    address = f"tcp://127.0.0.1:{free_ports(1)[0]}"
    out = tmp_path / "run"
    code, _, err = _cli(["run", "--robot", address, "--robot-timeout", "0.3", "--out", str(out)], capsys)
    assert code == 2
    assert err.strip() == (
        f"error: robot {address}: no answer to 'hello' within 0.3 s: the server stopped answering (hung, "
        "overloaded, or the network is down); raise --robot-timeout if it is only slow"
    )
    assert not out.exists()  # nothing had started: nothing is written
