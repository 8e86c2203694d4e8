"""The camera model from the command line: --camera and --calib-error, cell files that state noise,
``cell check``, and a served simulator's noisy camera over the wire."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from remote.serving import thread_server
from skillpoint.cell import Cell, load_cell, save_cell, tomllib
from skillpoint.cli import app
from skillpoint.perception.fusion import capture
from skillpoint.remote.client import RemoteRobot
from skillpoint.sensor import D435, CameraSetup
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv

runner = CliRunner()


def test_the_sim_cell_file_states_its_camera_noise_and_reads_back(tmp_path):
    out = tmp_path / "cell.toml"
    result = runner.invoke(
        app, ["sim", "cell-file", "--out", str(out), "--camera", "d435", "--scene-size", "64"]
    )
    assert result.exit_code == 0, result.output
    table = tomllib.loads(out.read_text())["camera"]
    assert table["noise"]["name"] == "d435" and "position" in table  # the model and its noise, one table
    cell = load_cell(out)
    assert cell.camera_noise == D435 and cell.camera is not None and cell.camera.width == 64


def test_an_unknown_camera_profile_is_refused_with_the_known_ones():
    result = runner.invoke(app, ["sim", "cell-file", "--out", "x.toml", "--camera", "kinect"])
    assert result.exit_code != 0
    assert "unknown camera profile 'kinect'" in result.output and "d435" in result.output


def test_a_served_robots_camera_is_not_set_by_the_client(tmp_path):
    result = runner.invoke(
        app, ["run", "--out", str(tmp_path / "r"), "--robot", "tcp://127.0.0.1:9", "--camera", "d435"]
    )
    assert result.exit_code != 0
    assert "robot serve --sim --camera" in str(result.exception) + result.output


def test_cell_check_accepts_a_calibration_error_it_can_take_out(tmp_path):
    report = tmp_path / "check.json"
    args = ["cell", "check", "--camera", "d435", "--calib-error", "2,0.3", "--seed", "4"]
    result = runner.invoke(app, [*args, "--captures", "1", "--frames", "3", "--json", str(report)])
    assert result.exit_code == 0, result.output
    assert "ok: every fixture within 3 mm" in result.output
    data = json.loads(report.read_text())
    assert data["ok"] and data["captures"][0]["applied"]
    assert max(data["fixture_offset_before_mm"].values()) > max(data["fixture_offset_after_mm"].values())


def test_cell_check_refuses_a_cell_file_whose_shaft_is_not_where_it_says(tmp_path):
    env = GearAssemblyEnv(EnvConfig(task="gear-3", render_policy_cameras=False))
    env.reset(seed=4)
    data = env.cell().to_dict()
    env.close()
    data["shafts"]["right shaft"]["xy_m"][0] += 0.008  # the file says 8 mm to the right of the shaft
    path = save_cell(Cell.from_dict(data), tmp_path / "moved.toml")
    result = runner.invoke(app, ["cell", "check", "--cell", str(path), "--seed", "4", "--captures", "1"])
    assert result.exit_code == 1
    assert "refused: the right shaft is" in result.output and "mm more than the 3 mm" in result.output


def test_a_run_under_a_d435_with_a_calibration_error_records_the_camera_and_its_correction(tmp_path):
    out = tmp_path / "run"
    args = ["run", "--out", str(out), "--task", "gear-1", "--seed", "2", "--camera", "d435"]
    result = runner.invoke(app, [*args, "--calib-error", "2,0.3", "--video-size", "0"])
    assert result.exit_code == 0, result.output
    assert "assembled (ended by done)" in result.output
    meta = json.loads((out / "run.json").read_text())
    assert meta["camera"]["label"] == "d435 + calib 2 mm/0.3°"
    first = json.loads((out / "steps" / "000" / "decision.json").read_text())
    registration = first["camera_registration"]
    assert registration["applied"] and registration["max_offset_mm"] > registration["max_residual_mm"]
    assert "camera corrected" in (out / "report.html").read_text()


def test_a_served_d435_gives_new_frames_and_its_reported_model_over_the_wire():
    setup = CameraSetup.parse("d435", "2,0.3")
    env = GearAssemblyEnv(
        EnvConfig(task="gear-1", scene_size=(96, 96), render_policy_cameras=False, camera=setup)
    )
    env.reset(seed=5)
    try:
        with thread_server(env) as server:
            robot = RemoteRobot(server.config.address)
            robot.connect()
            try:
                one, fused = robot.scene_images(), capture(robot, 3)
                a, b = (robot.camera_view("scene", (96, 96)).depth for _ in range(2))
                stated = robot.cell().camera_noise  # the served cell states its camera's noise
            finally:
                robot.close()
        assert stated == D435 and one.goal_depth_frames == 5
        assert fused.depth_frames == 3 and not np.array_equal(fused.depth, one.depth)
        # every frame is the camera's: its own noise and holes, unlike the exact render
        exact = env.render_camera("scene", (96, 96), depth=True)
        assert not np.array_equal(a, b) and (a == 0).any() and (b == 0).any() and not (exact == 0).any()
        true = env.camera_model("scene")  # the reported model is the miscalibrated one: 2 mm off
        assert np.linalg.norm(one.camera.position - true.position) == pytest.approx(0.002)
    finally:
        env.close()
