import json

import pytest
from typer.testing import CliRunner

from skillpoint.cli import app
from skillpoint.demo import DemoConfig, demo_skills

runner = CliRunner()


RUNS = (
    ("run", "gear-3", "perfect"),
    ("run-mask-miss0.1", "gear-3", "mask+miss=0.1"),
    ("run-gear-3-misplaced", "gear-3-misplaced", "perfect"),
    ("run-gear-3-misplaced-mask-miss0.1", "gear-3-misplaced", "mask+miss=0.1"),
)


@pytest.mark.slow
def test_demo_fast_runs_every_stage_and_reuses_its_artefacts(tmp_path):
    out = tmp_path / "demo"
    result = runner.invoke(app, ["demo", "--fast", "--out", str(out)])
    assert result.exit_code == 0, result.output
    for skill in ("pick", "insert", "place"):
        assert f"collect {skill}: 2 demonstrations" in result.output
        assert (out / "ckpt" / skill / "model.safetensors").is_file()
    # The loop runs each task twice on the same seed: perfect points, then under the pointing-error
    # model; place's task (a gear on another's shaft) after the main one.
    label = "oracle pointer ({}, segment locate) + rule reasoner, observed judge (baselines)"
    assert label.format("perfect points") in result.output
    assert label.format("mask + miss 10%") in result.output
    assert (
        "(a smoke run: its policies were trained for a few steps, not expected to assemble)" in result.output
    )
    assert [line.split(" seed")[0] for line in result.output.splitlines() if line.startswith("run: ")] == [
        f"run: {task}" for _, task, _ in RUNS
    ]
    for run, task, noise in RUNS:
        assert f"report: {out / run / 'report.html'}" in result.output
        episode = json.loads((out / run / "episode.json").read_text())
        assert 1 <= episode["iterations"] <= 4
        meta = json.loads((out / run / "run.json").read_text())
        assert meta["skills"] == f"learned:{out / 'ckpt'}"
        assert (meta["task"], meta["point_noise"]) == (task, noise)
        decisions = [json.loads(f.read_text()) for f in sorted((out / run / "steps").glob("*/decision.json"))]
        moved = [p for d in decisions for p in d.get("pointing_error", [])]
        # perfect points perturb nothing; the mask mode redraws every point (and records each one)
        assert (len(moved) > 0) == (noise != "perfect"), moved[:3]

    # A second run collects and trains nothing new. Training is bit-repeatable, so equal weights (or
    # losses) cannot tell a reuse from a retrain; what can: a retrain rewrites the periodic training
    # checkpoints and logs its steps again (with new it/s), a reuse only reads them. (Reuse does
    # re-save the top-level model.safetensors from the latest checkpoint, so that copy is not checked.)
    metrics = {s: (out / "ckpt" / s / "metrics.jsonl").read_text() for s in ("pick", "insert", "place")}
    assert all(m.count("\n") == 2 for m in metrics.values())  # 20 steps, logged every 10
    kept = [out / "data", *(out / "ckpt" / s / "checkpoints" for s in metrics)]
    before = _stat_tree(*kept)
    assert any("training_state" in f for f in before)
    said = []
    demo_skills(DemoConfig.fast(out), said.append)  # the demo's first half again (its loop ran above)
    skills = ("pick", "insert", "place")
    assert said[0].startswith("skills: recipe smoke: 2 demonstrations x 20 steps per primitive")
    collected = [line.split(" (")[0] for line in said if line.startswith("collect ")]
    assert collected == [f"collect {s}: 2 demonstrations in {out / 'data' / f'{s}.zarr'}" for s in skills]
    # the trainings run at once and are reported as they finish (with their time): in any order
    trained = [line.split(" (")[0] for line in said if line.startswith("train ")]
    assert sorted(trained) == sorted(f"train {s}: checkpoint {out / 'ckpt' / s}" for s in skills)
    assert said[-1].startswith("recipe smoke: ") and f"learned:{out / 'ckpt'}" in said[-1]
    assert json.loads((out / "recipe.json").read_text())["recipe"]["name"] == "smoke"
    after = _stat_tree(*kept)
    assert after == before, sorted(set(after.items()) ^ set(before.items()))
    assert {s: (out / "ckpt" / s / "metrics.jsonl").read_text() for s in metrics} == metrics


def test_the_default_demo_trains_three_skills_and_runs_two_tasks():
    config = DemoConfig()
    assert config.skills == ("pick", "insert", "place") and config.tasks == ("gear-3", "gear-3-misplaced")
    short = config.without_place()
    assert short.skills == ("pick", "insert") and short.tasks == ("gear-3",)
    assert config.run_dir("perfect") == config.out / "run"
    assert config.run_dir("mask+miss=0.1", "gear-3") == config.out / "run-mask-miss0.1"
    assert config.run_dir("perfect", "gear-3-misplaced") == config.out / "run-gear-3-misplaced"
    assert config.policy.frozen_encoder  # the demo trains on cached features (its time budget)


def _stat_tree(*roots):
    """Every file under the roots -> (inode, mtime in ns, size): what any rewrite changes."""
    return {
        str(f): (f.stat().st_ino, f.stat().st_mtime_ns, f.stat().st_size)
        for root in roots
        for f in sorted(root.rglob("*"))
        if f.is_file()
    }
