"""Build the assembly cell with `mujoco.MjSpec`.

Table, base plate with three shafts, spur gears with bores, an optional distractor, a floating
parallel-jaw gripper with a wrist force/torque sensor, and the cameras.

Contact modelling (MuJoCo's documentation on contacts and solver parameters; docs/ARCHITECTURE.md):
the gear bore is a ring of boxes around a capsule shaft, whose rounded tip is the lead-in chamfer.
Every physics parameter (timestep, contact stiffness, friction per surface, actuator gains and force
limits, the bore clearance) is in the block below, once, with its unit and why it has its value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from skillpoint.sim import constants as C
from skillpoint.sim.gears import gear_visual_mesh, ring_of_boxes, tube_mesh

# --- physics: every contact and actuator parameter, with its unit and the reason for its value ----

TIMESTEP_S = 0.002
"""Physics step, s: 500 Hz, 50 substeps per 10 Hz control step; stable for 1-2 cm parts at these gains."""
CONTACT_SOLREF = (0.004, 1.0)
"""(time constant s, damping ratio) of every contact: stiffer than MuJoCo's default 0.02 s, so a resting
gear sinks ~0.05 mm instead of ~0.3 mm (the size of the clearance); at least 2x the timestep."""
IMPRATIO = 10.0
"""Elliptic friction-cone impedance ratio (with `implicitfast`): closed grasps do not slip."""
CLEARANCE_M = 0.0005
"""Radial clearance between gear bore and shaft, m (IndustReal's 10 mm bore on a 9 mm shaft)."""
FRICTION = {
    "table": 0.7,  # parts lying on the table stay where they are put
    "plate": 0.6,
    "shaft": 0.15,  # smooth: a bore guided by the rounded tip slides down instead of wedging
    "gear": 0.8,  # bore ring and disc
    "palm": 0.8,
    "finger_v": 0.3,  # V-jaw faces: below tan(35 deg) = 0.7, so a hub closed on off-centre slides into
    # the V instead of sticking; four contacts at this friction still hold a gear many times its weight
    "finger_plate": 1.0,  # the finger's flat back plate
    "distractor": 0.8,
}
"""Sliding friction per surface (MuJoCo's first friction coefficient; torsional 0.005, rolling 1e-4)."""
PRIORITY = {"table": 1, "plate": 1, "shaft": 2, "finger": 3}
"""Geom priority: a contact takes the friction of the higher-priority geom (the finger's, the shaft's)."""
ARM_KP = {"x": 1500.0, "y": 1500.0, "z": 1500.0, "yaw": 8.0}
"""Position gains of the floating gripper, N/m (and N m/rad for yaw), critically damped: a 2 cm step
settles within one 0.1 s control step."""
ARM_FORCE_N = 40.0
"""Force limit of the x/y/z actuators, N: enough to carry and push a gear, small enough that a
collision with the plate does not blow up the contact."""
ARM_TORQUE_NM = 2.0
"""Torque limit of the yaw actuator, N m."""
FINGER_KP = 1000.0
"""Position gain of each finger, N/m."""
FINGER_FORCE_N = 12.0
"""Grip force limit per finger, N: holds the heaviest gear (36 g) with margin, without crushing
through the hub's contact."""
FINGER_DAMPING = 2.0
"""Finger joint damping, N s/m: the jaws close in ~4 control steps without bouncing off the hub."""


@dataclass(frozen=True)
class SceneConfig:
    """What the compiled model contains (episode-level variation is applied later, at reset).

    Attributes:
        gears: which gear types exist in the model (keys of `constants.GEARS`).
        clearance_m: radial clearance between bore and shaft.
        distractor: add a spacer block that is not part of the task.
        scene_size: (width, height) of the VLM scene camera images.
        policy_size: (width, height) of the policy cameras (wrist, front, side).
        table_spots: how many table spot markings the model holds (a tape square with its letter
            each, moved onto the episode's spots at reset).
    """

    gears: tuple[str, ...] = ("small", "medium", "large")
    clearance_m: float = CLEARANCE_M
    distractor: bool = False
    scene_size: tuple[int, int] = (512, 512)
    policy_size: tuple[int, int] = (96, 96)
    table_spots: int = 0

    def __post_init__(self) -> None:
        unknown = [g for g in self.gears if g not in C.PARTS]
        if unknown or not self.gears:
            raise ValueError(f"gears must be a non-empty subset of {list(C.PARTS)}, got {list(self.gears)}")
        if len(set(self.gears)) != len(self.gears):
            raise ValueError(f"gears must not repeat, got {list(self.gears)}")
        if not 0.0001 <= self.clearance_m <= 0.004:
            raise ValueError(f"clearance_m must be in [0.0001, 0.004] m, got {self.clearance_m}")
        for name, size in (("scene_size", self.scene_size), ("policy_size", self.policy_size)):
            if min(size) < 16 or max(size) > 2048:
                raise ValueError(f"{name} must be within 16..2048 pixels, got {size}")


@dataclass(frozen=True)
class CameraSpec:
    """A fixed camera: position, the point it looks at, vertical field of view."""

    name: str
    pos: tuple[float, float, float]
    target: tuple[float, float, float]
    fovy_deg: float


FIXED_CAMERAS: tuple[CameraSpec, ...] = (
    CameraSpec(C.SCENE_CAMERA, (0.0, -0.50, 0.50), (0.0, -0.03, 0.0), 40.0),
    CameraSpec("front", (0.0, -0.50, 0.26), (0.0, 0.0, 0.02), 52.0),
    CameraSpec("side", (0.52, -0.04, 0.28), (0.0, 0.0, 0.02), 52.0),
)
# The wrist camera sits on a bracket 8 cm behind the fingers, so it looks past a held gear at what is
# below the fingertips (in the gripper frame, whose origin is the tool centre point).
WRIST_CAMERA = CameraSpec("wrist", (-0.10, 0.0, 0.04), (0.0, 0.0, -0.06), 70.0)


def look_at_quat(pos: tuple[float, float, float], target: tuple[float, float, float]) -> np.ndarray:
    """Quaternion (w, x, y, z) of a MuJoCo camera at ``pos`` looking at ``target`` with world +z up."""
    fwd = np.asarray(target, float) - np.asarray(pos, float)
    fwd /= np.linalg.norm(fwd)
    up_hint = np.array([0.0, 0.0, 1.0]) if abs(fwd[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
    right = np.cross(fwd, up_hint)
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    mat = np.stack([right, up, -fwd], axis=1)  # columns: camera x, y, z in the world
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, mat.reshape(-1))
    return quat


def _contact(geom: mujoco.MjsGeom, friction: float, priority: int = 0, condim: int = 3) -> None:
    geom.friction = [friction, 0.005, 0.0001]
    geom.priority = priority
    geom.condim = condim
    geom.solref = list(CONTACT_SOLREF)
    geom.group = C.GROUP_COLLISION


def _visual(
    geom: mujoco.MjsGeom, group: int, rgba: tuple[float, ...] | None = None, material: str = ""
) -> None:
    geom.contype = 0
    geom.conaffinity = 0
    geom.group = group
    if rgba is not None:
        geom.rgba = list(rgba)
    if material:
        geom.material = material


def _assets(spec: mujoco.MjSpec) -> None:
    spec.add_texture(
        name="floor_tex",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        width=256,
        height=256,
        rgb1=[0.30, 0.32, 0.35],
        rgb2=[0.26, 0.28, 0.31],
    )
    floor = spec.add_material(name="floor", texrepeat=[8, 8], reflectance=0.0)
    floor.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "floor_tex"
    spec.add_material(name="table", rgba=[0.60, 0.61, 0.62, 1], specular=0.1, shininess=0.1)
    spec.add_material(name="plate", rgba=[0.42, 0.44, 0.47, 1], specular=0.5, shininess=0.5)
    spec.add_material(name="steel", rgba=[0.82, 0.83, 0.85, 1], specular=0.9, shininess=0.9, reflectance=0.1)
    spec.add_material(name="gripper_dark", rgba=[0.15, 0.15, 0.17, 1], specular=0.3)
    spec.add_material(name="gripper_light", rgba=[0.70, 0.71, 0.73, 1], specular=0.5)
    spec.add_material(name="backdrop", rgba=[0.62, 0.63, 0.64, 1], specular=0.0)
    spec.add_material(name="tape", rgba=[0.95, 0.78, 0.12, 1], specular=0.1)
    spec.add_material(name="ink", rgba=[0.08, 0.08, 0.10, 1], specular=0.0)
    for key in C.PARTS:
        spec.add_material(name=f"gear_{key}", rgba=list(C.PARTS[key].rgba), specular=0.4, shininess=0.4)


def _add_fixture(spec: mujoco.MjSpec) -> None:
    world = spec.worldbody
    floor = world.add_geom(
        name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.1], pos=[0, 0, -0.75]
    )
    _visual(floor, C.GROUP_FIXTURE, material="floor")

    tx, ty, tz = C.TABLE_HALF
    table = world.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_BOX, size=[tx, ty, tz], pos=[0, 0, -tz])
    _contact(table, friction=FRICTION["table"], priority=PRIORITY["table"])
    table_vis = world.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[tx, ty, tz], pos=[0, 0, -tz])
    _visual(table_vis, C.GROUP_FIXTURE, material="table")
    for sx in (-1, 1):
        for sy in (-1, 1):
            leg = world.add_geom(
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=[0.02, 0.02, 0.365],
                pos=[sx * (tx - 0.03), sy * (ty - 0.03), -0.405],
            )
            _visual(leg, C.GROUP_FIXTURE, material="gripper_dark")

    px, py = C.PLATE_CENTER_XY
    hx, hy, hz = C.PLATE_HALF
    plate = world.add_geom(name="plate", type=mujoco.mjtGeom.mjGEOM_BOX, size=[hx, hy, hz], pos=[px, py, hz])
    _contact(plate, friction=FRICTION["plate"], priority=PRIORITY["plate"])
    plate_vis = world.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[hx, hy, hz], pos=[px, py, hz])
    _visual(plate_vis, C.GROUP_FIXTURE, material="plate")
    for sx in (-1, 1):  # bolt heads in the plate's corners, for looks
        for sy in (-1, 1):
            bolt = world.add_geom(
                type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                size=[0.004, 0.001],
                pos=[px + sx * (hx - 0.01), py + sy * (hy - 0.01), C.PLATE_TOP_Z + 0.001],
            )
            _visual(bolt, C.GROUP_FIXTURE, material="steel")

    r = C.SHAFT_RADIUS
    for key, x in zip(C.SHAFT_KEYS, C.SHAFT_X, strict=True):
        fromto = [x, C.SHAFT_Y, C.PLATE_TOP_Z - 0.003, x, C.SHAFT_Y, C.PLATE_TOP_Z + C.SHAFT_HEIGHT - r]
        shaft = world.add_geom(
            name=f"shaft_{key}", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[r, 0, 0], fromto=fromto
        )
        _contact(shaft, friction=FRICTION["shaft"], priority=PRIORITY["shaft"])
        shaft_vis = world.add_geom(
            name=C.shaft_visual(key), type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[r, 0, 0], fromto=fromto
        )
        _visual(shaft_vis, C.GROUP_FIXTURE, material="steel")
        collar = world.add_geom(
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[r + 0.003, 0.0005],
            pos=[x, C.SHAFT_Y, C.PLATE_TOP_Z + 0.0005],
        )
        _visual(collar, C.GROUP_FIXTURE, material="steel")
        world.add_site(
            name=C.shaft_site(key), pos=[x, C.SHAFT_Y, C.PLATE_TOP_Z + C.SHAFT_HEIGHT], size=[0.002, 0, 0]
        )

    backdrop = world.add_geom(
        name="backdrop", type=mujoco.mjtGeom.mjGEOM_BOX, size=[1.5, 1.5, 0.001], pos=[0, 0, -0.0011]
    )
    _visual(backdrop, C.GROUP_BACKDROP, material="backdrop")


