import json

import pytest
from typer.testing import CliRunner

from skillpoint.cli import app, main
from skillpoint.sim.tasks import TASKS

runner = CliRunner()


def test_tasks_lists_every_variant():
    result = runner.invoke(app, ["tasks"], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    for name in TASKS:
        assert name in result.output


def test_tasks_into_a_pipe_prints_every_name_whole_on_its_own_line():
    result = runner.invoke(app, ["tasks"], env={"COLUMNS": "40"})  # not a terminal, and narrow
    assert result.exit_code == 0, result.output
    rows = [line.split("\t") for line in result.output.splitlines()]
    assert [row[0] for row in rows] == list(TASKS)
    assert all(len(row) == 5 for row in rows)


def test_scenes_render_writes_images_and_points(tmp_path):
    out = tmp_path / "scene"
    args = ["scenes", "render", "--task", "gear-3", "--seed", "0", "--out", str(out)]
    result = runner.invoke(app, [*args, "--scene-size", "128", "--policy-size", "32"])
    assert result.exit_code == 0, result.output
    for name in ("object", "current", "goal", "wrist", "front", "side"):
        assert (out / f"{name}.png").stat().st_size > 500
    meta = json.loads((out / "scene_state.json").read_text())
    assert set(meta["points"]) == {"object", "current", "goal"}
    assert "left shaft" in meta["points"]["current"]


def test_scenes_render_rejects_unknown_task(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["scenes", "render", "--task", "nope", "--out", str(tmp_path)])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(
        "error: Invalid value for '--task': unknown task 'nope'; valid:"
    )
    assert "gear-3-shuffled" in err[0] and not any(tmp_path.iterdir())
