"""The perception on a RealSense-like camera: fused frames, noise-aware segmentation, camera registration.

Each scene is the simulator's gear-3 cell rendered through `skillpoint.sim.rgbd` with the ``d435``
profile (and a calibration error where named); the truth the assertions compare with is the
simulator's, read only here.
"""

import dataclasses

import numpy as np
import pytest

from skillpoint.agent import NOISY_DEPTH_FRAMES
from skillpoint.cell import Cell
from skillpoint.perception.calibration import register_camera
from skillpoint.perception.cellview import view_cell
from skillpoint.perception.fusion import capture
from skillpoint.perception.locate import SegmentConfig, find_objects
from skillpoint.sensor import D435, CalibrationError, CameraSetup
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv
from skillpoint.sim.oracle import SimTruth

PARTS = ("small gear", "medium gear", "large gear")


def noisy_env(task="gear-3", calib=None):
    setup = CameraSetup(D435, calib or CalibrationError())
    return GearAssemblyEnv(EnvConfig(task=task, render_policy_cameras=False, camera=setup))


@pytest.fixture(scope="module")
def d435_scene():
    env = noisy_env()
    env.reset(seed=7)
    images = capture(env, NOISY_DEPTH_FRAMES)
    truth = {label: SimTruth(env).true_point(label) for label in PARTS}
    cell = env.cell()
    yield env, images, cell, truth
    env.close()


def test_the_cell_states_the_camera_noise_and_the_segmentation_reads_it(d435_scene):
    _, images, cell, _ = d435_scene
    assert cell.camera_noise == D435
    cfg = SegmentConfig.for_cell(cell)
    assert cfg.noisy and cfg.noise_1m_m == D435.sigma_1m_m
    # the thresholds follow the noise: a raise must clear 4 RMS of the fused depth at the cell
    z = float(np.median(images.depth[images.depth > 0]))
    assert cfg.step_m(cfg.raise_m, z, 1) > cfg.step_m(cfg.raise_m, z, NOISY_DEPTH_FRAMES) >= cfg.raise_m
    assert cfg.step_m(0.0, z, 1) == pytest.approx(4 * D435.sigma_at(z), rel=0.05)


def test_on_d435_depth_every_gear_is_found_read_and_located_to_a_median_of_2_mm(d435_scene):
    _, images, cell, truth = d435_scene
    assert images.depth_frames == NOISY_DEPTH_FRAMES
    view = view_cell(images.depth, images.camera, cell, frames=images.depth_frames)
    xy, z = [], []
    for label in PARTS:
        seen = view.where(label)
        assert seen is not None, f"{label} not read once: {view.describe()}"
        assert seen.level == "flat" and seen.shaft is None
        xy.append(np.hypot(*(np.asarray(seen.xy) - truth[label][:2])))
        z.append(abs(seen.top_z - truth[label][2]))
    assert max(xy) < 0.003 and np.median(xy) < 0.002, xy
    assert max(z) < 0.002, z
    # specks of noise and the plate's edge are not read as parts: nothing unknown on the table
    assert [s.describe() for s in view if s.part is None and s.level != "bare"] == []


def test_the_same_depth_read_as_if_exact_breaks_into_specks(d435_scene):
    """Can fail: without the stated noise, the same d435 depth is read with the exact camera's thresholds."""
    cell = d435_scene[2]
    exact = dataclasses.replace(cell, camera_noise=dataclasses.replace(D435, sigma_1m_m=0.0, unit_m=0.0))
    one_frame = capture_one(d435_scene)
    noisy = find_objects(one_frame.depth, one_frame.camera, SegmentConfig.for_cell(cell))
    naive = find_objects(one_frame.depth, one_frame.camera, SegmentConfig.for_cell(exact))
    assert len(naive.points) > len(noisy.points) + 3


def capture_one(scene):
    env = scene[0]
    return capture(env, 1)


def test_a_calibration_error_is_seen_on_the_fixtures_and_taken_out():
    env = noisy_env(calib=CalibrationError(0.002, 0.3))
    try:
        env.reset(seed=11)
        cell = env.cell()
        truth = SimTruth(env)
        images = capture(env, NOISY_DEPTH_FRAMES)
        fix = register_camera(images.depth, images.camera, cell, images.depth_frames)
        assert fix.applied and set(fix.before) == set(cell.shafts)
        assert fix.max_offset_m > 0.002  # the error moves the fixtures by millimetres
        assert fix.max_residual_m < fix.max_offset_m
        assert abs(fix.tilt_deg - 0.3) < 0.25 or fix.tilt_deg > 0.05  # the table was seen tilted

        def gear_error(camera):
            view = view_cell(images.depth, camera, cell, frames=images.depth_frames)
            return max(np.hypot(*(np.asarray(view.where(p).xy) - truth.true_point(p)[:2])) for p in PARTS)

        before, after = gear_error(images.camera), gear_error(fix.apply(images.camera))
        assert after < before and after < 0.003, (before, after)
    finally:
        env.close()


def test_an_exact_camera_is_left_as_it_is():
    env = GearAssemblyEnv(EnvConfig(task="gear-3", render_policy_cameras=False))
    try:
        env.reset(seed=11)
        images = env.scene_images()
        fix = register_camera(images.depth, images.camera, env.cell())
        assert not fix.applied and fix.max_offset_m < 0.0005
        assert fix.apply(images.camera) is images.camera
    finally:
        env.close()


def test_a_cell_file_whose_shaft_moved_is_not_absorbed():
    env = noisy_env()
    try:
        env.reset(seed=3)
        cell = env.cell()
        shafts = dict(cell.shafts)
        right = shafts["right shaft"]
        shafts["right shaft"] = dataclasses.replace(right, xy_m=(right.xy_m[0] + 0.008, right.xy_m[1]))
        moved = dataclasses.replace(cell, shafts=shafts)
        images = capture(env, NOISY_DEPTH_FRAMES)
        fix = register_camera(images.depth, images.camera, moved, images.depth_frames)
        assert fix.after["right shaft"][0] < -0.004  # the right shaft still disagrees after the correction
    finally:
        env.close()


def test_the_registration_says_why_when_no_table_is_near_the_cell_files_height():
    env = noisy_env()
    try:
        env.reset(seed=3)
        cell = env.cell()
        low = Cell.from_dict({**cell.to_dict(), "table_z_m": -0.05, "base_z_m": -0.038})
        images = capture(env, 1)
        fix = register_camera(images.depth, images.camera, low)
        assert not fix.applied and "no table plane" in fix.note
        assert fix.describe().startswith("camera not registered")
    finally:
        env.close()