SPOT_GLYPHS: dict[str, tuple[str, ...]] = {
    "A": ("01110", "10001", "10001", "11111", "10001", "10001", "10001"),
    "B": ("11110", "10001", "10001", "11110", "10001", "10001", "11110"),
    "C": ("01111", "10000", "10000", "10000", "10000", "10000", "01111"),
}
"""5x7 glyphs of the spot letters, top row first (as read from the scene camera, which looks at +y)."""


def _add_spot_markings(spec: mujoco.MjSpec, count: int) -> None:
    """``count`` table spot markings: a tape square with its letter printed inside.

    Each is on its own joint-less body, parked below the table until reset moves it onto the episode's
    spot. Visual only, and flatter than anything the depth image splits off: a real cell's tape.
    """
    from skillpoint.sim.tasks import SPOT_NAMES

    half, tape, thick, px = C.SPOT_SQUARE_M / 2, C.SPOT_TAPE_M / 2, C.SPOT_TAPE_THICK_M / 2, C.SPOT_GLYPH_PX_M
    for i in range(count):
        body = spec.worldbody.add_body(name=C.spot_body(i), pos=[0.0, 0.0, -1.0])
        for x, y, sx, sy in (
            (0, half - tape, half, tape),
            (0, tape - half, half, tape),
            (half - tape, 0, tape, half),
            (tape - half, 0, tape, half),
        ):
            edge = body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[sx, sy, thick], pos=[x, y, thick])
            _visual(edge, C.GROUP_FIXTURE, material="tape")
        for r, row in enumerate(SPOT_GLYPHS[SPOT_NAMES[i]]):
            for c, ink in enumerate(row):
                if ink == "1":
                    cell = body.add_geom(
                        type=mujoco.mjtGeom.mjGEOM_BOX,
                        size=[px / 2, px / 2, thick],
                        pos=[(c - 2) * px, (3 - r) * px, thick],
                    )
                    _visual(cell, C.GROUP_FIXTURE, material="ink")


