"""A `Robot` that is not the simulator: a ray-cast toy cell, for tests of the loop's world boundary.

No MuJoCo, no `SimTruth`: the cell is a table, a base plate, three shafts and some gears (a disc and a
hub each), rendered into a depth image by casting every pixel's ray at those solids. The gripper is a
point that moves by the commanded deltas; closing it within reach of a hub grasps that gear, opening
it drops the gear straight down, onto a shaft when its bore is over one. `ProtocolOnly` wraps it so
that touching anything `skillpoint.robot.Robot` does not name raises.

`DescendSkill` is a skill built on `Robot.step` alone (descend, close or open, rise), so the whole loop
runs through the protocol.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from skillpoint.cell import Cell, PartGeometry, Shaft
from skillpoint.geometry import CameraModel
from skillpoint.robot import Robot
from skillpoint.skills.base import SkillRun
from skillpoint.types import CameraView, SceneImages

PLATE = ((0.0, 0.10), (0.135, 0.045), 0.012)  # centre, half extents, top height
SHAFTS = {"left shaft": -0.08, "middle shaft": 0.0, "right shaft": 0.08}
SHAFT_Y, SHAFT_R, TIP_Z = 0.10, 0.0045, 0.032
HUB_R, HEIGHT, DISC_H, GRASP = 0.009, 0.024, 0.008, 0.016
GEARS = {"small gear": 0.016, "medium gear": 0.023, "large gear": 0.030}
HOME = (0.20, 0.06, 0.16, 0.0)


def look_at(position, target, size: int) -> CameraModel:
    """A pinhole camera at ``position`` looking at ``target`` (+z up), 50 degrees field of view."""
    p, t = np.asarray(position, float), np.asarray(target, float)
    forward = (t - p) / np.linalg.norm(t - p)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return CameraModel("toy", size, size, 50.0, p, np.stack([right, up, -forward], axis=1))


@dataclass
class Gear:
    label: str
    xy: tuple[float, float]
    z: float = 0.0  # bottom face


@dataclass
class ToyCell:
    """The world: gears, the gripper, the goal; renders depth by ray casting."""

    gears: dict[str, Gear]
    goal: dict[str, str]  # gear label -> shaft label
    size: int = 256
    tcp: np.ndarray = field(default_factory=lambda: np.array(HOME, float))
    opening: float = 0.045
    held: str | None = None
    steps: int = 0

    def __post_init__(self) -> None:
        self.camera = look_at((0.0, -0.55, 0.50), (0.0, 0.0, 0.0), self.size)

    def cell(self) -> Cell:
        parts = {
            k: PartGeometry(k, r, HEIGHT, HUB_R, rim_height_m=DISC_H)
            for k, r in GEARS.items()
            if k in self.gears
        }
        shafts = {k: Shaft(k, (x, SHAFT_Y), SHAFT_R, TIP_Z) for k, x in SHAFTS.items()}
        return Cell(
            "toy",
            parts,
            shafts,
            base_z_m=PLATE[2],
            home_pose=HOME,
            workspace_low=(-0.27, -0.22, 0.004),
            workspace_high=(0.27, 0.22, 0.28),
            work_area_m=(-0.32, -0.26, 0.32, 0.26),
        )

    # --- physics, such as it is
    def step(self, action: np.ndarray) -> None:
        a = np.clip(np.asarray(action, float), -1, 1)
        self.tcp[:3] += a[:3] * 0.02
        self.tcp[3] += a[3] * 0.2
        self.tcp[2] = max(self.tcp[2], 0.004)
        closing, is_open = a[4] > 0, self.opening > 0.043
        if closing and is_open:
            near = [g for g in self.gears.values() if math.dist(g.xy, self.tcp[:2]) < 0.006]
            reach = [g for g in near if abs(self.tcp[2] - (g.z + GRASP)) < 0.006]
            if reach:
                self.held, self.opening = reach[0].label, 0.0038
            else:
                self.opening = 0.0
        elif not closing and not is_open:
            if self.held is not None:
                self._drop(self.gears[self.held])
            self.held, self.opening = None, 0.045
        if self.held is not None:
            g = self.gears[self.held]
            g.xy, g.z = (float(self.tcp[0]), float(self.tcp[1])), float(self.tcp[2] - GRASP)
        self.steps += 1

    def _drop(self, gear: Gear) -> None:
        for x in SHAFTS.values():
            if math.dist(gear.xy, (x, SHAFT_Y)) < 0.004 and gear.z < TIP_Z + 0.01:
                gear.xy, gear.z = (x, SHAFT_Y), PLATE[2]
                return
        gear.z = 0.0

    # --- rendering: planar depth by ray casting
    def depth(self, gears: dict[str, Gear] | None = None) -> np.ndarray:
        cam = self.camera
        v, u = np.mgrid[: cam.height, : cam.width]
        uv = np.stack([u.ravel(), v.ravel()], axis=1).astype(float)
        ray = cam.pixel_to_world(uv, 1.0) - cam.position  # (N, 3) per metre of planar depth
        o = cam.position
        t = np.full(len(uv), np.inf)
        t = np.minimum(t, _plane(o, ray, 0.0, (-0.32, -0.26, 0.32, 0.26)))
        (cx, cy), (hx, hy), top = PLATE
        t = np.minimum(t, _plane(o, ray, top, (cx - hx, cy - hy, cx + hx, cy + hy)))
        for x in SHAFTS.values():
            t = np.minimum(t, _cylinder(o, ray, (x, SHAFT_Y), SHAFT_R, PLATE[2], TIP_Z))
        for g in (gears or self.gears).values():
            if g.label == self.held and gears is None:
                continue  # up in the gripper: above what the map keeps anyway
            t = np.minimum(t, _cylinder(o, ray, g.xy, GEARS[g.label], g.z, g.z + DISC_H))
            t = np.minimum(t, _cylinder(o, ray, g.xy, HUB_R, g.z, g.z + HEIGHT))
        return np.where(np.isfinite(t), t, 10.0).reshape(cam.height, cam.width).astype(np.float32)

    def goal_gears(self) -> dict[str, Gear]:
        return {k: Gear(k, (SHAFTS[s], SHAFT_Y), PLATE[2]) for k, s in self.goal.items()}

    def pixels(self, gears: dict[str, Gear]) -> dict[str, tuple[float, float]]:
        points = {
            k: (*g.xy, g.z + HEIGHT) for k, g in gears.items() if k != self.held or gears is not self.gears
        }
        points |= {k: (x, SHAFT_Y, TIP_Z) for k, x in SHAFTS.items()}
        uv, _ = self.camera.world_to_pixel(np.array(list(points.values())))
        return {k: (float(a), float(b)) for k, (a, b) in zip(points, uv, strict=True)}

    def ground_truth_points(self) -> dict:
        """The test's oracle (not part of the robot): every name's pixel, current and goal."""
        goal = self.pixels(self.goal_gears())
        return {"current": self.pixels(self.gears), "goal": goal, "object": {}}

    def seated(self) -> dict[str, bool]:
        return {k: g.xy == (SHAFTS[self.goal[k]], SHAFT_Y) and g.z == PLATE[2] for k, g in self.gears.items()}


def _plane(o, ray, z, box):
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (z - o[2]) / ray[:, 2]
    p = o + t[:, None] * ray
    inside = (t > 0) & (p[:, 0] >= box[0]) & (p[:, 0] <= box[2]) & (p[:, 1] >= box[1]) & (p[:, 1] <= box[3])
    return np.where(inside, t, np.inf)


def _cylinder(o, ray, xy, r, z0, z1):
    """Nearest hit of each ray with a vertical solid cylinder (its top disc or its side)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t_top = (z1 - o[2]) / ray[:, 2]
    p = o + t_top[:, None] * ray
    top = np.where((t_top > 0) & (np.hypot(p[:, 0] - xy[0], p[:, 1] - xy[1]) <= r), t_top, np.inf)
    dx, dy = o[0] - xy[0], o[1] - xy[1]
    a = ray[:, 0] ** 2 + ray[:, 1] ** 2
    b = 2 * (dx * ray[:, 0] + dy * ray[:, 1])
    c = dx**2 + dy**2 - r**2
    disc = b**2 - 4 * a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        t_side = (-b - np.sqrt(disc)) / (2 * a)
    z = o[2] + t_side * ray[:, 2]
    side = np.where((disc >= 0) & (t_side > 0) & (z >= z0) & (z <= z1), t_side, np.inf)
    return np.minimum(top, side)


