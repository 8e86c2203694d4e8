"""`GearAssemblyEnv`: the gear-assembly cell as a Gymnasium environment.

Every stretch of physics the env runs (a control step, the settling at reset and after a teleport) is
checked for MuJoCo's warning counters and a non-finite state afterwards, and raises `SimulationError`
naming what went wrong. MuJoCo's own warning text goes to this module's logger (importing it installs
the handler, unless the process has set its own), not to ``MUJOCO_LOG.TXT`` in the working directory,
where MuJoCo's default handler would append it.
"""

from __future__ import annotations

import atexit
import logging
import math
import weakref
from collections.abc import Collection
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar

import gymnasium as gym
import mujoco
import numpy as np

from skillpoint.cell import Cell, PartGeometry, Shaft
from skillpoint.errors import SimulationError, SkillpointError
from skillpoint.geometry import CameraModel
from skillpoint.sensor import D405, CameraSetup
from skillpoint.sim import constants as C
from skillpoint.sim import predicates as P
from skillpoint.sim import views
from skillpoint.sim.rgbd import RGBDCamera
from skillpoint.sim.scene import CLEARANCE_M, SceneConfig, build_model
from skillpoint.sim.tasks import EpisodeLayout, TaskSpec, get_task, instruction, sample_layout
from skillpoint.types import CameraView, ImageName, Observation, SceneImages


@dataclass(frozen=True)
class EnvConfig:
    """Configuration of `GearAssemblyEnv`.

    Attributes:
        task: a name in `skillpoint.sim.tasks.TASKS`.
        control_hz: policy rate; each step runs ``1 / (control_hz * timestep)`` physics substeps.
        max_delta_m: translation per step for an action component of 1.0.
        max_delta_yaw_rad: rotation per step for an action component of 1.0.
        clearance_m: bore-to-shaft radial clearance.
        scene_size: (width, height) of the VLM scene camera.
        policy_size: (width, height) of the wrist, front and side cameras.
        render_policy_cameras: render the policy cameras into every observation (off for fast
            scripted rollouts that need no images).
        camera: the scene camera's noise profile and calibration error (`skillpoint.sim.rgbd`); the
            default is the exact camera, exactly calibrated.
    """

    task: str = "gear-3"
    control_hz: float = 10.0
    max_delta_m: float = 0.02
    max_delta_yaw_rad: float = 0.2
    clearance_m: float = CLEARANCE_M
    scene_size: tuple[int, int] = (512, 512)
    policy_size: tuple[int, int] = (96, 96)
    render_policy_cameras: bool = True
    camera: CameraSetup = field(default_factory=CameraSetup)

    def __post_init__(self) -> None:
        get_task(self.task)
        if not 1.0 <= self.control_hz <= 100.0:
            raise ValueError(f"control_hz must be in [1, 100], got {self.control_hz}")
        if not 0.0 < self.max_delta_m <= 0.05:
            raise ValueError(f"max_delta_m must be in (0, 0.05], got {self.max_delta_m}")

    def scene_config(self) -> SceneConfig:
        """The model this configuration needs."""
        spec = get_task(self.task)
        return SceneConfig(
            gears=spec.gears,
            clearance_m=self.clearance_m,
            distractor=spec.distractor,
            scene_size=self.scene_size,
            policy_size=self.policy_size,
            table_spots=spec.table_spots,
        )


SETTLE_SEATED_S = 0.2
"""Extra simulated time at reset when gears start seated on shafts, s: they sink onto the plate by the
contact penetration (~0.05 mm) and come to rest well within it."""
SETTLE_TELEPORT_S = 0.3
WRIST_STREAM = 0x3D405
"""Added to the episode seed for the wrist camera's noise stream (the scene camera's stays as it was)."""
"""Simulated time after `GearAssemblyEnv.set_gear_pose`, s: a gear put on the table comes to rest."""

log = logging.getLogger(__name__)


def _log_mujoco_warning(message: str) -> None:
    """MuJoCo's warning text (``mju_warning``), to the log; the env raises for what it means."""
    log.warning("MuJoCo: %s", message)


if mujoco.get_mju_user_warning() is None:  # a handler the process installed itself is kept
    mujoco.set_mju_user_warning(_log_mujoco_warning)

# Force (N) and torque (N m) range of the wrist sensor; readings are clipped to it, like a real sensor.
WRENCH_LIMIT = np.array([100.0, 100.0, 100.0, 10.0, 10.0, 10.0], dtype=np.float32)