def _annulus_inertia(mass: float, r_in: float, r_out: float, height: float) -> tuple[float, float, float]:
    ixx = mass * (3 * (r_in**2 + r_out**2) + height**2) / 12.0
    izz = mass * (r_in**2 + r_out**2) / 2.0
    return ixx, ixx, izz


def _box_ring(body: mujoco.MjsBody, name: str, pieces: list) -> None:
    """Collision boxes ``<body>_<name><i>`` of a part, one per `gears.BoxPiece`."""
    for i, piece in enumerate(pieces):
        g = body.add_geom(
            name=f"{body.name}_{name}{i}", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(piece.half)
        )
        g.pos, g.quat = list(piece.pos), list(piece.quat)
        _contact(g, friction=FRICTION["gear"])


def _mesh_visual(
    spec: mujoco.MjSpec, body: mujoco.MjsBody, name: str, mesh: tuple[np.ndarray, np.ndarray], material: str
) -> None:
    """A visual mesh geom ``<body>_<name>`` of a part.

    Its mesh asset is ``<body>_mesh`` for the main visual (``name == "visual"``), else
    ``<body>_<name>_mesh``: the names the model always had.
    """
    verts, faces = mesh
    mesh_name = f"{body.name}_{name}_mesh" if name != "visual" else f"{body.name}_mesh"
    spec.add_mesh(name=mesh_name, uservert=verts.reshape(-1).tolist(), userface=faces.reshape(-1).tolist())
    geom = body.add_geom(name=f"{body.name}_{name}", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh_name)
    _visual(geom, C.GROUP_PARTS, material=material)


