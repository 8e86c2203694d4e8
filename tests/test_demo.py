import json

from typer.testing import CliRunner

from skillpoint.cli import app

runner = CliRunner()


def test_demo_fast_runs_every_stage_and_reuses_its_artefacts(tmp_path):
    out = tmp_path / "demo"
    result = runner.invoke(app, ["demo", "--fast", "--out", str(out)])
    assert result.exit_code == 0, result.output
    for skill in ("pick", "insert"):
        assert f"collect {skill}: 2 demonstrations" in result.output
        assert (out / "ckpt" / skill / "model.safetensors").is_file()
    assert "oracle pointer + rule reasoner (baselines)" in result.output
    assert f"report: {out / 'run' / 'report.html'}" in result.output
    episode = json.loads((out / "run" / "episode.json").read_text())
    assert 1 <= episode["iterations"] <= 4
    meta = json.loads((out / "run" / "run.json").read_text())
    assert meta["skills"] == f"learned:{out / 'ckpt'}"

    # A second run collects and trains nothing new.
    weights = (out / "ckpt" / "pick" / "model.safetensors").read_bytes()
    again = runner.invoke(app, ["demo", "--fast", "--out", str(out)])
    assert again.exit_code == 0, again.output
    assert "1/2 demonstrations" not in again.output
    assert (out / "ckpt" / "pick" / "model.safetensors").read_bytes() == weights
