"""`--rerun`: an episode logged to a Rerun recording, read back with Rerun's own reader."""

import json
import re
import sys

import numpy as np
import pytest
from typer.testing import CliRunner

from skillpoint.cli import app
from skillpoint.errors import ConfigError
from skillpoint.report.rerun_log import ENTITIES, RerunRecorder, read_entities
from skillpoint.runs import RunConfig

runner = CliRunner()


def test_a_run_logs_its_images_decisions_targets_path_and_verdicts_on_one_timeline(tmp_path):
    rrd = tmp_path / "rec" / "gear1.rrd"
    args = ["run", "--task", "gear-1", "--seed", "2", "--skills", "scripted", "--out", str(tmp_path / "run")]
    result = runner.invoke(app, [*args, "--scene-size", "128", "--video-size", "0", "--rerun", str(rrd)])
    assert result.exit_code == 0, result.output
    entities = read_entities(rrd)
    assert set(ENTITIES) <= entities, sorted(entities)
    assert {"judges/observed", "judges/sim", "stage1/current/markers"} <= entities  # decider and witness
    assert not any(e.startswith("policy/") for e in entities)  # the scripted skills render no camera
    assert json.loads((tmp_path / "run" / "run.json").read_text())["rerun"] == str(rrd)
    assert (tmp_path / "run" / "report.html").is_file()  # the trace is written beside it, as always


class Cameras:
    """A robot whose wrist camera shows something and whose front camera was not rendered (zeros)."""

    def tcp_pose(self):
        return np.array([0.1, 0.2, 0.3, 0.0])

    def gripper_opening(self):
        return 0.04

    def policy_observation(self):
        return {"wrist": np.full((8, 8, 3), 90, np.uint8), "front": np.zeros((8, 8, 3), np.uint8)}


def test_policy_cameras_are_logged_every_nth_step_when_rendered_and_a_stopped_run_stays_readable(tmp_path):
    def logged(frames):
        rrd = tmp_path / f"{frames}.rrd"
        recorder = RerunRecorder(rrd, {"task": "gear-1", "seed": 2}, policy_every=2)
        for _ in range(frames):
            recorder.on_frame(Cameras())
        recorder.close()  # as after Ctrl-C: no on_end, what was logged is kept
        return read_entities(rrd)

    assert "policy/wrist" not in logged(1)  # step 1 of every 2nd: not yet
    entities = logged(2)
    assert {"run", "robot/tcp", "robot/finger_opening_m", "policy/wrist"} <= entities
    assert "policy/front" not in entities and "episode" not in entities


def test_a_bench_logs_one_recording_per_episode(tmp_path):
    args = ["bench", "execute", "--task", "gear-1", "--episodes", "2", "--scene-size", "128"]
    result = runner.invoke(app, [*args, "--out", str(tmp_path / "b"), "--rerun", str(tmp_path / "rrd")])
    assert result.exit_code == 0, result.output
    assert re.search(r"^ran 2 episodes in \d+ min \d+ s on 1 worker$", result.output, re.M)  # the time
    again = runner.invoke(app, [*args, "--out", str(tmp_path / "b")])  # resumed: nothing left to run
    assert "ran 0 episodes in 0 min" in again.output
    files = sorted(p.name for p in (tmp_path / "rrd").iterdir())
    assert len(files) == 2 and files[0].endswith("-100000.rrd") and files[1].endswith("-100001.rrd")
    assert files[0].startswith("rule-reasoner-scripted-skills")
    assert set(ENTITIES) <= read_entities(tmp_path / "rrd" / files[0])


def test_without_rerun_sdk_the_option_is_refused_with_how_to_install_it(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "rerun", None)  # import rerun raises ImportError
    with pytest.raises(ConfigError, match=r'pip install -e "\.\[rerun\]"'):
        RunConfig(rerun=tmp_path / "x.rrd")