class ToyRobot:
    """`skillpoint.robot.Robot` on a `ToyCell`."""

    control_hz = 10.0
    max_delta_m = 0.02
    max_delta_yaw_rad = 0.2

    def __init__(self, world: ToyCell) -> None:
        self.world = world

    def step(self, action):
        self.world.step(action)
        return self.policy_observation(), 0.0, False, False, {}

    def select_cameras(self, cameras):
        return None  # a robot may carry every camera whatever is selected

    def policy_observation(self):
        blank = np.zeros((32, 32, 3), np.uint8)
        return {
            "wrist": blank,
            "front": blank,
            "side": blank,
            "ee_pose": self.world.tcp.astype(np.float32),
            "gripper": np.array([self.world.opening], np.float32),
            "wrench": np.zeros(6, np.float32),
        }

    def tcp_pose(self):
        return self.world.tcp.copy()

    def gripper_opening(self):
        return self.world.opening

    def wrench(self):
        return np.zeros(6)

    def scene_images(self):
        size = self.world.size
        blank = np.full((size, size, 3), 128, np.uint8)
        return SceneImages(
            images={"object": blank, "current": blank.copy(), "goal": blank.copy()},
            depth=self.world.depth(),
            camera=self.world.camera,
            goal_depth=self.world.depth(self.world.goal_gears()),
        )

    def camera_view(self, camera, size):
        return CameraView(np.zeros((*size, 3), np.uint8), None, self.world.camera)

    def snapshot(self, size):
        return np.zeros((*size, 3), np.uint8)

    def instruction(self):
        return "Assemble the gears onto the shafts as shown in the goal image."

    def object_labels(self):
        return tuple(self.world.gears)

    def location_labels(self):
        return tuple(SHAFTS)

    def spot_labels(self):
        return ()

    def stack_order(self):
        return ()

    def cell(self):
        return self.world.cell()

    def connect(self):
        pass

    def close(self):
        pass