@dataclass
class _Ids:
    """MJCF ids and addresses, looked up once."""

    arm_joints: np.ndarray
    arm_qpos: np.ndarray
    arm_dof: np.ndarray
    finger_qpos: np.ndarray
    arm_act: np.ndarray
    finger_act: np.ndarray
    gear_body: dict[str, int]
    gear_qpos: dict[str, int]
    gear_geoms: dict[str, set[int]]
    fingers: tuple[int, int]
    force_adr: int
    torque_adr: int
    key_light: int
    distractor_qpos: int | None
    gear_materials: dict[str, int] = field(default_factory=dict)


def _close_renderers(renderers: dict[tuple[int, int, bool], mujoco.Renderer]) -> None:
    for r in renderers.values():
        r.close()
    renderers.clear()


def _quat_z(yaw: float) -> np.ndarray:
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


class GearAssemblyEnv(gym.Env):
    """Assemble spur gears onto the three shafts of a base plate with a floating parallel gripper.

    ## Description
    A table holds a base plate with three vertical shafts (left, middle, right as seen from the scene
    camera) and 1-3 spur gears (small, medium, large) lying in front of it. Each gear has a goal shaft;
    it must be picked by its hub, carried over its shaft, inserted until it sits on the plate (0.5 mm
    radial clearance by default) and released. The gripper floats in x, y, z and yaw under position
    control with gravity compensation; a force/torque sensor sits between wrist and fingers.

    ## Action Space
    ``Box(-1, 1, (5,), float32)``: ``(dx, dy, dz, dyaw, grip)``. The first four are end-effector deltas
    scaled by ``max_delta_m`` (2 cm) and ``max_delta_yaw_rad`` (0.2 rad) per step and integrated into the
    position controller's target (clipped to the workspace and to 3 cm ahead of the measured pose).
    ``grip`` is absolute: -1 fully open (45 mm), +1 closed. Control rate 10 Hz, 50 physics substeps.

    ## Observation Space
    A ``Dict``: ``wrist``, ``front``, ``side``: ``uint8 (H, W, 3)`` images (96x96 by default);
    ``ee_pose``: ``float32 (4,)`` tool-centre-point x, y, z (m) and yaw (rad); ``gripper``: ``float32 (1,)``
    finger opening (m); ``wrench``: ``float32 (6,)`` wrist force (N) and torque (N m) in the sensor frame,
    tared at reset.

    ## Rewards
    Sparse: 1.0 on a step where the task predicate holds, else 0.0.

    ## Starting State
    Drawn from the seed (`skillpoint.sim.tasks.sample_layout`): gear poses on the table, the goal
    assignment (for shuffled variants), colour and lighting jitter, the distractor's pose; in the
    ``misplaced`` variant one or two gears start seated on other gears' goal shafts, and variants with
    ``table_spots`` name free table places to put a gear down on (`table_spots`). The gripper starts
    open at its home pose. ``options={"layout": EpisodeLayout}`` sets the layout explicitly.

    ## Episode End
    Terminates when every assigned gear is seated on its goal shaft and released
    (``info["is_success"]``). The registered id applies a 600-step (60 s) `TimeLimit`.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self, config: EnvConfig | None = None, render_mode: str | None = None, **overrides: Any
    ) -> None:
        self.config = replace(config or EnvConfig(), **overrides)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.task: TaskSpec = get_task(self.config.task)
        self.model = build_model(self.config.scene_config())
        self.data = mujoco.MjData(self.model)
        self._n_substeps = max(1, round(1.0 / (self.config.control_hz * self.model.opt.timestep)))
        self._ids = self._lookup_ids()
        self._spot_bodies = [self.model.body(C.spot_body(i)).id for i in range(self.task.table_spots)]
        self._renderers: dict[tuple[int, int, bool], mujoco.Renderer] = {}
        self.views = views.SceneViews(self)
        """The Stage-1 images, their ground truth and masks, with their scratch states and renders."""
        self.rgbd = RGBDCamera(self.config.camera, None)
        self._wrist_rgbd = RGBDCamera(CameraSetup(D405), None)
        """The scene camera as the robot's driver returns it (noise, calibration error); per episode."""
        self._base_light = self.model.light_diffuse[self._ids.key_light].copy()
        self._target = np.zeros(4)
        self._grip_cmd = -1.0
        self._tare = np.zeros(6)
        self._steps = 0
        self.layout: EpisodeLayout | None = None
        self.render_policy_cameras = self.config.render_policy_cameras
        """Render the policy cameras into observations (can be switched off for unrecorded set-up)."""
        self._cameras: tuple[str, ...] | None = None
        """The policy cameras `step` renders (`select_cameras`); None: all of them."""

        w, h = self.config.policy_size
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(5,), dtype=np.float32)
        image = gym.spaces.Box(0, 255, shape=(h, w, 3), dtype=np.uint8)
        self.observation_space = gym.spaces.Dict(
            {
                "wrist": image,
                "front": image,
                "side": image,
                "ee_pose": gym.spaces.Box(
                    low=np.array([*self.model.jnt_range[self._ids.arm_joints, 0]], dtype=np.float32),
                    high=np.array([*self.model.jnt_range[self._ids.arm_joints, 1]], dtype=np.float32),
                    dtype=np.float32,
                ),
                "gripper": gym.spaces.Box(0.0, 2 * C.FINGER_MAX + 0.01, shape=(1,), dtype=np.float32),
                "wrench": gym.spaces.Box(-WRENCH_LIMIT, WRENCH_LIMIT, dtype=np.float32),
            }
        )

    # ------------------------------------------------------------------ set-up
    def _state_changed(self) -> None:
        """Forget the renders of the state before (the current image and its depth)."""
        self.views.forget_current()

    def _lookup_ids(self) -> _Ids:
        m = self.model
        gear_body = {k: m.body(C.gear_body(k)).id for k in self.task.gears}
        gear_geoms = {k: {g for g in range(m.ngeom) if m.geom_bodyid[g] == b} for k, b in gear_body.items()}
        return _Ids(
            arm_joints=np.array([m.joint(j).id for j in C.GRIPPER_JOINTS]),
            arm_qpos=np.array([m.joint(j).qposadr[0] for j in C.GRIPPER_JOINTS]),
            arm_dof=np.array([m.joint(j).dofadr[0] for j in C.GRIPPER_JOINTS]),
            finger_qpos=np.array([m.joint(j).qposadr[0] for j in C.FINGER_JOINTS]),
            arm_act=np.array([m.actuator(a).id for a in C.ARM_ACTUATORS]),
            finger_act=np.array([m.actuator(a).id for a in C.FINGER_ACTUATORS]),
            gear_body=gear_body,
            gear_qpos={k: m.joint(f"{C.gear_body(k)}_free").qposadr[0] for k in self.task.gears},
            gear_geoms=gear_geoms,
            fingers=(m.body(C.FINGER_BODIES[0]).id, m.body(C.FINGER_BODIES[1]).id),
            force_adr=m.sensor(C.FORCE_SENSOR).adr[0],
            torque_adr=m.sensor(C.TORQUE_SENSOR).adr[0],
            key_light=m.light("key").id,
            distractor_qpos=m.joint("distractor_free").qposadr[0] if self.task.distractor else None,
            gear_materials={k: m.material(f"gear_{k}").id for k in self.task.gears},
        )

    def _renderer(self, size: tuple[int, int], shadows: bool) -> mujoco.Renderer:
        key = (size[0], size[1], shadows)
        if key not in self._renderers:
            first = not self._renderers
            try:
                r = mujoco.Renderer(self.model, height=size[1], width=size[0])
            except mujoco.FatalError as exc:
                raise SkillpointError(
                    f"offscreen rendering failed ({exc}). MuJoCo picks its GL backend when it is first "
                    "imported: set MUJOCO_GL=egl (or osmesa) in the environment, or import skillpoint.sim "
                    "before mujoco"
                ) from exc
            r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = shadows
            self._renderers[key] = r
            if first:
                # Free GL contexts when the env is collected, and at exit before EGL is terminated:
                # atexit runs last-registered first, and this runs after EGL registered its own hook
                # (weakref.finalize's exit hook may have been registered earlier, e.g. in a worker).
                weakref.finalize(self, _close_renderers, self._renderers).atexit = False
                atexit.register(_close_renderers, self._renderers)
        return self._renderers[key]

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        """Start an episode; the layout is drawn from the seed unless ``options["layout"]`` gives one.

        Raises:
            SimulationError: the physics went unstable while the new episode settled.
        """
        super().reset(seed=seed)
        layout = (options or {}).get("layout") or sample_layout(self.task, self.np_random)
        self.layout = layout
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)  # also clears the warning counters
        warnings = d.warning.number.copy()
        for key, mat in self._ids.gear_materials.items():
            m.mat_rgba[mat] = layout.colours[key]
        m.light_diffuse[self._ids.key_light] = self._base_light * layout.light_scale
        m.light_dir[self._ids.key_light] = layout.light_dir
        for key, (x, y, yaw) in layout.gear_poses.items():
            # A gear that starts on a shaft is centred on it with its bottom face on the plate top.
            z = C.PLATE_TOP_Z if key in layout.initial_shafts else 0.0
            self._set_free(d, self._ids.gear_qpos[key], (x, y, z), yaw)
        for i, body in enumerate(self._spot_bodies):  # the tape markings onto the episode's spots
            spots = list(layout.table_spots.values())
            m.body_pos[body] = (*spots[i], 0.0) if i < len(spots) else (0.0, 0.0, -1.0)
        if self._ids.distractor_qpos is not None and layout.distractor_pose is not None:
            x, y, yaw = layout.distractor_pose
            self._set_free(d, self._ids.distractor_qpos, (x, y, 0.0), yaw)
        self._set_gripper(d, np.asarray(C.HOME_POSE), opening=2 * C.FINGER_MAX)
        self._target = np.asarray(C.HOME_POSE, dtype=np.float64).copy()
        self._grip_cmd = -1.0
        self._apply_ctrl()
        mujoco.mj_forward(m, d)
        for _ in range(self._n_substeps):  # let contacts settle before the first observation
            mujoco.mj_step(m, d)
        if layout.initial_shafts:  # seated gears settle onto the plate for a little longer
            self._settle(SETTLE_SEATED_S)
        self._check_stable(warnings, "while settling the reset")
        self._tare = self._raw_wrench()
        self.views.clear()
        self.rgbd = RGBDCamera(self.config.camera, seed)
        self._wrist_rgbd = RGBDCamera(CameraSetup(D405), None if seed is None else seed + WRIST_STREAM)
        self._steps = 0
        return self._observation(), self.task_info()

    def step(self, action: np.ndarray) -> tuple[dict, float, bool, bool, dict]:
        """Apply one 10 Hz action (see the class docstring) and simulate until the next control tick.

        Raises:
            SimulationError: the action holds a NaN or Inf (nothing is applied), or the physics went
                unstable during the step (a NaN or Inf in qpos or qvel, or a MuJoCo warning such as
                bad qacc, after which MuJoCo has reset the state); reset the env to go on.
        """
        self._steps += 1  # this step's 1-based index since reset, for the errors
        index = self._steps
        a = np.asarray(action, dtype=np.float64).reshape(5)
        if not np.isfinite(a).all():
            raise SimulationError(
                f"step {index}: the action {a.tolist()} holds a NaN or Inf; nothing was applied (the "
                "policy or controller that sent it is at fault)"
            )
        a = np.clip(a, -1.0, 1.0)
        delta = np.concatenate([a[:3] * self.config.max_delta_m, [a[3] * self.config.max_delta_yaw_rad]])
        target = self._target + delta
        tcp = self.tcp_pose()
        # Anti-windup: the target never runs more than 3 cm / 0.5 rad ahead of where the gripper is.
        target[:3] = tcp[:3] + np.clip(target[:3] - tcp[:3], -0.03, 0.03)
        target[3] = tcp[3] + np.clip(target[3] - tcp[3], -0.5, 0.5)
        target[:3] = np.clip(target[:3], C.WORKSPACE_LOW, C.WORKSPACE_HIGH)
        target[3] = np.clip(target[3], -math.pi, math.pi)
        self._target = target
        self._grip_cmd = float(a[4])
        self._apply_ctrl()
        warnings = self.data.warning.number.copy()  # (mjNWARNING,) counts; a few microseconds a step
        for _ in range(self._n_substeps):
            mujoco.mj_step(self.model, self.data)
        self._check_stable(warnings, f"during step {index}")
        self._state_changed()
        info = self.task_info()
        success = info["is_success"]
        return self._observation(), float(success), success, False, info

    def _check_stable(self, warnings_before: np.ndarray, when: str) -> None:
        """Raise `SimulationError` if MuJoCo warned since ``warnings_before`` or the state is not finite.

        Args:
            warnings_before: ``data.warning.number`` before the physics ran.
            when: what ran, for the message (``"during step 7"``, ``"while settling the reset"``).
        """
        m, d = self.model, self.data
        new = d.warning.number - warnings_before
        if not new.any() and np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all():
            return
        W = mujoco.mjtWarning

        def joint(i: int, qpos: bool) -> str:
            j = np.searchsorted(m.jnt_qposadr, i, side="right") - 1 if qpos else m.dof_jntid[i]
            return m.joint(int(j)).name

        problems = []
        for i in np.flatnonzero(new):
            kind, info = W(int(i)), int(d.warning[i].lastinfo)  # lastinfo: the qpos, dof or actuator
            at = {W.mjWARN_BADQPOS: "qpos", W.mjWARN_BADQVEL: "dof", W.mjWARN_BADQACC: "dof"}.get(kind)
            where = f" at {joint(info, at == 'qpos')}" if at else ""
            if kind == W.mjWARN_BADCTRL:
                where = f" at {m.actuator(info).name}"
            problems.append(f"MuJoCo warned {kind.name}{where} ({new[i]} time(s))")
        for name, values in (("qpos", d.qpos), ("qvel", d.qvel)):
            bad = np.flatnonzero(~np.isfinite(values))
            if bad.size:
                joints = sorted({joint(int(i), name == "qpos") for i in bad})
                problems.append(f"{name} is not finite at {', '.join(joints)}")
        raise SimulationError(
            f"the simulation went unstable {when} (t={d.time:.2f} s): {'; '.join(problems)}; "
            "reset the env to go on (MuJoCo may have reset the state already). If it recurs, check the "
            "actions sent and the timestep and contact settings in the physics block of sim/scene.py"
        )

    def render(self) -> np.ndarray | None:
        """The scene camera image (``render_mode="rgb_array"``)."""
        if self.render_mode != "rgb_array":
            return None
        return self.render_camera(C.SCENE_CAMERA, self.config.scene_size)

    def connect(self) -> None:
        """Nothing to connect to: the simulator is ready once built (`skillpoint.robot.Robot.connect`)."""

    def close(self) -> None:
        """Release the GL contexts."""
        _close_renderers(self._renderers)

    # ------------------------------------------------------------------ state access
    @staticmethod
    def _set_free(d: mujoco.MjData, adr: int, pos: tuple[float, float, float], yaw: float) -> None:
        d.qpos[adr : adr + 3] = pos
        d.qpos[adr + 3 : adr + 7] = _quat_z(yaw)

    def _settle(self, duration_s: float) -> None:
        """Simulate ``duration_s`` with the controls unchanged (no control step: set-ups only)."""
        for _ in range(max(1, round(duration_s / self.model.opt.timestep))):
            mujoco.mj_step(self.model, self.data)

    def set_gear_pose(self, gear: str, pos: tuple[float, float, float], yaw_rad: float) -> None:
        """Teleport a gear (privileged: set-ups and disturbances, not part of `skillpoint.robot.Robot`).

        The gear is put at ``pos`` (its frame: the centre of the bottom face) upright with ``yaw_rad``,
        at rest, then the world settles for `SETTLE_TELEPORT_S` with the gripper's controls unchanged.

        Args:
            gear: a gear key of the task.
            pos: (x, y, z) in metres; z = 0 lies it on the table, `constants.PLATE_TOP_Z` on a shaft.
            yaw_rad: rotation about +z.

        Raises:
            SimulationError: the physics went unstable while the world settled.
        """
        adr = self._ids.gear_qpos[gear]
        dof = self.model.jnt_dofadr[self.model.joint(f"{C.gear_body(gear)}_free").id]
        warnings = self.data.warning.number.copy()
        self._set_free(self.data, adr, pos, yaw_rad)
        self.data.qvel[dof : dof + 6] = 0.0
        mujoco.mj_forward(self.model, self.data)
        self._settle(SETTLE_TELEPORT_S)
        self._state_changed()
        self._check_stable(warnings, f"while settling after the {C.PARTS[gear].label} was set down")

    def _set_gripper(self, d: mujoco.MjData, pose: np.ndarray, opening: float) -> None:
        d.qpos[self._ids.arm_qpos] = pose
        d.qpos[self._ids.finger_qpos] = opening / 2

    # scratch states (the goal and object images, `skillpoint.sim.views`): never the live `data`
    def pose_part(self, d: mujoco.MjData, part: str, pos: tuple[float, float, float], yaw: float) -> None:
        """Put ``part`` (a `constants.PARTS` key) at ``pos``, upright with ``yaw``, in scratch data ``d``."""
        self._set_free(d, self._ids.gear_qpos[part], pos, yaw)

    def pose_gripper(self, d: mujoco.MjData, pose: np.ndarray, opening: float) -> None:
        """Put the gripper at ``pose`` (x, y, z, yaw), fingers ``opening`` apart, in scratch data ``d``."""
        self._set_gripper(d, pose, opening)

    def part_bodies(self) -> dict[str, int]:
        """Part key -> its body id in the model."""
        return dict(self._ids.gear_body)

    def _apply_ctrl(self) -> None:
        d = self.data
        d.ctrl[self._ids.arm_act] = self._target
        d.ctrl[self._ids.finger_act] = C.FINGER_MAX * (1.0 - self._grip_cmd) / 2.0

    @property
    def control_hz(self) -> float:
        """Rate of `step`, Hz."""
        return self.config.control_hz

    @property
    def max_delta_m(self) -> float:
        """Translation commanded by an action component of 1.0, metres."""
        return self.config.max_delta_m

    @property
    def max_delta_yaw_rad(self) -> float:
        """Rotation commanded by an action component of 1.0, radians."""
        return self.config.max_delta_yaw_rad

    def tcp_pose(self) -> np.ndarray:
        """(4,) measured tool-centre-point x, y, z, yaw."""
        return self.data.qpos[self._ids.arm_qpos].copy()

    def target_pose(self) -> np.ndarray:
        """(4,) the position controller's current target."""
        return self._target.copy()

    def gripper_opening(self) -> float:
        """Distance between the fingers' grip surfaces, metres."""
        return float(self.data.qpos[self._ids.finger_qpos].sum())

    def _raw_wrench(self) -> np.ndarray:
        s = self.data.sensordata
        return np.concatenate(
            [
                s[self._ids.force_adr : self._ids.force_adr + 3],
                s[self._ids.torque_adr : self._ids.torque_adr + 3],
            ]
        )

    def wrench(self) -> np.ndarray:
        """(6,) tared wrist force (N) and torque (N m)."""
        return self._raw_wrench() - self._tare

    def gear_states(self) -> dict[str, P.GearState]:
        """Pose and finger contacts of every gear (privileged: `SimTruth`, not `skillpoint.robot.Robot`)."""
        d = self.data
        body_of = self.model.geom_bodyid
        touching: dict[int, set[int]] = {self._ids.fingers[0]: set(), self._ids.fingers[1]: set()}
        for i in range(d.ncon):
            c = d.contact[i]
            for mine, other in ((c.geom1, c.geom2), (c.geom2, c.geom1)):
                finger = int(body_of[mine])
                if finger in touching:
                    touching[finger].add(int(body_of[other]))
        states = {}
        for key, body in self._ids.gear_body.items():
            states[key] = P.GearState(
                pos=d.xpos[body].copy(),
                axis=d.xmat[body].reshape(3, 3)[:, 2].copy(),
                left_contact=body in touching[self._ids.fingers[0]],
                right_contact=body in touching[self._ids.fingers[1]],
            )
        return states

    def held_gear(self) -> str | None:
        """The gear both finger pads touch, if any."""
        for key, state in self.gear_states().items():
            if P.is_held(state):
                return key
        return None

    def shaft_tip(self, shaft: str) -> np.ndarray:
        """(3,) world position of a shaft's tip."""
        return np.array([*P.shaft_xy(shaft), C.PLATE_TOP_Z + C.SHAFT_HEIGHT])

    def task_info(self) -> dict[str, Any]:
        """``info`` of the current state: ``is_success`` and, per gear, its goal, shaft, seated, held."""
        assert self.layout is not None, "call reset() first"
        states = self.gear_states()
        under = self.layout.under
        seated = P.seated_on_goal(states, self.layout.assignment, under)
        gears = {}
        for key, st in states.items():
            goal = self.layout.assignment[key]
            gears[key] = {
                "label": C.PARTS[key].label,
                "goal_shaft": goal,
                "on_shaft": P.on_shaft(st),
                "seated": seated[key],
                "held": P.is_held(st),
                "pos": st.pos.tolist(),
            }
        return {"is_success": P.task_success(states, self.layout.assignment, under), "gears": gears}

    # ------------------------------------------------------------------ observations
    def policy_observation(self) -> dict[str, np.ndarray]:
        """The observation dict of the current state (what `step` returns), every camera rendered now."""
        return self._observation(C.POLICY_CAMERAS)

    def select_cameras(self, cameras: Collection[str] | None) -> tuple[str, ...] | None:
        """The policy cameras the next steps render (None: all; see `skillpoint.robot.Robot`).

        An unselected camera is left out of the step's observation (it is not a black image). With
        ``render_policy_cameras`` off every camera is a black image, whatever is selected.

        Returns:
            The previous selection, to restore it.

        Raises:
            ValueError: a name that is not a policy camera.
        """
        previous = self._cameras
        if cameras is None:
            self._cameras = None
            return previous
        unknown = sorted(set(cameras) - set(C.POLICY_CAMERAS))
        if unknown:
            raise ValueError(f"no policy camera {unknown}; the policy cameras are {list(C.POLICY_CAMERAS)}")
        self._cameras = tuple(cam for cam in C.POLICY_CAMERAS if cam in cameras)
        return previous

    def _observation(self, cameras: tuple[str, ...] | None = None) -> dict[str, np.ndarray]:
        """The observation now, with ``cameras`` (default: the selected ones) rendered."""
        obs: dict[str, np.ndarray] = {
            "ee_pose": self.tcp_pose().astype(np.float32),
            "gripper": np.array([self.gripper_opening()], dtype=np.float32),
            "wrench": np.clip(self.wrench(), -WRENCH_LIMIT, WRENCH_LIMIT).astype(np.float32),
        }
        w, h = self.config.policy_size
        if not self.render_policy_cameras:
            obs.update({cam: np.zeros((h, w, 3), np.uint8) for cam in C.POLICY_CAMERAS})
            return obs
        if cameras is None:
            cameras = C.POLICY_CAMERAS if self._cameras is None else self._cameras
        for cam in cameras:
            obs[cam] = self.render_camera(cam, self.config.policy_size)
        return obs

    def render_camera(
        self,
        camera: str,
        size: tuple[int, int],
        data: mujoco.MjData | None = None,
        groups: tuple[int, ...] = (C.GROUP_PARTS, C.GROUP_FIXTURE, C.GROUP_GRIPPER, C.GROUP_CLUTTER),
        depth: bool = False,
        shadows: bool | None = None,
        segmentation: bool = False,
    ) -> np.ndarray:
        """Render one camera: RGB, or its metric depth, or its geom ids.

        (H, W, 3) uint8 RGB; (H, W) float32 metric depth with ``depth=True``; (H, W) int32 geom ids
        (-1: nothing) with ``segmentation=True``.

        Shadows are drawn for the scene camera only by default: the shadow map is re-rendered on every
        call, which on a CPU rasteriser costs more than the small policy images themselves.
        """
        if shadows is None:
            shadows = camera == C.SCENE_CAMERA and not depth
        r = self._renderer(size, shadows)
        opt = mujoco.MjvOption()
        opt.geomgroup[:] = [1 if g in groups else 0 for g in range(len(opt.geomgroup))]
        if depth:
            r.enable_depth_rendering()
        if segmentation:
            r.enable_segmentation_rendering()
        try:
            r.update_scene(data if data is not None else self.data, camera=camera, scene_option=opt)
            out = r.render()
        finally:
            if depth:
                r.disable_depth_rendering()
            if segmentation:
                r.disable_segmentation_rendering()
        if segmentation:
            ids = out[..., 0].copy()
            ids[out[..., 1] != int(mujoco.mjtObj.mjOBJ_GEOM)] = -1
            return ids
        return out.astype(np.float32) if depth else out

    def camera_model(self, camera: str, size: tuple[int, int] | None = None) -> CameraModel:
        """Intrinsics and extrinsics of a camera at its current pose."""
        cam = self.model.camera(camera)
        w, h = size or (self.config.scene_size if camera == C.SCENE_CAMERA else self.config.policy_size)
        return CameraModel(
            name=camera,
            width=w,
            height=h,
            fovy_deg=float(self.model.cam_fovy[cam.id]),
            position=self.data.cam_xpos[cam.id].copy(),
            rotation=self.data.cam_xmat[cam.id].reshape(3, 3).copy(),
        )

    def observation(self) -> Observation:
        """The cross-stage `Observation`: policy cameras plus the scene camera with depth."""
        raw = self._observation()
        images = {cam: raw[cam] for cam in C.POLICY_CAMERAS}
        images[C.SCENE_CAMERA] = self.render_camera(C.SCENE_CAMERA, self.config.scene_size)
        depth = {C.SCENE_CAMERA: self.render_camera(C.SCENE_CAMERA, self.config.scene_size, depth=True)}
        cams = {c: self.camera_model(c) for c in (*C.POLICY_CAMERAS, C.SCENE_CAMERA)}
        return Observation(images, depth, cams, raw["ee_pose"], float(raw["gripper"][0]), raw["wrench"])

    # ------------------------------------------------------------------ the three VLM images
    def scene_images(self) -> SceneImages:
        """The Stage-1 images: parts (object), now (current), goal (`skillpoint.sim.views`)."""
        return self.views.scene_images()

    def ground_truth_points(self) -> dict[ImageName, dict[str, tuple[float, float]]]:
        """Pixel of every named part and shaft in each Stage-1 image (privileged: `SimTruth`; `sim.views`)."""
        return self.views.ground_truth_points()

    def camera_view(self, camera: str, size: tuple[int, int]) -> CameraView:
        """One camera's RGB image, metric depth and model at ``size`` (e.g. a close-up wrist view).

        Under a camera profile (`rgbd`) the scene camera's is a new frame of it: new noise, its
        reported model; the wrist camera's a new frame of a D405.
        """
        # a cell with a real scene camera has a real wrist camera too: a close-range one (D405) with
        # its own noise stream (its hand-eye calibration is not modelled: it reports its true model)
        real = None if self.rgbd.ideal else {C.SCENE_CAMERA: self.rgbd, "wrist": self._wrist_rgbd}.get(camera)
        cache = self.views.cache
        if (
            real is not None
            and camera == C.SCENE_CAMERA
            and tuple(size) == tuple(self.config.scene_size)
            and "current_exact" in cache
        ):
            image, depth = cache["current_exact"], cache["depth_exact"]  # this state's exact render
        else:
            image, depth = self.render_camera(camera, size), self.render_camera(camera, size, depth=True)
        true = self.camera_model(camera, size)
        if real is None:
            return CameraView(image=image, depth=depth, camera=true)
        return CameraView(
            image=real.rgb(image), depth=real.depth(depth, image, true), camera=real.camera(true)
        )

    def snapshot(self, size: tuple[int, int]) -> np.ndarray:
        """An RGB frame of the scene camera at ``size``, without shadows (for the episode video)."""
        return self.render_camera(C.SCENE_CAMERA, size, shadows=False)

    def instruction(self) -> str:
        """The task in words (with the stacking order the goal image hides, on ``gear-3-stacked``)."""
        return instruction(self.task, self.layout)

    def stack_order(self) -> tuple[tuple[str, str], ...]:
        """(lower part, the part on top of it) label pairs: the lower one goes onto that shaft first."""
        if self.layout is None:
            return ()
        return tuple((C.PARTS[lo].label, C.PARTS[up].label) for lo, up in self.layout.under.items())

    def object_labels(self) -> tuple[str, ...]:
        """Pointer names of the task's parts."""
        return tuple(C.PARTS[k].label for k in self.task.gears)

    def location_labels(self) -> tuple[str, ...]:
        """Pointer names of the shafts, then of the episode's table spots (variants that have them)."""
        spots = tuple(self.layout.table_spots) if self.layout is not None else ()
        return (*(C.shaft_label(s) for s in C.SHAFT_KEYS), *spots)

    def spot_labels(self) -> tuple[str, ...]:
        """Pointer names of the episode's free table spots (the targets of ``place``)."""
        return tuple(self.layout.table_spots) if self.layout is not None else ()

    def cell(self) -> Cell:
        """This episode's cell as data (`skillpoint.cell.Cell`): what a real cell writes in its cell file.

        The part table, the three shafts, the episode's table spots, the plate and table heights, home,
        workspace and travel height, and which part stacks under which.
        """
        assert self.layout is not None, "call reset() first"
        from skillpoint.control import TRAVEL_Z

        parts = {
            C.PARTS[k].label: PartGeometry(
                C.PARTS[k].label,
                C.PARTS[k].tip_radius,
                C.PARTS[k].height,
                C.HUB_RADIUS,
                rim_height_m=C.GEAR_THICKNESS if C.PARTS[k].teeth else 0.0,
            )
            for k in self.task.gears
        }
        shafts = {
            C.shaft_label(k): Shaft(
                C.shaft_label(k), tuple(P.shaft_xy(k).tolist()), C.SHAFT_RADIUS, float(self.shaft_tip(k)[2])
            )
            for k in C.SHAFT_KEYS
        }
        return Cell(
            name=f"sim:{self.task.name}",
            parts=parts,
            shafts=shafts,
            spots={label: (float(x), float(y)) for label, (x, y) in self.layout.table_spots.items()},
            table_z_m=0.0,
            base_z_m=C.PLATE_TOP_Z,
            home_pose=tuple(float(v) for v in C.HOME_POSE),
            workspace_low=C.WORKSPACE_LOW,
            workspace_high=C.WORKSPACE_HIGH,
            travel_z_m=TRAVEL_Z,
            max_part_z_m=0.08,
            work_area_m=(-C.TABLE_HALF[0], -C.TABLE_HALF[1], C.TABLE_HALF[0], C.TABLE_HALF[1]),
            stack_levels=dict(self.stack_order()),
            camera=self.rgbd.camera(self.camera_model(C.SCENE_CAMERA)),
            camera_noise=self.config.camera.noise,
        )

    def table_spots(self) -> dict[str, np.ndarray]:
        """Spot label -> (3,) its point on the table (z = 0); none without spots (privileged: `SimTruth`)."""
        assert self.layout is not None, "call reset() first"
        return {label: np.array([x, y, 0.0]) for label, (x, y) in self.layout.table_spots.items()}