def _add_gear(spec: mujoco.MjSpec, gear: C.GearSpec, bore_radius: float, index: int) -> None:
    """A part with a bore on a free joint: a toothed gear with its hub, or (``teeth == 0``) a plain ring.

    A gear collides through its bore ring and disc ring of boxes; the spacer ring through one ring of
    boxes from the bore to its outer radius.
    """
    # Parked off the table until reset() places it; a free joint per part.
    body = spec.worldbody.add_body(name=C.gear_body(gear.key), pos=[0.5 + 0.1 * index, 0.5, 0.05])
    body.add_freejoint(name=f"{C.gear_body(gear.key)}_free")
    body.explicitinertial = True
    body.mass = gear.mass
    material = f"gear_{gear.key}"
    if gear.teeth == 0:
        body.ipos = [0, 0, gear.height / 2]
        body.inertia = list(_annulus_inertia(gear.mass, bore_radius, gear.tip_radius, gear.height))
        _box_ring(body, "bore", ring_of_boxes(bore_radius, gear.tip_radius, 16, 0.0, gear.height))
        _mesh_visual(
            spec, body, "visual", tube_mesh(gear.tip_radius, bore_radius, 0.0, gear.height), material
        )
    else:
        body.ipos = [0, 0, gear.height * 0.35]
        body.inertia = list(_annulus_inertia(gear.mass, bore_radius, gear.root_radius, gear.height))
        _box_ring(body, "bore", ring_of_boxes(bore_radius, C.HUB_RADIUS, 16, 0.0005, gear.height))
        n_disc = 10 if gear.root_radius > 0.02 else 8
        disc = ring_of_boxes(
            C.HUB_RADIUS - 0.001, gear.root_radius, n_disc, 0.0, C.GEAR_THICKNESS, phase=math.pi / n_disc
        )
        _box_ring(body, "disc", disc)
        teeth = gear_visual_mesh(gear.tip_radius, gear.root_radius, gear.teeth, bore_radius, C.GEAR_THICKNESS)
        _mesh_visual(spec, body, "visual", teeth, material)
        hub = tube_mesh(C.HUB_RADIUS, bore_radius, C.GEAR_THICKNESS - 0.0005, gear.height)
        _mesh_visual(spec, body, "hub", hub, material)
    body.add_site(name=f"{body.name}_top", pos=[0, 0, gear.height], size=[0.002, 0, 0])


