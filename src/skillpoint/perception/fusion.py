"""Several depth frames of one parked state, fused into one: their per-pixel median.

A stereo depth camera's noise is mostly new in every frame, so while the arm is parked the loop
takes a few frames (`capture`) and keeps each pixel's median: its noise falls to about
1.25 / sqrt(n) of one frame's, and a flying pixel or a hole of one frame is outvoted. A pixel that is
a hole in most frames stays a hole (0 m): it is never filled with a guess.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from skillpoint.robot import Robot
from skillpoint.types import SceneImages


def fuse_depth(frames: list[np.ndarray]) -> np.ndarray:
    """(H, W) float32: the per-pixel median of the frames' valid depths; 0 where most have none."""
    stack = np.stack([np.asarray(f, np.float32) for f in frames])  # (N, H, W)
    valid = np.isfinite(stack) & (stack > 0)
    if len(frames) == 1:
        return np.where(valid[0], stack[0], 0.0).astype(np.float32)
    # the median of the valid values: holes sort last (inf), the middle of the valid ones is taken
    keyed = np.sort(np.where(valid, stack, np.inf), axis=0)
    count = valid.sum(axis=0)
    lo = np.clip((count - 1) // 2, 0, len(frames) - 1)
    hi = np.clip(count // 2, 0, len(frames) - 1)
    rows, cols = np.indices(count.shape)
    median = (keyed[lo, rows, cols] + keyed[hi, rows, cols]) / 2
    return np.where(2 * count > len(frames), median, 0.0).astype(np.float32)


def capture(robot: Robot, frames: int) -> SceneImages:
    """The robot's Stage-1 images, with the current depth fused from ``frames`` frames of the camera.

    The first frame is `Robot.scene_images`'s; the others are new frames of the same camera
    (`Robot.camera_view` at the current image's size). One frame, or a robot that gives no depth or
    camera: the images as they are.
    """
    images = robot.scene_images()
    if frames <= 1 or images.depth is None or images.camera is None:
        return images
    camera = images.camera
    depths = [images.depth]
    for _ in range(frames - 1):
        view = robot.camera_view(camera.name, (camera.width, camera.height))
        if view.depth is not None and view.depth.shape == images.depth.shape:
            depths.append(view.depth)
    return replace(images, depth=fuse_depth(depths), depth_frames=len(depths))
