"""Several depth frames of one parked state, fused into one: their per-pixel median.

A stereo depth camera's noise is mostly new in every frame, so while the arm is parked the loop
takes a few frames (`capture`) and keeps each pixel's median: its noise falls to about
1.25 / sqrt(n) of one frame's, and a flying pixel or a hole of one frame is outvoted. A pixel that is
a hole in most frames stays a hole (0 m): it is never filled with a guess.
"""

from __future__ import annotations

from dataclasses import replace

from skillpoint.geometry import fuse_depth
from skillpoint.robot import Robot
from skillpoint.types import SceneImages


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