PROTOCOL = {n for n in dir(Robot) if not n.startswith("_")} | set(Robot.__annotations__)


class ProtocolOnly:
    """Forwards what `Robot` names; anything else the caller touches raises and is recorded in ``refused``.

    A test asserts ``refused == []``: a caller that swallows the AttributeError (``getattr(robot, name,
    None)``, ``hasattr``) still leaves the name there.
    """

    def __init__(self, robot: object) -> None:
        object.__setattr__(self, "_robot", robot)
        object.__setattr__(self, "touched", set())
        object.__setattr__(self, "refused", [])

    def __getattr__(self, name: str):
        if name not in PROTOCOL:
            self.refused.append(name)
            raise AttributeError(f"the loop touched {name!r}, which skillpoint.robot.Robot does not name")
        self.touched.add(name)
        return getattr(self._robot, name)


@dataclass
class DescendSkill:
    """A pick or insert through `Robot.step` only: descend to the grasp (or seat) height, close or
    open, rise. From Move's hand-over (5 cm above the hub top or the shaft tip)."""

    name: str

    def run(self, robot, on_step=None):
        drop = 0.05 + (HEIGHT - GRASP) if self.name == "pick" else 0.05 + (TIP_Z - PLATE[2]) - GRASP + 0.004
        grip = 1.0 if self.name == "pick" else -1.0
        held = -grip  # keep what the fingers do now while descending
        n = 0
        for _ in range(4):
            action = np.array([0, 0, -drop / 4 / robot.max_delta_m, 0, held], np.float32)
            robot.step(action)
            n += 1
        for _ in range(2):
            robot.step(np.array([0, 0, 0, 0, grip], np.float32))
            n += 1
        for _ in range(3):
            robot.step(np.array([0, 0, 1.0, 0, grip], np.float32))
            n += 1
        return SkillRun(n)
