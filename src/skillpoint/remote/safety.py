"""The server's safety layer: what a robot server does to every motion command before the robot gets it.

Enforced where the robot is (`skillpoint.remote.server.RobotServer`), so no client can bypass it:

1. **Refuse a non-finite action** (NaN or Inf): nothing moves, the request fails.
2. **Per-step limit** (LeRobot's ``max_relative_target``): the commanded translation of one step is
   at most ``max_step_m`` (its length, so the direction is kept) and the yaw at most
   ``max_step_yaw_rad``; a larger one is scaled down, logged, and reported in the step's ``info``.
3. **Workspace box**: the tool centre point the step commands (the measured pose plus the limited
   delta) is clamped into the cell's workspace box, logged and reported the same way.
4. **Watchdog**: no motion command for ``watchdog_s`` (LeKiwi's 0.5 s) makes the robot hold.
5. **Emergency stop** (``skillpoint robot stop ADDRESS``): every motion, and every reset of the
   simulated cell, is refused until ``skillpoint robot resume ADDRESS``.

Holding means no motion: the server stops commanding, and calls the driver's ``hold()`` when it has
one (a velocity-controlled arm must be told to stop; the simulator does not move between commands,
so for it holding is only recorded). An action that needs no limit reaches the robot untouched (the
same object), so a served simulator runs the very episode it runs in process. The defaults never
limit a legal action of the simulated cell (2 cm per axis is at most 3.46 cm, 0.2 rad of yaw): lower
them for a real arm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from skillpoint.errors import ConfigError

Box = tuple[tuple[float, float, float], tuple[float, float, float]]
"""(low, high) corners, world metres."""


@dataclass(frozen=True)
class SafetyConfig:
    """The server's limits (see the module docstring).

    Attributes:
        max_step_m: the longest translation one step may command, metres (LeRobot's
            max_relative_target); longer ones are scaled down to it.
        max_step_yaw_rad: the largest yaw one step may command, radians.
        watchdog_s: no motion command for this long makes the robot hold, seconds.
    """

    max_step_m: float = 0.035
    max_step_yaw_rad: float = 0.2
    watchdog_s: float = 0.5

    def __post_init__(self) -> None:
        if not 0 < self.max_step_m <= 0.2:
            raise ConfigError(f"max_step_m must be in (0, 0.2] m, got {self.max_step_m}")
        if not 0 < self.max_step_yaw_rad <= math.pi:
            raise ConfigError(f"max_step_yaw_rad must be in (0, pi] rad, got {self.max_step_yaw_rad}")
        if not 0.05 <= self.watchdog_s <= 60:
            raise ConfigError(f"watchdog_s must be in [0.05, 60] s, got {self.watchdog_s}")


class UnsafeActionError(Exception):
    """An action the server refuses outright (it holds a NaN or Inf)."""


def limit_action(
    action: np.ndarray,
    tcp: np.ndarray,
    max_delta_m: float,
    max_delta_yaw_rad: float,
    config: SafetyConfig,
    workspace: Box,
) -> tuple[np.ndarray, list[str]]:
    """The action the robot may get, and one line per limit that changed it (pure).

    Args:
        action: ``(dx, dy, dz, dyaw, grip)`` in [-1, 1] (components beyond are clipped, like the robot).
        tcp: (4,) the measured tool-centre-point pose.
        max_delta_m: metres one action component of 1.0 commands (the robot's scale).
        max_delta_yaw_rad: radians one yaw component of 1.0 commands.
        config: the limits.
        workspace: the box the commanded tool centre point must stay in.

    Returns:
        ``action`` itself when nothing was limited (so the robot gets exactly what was sent), else a
        new float64 action; and the notes (empty when nothing was limited).

    Raises:
        UnsafeActionError: the action is not finite.
    """
    raw = np.asarray(action)
    a = raw.astype(np.float64).reshape(5)
    if not np.isfinite(a).all():
        raise UnsafeActionError(f"the action {a.tolist()} holds a NaN or Inf; refused, nothing moved")
    clipped = np.clip(a, -1.0, 1.0)
    delta = clipped[:3] * max_delta_m
    yaw = float(clipped[3] * max_delta_yaw_rad)
    notes: list[str] = []
    length = float(np.linalg.norm(delta))
    if length > config.max_step_m:
        delta = delta * (config.max_step_m / length)
        notes.append(
            f"step translation {length * 1000:.1f} mm limited to {config.max_step_m * 1000:.1f} mm "
            "(max_step_m)"
        )
    if abs(yaw) > config.max_step_yaw_rad:
        notes.append(
            f"step yaw {yaw:.3f} rad limited to {config.max_step_yaw_rad:.3f} rad (max_step_yaw_rad)"
        )
        yaw = math.copysign(config.max_step_yaw_rad, yaw)
    here = np.asarray(tcp, np.float64)[:3]
    aim = here + delta
    low, high = np.asarray(workspace[0], np.float64), np.asarray(workspace[1], np.float64)
    inside = np.clip(aim, low, high)
    if np.any(inside != aim):
        delta = inside - here
        notes.append(
            f"target ({aim[0]:.3f}, {aim[1]:.3f}, {aim[2]:.3f}) m is outside the workspace "
            f"x [{low[0]:g}, {high[0]:g}], y [{low[1]:g}, {high[1]:g}], z [{low[2]:g}, {high[2]:g}]: "
            f"clamped to ({inside[0]:.3f}, {inside[1]:.3f}, {inside[2]:.3f})"
        )
    if not notes:
        return raw, notes
    limited = np.empty(5, np.float64)
    limited[:3] = np.clip(delta / max_delta_m, -1.0, 1.0)
    limited[3] = yaw / max_delta_yaw_rad
    limited[4] = clipped[4]
    return limited, notes