def _add_distractor(spec: mujoco.MjSpec) -> None:
    body = spec.worldbody.add_body(name="distractor", pos=[0.6, 0.6, 0.05])
    body.add_freejoint(name="distractor_free")
    hx, hy, hz = C.DISTRACTOR_HALF
    g = body.add_geom(
        name="distractor_box", type=mujoco.mjtGeom.mjGEOM_BOX, size=[hx, hy, hz], pos=[0, 0, hz], mass=0.02
    )
    _contact(g, friction=FRICTION["distractor"])
    vis = body.add_geom(
        type=mujoco.mjtGeom.mjGEOM_BOX, size=[hx, hy, hz], pos=[0, 0, hz], rgba=[0.95, 0.75, 0.1, 1]
    )
    _visual(vis, C.GROUP_CLUTTER)
    vis.mass = 0


def _box_pair(
    body: mujoco.MjsBody,
    name: str,
    size: list[float],
    pos: list[float],
    *,
    mass: float,
    friction: float,
    material: str,
    priority: int = 0,
    condim: int = 3,
    quat: list[float] | None = None,
) -> mujoco.MjsGeom:
    """A collision box and its visual twin (the same box, drawn with ``material``) on ``body``.

    The collision box carries the name, the mass and the contact parameters; the twin has no contacts
    and sits in the gripper's visual group.
    """
    placement = {"type": mujoco.mjtGeom.mjGEOM_BOX, "size": size, "pos": pos}
    if quat is not None:
        placement["quat"] = quat
    box = body.add_geom(name=name, **placement, mass=mass)
    _contact(box, friction=friction, priority=priority, condim=condim)
    _visual(body.add_geom(**placement), C.GROUP_GRIPPER, material=material)
    return box


