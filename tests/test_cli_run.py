import json

from typer.testing import CliRunner

from skillpoint.cli import app

runner = CliRunner()


def test_run_with_scripted_skills_writes_trace_video_and_report(tmp_path):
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
    assert (out / "report.html").stat().st_size > 10_000 and (out / "episode.mp4").is_file()


def test_run_with_missing_checkpoints_says_how_to_make_them(tmp_path):
    result = runner.invoke(app, ["run", "--skills", f"learned:{tmp_path}", "--out", str(tmp_path / "r")])
    assert result.exit_code != 0
    assert "skillpoint train" in str(result.exception) or "skillpoint train" in result.output


def test_run_rejects_an_unknown_skills_spec(tmp_path):
    result = runner.invoke(app, ["run", "--skills", "magic", "--out", str(tmp_path / "r")])
    assert result.exit_code != 0
    assert "learned:DIR" in str(result.exception) or "learned:DIR" in result.output
