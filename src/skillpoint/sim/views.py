"""The three Stage-1 images of the simulated cell and their ground-truth points.

``current`` is the scene camera now. ``goal`` is the same camera with every gear seated on its goal
shaft; ``object`` shows the parts alone in a row on a neutral backdrop (same intrinsics). Both are
rendered from scratch copies of the state, never by moving the real one, and cached per episode.
`ground_truth_points` projects where every part and shaft really is, for the ``oracle`` pointer and
scene packs. Table spots (variants with ``table_spots``) are marked on the table as a real cell marks
them, a yellow tape square with the spot's letter inside (`skillpoint.sim.scene`), seen in the
current and goal images; their ground-truth pixel is the square's centre and their mask the square.
"""

from __future__ import annotations

from typing import Any, Protocol

import mujoco
import numpy as np

from skillpoint.geometry import CameraModel, fuse_depth
from skillpoint.sim import constants as C
from skillpoint.sim import predicates as P
from skillpoint.sim.rgbd import RGBDCamera
from skillpoint.sim.tasks import EpisodeLayout
from skillpoint.types import ImageName, SceneImages


class SceneSource(Protocol):
    """What the views read of the simulated cell (`skillpoint.sim.env.GearAssemblyEnv` is one)."""

    model: mujoco.MjModel
    data: mujoco.MjData
    layout: EpisodeLayout | None
    config: Any  # its scene_size
    rgbd: RGBDCamera

    def render_camera(
        self, camera: str, size: tuple[int, int], data: mujoco.MjData | None = None, **kw: Any
    ) -> Any:
        """One camera's RGB (or depth, or geom ids) of ``data`` (default: the live state)."""
        ...

    def camera_model(self, camera: str, size: tuple[int, int] | None = None) -> CameraModel:
        """The camera's true model."""
        ...

    def gear_states(self) -> dict[str, P.GearState]:
        """Every part's true pose."""
        ...

    def shaft_tip(self, shaft: str) -> np.ndarray:
        """(3,) the shaft's tip."""
        ...

    def table_spots(self) -> dict[str, np.ndarray]:
        """Spot label -> its point on the table."""
        ...

    def pose_part(self, d: mujoco.MjData, part: str, pos: tuple[float, float, float], yaw: float) -> None:
        """Put a part in scratch data."""
        ...

    def pose_gripper(self, d: mujoco.MjData, pose: np.ndarray, opening: float) -> None:
        """Put the gripper in scratch data."""
        ...

    def part_bodies(self) -> dict[str, int]:
        """Part key -> body id."""
        ...


GOAL_DEPTH_FRAMES = 5
"""Frames the goal image's depth is fused from on a noisy camera (a cell photographs its goal parked)."""