def _add_gripper(spec: mujoco.MjSpec) -> None:
    lo, hi = C.WORKSPACE_LOW, C.WORKSPACE_HIGH
    base = spec.worldbody.add_body(name="gripper", pos=[0, 0, 0], gravcomp=1.0)
    for name, axis, rng in (
        ("gripper_x", [1, 0, 0], [lo[0] - 0.01, hi[0] + 0.01]),
        ("gripper_y", [0, 1, 0], [lo[1] - 0.01, hi[1] + 0.01]),
        ("gripper_z", [0, 0, 1], [0.0, hi[2] + 0.01]),
    ):
        base.add_joint(name=name, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=axis, range=rng, armature=0.05)
    base.add_joint(
        name="gripper_yaw",
        type=mujoco.mjtJoint.mjJNT_HINGE,
        axis=[0, 0, 1],
        range=[-3.2, 3.2],
        armature=0.002,
    )
    base.explicitinertial = True
    base.mass, base.inertia = 0.6, [0.002, 0.002, 0.002]
    base.add_site(name=C.TCP_SITE, pos=[0, 0, 0], size=[0.003, 0, 0])

    # Joint-less body between wrist and fingers: the force/torque sensor measures what passes through it.
    ft = base.add_body(name="ft_body", pos=[0, 0, 0.06], gravcomp=1.0)
    ft.add_site(name=C.FT_SITE, pos=[0, 0, 0], size=[0.004, 0, 0])
    wrist = ft.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.018, 0.012], pos=[0, 0, 0.012], mass=0.1)
    _visual(wrist, C.GROUP_GRIPPER, material="gripper_dark")
    flange = ft.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.026, 0.03], pos=[0, 0, 0.054], mass=0.1)
    _visual(flange, C.GROUP_GRIPPER, material="gripper_light")

    _box_pair(
        ft,
        "palm",
        [0.014, 0.034, 0.011],
        [0, 0, -0.015],
        mass=0.15,
        friction=FRICTION["palm"],
        material="gripper_dark",
    )
    # Camera bracket from the palm back to the wrist camera.
    cam_local = np.asarray(WRIST_CAMERA.pos) - np.array([0, 0, 0.06])
    bracket = ft.add_geom(
        type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        size=[0.003, 0, 0],
        fromto=[-0.012, 0, -0.01, *cam_local],
        mass=0.01,
    )
    _visual(bracket, C.GROUP_GRIPPER, material="gripper_light")
    cam_box = ft.add_geom(
        type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.008, 0.012, 0.008], pos=list(cam_local), mass=0.02
    )
    _visual(cam_box, C.GROUP_GRIPPER, material="gripper_dark")
    ft.add_camera(
        name=WRIST_CAMERA.name,
        pos=list(cam_local + np.array([0.006, 0, -0.006])),
        quat=list(
            look_at_quat(tuple(cam_local), tuple(np.asarray(WRIST_CAMERA.target) - np.array([0, 0, 0.06])))
        ),
        fovy=WRIST_CAMERA.fovy_deg,
    )

    fx, fy, fz = C.FINGER_HALF
    for side, sign in (("left", 1.0), ("right", -1.0)):
        # Finger frame at the palm's bottom on the centre line; its joint slides it outwards.
        finger = ft.add_body(name=f"finger_{side}_body", pos=[0, 0, -0.026], gravcomp=1.0)
        finger.add_joint(
            name=f"finger_{side}",
            type=mujoco.mjtJoint.mjJNT_SLIDE,
            axis=[0, sign, 0],
            range=[0.0, C.FINGER_MAX],
            armature=0.01,
            damping=FINGER_DAMPING,
        )
        # V-jaw finger: two grip faces forming a V that opens toward the other finger, each at
        # FINGER_V_ANGLE to the finger's x axis, hanging from the palm (34 mm above the TCP) to 7 mm
        # below it. A round hub closed on off-centre touches a face whose normal leans toward the V's
        # apex, and with friction below tan(angle) it slides there: the grasp centres itself along x
        # as the two fingers centre it along y. The V's edges are at the joint position, so the joint
        # value is half the opening.
        w, t, a = C.FINGER_V_HALF_WIDTH, C.FINGER_V_THICKNESS, C.FINGER_V_ANGLE
        cx = w / 2 + t / 2 * math.sin(a)  # face box centre: the face's midpoint moved t/2 behind it
        cy = w * math.tan(a) / 2 + t / 2 * math.cos(a)
        for k, sx in enumerate((-1.0, 1.0)):
            angle = -sx * sign * a
            quat = [math.cos(angle / 2), 0.0, 0.0, math.sin(angle / 2)]
            size = [w / math.cos(a) / 2, t / 2, fz]
            pos = [sx * cx, sign * cy, -fz]
            _box_pair(
                finger,
                f"pad_{side}{k}",
                size,
                pos,
                quat=quat,
                mass=0.01,
                friction=FRICTION["finger_v"],
                priority=PRIORITY["finger"],
                condim=4,
                material="steel",
            )
        plate_pos = [0, sign * (w * math.tan(a) + t + fy), -fz]
        _box_pair(
            finger,
            f"plate_{side}",
            [fx, fy, fz],
            plate_pos,
            mass=0.03,
            friction=FRICTION["finger_plate"],
            priority=PRIORITY["finger"],
            material="gripper_light",
        )

    spec.add_exclude(bodyname1="gripper", bodyname2="ft_body")


