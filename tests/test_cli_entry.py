"""The console entry point as a user meets it: a subprocess, its exit status and its stderr.

A user error (a bad option value, a missing checkpoint, an unknown task, an output directory that
holds other settings) ends in exactly one ``error: ...`` line on stderr and exit status 2, never a
traceback. CliRunner tests call the Typer app and skip `skillpoint.cli.main`, where that promise is
kept, so these run ``python -m skillpoint`` (the same `main` as the ``skillpoint`` script).
"""

import json
import os
import subprocess
import sys

import pytest

USAGE_ERROR = 2


def skillpoint(*args, cwd):
    """Run ``python -m skillpoint ARGS``; (exit status, stdout, stderr)."""
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    done = subprocess.run(
        [sys.executable, "-m", "skillpoint", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    return done.returncode, done.stdout, done.stderr


def the_error_line(stderr):
    """The one line stderr holds, which must be an ``error:`` line (no traceback, nothing else)."""
    assert "Traceback" not in stderr, stderr
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), stderr
    return lines[0]


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["run", "--skills", "bogus"], ["'bogus'", "'scripted' or 'learned:DIR'"]),
        (["run", "--skills", "learned:/nonexistent"], ["/nonexistent/pick", "skillpoint train"]),
        (["run", "--task", "nope"], ["--task", "unknown task 'nope'", "gear-3-shuffled", "--help"]),
    ],
    ids=["bad-skills", "missing-checkpoint", "unknown-task"],
)
def test_a_bad_run_request_ends_in_one_error_line_and_exit_2(tmp_path, args, says):
    code, _, stderr = skillpoint(*args, "--out", str(tmp_path / "run"), cwd=tmp_path)
    assert code == USAGE_ERROR
    line = the_error_line(stderr)
    assert all(part in line for part in says), line  # what was wrong, and what to do instead
    assert not (tmp_path / "run").exists()  # refused before anything is written


def test_bench_execute_into_an_out_with_other_settings_ends_in_one_error_line(tmp_path, monkeypatch):
    # The first bench runs in this process with the simulator faked out (the resume tests in
    # tests/bench cover it); what matters is that --out then holds a real config.json and log.
    from skillpoint.bench import execute
    from skillpoint.cli import main

    monkeypatch.setattr(
        execute._EpisodeRunner, "run", lambda self, row, seed: {"success": True, "parts": {}, "wall_s": 0.0}
    )
    out = tmp_path / "bench"
    args = ["bench", "execute", "--task", "gear-1", "--episodes", "1", "--out", str(out)]
    with pytest.raises(SystemExit) as first:
        main([*args, "--max-iterations", "12"])
    assert first.value.code == 0
    log = (out / "episodes.jsonl").read_text()

    code, _, stderr = skillpoint(*args, "--max-iterations", "3", cwd=tmp_path)
    assert code == USAGE_ERROR
    assert the_error_line(stderr) == (
        f"error: {out} holds an execute bench with other settings (max_iterations: 12 there, 3 now); "
        f"use another --out, or rerun with the settings in {out / 'config.json'}"
    )
    assert (out / "episodes.jsonl").read_text() == log  # nothing finished is lost or added
    assert json.loads((out / "config.json").read_text())["max_iterations"] == 12
