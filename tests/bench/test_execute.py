import json

import pytest

from skillpoint.bench.execute import ExecuteConfig, format_table, run_execute
from skillpoint.data.collect import CollectConfig, collect
from skillpoint.errors import ConfigError


def test_scripted_row_on_held_out_seeds_and_resume(tmp_path):
    config = ExecuteConfig(task="gear-1", episodes=1, scene_size=128)
    rows = run_execute(config, tmp_path)
    assert [r.label for r in rows] == ["rule reasoner + scripted skills (upper bound)"]
    assert rows[0].k == rows[0].n == 1
    lines = (tmp_path / "episodes.jsonl").read_text().splitlines()
    assert len(lines) == 1 and json.loads(lines[0])["seed"] == 100_000

    # Asking for more episodes continues; nothing already done is run again.
    rows = run_execute(ExecuteConfig(task="gear-1", episodes=2, scene_size=128), tmp_path)
    seeds = [json.loads(x)["seed"] for x in (tmp_path / "episodes.jsonl").read_text().splitlines()]
    assert seeds == [100_000, 100_001] and rows[0].n == 2
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["rows"][0]["n"] == 2 and results["rows"][0]["parts"]["medium gear"]["n"] == 2
    table = format_table(rows)
    assert table[0] == ["system", "full task", "medium gear"]

    with pytest.raises(ConfigError, match="other settings"):
        run_execute(ExecuteConfig(task="gear-3", episodes=1, scene_size=128), tmp_path)


def test_monolithic_row_runs_a_whole_task_checkpoint(tmp_path, train_tiny):
    config = CollectConfig(skill="task", task="gear-1", episodes=1, image_size=32)
    ckpt = train_tiny(collect(tmp_path / "task.zarr", config).path, tmp_path / "mono")
    config = ExecuteConfig(
        task="gear-1",
        episodes=1,
        monolithic=str(ckpt),
        scripted=False,
        monolithic_max_steps=12,
        scene_size=128,
    )
    rows = run_execute(config, tmp_path / "bench")
    assert [r.label for r in rows] == ["monolithic policy (no VLM)"]
    rec = rows[0].episodes[0]
    assert rec["steps"] == 12 and rec["success"] is False  # two training steps do not assemble anything
    assert set(rec["parts"]) == {"medium gear"}


def test_config_needs_something_to_run():
    with pytest.raises(ConfigError, match="nothing to run"):
        ExecuteConfig(scripted=False)
    with pytest.raises(ConfigError, match="learned:DIR"):
        ExecuteConfig(skills="scripted")


def test_cli_passes_the_scene_size_and_prints_the_table(tmp_path):
    from typer.testing import CliRunner

    from skillpoint.cli import app

    args = ["bench", "execute", "--task", "gear-1", "--episodes", "1", "--scene-size", "96"]
    result = CliRunner().invoke(app, [*args, "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    assert json.loads((tmp_path / "config.json").read_text())["scene_size"] == 96
    assert "scripted skills" in result.output and "1/1" in result.output