def _add_actuators(spec: mujoco.MjSpec) -> None:
    for axis in ("x", "y", "z", "yaw"):
        a = spec.add_actuator(name=f"act_{axis}", target=f"gripper_{axis}", trntype=mujoco.mjtTrn.mjTRN_JOINT)
        a.set_to_position(kp=ARM_KP[axis], dampratio=1.0)
        limit = ARM_TORQUE_NM if axis == "yaw" else ARM_FORCE_N
        a.forcerange = [-limit, limit]
        a.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    for side in ("left", "right"):
        a = spec.add_actuator(
            name=f"act_finger_{side}", target=f"finger_{side}", trntype=mujoco.mjtTrn.mjTRN_JOINT
        )
        a.set_to_position(kp=FINGER_KP, dampratio=1.0)
        a.ctrlrange = [0.0, C.FINGER_MAX]
        a.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        a.forcerange = [-FINGER_FORCE_N, FINGER_FORCE_N]
        a.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE


def _add_sensors(spec: mujoco.MjSpec) -> None:
    for name, kind in (
        (C.FORCE_SENSOR, mujoco.mjtSensor.mjSENS_FORCE),
        (C.TORQUE_SENSOR, mujoco.mjtSensor.mjSENS_TORQUE),
    ):
        spec.add_sensor(name=name, type=kind, objtype=mujoco.mjtObj.mjOBJ_SITE, objname=C.FT_SITE)


def _add_lights_and_cameras(spec: mujoco.MjSpec, config: SceneConfig) -> None:
    world = spec.worldbody
    world.add_light(
        name="key",
        pos=[0.1, -0.15, 1.2],
        dir=[-0.1, 0.15, -1.0],
        diffuse=[0.65, 0.65, 0.63],
        specular=[0.2, 0.2, 0.2],
        castshadow=True,
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
    )
    world.add_light(
        name="fill",
        pos=[-0.5, 0.2, 1.0],
        dir=[0.4, -0.1, -1.0],
        diffuse=[0.22, 0.22, 0.24],
        specular=[0, 0, 0],
        castshadow=False,
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
    )
    for cam in FIXED_CAMERAS:
        world.add_camera(
            name=cam.name, pos=list(cam.pos), quat=list(look_at_quat(cam.pos, cam.target)), fovy=cam.fovy_deg
        )
    spec.visual.headlight.ambient = [0.22, 0.22, 0.22]
    spec.visual.headlight.diffuse = [0.18, 0.18, 0.18]
    spec.visual.headlight.specular = [0.0, 0.0, 0.0]
    spec.visual.global_.offwidth = max(config.scene_size[0], config.policy_size[0], 640)
    spec.visual.global_.offheight = max(config.scene_size[1], config.policy_size[1], 480)
    spec.visual.quality.shadowsize = 2048
    # The floor plane would make the model's extent metres wide; pin it to the work cell so the
    # directional shadow map (which covers +-shadowclip * extent) resolves millimetre parts.
    spec.stat.extent = 0.6
    spec.stat.center = [0.0, 0.0, 0.05]
    spec.visual.map.shadowclip = 1.5  # smaller values show shadow acne on the table at some light angles


def _hide_sites(spec: mujoco.MjSpec) -> None:
    for site in spec.sites:
        site.group = C.GROUP_COLLISION


def build_spec(config: SceneConfig) -> mujoco.MjSpec:
    """The assembly cell as an editable `MjSpec`."""
    spec = mujoco.MjSpec()
    spec.modelname = "skillpoint_gear_assembly"
    spec.compiler.degree = False  # joint ranges in radians (camera fovy stays in degrees)
    spec.option.timestep = TIMESTEP_S
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = IMPRATIO
    spec.option.noslip_iterations = 0
    _assets(spec)
    _add_fixture(spec)
    bore = C.SHAFT_RADIUS + config.clearance_m
    for i, key in enumerate(config.gears):
        _add_gear(spec, C.PARTS[key], bore, i)
    if config.distractor:
        _add_distractor(spec)
    if config.table_spots:
        _add_spot_markings(spec, config.table_spots)
    _add_gripper(spec)
    _add_actuators(spec)
    _add_sensors(spec)
    _add_lights_and_cameras(spec, config)
    _hide_sites(spec)
    return spec


def build_model(config: SceneConfig | None = None) -> mujoco.MjModel:
    """Compile the assembly cell."""
    return build_spec(config or SceneConfig()).compile()
