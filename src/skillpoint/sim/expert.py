"""A scripted expert that acts only through the env's action interface (no teleporting).

It reads privileged simulator state (gear and shaft poses) to choose waypoints, then produces the same
5-D actions a policy would. Each skill is a generator of actions that reads the env's state afresh at
every step, so it reacts to what really happens (a grasp that shifted the gear, a slow descent).

Skills: `init`, `move_to` (the loop's Move), `pick(gear)`, `place(gear, xy)`, `insert(gear, shaft)`,
and `task()` (the whole assembly, re-planned after every skill with `skillpoint.sim.oracle.plan_next_step`
from where the parts really are: a gear on a wrong shaft is taken off first, and put down on a free
table spot while its own goal is taken; a spacer ring goes on before its gear). Every skill works on
any part of `constants.PARTS` (a gear or the spacer ring) by its own height and grasp height.
`control.drive` steps the env through any of them.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from skillpoint import control
from skillpoint.control import CLOSE, OPEN, TRAVEL_Z
from skillpoint.sim import constants as C
from skillpoint.sim import predicates as P
from skillpoint.sim.env import GearAssemblyEnv
from skillpoint.sim.oracle import PlannedStep, plan_next_step


@dataclass(frozen=True)
class ExpertConfig:
    """Gains and tolerances of the scripted expert.

    Attributes:
        gain: fraction of the remaining error commanded per step (free-space motions).
        servo_gain: fraction of the remaining xy error corrected per step while approaching a part
            or a shaft. Lower than ``gain`` on purpose: the correction is spread over ~6 steps of
            visual feedback, as a human teleoperator would do, which is what a policy can learn from
            10 demonstrations (a one-step jump gives it one informative sample per episode).
        tol_m: position tolerance for reaching a waypoint.
        insert_speed_m: max descent per step while inserting.
        grasp_steps: steps to wait while the fingers close.
        release_steps: steps to wait while the fingers open.
        lift_m: how far pick lifts the gear above its grasp height.
        contact_force_n: insert stops pushing when the wrist feels the plate: the tared vertical
            force drops below minus this (the held gear's weight reads about +0.4 N).
        search: when the insert is blocked above the seat (the bore on the shaft's tip), search for
            the shaft on a spiral before releasing (a real cell's force-guided search; the expert
            then needs no exact alignment).
        blocked_m: the gear is blocked when its bottom stops more than this above the plate.
        search_radius_m: how far the spiral circles out (past the worst aim error it recovers from).
        search_pitch_m: spiral pitch: less than the capture radius (~4 mm), so it passes near the axis.
        search_step_m: advance along the spiral per step.
        search_press_m: how far below the blocked height the tool is commanded while searching.
    """

    gain: float = 0.8
    servo_gain: float = 0.35
    tol_m: float = 0.002
    insert_speed_m: float = 0.004
    grasp_steps: int = 5
    release_steps: int = 4
    lift_m: float = 0.07
    contact_force_n: float = 1.5
    search: bool = True
    blocked_m: float = 0.004
    search_radius_m: float = 0.009
    search_pitch_m: float = 0.003
    search_step_m: float = 0.002
    search_press_m: float = 0.003


Action = np.ndarray
TILTED_RAD = np.radians(3.0)
"""A part tilted more than this (resting on a shaft's tip) is grasped along its own axis."""


class ScriptedExpert:
    """Privileged controller producing env actions for every primitive."""

    def __init__(self, env: GearAssemblyEnv, config: ExpertConfig | None = None) -> None:
        self.env = env
        self.config = config or ExpertConfig()

    # ------------------------------------------------------------ low level
    def _action(self, target: np.ndarray, grip: float, max_step_m: float | None = None) -> Action:
        """Proportional step from the measured pose toward ``target`` (x, y, z, yaw)."""
        return control.p_action(self.env, target, grip, self.config.gain, max_step_m)

    def _reach(
        self, target: np.ndarray, grip: float, max_steps: int = 40, max_step_m: float | None = None
    ) -> Iterator[Action]:
        """Step toward ``target`` until within tolerance (or ``max_steps``)."""
        cfg = self.config
        return control.reach(self.env, target, grip, max_steps, max_step_m, cfg.gain, cfg.tol_m)

    def hold(self, steps: int, grip: float) -> Iterator[Action]:
        """Keep the current pose for ``steps`` steps with the given gripper command."""
        return control.hold(steps, grip)

    def _servo(
        self,
        xy_goal: Callable[[], np.ndarray],
        z_goal: float,
        guard_z: float,
        grip: float,
        z_speed_m: float,
        max_steps: int = 30,
        guard_tol_m: float = 0.002,
    ) -> Iterator[Action]:
        """Correct xy toward ``xy_goal()`` by ``servo_gain`` per step while descending toward ``z_goal``.

        The gripper stays above ``guard_z`` until the xy error is below ``guard_tol_m``, so a part is
        never hit from the side; the descent is at most ``z_speed_m`` per step.
        """
        cfg, ecfg = self.config, self.env.config
        for _ in range(max_steps):
            tcp = self.env.tcp_pose()
            xy_err = xy_goal() - tcp[:2]
            if np.linalg.norm(xy_err) < cfg.tol_m and abs(z_goal - tcp[2]) < cfg.tol_m:
                return
            z_target = z_goal if np.linalg.norm(xy_err) < guard_tol_m else max(z_goal, guard_z)
            step = np.zeros(3)
            step[:2] = np.clip(cfg.servo_gain * xy_err, -ecfg.max_delta_m, ecfg.max_delta_m)
            step[2] = np.clip(cfg.gain * (z_target - tcp[2]), -z_speed_m, ecfg.max_delta_m)
            a = np.zeros(5, np.float32)
            a[:3] = step / ecfg.max_delta_m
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
        return control.move_to(self.env, pose, grip, travel_z, self.config.gain, self.config.tol_m)

    def init(self) -> Iterator[Action]:
        """Open the gripper and return to the home pose."""
        yield from self.hold(self.config.release_steps, OPEN)
        yield from self.move_to(np.asarray(C.HOME_POSE), grip=OPEN)

    def pick_hover(self, gear: str, z_offset_m: float = 0.05) -> np.ndarray:
        """The pose Move goes to before pick: above the part's top (a gear's hub top) by ``z_offset_m``."""
        st = self.env.gear_states()[gear]
        top = st.pos[2] + C.PARTS[gear].height
        return np.array([st.pos[0], st.pos[1], top + z_offset_m, self.env.tcp_pose()[3]])

    def pick(
        self, gear: str, grasp_dz_m: float = 0.0, grasp_dxy_m: tuple[float, float] = (0.0, 0.0)
    ) -> Iterator[Action]:
        """Grasp ``gear`` by its hub from wherever the gripper is above it, and lift it.

        Args:
            gear: the gear key.
            grasp_dz_m: close this much higher (or lower) on the hub than the nominal grasp height.
            grasp_dxy_m: aim the fingers this far off the hub's axis (x, y): an off-centre grasp.
        """
        cfg, part = self.config, C.PARTS[gear]
        st = self.env.gear_states()[gear]
        tilted = P.tilt_rad(st) > TILTED_RAD

        def hub(state: P.GearState, along: float) -> np.ndarray:
            # a tilted part (on a shaft's tip) is grasped on its hub's axis, not above its frame
            return state.pos + state.axis * along if tilted else state.pos + np.array([0, 0, along])

        grasp_z = hub(st, part.grasp_height)[2] + grasp_dz_m
        # Descend at a steady 8 mm/step while correcting xy: the height (and so when to close) never
        # depends on how well the gripper is centred, unless it is so far off (> 6 mm) that a finger
        # would land on the hub; then the fingertips wait 5 mm above the hub top.
        guard_z = hub(st, part.height)[2] + 0.012
        aim = np.asarray(grasp_dxy_m, float)
        yield from self._servo(
            lambda: hub(self.env.gear_states()[gear], part.grasp_height)[:2] + aim,
            grasp_z,
            guard_z,
            OPEN,
            z_speed_m=0.008,
            guard_tol_m=0.006,
        )
        yield from self.hold(cfg.grasp_steps, CLOSE)
        lift = np.array([*self.env.tcp_pose()[:2], grasp_z + cfg.lift_m, self.env.tcp_pose()[3]])
        yield from self._reach(lift, CLOSE, max_steps=20)

    def insert_hover(self, shaft: str, z_offset_m: float = 0.035) -> np.ndarray:
        """The pose Move goes to before insert: the held gear's bore ``z_offset_m`` above the shaft tip."""
        tcp = self.env.tcp_pose()
        held = self.env.held_gear()
        grasp_above = (tcp[2] - self.env.gear_states()[held].pos[2]) if held else C.GRASP_HEIGHT
        tip = self.env.shaft_tip(shaft)
        return np.array([tip[0], tip[1], tip[2] + z_offset_m + grasp_above, tcp[3]])

    def insert(
        self, gear: str, shaft: str, aim_offset_m: tuple[float, float] = (0.0, 0.0)
    ) -> Iterator[Action]:
        """Insert the held ``gear`` onto ``shaft`` until seated, release it and back off.

        ``aim_offset_m`` aims the bore that far off the shaft's axis (x, y): a set-up for the state a
        misaligned insert leaves (the gear resting on the shaft's tip); the default aims true.
        """
        cfg = self.config
        shaft_xy = P.shaft_xy(shaft) + np.asarray(aim_offset_m, float)
        tip_z = C.PLATE_TOP_Z + C.SHAFT_HEIGHT

        def aligned_target(gear_bottom_z: float) -> np.ndarray:
            tcp = self.env.tcp_pose()
            st = self.env.gear_states()[gear]
            offset = tcp[:2] - st.pos[:2]  # where the gear sits in the grasp
            return np.array([*(shaft_xy + offset), gear_bottom_z + (tcp[2] - st.pos[2]), tcp[3]])

        # Centre the bore over the shaft while lowering it to 4 mm above the tip (never below 6 mm
        # while more than 4 mm off: within that the tip's chamfer guides the bore), then descend
        # slowly, still correcting xy, until the wrist feels the plate (force-guarded: the cue to stop
        # is in the observation, not in the simulator's state).
        def bore_goal() -> np.ndarray:
            return aligned_target(tip_z)[:2]

        grasp_above = self.env.tcp_pose()[2] - self.env.gear_states()[gear].pos[2]
        tcp_yaw = self.env.tcp_pose()[3]
        yield from self._servo(
            bore_goal,
            tip_z + 0.004 + grasp_above,
            tip_z + 0.006 + grasp_above,
            CLOSE,
            z_speed_m=0.008,
            guard_tol_m=0.004,
        )
        yield from self._press_down(aligned_target)
        if cfg.search and self.env.tcp_pose()[2] - grasp_above > C.PLATE_TOP_Z + cfg.blocked_m:
            # blocked above the seat: the bore sits on the shaft's tip. Search for it blind, from the
            # wrist alone: press lightly while circling out on a spiral until the gear drops.
            yield from self._spiral_search(grasp_above)
            yield from self._press_down(
                lambda z: np.array([*self.env.tcp_pose()[:2], z + grasp_above, tcp_yaw])
            )
        yield from self.hold(cfg.release_steps, OPEN)
        up = self.env.tcp_pose()
        up[2] += 0.06
        yield from self._reach(up, OPEN, max_steps=15)

    def _press_down(self, target: Callable[[float], np.ndarray]) -> Iterator[Action]:
        """Descend slowly toward the plate (``target(gear bottom z)``) until the wrist feels contact."""
        cfg = self.config
        for _ in range(30):
            if self.env.wrench()[2] < -cfg.contact_force_n:
                return
            yield self._action(target(C.PLATE_TOP_Z - 0.003), CLOSE, max_step_m=cfg.insert_speed_m)

    def _spiral_search(self, grasp_above: float) -> Iterator[Action]:
        """Circle out from where the gear was blocked, pressing down, until the tool drops.

        The tool drops when the bore finds the shaft; the spiral stops at `ExpertConfig.search_radius_m`.
        It reads only the tool's pose.
        """
        cfg, ecfg = self.config, self.env.config
        start = self.env.tcp_pose()
        blocked_z = start[2]
        theta, radius = 0.0, 0.0
        while radius < cfg.search_radius_m:
            if self.env.tcp_pose()[2] < blocked_z - cfg.blocked_m:
                return  # it went down: on the shaft
            # advance about search_step_m along the spiral r = pitch * theta / (2 pi)
            theta += cfg.search_step_m / max(radius, cfg.search_step_m)
            radius = cfg.search_pitch_m * theta / (2 * np.pi)
            xy = start[:2] + radius * np.array([np.cos(theta), np.sin(theta)])
            target = np.array([*xy, blocked_z - cfg.search_press_m, start[3]])
            yield self._action(target, CLOSE, max_step_m=ecfg.max_delta_m)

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

    def plan(self) -> PlannedStep:
        """The next step from the current state (`plan_next_step`; held: what both pads touch)."""
        env = self.env
        assert env.layout is not None, "call env.reset() first"
        return plan_next_step(
            env.gear_states(), env.layout.assignment, env.held_gear(), env.table_spots(), env.layout.under
        )

    def run_step(self, step: PlannedStep) -> Iterator[Action]:
        """One planned skill with the Move before it: pick, insert on a shaft, or place on a table spot."""
        if step.gear is None or step.skill == "done":
            return
        if step.skill == "pick":
            yield from self.move_to(self.pick_hover(step.gear), grip=OPEN)
            yield from self.pick(step.gear)
        elif step.skill == "insert":
            assert step.target is not None
            yield from self.move_to(self.insert_hover(step.target), grip=CLOSE)
            yield from self.insert(step.gear, step.target)
        elif step.skill == "place":
            assert step.target is not None
            yield from self.place(step.gear, self.env.table_spots()[step.target][:2])

    def task(self, between: Callable[[int], Any] | None = None, max_skills: int = 16) -> Iterator[Action]:
        """The whole assembly, re-planned from the current state before every skill.

        ``init``, then `plan` and `run_step` until the plan says done (or a place finds no free table
        spot, or ``max_skills`` skills ran), then ``init``. On a scene with nothing on a wrong shaft
        and every skill succeeding these are the actions of the fixed plan: every gear, largest first,
        picked and inserted on its goal shaft.

        Args:
            between: called with the 0-based skill index before each plan (e.g. a disturbance
                schedule's ``lambda i: schedule.maybe(env, i)``); the plan reads the state after it.
            max_skills: skill budget (a failed skill is planned again from what it left).
        """
        assert self.env.layout is not None, "call env.reset() first"
        yield from self.init()
        for index in range(max_skills):
            if between is not None:
                between(index)
            step = self.plan()
            if step.skill == "done" or (step.skill == "place" and step.target is None):
                break
            yield from self.run_step(step)
        yield from self.init()
