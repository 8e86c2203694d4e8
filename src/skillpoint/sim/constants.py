"""Names and dimensions of the simulated assembly cell, in one place (metres, kilograms, radians).

MJCF element names are looked up once by the env; labels (``"large gear"``) are what the pointer is
asked for and what scene packs store. World frame: +x to the right as seen from the scene camera,
+y away from it, +z up; the table top is the plane z = 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

# --- table and fixture --------------------------------------------------------------------------
TABLE_HALF = (0.32, 0.26, 0.02)  # half extents of the table box; its top is z = 0
PLATE_CENTER_XY = (0.0, 0.10)
PLATE_HALF = (0.135, 0.045, 0.006)
PLATE_TOP_Z = 2 * PLATE_HALF[2]  # the base plate lies on the table

SHAFT_KEYS = ("left", "middle", "right")
SHAFT_X = (-0.08, 0.0, 0.08)
SHAFT_Y = PLATE_CENTER_XY[1]
SHAFT_RADIUS = 0.0045
SHAFT_HEIGHT = 0.020  # above the plate top, to the tip of the rounded end

# --- gears -------------------------------------------------------------------------------------
GEAR_THICKNESS = 0.008  # the toothed disc
GEAR_HEIGHT = 0.024  # disc + hub, bottom face to hub top
HUB_RADIUS = 0.009
GRASP_HEIGHT = 0.016  # tool centre point above the gear's bottom face when grasping the hub


@dataclass(frozen=True)
class GearSpec:
    """One part type that goes onto a shaft: a gear, or the plain spacer ring (``teeth == 0``).

    Attributes:
        key: short name used in MJCF names (``gear_<key>``).
        label: the name the pointer is asked for.
        tip_radius: radius to the tooth tips (a spacer: its outer radius).
        teeth: number of teeth (0: a plain ring, the spacer).
        rgba: base colour (jittered per episode).
        mass: kilograms.
        height: bottom face to top face, m (a gear: disc + hub).
        grasp_height: tool centre point above the bottom face when grasping it, m.
        keep_clear: other parts on the table stay this far plus 15 mm from its axis, rim to rim
            (`footprint`); 0: its tip radius.
    """

    key: str
    label: str
    tip_radius: float
    teeth: int
    rgba: tuple[float, float, float, float]
    mass: float
    height: float = GEAR_HEIGHT
    grasp_height: float = GRASP_HEIGHT
    keep_clear: float = 0.0

    @property
    def footprint(self) -> float:
        """Radius other parts on the table keep 15 mm clear of, m (the tip radius, or ``keep_clear``)."""
        return max(self.tip_radius, self.keep_clear)

    @property
    def root_radius(self) -> float:
        """Radius at the tooth roots (the collision disc's radius)."""
        return self.tip_radius - 0.0025


GEARS: dict[str, GearSpec] = {
    "small": GearSpec("small", "small gear", 0.016, 14, (0.86, 0.18, 0.14, 1.0), 0.012),
    "medium": GearSpec("medium", "medium gear", 0.023, 20, (0.16, 0.62, 0.26, 1.0), 0.022),
    "large": GearSpec("large", "large gear", 0.030, 26, (0.16, 0.36, 0.86, 1.0), 0.036),
}

# --- spacer ring (gear-3-stacked) ---------------------------------------------------------------
SPACER_HEIGHT = 0.010
"""Height of the spacer ring, m: a gear on it still has 10 mm of shaft in its bore (the shaft stands 20 mm
above the plate), and the fingers closing on it (tips 7 mm below the tool centre point) stay 1.5 mm
above the table."""
SPACER = GearSpec(
    "spacer",
    "spacer ring",
    HUB_RADIUS,  # the fingers hold it like a gear's hub
    0,
    (0.62, 0.30, 0.72, 1.0),
    0.006,
    height=SPACER_HEIGHT,
    grasp_height=0.0085,
    # The open fingers reach 38 mm from the axis and close with their tips 1.5 mm above the table,
    # below a neighbour's disc (8 mm): neighbours keep the clearance a large gear would need.
    keep_clear=0.030,
)
"""The spacer ring of ``gear-3-stacked``: a plain tube with the gears' bore that must go onto a shaft
before that shaft's gear."""
PARTS: dict[str, GearSpec] = {**GEARS, "spacer": SPACER}
"""Every part type that goes onto a shaft: the gears, then the spacer ring."""

# --- distractor --------------------------------------------------------------------------------
DISTRACTOR_HALF = (0.014, 0.014, 0.01)  # a square spacer block

# --- gripper -----------------------------------------------------------------------------------
FINGER_MAX = 0.0225  # each finger's travel from the centre line (max opening 45 mm)
FINGER_HALF = (0.011, 0.002, 0.0205)  # finger plate: x (width), y (thickness), z (length)
# Each finger is a V-jaw: two faces from x = -13 mm to the apex to +13 mm, at 35 degrees to the
# finger's x axis. Holding a hub (radius 9 mm) the V's edges stay 1.9 mm from the centre line.
FINGER_V_HALF_WIDTH = 0.013
FINGER_V_ANGLE = math.radians(35.0)
FINGER_V_THICKNESS = 0.003
HOME_POSE = (
    0.20,
    0.06,
    0.16,
    0.0,
)  # top-right of the scene view, clear of plate and parts  # x, y, z, yaw of the tool centre point

# Where the gripper may be driven (tool centre point). Targets outside are refused.
WORKSPACE_LOW = (-0.27, -0.22, 0.004)
WORKSPACE_HIGH = (0.27, 0.22, 0.28)

# Where gears may start on the table (in front of the base plate).
SPAWN_LOW = (-0.20, -0.17)
SPAWN_HIGH = (0.20, 0.0)

# Named free table spots (places to put a gear down), drawn per episode where no part is.
SPOT_CLEARANCE_M = GEARS["large"].tip_radius + 0.015
"""How far a table spot's centre stays from the rim of every part on the table, m: room for the largest
gear (tip radius 30 mm) put down on it, with the 15 mm the fingers need between parts."""
SPOT_SPACING_M = 2 * GEARS["large"].tip_radius + 0.015
"""Least distance between two table spots, m: two large gears put down on them stay 15 mm apart."""
SPOT_SQUARE_M = 0.030
"""Side of the tape square that marks a table spot on the table, m (a real cell tapes its spots)."""
SPOT_TAPE_M = 0.003
"""Width of the tape, m."""
SPOT_TAPE_THICK_M = 0.0004
"""Thickness of the tape (and of the printed letter): far below what the depth image splits off, m."""
SPOT_GLYPH_PX_M = 0.0022
"""Side of one cell of a spot letter's 5x7 glyph, m (the letter is 11 x 15 mm, inside the square)."""


def spot_body(index: int) -> str:
    """MJCF body name of the marking of the ``index``-th table spot (A, B, C)."""
    return f"spot_marking_{index}"


# --- MJCF names --------------------------------------------------------------------------------
GRIPPER_JOINTS = ("gripper_x", "gripper_y", "gripper_z", "gripper_yaw")
FINGER_JOINTS = ("finger_left", "finger_right")
ARM_ACTUATORS = ("act_x", "act_y", "act_z", "act_yaw")
FINGER_ACTUATORS = ("act_finger_left", "act_finger_right")
FINGER_BODIES = ("finger_left_body", "finger_right_body")
TCP_SITE = "tcp"
FT_SITE = "ft_site"
FORCE_SENSOR = "wrist_force"
TORQUE_SENSOR = "wrist_torque"
SCENE_CAMERA = "scene"
POLICY_CAMERAS = ("wrist", "front", "side")


def gear_body(key: str) -> str:
    """MJCF body name of a gear."""
    return f"gear_{key}"


def shaft_site(key: str) -> str:
    """MJCF site name at the tip of a shaft."""
    return f"shaft_{key}_tip"


def shaft_visual(key: str) -> str:
    """MJCF geom name of a shaft's visual capsule (its mask in the segmentation)."""
    return f"shaft_{key}_visual"


def shaft_label(key: str) -> str:
    """Pointer label of a shaft (left/middle/right as seen from the scene camera)."""
    return f"{key} shaft"


# Geom groups (MjvOption.geomgroup): what each render shows.
GROUP_PARTS = 0  # gears (visual)
GROUP_FIXTURE = 1  # table, plate, shafts (visual)
GROUP_GRIPPER = 2  # gripper (visual)
GROUP_COLLISION = 3  # collision geoms (never rendered)
GROUP_BACKDROP = 4  # neutral background of the object image
GROUP_CLUTTER = 5  # distractor parts (visual)


# --- disturbances (`skillpoint.sim.disturb`; here so that checking a count loads no simulator) ----
DISTURB_FIRST_ITERATION = 2
"""The earliest iteration a disturbance comes before, by default: after a pick and an insert."""
DISTURB_LAST_ITERATION = 6
"""The latest, by default (the loop's default budget is 12 iterations: room to redo the work)."""
DISTURB_MAX_EVENTS = DISTURB_LAST_ITERATION - DISTURB_FIRST_ITERATION + 1
"""Most disturbances an episode can get with the default iterations (5): one per iteration at most."""
