"""A scripted expert that acts only through the env's action interface (no teleporting).

It reads privileged simulator state (gear and shaft poses) to choose waypoints, then produces the same
5-D actions a policy would. Each skill is a generator of actions that reads the env's state afresh at
every step, so it reacts to what really happens (a grasp that shifted the gear, a slow descent).

Skills: `init`, `move_to` (the loop's Move), `pick(gear)`, `place(gear, xy)`, `insert(gear, shaft)`,
and `task()` (the whole assembly). `run` steps the env through a skill and collects the transitions.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from skillpoint.sim import constants as C
from skillpoint.sim import predicates as P
from skillpoint.sim.env import GearAssemblyEnv

OPEN, CLOSE = -1.0, 1.0
TRAVEL_Z = 0.12  # tool-centre-point height for moves between places (clears every part)


@dataclass(frozen=True)
class ExpertConfig:
    """Gains and tolerances of the scripted expert.

    Attributes:
        gain: fraction of the remaining error commanded per step.
        tol_m: position tolerance for reaching a waypoint.
        insert_speed_m: max descent per step while inserting.
        grasp_steps: steps to wait while the fingers close.
        release_steps: steps to wait while the fingers open.
        lift_m: how far pick lifts the gear above its grasp height.
    """

    gain: float = 0.8
    tol_m: float = 0.002
    insert_speed_m: float = 0.004
    grasp_steps: int = 5
    release_steps: int = 4
    lift_m: float = 0.07


Action = np.ndarray


class ScriptedExpert:
    """Privileged controller producing env actions for every primitive."""

    def __init__(self, env: GearAssemblyEnv, config: ExpertConfig | None = None) -> None:
        self.env = env
        self.config = config or ExpertConfig()

    # ------------------------------------------------------------ low level
    def _action(self, target: np.ndarray, grip: float, max_step_m: float | None = None) -> Action:
        """Proportional step from the measured pose toward ``target`` (x, y, z, yaw)."""
        cfg, ecfg = self.config, self.env.config
        err = np.asarray(target, float) - self.env.tcp_pose()
        err[3] = (err[3] + math.pi) % (2 * math.pi) - math.pi
        step = cfg.gain * err
        limit = min(max_step_m or ecfg.max_delta_m, ecfg.max_delta_m)
        step[:3] = np.clip(step[:3], -limit, limit)
        a = np.empty(5, np.float32)
        a[:3] = step[:3] / ecfg.max_delta_m
        a[3] = np.clip(step[3] / ecfg.max_delta_yaw_rad, -1.0, 1.0)
        a[4] = grip
        return a

    def _reach(
        self, target: np.ndarray, grip: float, max_steps: int = 40, max_step_m: float | None = None
    ) -> Iterator[Action]:
        """Step toward ``target`` until within tolerance (or ``max_steps``)."""
        target = np.asarray(target, float)
        for _ in range(max_steps):
            if np.linalg.norm(target[:3] - self.env.tcp_pose()[:3]) < self.config.tol_m:
                return
            yield self._action(target, grip, max_step_m)

    def hold(self, steps: int, grip: float) -> Iterator[Action]:
        """Keep the current pose for ``steps`` steps with the given gripper command."""
        for _ in range(steps):
            a = np.zeros(5, np.float32)
            a[4] = grip
            yield a

    def _grip_now(self) -> float:
        return CLOSE if self.env.held_gear() is not None else OPEN

    # ------------------------------------------------------------ primitives
    def move_to(
        self, pose: np.ndarray, grip: float | None = None, travel_z: float = TRAVEL_Z
    ) -> Iterator[Action]:
        """Move: rise to the travel height, cross over, descend to ``pose`` (x, y, z, yaw)."""
        grip = self._grip_now() if grip is None else grip
        pose = np.asarray(pose, float)
        here = self.env.tcp_pose()
        up = max(travel_z, here[2], pose[2])
        if np.linalg.norm(pose[:2] - here[:2]) > 0.01:
            yield from self._reach(np.array([*here[:2], up, here[3]]), grip, max_steps=20)
            yield from self._reach(np.array([*pose[:2], up, pose[3]]), grip, max_steps=40)
        yield from self._reach(pose, grip, max_steps=30)

    def init(self) -> Iterator[Action]:
        """Open the gripper and return to the home pose."""
        yield from self.hold(self.config.release_steps, OPEN)
        yield from self.move_to(np.asarray(C.HOME_POSE), grip=OPEN)

    def pick_hover(self, gear: str, z_offset_m: float = 0.05) -> np.ndarray:
        """The pose Move goes to before pick: above the gear's hub top by ``z_offset_m``."""
        st = self.env.gear_states()[gear]
        return np.array(
            [st.pos[0], st.pos[1], st.pos[2] + C.GEAR_HEIGHT + z_offset_m, self.env.tcp_pose()[3]]
        )

    def pick(self, gear: str) -> Iterator[Action]:
        """Grasp ``gear`` by its hub from wherever the gripper is above it, and lift it."""
        cfg = self.config
        yaw = self.env.tcp_pose()[3]

        def gear_xy() -> np.ndarray:
            return self.env.gear_states()[gear].pos[:2]

        st = self.env.gear_states()[gear]
        hover_z = max(self.env.tcp_pose()[2], st.pos[2] + C.GEAR_HEIGHT + 0.02)
        yield from self._reach(np.array([*gear_xy(), hover_z, yaw]), OPEN, max_steps=25)
        grasp_z = st.pos[2] + C.GRASP_HEIGHT
        for _ in range(25):  # descend while tracking the gear
            target = np.array([*gear_xy(), grasp_z, yaw])
            if np.linalg.norm(target[:3] - self.env.tcp_pose()[:3]) < cfg.tol_m:
                break
            yield self._action(target, OPEN, max_step_m=0.012)
        yield from self.hold(cfg.grasp_steps, CLOSE)
        lift = np.array([*self.env.tcp_pose()[:2], grasp_z + cfg.lift_m, yaw])
        yield from self._reach(lift, CLOSE, max_steps=20)

    def insert_hover(self, shaft: str, z_offset_m: float = 0.035) -> np.ndarray:
        """The pose Move goes to before insert: the held gear's bore ``z_offset_m`` above the shaft tip."""
        tcp = self.env.tcp_pose()
        held = self.env.held_gear()
        grasp_above = (tcp[2] - self.env.gear_states()[held].pos[2]) if held else C.GRASP_HEIGHT
        tip = self.env.shaft_tip(shaft)
        return np.array([tip[0], tip[1], tip[2] + z_offset_m + grasp_above, tcp[3]])

    def insert(self, gear: str, shaft: str) -> Iterator[Action]:
        """Insert the held ``gear`` onto ``shaft`` until seated, release it and back off."""
        cfg = self.config
        shaft_xy = P.shaft_xy(shaft)
        tip_z = C.PLATE_TOP_Z + C.SHAFT_HEIGHT

        def aligned_target(gear_bottom_z: float) -> np.ndarray:
            tcp = self.env.tcp_pose()
            st = self.env.gear_states()[gear]
            offset = tcp[:2] - st.pos[:2]  # where the gear sits in the grasp
            return np.array([*(shaft_xy + offset), gear_bottom_z + (tcp[2] - st.pos[2]), tcp[3]])

        # Align over the shaft with the bore 1 cm above the tip, then descend slowly, correcting xy.
        for _ in range(25):
            target = aligned_target(tip_z + 0.01)
            if np.linalg.norm(target[:3] - self.env.tcp_pose()[:3]) < cfg.tol_m:
                break
            yield self._action(target, CLOSE)
        for _ in range(30):
            st = self.env.gear_states()[gear]
            if P.is_seated(st, shaft):
                break
            yield self._action(aligned_target(C.PLATE_TOP_Z - 0.003), CLOSE, max_step_m=cfg.insert_speed_m)
        yield from self.hold(cfg.release_steps, OPEN)
        up = self.env.tcp_pose()
        up[2] += 0.06
        yield from self._reach(up, OPEN, max_steps=15)

    def place(self, gear: str, xy: np.ndarray, surface_z: float = 0.0) -> Iterator[Action]:
        """Put the held ``gear`` down at ``xy`` on a surface at height ``surface_z``, release, back off."""
        tcp = self.env.tcp_pose()
        above = tcp[2] - self.env.gear_states()[gear].pos[2]
        xy = np.asarray(xy, float)
        yield from self.move_to(np.array([*xy, surface_z + above + 0.03, tcp[3]]), grip=CLOSE)
        yield from self._reach(
            np.array([*xy, surface_z + above + 0.001, tcp[3]]), CLOSE, max_steps=20, max_step_m=0.006
        )
        yield from self.hold(self.config.release_steps, OPEN)
        up = self.env.tcp_pose()
        up[2] += 0.06
        yield from self._reach(up, OPEN, max_steps=15)

    def task(self) -> Iterator[Action]:
        """The whole assembly: every gear, largest first, picked and inserted on its goal shaft."""
        assert self.env.layout is not None, "call env.reset() first"
        yield from self.init()
        for gear in sorted(self.env.layout.assignment, key=lambda k: -C.GEARS[k].tip_radius):
            shaft = self.env.layout.assignment[gear]
            yield from self.move_to(self.pick_hover(gear), grip=OPEN)
            yield from self.pick(gear)
            yield from self.move_to(self.insert_hover(shaft), grip=CLOSE)
            yield from self.insert(gear, shaft)
        yield from self.init()


def run(env: GearAssemblyEnv, actions: Iterator[Action], max_steps: int = 1000) -> list[dict]:
    """Step ``env`` through a skill's actions; returns one dict per step (obs, action, info)."""
    steps = []
    for i, action in enumerate(actions):
        if i >= max_steps:
            break
        obs, _, _, _, info = env.step(action)
        steps.append({"action": action, "obs": obs, "info": info})
    return steps
