"""The cell as data: cell files (TOML), photos for the goal and object images, and the loop reading both."""

import json

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from skillpoint.cell import Cell, load_cell, save_cell
from skillpoint.cli import app, main
from skillpoint.errors import ConfigError
from skillpoint.photos import load_photos
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv

runner = CliRunner()


@pytest.fixture(scope="module")
def stacked_cell():
    env = GearAssemblyEnv(
        EnvConfig(task="gear-3-stacked", scene_size=(128, 128), render_policy_cameras=False)
    )
    env.reset(seed=1)
    yield env.cell()
    env.close()


def test_the_sim_writes_its_cell_file_and_it_reads_back_the_same(tmp_path, stacked_cell):
    result = runner.invoke(
        app,
        [
            "sim",
            "cell-file",
            "--task",
            "gear-3-stacked",
            "--seed",
            "1",
            "--scene-size",
            "128",
            "--out",
            str(tmp_path / "cell.toml"),
        ],
    )
    assert result.exit_code == 0, result.output
    cell = load_cell(tmp_path / "cell.toml")
    assert json.dumps(cell.to_dict()) == json.dumps(stacked_cell.to_dict())
    assert cell.stack_levels == dict(stacked_cell.stack_levels) and len(cell.spots) == 2
    assert cell.camera.width == 128 and cell.parts["medium gear"].rim_height_m == 0.008
    text = (tmp_path / "cell.toml").read_text()
    assert '[shafts."left shaft"]' in text and "xy_m = [-0.08, 0.1]" in text


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda t: t.replace("[parts.", "[pieces."), r"unknown field\(s\) \['pieces'\]"),
        (lambda t: t.replace("radius_m = 0.016\n", ""), "lacks the field 'radius_m'"),
        (lambda t: t.replace("workspace_low = [-0.27", "workspace_low = [0.5"), "workspace_low .* below"),
        (lambda t: t.replace("height_m = 0.024", "height_m = -0.024", 1), "part 'small gear'"),
        (lambda t: t.replace("xy_m = [-0.08, 0.1]", 'xy_m = "left"'), "malformed field"),
        (lambda t: t + "\n[broken\n", "not a readable TOML"),
    ],
)
def test_a_bad_cell_file_is_refused_naming_the_file_and_the_field(tmp_path, stacked_cell, edit, message):
    path = save_cell(stacked_cell, tmp_path / "cell.toml")
    path.write_text(edit(path.read_text()))
    with pytest.raises(ConfigError, match=message) as err:
        load_cell(path)
    assert str(path) in str(err.value)


def test_the_radius_and_level_tolerances_derive_from_the_part_table(stacked_cell):
    # 16/23/30 mm gears, a 9 mm ring, 4.5 mm shafts: the ring-shaft gap (4.5 mm) halves
    assert stacked_cell.radius_tolerance_m == pytest.approx(0.00225)
    # the 10 mm ring is the smallest height step: half of it, 5 mm
    assert stacked_cell.level_tolerance_m == pytest.approx(0.005)
    below = stacked_cell.stack_levels
    upper = next(iter(below.values()))
    assert stacked_cell.goal_level_z(upper) == pytest.approx(stacked_cell.base_z_m + 0.010)


def test_run_reads_the_cell_file_geometry_not_the_simulator_constants(tmp_path, capsys):
    """A cell file whose workspace stops short of the gear: the loop refuses the pick target, which
    it could only do by reading the workspace from the file (the simulator's box holds the gear)."""
    env = GearAssemblyEnv(EnvConfig(task="gear-1", scene_size=(128, 128), render_policy_cameras=False))
    env.reset(seed=2)
    cell = env.cell()
    env.close()
    data = cell.to_dict()
    data["workspace_low"] = [0.15, -0.22, 0.004]  # only the right edge of the table
    path = save_cell(Cell.from_dict(data), tmp_path / "narrow.toml")
    out = tmp_path / "run"
    result = runner.invoke(
        app,
        [
            "run",
            "--task",
            "gear-1",
            "--seed",
            "2",
            "--scene-size",
            "128",
            "--video-size",
            "0",
            "--max-iterations",
            "2",
            "--cell",
            str(path),
            "--out",
            str(out),
        ],
    )
    assert result.exit_code == 0, result.output
    steps = json.loads((out / "episode.json").read_text())["steps"]
    assert steps[0]["outcome"] == "refused" and "outside the workspace x [0.15, 0.27]" in steps[0]["error"]
    assert json.loads((out / "run.json").read_text())["cell_file"] == str(path)


def test_goal_and_object_photos_replace_the_robots_images_and_a_wrong_size_is_refused(tmp_path, capsys):
    goal = np.zeros((128, 128, 3), np.uint8)
    goal[:, :64] = (200, 10, 10)
    Image.fromarray(goal).save(tmp_path / "goal.png")
    Image.fromarray(goal[:100]).save(tmp_path / "small.png")
    out = tmp_path / "run"
    base = [
        "run",
        "--task",
        "gear-1",
        "--seed",
        "2",
        "--scene-size",
        "128",
        "--video-size",
        "0",
        "--max-iterations",
        "1",
    ]
    result = runner.invoke(app, [*base, "--goal-image", str(tmp_path / "goal.png"), "--out", str(out)])
    assert result.exit_code == 0, result.output
    seen = np.asarray(Image.open(out / "steps" / "000" / "raw_goal.png"))
    np.testing.assert_array_equal(seen, goal)  # the photo, not the simulator's goal render
    with pytest.raises(SystemExit) as stop:
        main([*base, "--goal-image", str(tmp_path / "small.png"), "--out", str(tmp_path / "r2")])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert "is 128x100, the scene camera's images are 128x128" in err and not (tmp_path / "r2").exists()
    with pytest.raises(ConfigError, match="does not exist"):
        load_photos(goal_image=tmp_path / "nope.png")
    depth = (np.ones((128, 128)) * 600).astype(np.uint16)  # 0.6 m, as a 16-bit PNG in millimetres
    Image.fromarray(depth).save(tmp_path / "depth.png")
    assert load_photos(goal_depth=tmp_path / "depth.png").goal_depth[0, 0] == pytest.approx(0.6)
