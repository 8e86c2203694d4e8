import json
import shutil

import pytest
import torch
from typer.testing import CliRunner

from skillpoint.agent import AgentConfig
from skillpoint.cli import app, main
from skillpoint.data.collect import CollectConfig, collect
from skillpoint.runs import RunConfig, run_episode

runner = CliRunner()


def test_run_with_scripted_skills_writes_trace_video_and_report(tmp_path, policy_renders):
    out = tmp_path / "run"
    args = ["run", "--task", "gear-1", "--seed", "2", "--skills", "scripted", "--out", str(out)]
    result = runner.invoke(app, [*args, "--scene-size", "128", "--video-size", "64"])
    assert result.exit_code == 0, result.output
    assert "[1] pick(medium gear) success" in result.output
    assert "assembled (ended by done)" in result.output
    episode = json.loads((out / "episode.json").read_text())
    assert episode["success"] and episode["iterations"] == 3
    meta = json.loads((out / "run.json").read_text())
    assert meta["pointer"] == "oracle" and meta["reasoner"] == "rule" and meta["skills"] == "scripted"
    assert meta["seed"] == 2 and meta["split"] == "train"  # a training scene, and the run says so
    assert "seed 2 (train split)" in (out / "report.html").read_text()
    assert (out / "report.html").stat().st_size > 10_000 and (out / "episode.mp4").is_file()
    assert policy_renders == {"wrist": 0, "front": 0, "side": 0}  # no scripted skill reads them


def _main(argv, capsys):
    """Run `skillpoint.cli.main` (where user errors become one line and exit 2); (code, stderr lines)."""
    with pytest.raises(SystemExit) as stop:
        main(argv)
    return stop.value.code, capsys.readouterr().err.strip().splitlines()


def test_run_with_missing_checkpoints_says_how_to_make_them(tmp_path, capsys):
    code, err = _main(["run", "--skills", f"learned:{tmp_path}", "--out", str(tmp_path / "r")], capsys)
    assert code == 2 and len(err) == 1
    assert err[0].startswith(f"error: no checkpoint for 'pick' at {tmp_path / 'pick'}; train one with: ")
    assert "skillpoint collect --skill pick --out data/pick.zarr && skillpoint train --data" in err[0]


def test_run_rejects_an_unknown_skills_spec(tmp_path, capsys):
    code, err = _main(["run", "--skills", "magic", "--out", str(tmp_path / "r")], capsys)
    assert code == 2
    assert err == [
        "error: skills must be 'scripted' or 'learned:DIR' (checkpoints in DIR/<skill>), got 'magic'"
    ]


def test_a_learned_run_repeats_exactly_for_its_seed(tmp_path, train_tiny, policy_renders):
    data = collect(
        tmp_path / "pick.zarr", CollectConfig(skill="pick", task="gear-1", episodes=1, image_size=32)
    )
    ckpt = train_tiny(data.path, tmp_path / "ckpt" / "pick")
    collected = dict(policy_renders)  # the demonstrations' frames
    shutil.copytree(ckpt, tmp_path / "ckpt" / "insert")  # any checkpoint will do: only noise is compared
    config = RunConfig(
        task="gear-1",
        seed=3,
        skills=f"learned:{tmp_path / 'ckpt'}",
        agent=AgentConfig(max_iterations=1),
        scene_size=96,
        video_size=0,
    )
    trajectories = []
    for name, rng_state in (("a", 1), ("b", 2)):
        torch.manual_seed(rng_state)  # whatever drew from torch's RNG before must not matter
        run_episode(config, tmp_path / name)
        trajectories.append((tmp_path / name / "steps" / "000" / "trajectory.json").read_text())
    assert len(json.loads(trajectories[0])) > 10  # the skill ran: the policy drove the arm
    assert trajectories[0] == trajectories[1]
    steps = len(json.loads(trajectories[0]))
    # the policy's cameras are rendered, but only for the frames its predictions read: none for Move
    rendered = {c: (policy_renders[c] - collected[c]) / 2 for c in policy_renders}  # per run
    assert all(0 < n < steps / 2 for n in rendered.values()), (rendered, steps)


def _old_run(out):
    """What an earlier gear-2 run left in ``out`` (five iterations), and a file of the user's."""
    for i in range(5):
        (out / "steps" / f"{i:03d}").mkdir(parents=True)
    (out / "run.json").write_text(json.dumps({"task": "gear-2", "seed": 0}))
    (out / "notes.txt").write_text("mine")


def test_run_refuses_an_out_that_holds_another_run_unless_overwrite(tmp_path, capsys):
    out = tmp_path / "run"
    _old_run(out)
    args = [
        "run",
        "--task",
        "gear-1",
        "--seed",
        "2",
        "--out",
        str(out),
        "--scene-size",
        "96",
        "--video-size",
        "0",
    ]
    code, err = _main(args, capsys)
    assert code == 2 and len(err) == 1
    assert err[0].startswith(f"error: {out} already holds a run (task gear-2, seed 0); use another --out")
    assert "--overwrite" in err[0]
    assert sorted(p.name for p in (out / "steps").iterdir()) == [f"{i:03d}" for i in range(5)]  # untouched

    code, _ = _main([*args, "--overwrite"], capsys)
    assert code == 0
    episode = json.loads((out / "episode.json").read_text())
    assert (
        sorted(p.name for p in (out / "steps").iterdir())
        == ["000", "001", "002"]
        == [f"{s['iteration']:03d}" for s in episode["steps"]]
    )
    assert (out / "report.html").read_text().count("<h2>Iteration") == 3
    assert (out / "notes.txt").read_text() == "mine"  # not the run's: left alone


def test_run_writes_into_an_out_that_holds_no_run(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    args = [
        "run",
        "--task",
        "gear-1",
        "--seed",
        "2",
        "--out",
        str(out),
        "--scene-size",
        "96",
        "--video-size",
        "0",
    ]
    code, _ = _main(args, capsys)
    assert code == 0 and (out / "report.html").is_file() and (out / "notes.txt").read_text() == "mine"


def test_run_help_says_what_overwrite_clears():
    result = runner.invoke(app, ["run", "--help"], env={"COLUMNS": "200"})
    assert "--overwrite" in result.output and "steps/" in result.output


@pytest.mark.parametrize("count", ["9", "-1"])
def test_run_refuses_a_disturb_count_outside_0_to_5_in_one_line(tmp_path, capsys, count):
    code, err = _main(["run", "--task", "gear-1", "--disturb", count, "--out", str(tmp_path / "r")], capsys)
    assert code == 2 and len(err) == 1, err
    assert "--disturb" in err[0] and "[0, 5]" in err[0], err
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("count", [9, -1])
def test_the_run_config_refuses_a_disturb_count_outside_0_to_5(count):
    from skillpoint.errors import ConfigError

    with pytest.raises(ConfigError, match=r"disturb must be in \[0, 5\]"):
        RunConfig(disturb=count)