class SceneViews:
    """The Stage-1 images of one env, their ground truth and masks (see the module docstring).

    Owns the scratch states the goal and object images are rendered from and the per-episode cache
    of renders; reads the env through its public methods only.

    Args:
        env: the env whose scene camera it renders.
    """

    def __init__(self, env: SceneSource) -> None:
        self.env = env
        self._goal = mujoco.MjData(env.model)
        self._object = mujoco.MjData(env.model)
        self.cache: dict[str, np.ndarray] = {}
        """Renders of this episode: ``goal``, ``goal_depth``, ``object``; of this state: ``current``,
        ``depth`` (and on a noisy camera their exact renders, ``current_exact``, ``depth_exact``)."""

    def clear(self) -> None:
        """Forget every render (a new episode)."""
        self.cache.clear()

    def forget_current(self) -> None:
        """Forget the renders of the state before (the current image and its depth)."""
        for key in ("current", "depth", "current_exact", "depth_exact"):
            self.cache.pop(key, None)

    def goal_state(self) -> mujoco.MjData:
        """Scratch data with every part seated on its goal shaft at its goal level and the gripper at home."""
        env, g = self.env, self._goal
        assert env.layout is not None, "call reset() first"
        g.qpos[:] = env.data.qpos
        levels = P.goal_levels(env.layout.assignment, env.layout.under)
        for key, shaft in env.layout.assignment.items():
            x, y = P.shaft_xy(shaft)
            env.pose_part(g, key, (x, y, levels[key]), env.layout.gear_poses[key][2])
        env.pose_gripper(g, np.asarray(C.HOME_POSE), opening=2 * C.FINGER_MAX)
        mujoco.mj_kinematics(env.model, g)
        mujoco.mj_camlight(env.model, g)
        return g

    def object_positions(self) -> dict[str, np.ndarray]:
        """Where each gear lies in the object image (a row across the camera's view)."""
        assert self.env.layout is not None, "call reset() first"
        order = self.env.layout.object_order
        xs = np.linspace(-0.07, 0.07, len(order)) * (len(order) > 1)
        return {k: np.array([x * 1.4, -0.02, 0.0]) for k, x in zip(order, xs, strict=True)}

    def object_state(self) -> mujoco.MjData:
        """Scratch data with the gears laid out in a row on the neutral backdrop."""
        env, o = self.env, self._object
        o.qpos[:] = env.data.qpos
        for key, pos in self.object_positions().items():
            env.pose_part(o, key, tuple(pos), 0.0)
        mujoco.mj_kinematics(env.model, o)
        mujoco.mj_camlight(env.model, o)
        return o

    def scene_images(self) -> SceneImages:
        """The Stage-1 images: parts (object), now (current), goal; the current and goal depth, the camera.

        Goal (with its depth: the assembled cell as an RGB-D camera sees it) and object are rendered once
        per episode; current and its depth once per state.
        """
        env, cache = self.env, self.cache
        size, rgbd = env.config.scene_size, env.rgbd
        true = env.camera_model(C.SCENE_CAMERA)
        if "goal" not in cache:  # taken once per episode, by the same (noisy) camera
            goal = self.goal_state()
            image = env.render_camera(C.SCENE_CAMERA, size, goal)
            cache["goal"] = rgbd.rgb(image)
            exact = env.render_camera(C.SCENE_CAMERA, size, goal, depth=True)
            # the goal is photographed once, parked, fused from as many frames as the loop's captures
            frames = [rgbd.depth(exact, image, true) for _ in range(1 if rgbd.ideal else GOAL_DEPTH_FRAMES)]
            cache["goal_depth"] = frames[0] if len(frames) == 1 else fuse_depth(frames)
            cache["object"] = rgbd.rgb(
                env.render_camera(
                    C.SCENE_CAMERA, size, self.object_state(), groups=(C.GROUP_PARTS, C.GROUP_BACKDROP)
                )
            )
        if "current" not in cache:
            image, depth = (
                env.render_camera(C.SCENE_CAMERA, size),
                env.render_camera(C.SCENE_CAMERA, size, depth=True),
            )
            if (
                not rgbd.ideal
            ):  # the exact render, for more frames of this state (`GearAssemblyEnv.camera_view`)
                cache["current_exact"], cache["depth_exact"] = image, depth
            cache["current"], cache["depth"] = rgbd.rgb(image), rgbd.depth(depth, image, true)
        images: dict[ImageName, np.ndarray] = {n: cache[n] for n in ("object", "current", "goal")}
        return SceneImages(
            images=images,
            depth=cache["depth"],
            camera=rgbd.camera(true),
            goal_depth=cache["goal_depth"],
            goal_depth_frames=1 if rgbd.ideal else GOAL_DEPTH_FRAMES,
        )

    def ground_truth_points(self) -> dict[ImageName, dict[str, tuple[float, float]]]:
        """Pixel of every named part and place in each Stage-1 image (part: its top; shaft: tip; spot: table).

        Projections of the true 3-D positions. Occlusion is not checked, except that a part under another
        one on a shaft (a spacer ring under its gear: `predicates.covered`, and in the goal image every part
        that goes under another) has no point there, as a pointer could not see it. Shafts and table spots
        are on the current and goal images, parts on all three.
        """
        env = self.env
        assert env.layout is not None, "call reset() first"
        cam = env.camera_model(C.SCENE_CAMERA)
        states = env.gear_states()
        hidden = P.covered(states)

        def lift(key: str) -> np.ndarray:
            return np.array([0.0, 0.0, C.PARTS[key].height])

        def project(points: dict[str, np.ndarray]) -> dict[str, tuple[float, float]]:
            if not points:
                return {}
            uv, _ = cam.world_to_pixel(np.stack(list(points.values())))
            return {k: (float(u), float(v)) for k, (u, v) in zip(points, uv, strict=True)}

        shafts = {C.shaft_label(s): env.shaft_tip(s) for s in C.SHAFT_KEYS} | env.table_spots()
        current = {
            C.PARTS[k].label: st.pos + st.axis * C.PARTS[k].height
            for k, st in states.items()
            if k not in hidden
        }
        levels = P.goal_levels(env.layout.assignment, env.layout.under)
        goal = {
            C.PARTS[k].label: np.array([*P.shaft_xy(s), levels[k]]) + lift(k)
            for k, s in env.layout.assignment.items()
            if k not in env.layout.under
        }
        objects = {C.PARTS[k].label: p + lift(k) for k, p in self.object_positions().items()}
        return {
            "object": project(objects),
            "current": {**project(current), **project(shafts)},
            "goal": {**project(goal), **project(shafts)},
        }

    def _label_of_geom(self) -> dict[int, str]:
        """Visual geom id -> the label of the part or shaft it belongs to."""
        m = self.env.model
        out = {}
        for key, body in self.env.part_bodies().items():
            for g in range(m.ngeom):
                if m.geom_bodyid[g] == body and m.geom_group[g] == C.GROUP_PARTS:
                    out[g] = C.PARTS[key].label
        for shaft in C.SHAFT_KEYS:
            out[m.geom(C.shaft_visual(shaft)).id] = C.shaft_label(shaft)
        return out

    def spot_square(self, centre: np.ndarray, side_m: float = C.SPOT_SQUARE_M) -> np.ndarray:
        """(H, W) bool: the scene-camera pixels whose ray meets the table top inside a spot's tape square.

        Every pixel's ray is intersected with the plane z = 0; what stands on the table in front of the
        square is not taken out (a spot is a place, and a gear put on it still marks it).
        """
        cam = self.env.camera_model(C.SCENE_CAMERA)
        v, u = np.mgrid[0 : cam.height, 0 : cam.width]
        uv = np.stack([u.ravel(), v.ravel()], axis=1).astype(float)  # (H*W, 2)
        ray = (
            cam.pixel_to_world(uv, 1.0) - cam.position
        )  # (H*W, 3): the point at unit depth, minus the centre
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -cam.position[2] / ray[:, 2]  # (H*W,) the depth where the ray meets z = 0
        hit = cam.position + t[:, None] * ray  # (H*W, 3)
        near = (t > 0) & (np.abs(hit[:, :2] - np.asarray(centre)[:2]).max(axis=1) <= side_m / 2)
        return near.reshape(cam.height, cam.width)

    def part_masks(self, image: str, labels: tuple[str, ...] | None = None) -> dict[str, np.ndarray]:
        """The visible mask of every part and shaft in one Stage-1 image (the simulator's segmentation).

        Table spots (current and goal images) get their tape square (`spot_square`) instead of a segment.

        Args:
            image: ``current``, ``goal`` or ``object``.
            labels: only these labels (None: all).

        Returns:
            label -> (H, W) bool: the pixels where that part (or shaft) is what the camera sees.
        """
        env = self.env
        size = env.config.scene_size
        data = {"current": None, "goal": self.goal_state() if image == "goal" else None}.get(image)
        groups = (C.GROUP_PARTS, C.GROUP_FIXTURE, C.GROUP_GRIPPER, C.GROUP_CLUTTER)
        if image == "object":
            data, groups = self.object_state(), (C.GROUP_PARTS, C.GROUP_BACKDROP)
        ids = env.render_camera(C.SCENE_CAMERA, size, data, groups=groups, segmentation=True)
        names = self._label_of_geom()
        masks: dict[str, np.ndarray] = {}
        for geom, label in names.items():
            if labels is not None and label not in labels:
                continue
            hit = ids == geom
            masks[label] = masks[label] | hit if label in masks else hit
        if image != "object":
            for label, point in env.table_spots().items():
                if labels is None or label in labels:
                    masks[label] = self.spot_square(point)
        return masks
