"""Disturbances: the world changes under the robot between the loop's iterations.

`disturb` is one privileged event, drawn from a generator: a gear on a shaft is knocked off onto a
free place on the table, or a gear on the table is moved to another free place (teleported upright and
settled by `GearAssemblyEnv.set_gear_pose`, never while held). It returns one line saying what
happened, naming the gear. `DisturbSchedule` decides, from its own seed, at which iteration of an
episode the event comes; a runner calls ``schedule.maybe(env, iteration)`` between iterations.

A free place on the table (`free_table_pose`) is in the spawn area (in front of the plate, in the
scene camera's view), 15 mm rim to rim from every other gear and from the distractor, clear of the
episode's named table spots (so that they stay free for ``place``) and of the gripper.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from skillpoint.errors import ConfigError
from skillpoint.sim import constants as C
from skillpoint.sim import predicates as P
from skillpoint.sim.env import GearAssemblyEnv

PART_GAP_M = 0.015
"""Rim-to-rim distance a disturbed gear keeps from every other part, m (the fingers fit between)."""
MOVE_MIN_M = 0.03
"""A moved table gear lands at least this far from where it was, m."""
GRIPPER_CLEARANCE_M = C.GEARS["large"].tip_radius + 0.01
"""A disturbed gear lands at least its radius plus this from the gripper's axis (whatever it holds), m."""
DISTURB_STREAM = 0xD157
"""Mixed into a schedule's seed, so its draws are not those of the env's layout with the same seed."""
FIRST_ITERATION = C.DISTURB_FIRST_ITERATION
LAST_ITERATION = C.DISTURB_LAST_ITERATION
MAX_EVENTS = C.DISTURB_MAX_EVENTS


def _clear_of(xy: np.ndarray, centre: np.ndarray, distance_m: float) -> bool:
    return bool(np.linalg.norm(xy - centre[:2]) >= distance_m)


def free_table_pose(
    env: GearAssemblyEnv, gear: str, rng: np.random.Generator, max_tries: int = 500
) -> tuple[float, float, float] | None:
    """A free (x, y, yaw) on the table for ``gear`` (see the module docstring), or None if none found.

    Args:
        env: the environment, read now.
        gear: the gear to put there (it is not an obstacle to itself).
        rng: where the candidates are drawn from (uniformly, rejection sampling).
        max_tries: candidates to draw before giving up.
    """
    assert env.layout is not None, "call reset() first"
    r = C.PARTS[gear].footprint
    states = env.gear_states()
    others = [(st.pos, C.PARTS[k].footprint) for k, st in states.items() if k != gear]
    if env._ids.distractor_qpos is not None:
        adr = env._ids.distractor_qpos
        others.append((env.data.qpos[adr : adr + 3].copy(), math.hypot(*C.DISTRACTOR_HALF[:2])))
    spots = list(env.table_spots().values())
    tcp = env.tcp_pose()
    here = states[gear].pos
    lo, hi = np.asarray(C.SPAWN_LOW) + r, np.asarray(C.SPAWN_HIGH) - r
    for _ in range(max_tries):
        xy = rng.uniform(lo, hi)
        yaw = float(rng.uniform(-math.pi, math.pi))
        if (
            all(_clear_of(xy, pos, r + other_r + PART_GAP_M) for pos, other_r in others)
            and all(_clear_of(xy, spot, r + C.SPOT_CLEARANCE_M) for spot in spots)
            and _clear_of(xy, tcp, r + GRIPPER_CLEARANCE_M)
            and _clear_of(xy, here, MOVE_MIN_M)
        ):
            return float(xy[0]), float(xy[1]), yaw
    return None


def disturb(env: GearAssemblyEnv, rng: np.random.Generator) -> str:
    """Knock a gear off its shaft, or move a gear on the table, drawn from ``rng``; say what happened.

    The kind is drawn evenly among those possible now (a gear seated or resting on a shaft; a gear on
    the table), then the gear evenly among its candidates; held gears are never touched. The gear is
    teleported upright to a `free_table_pose` and the world settles.

    Args:
        env: the environment (changed in place).
        rng: the draws.

    Returns:
        One line, e.g. ``"the large gear was knocked off the right shaft onto the table at (0.052,
        -0.101) m"``; an empty string when there was nothing to disturb (or no free place for it).
    """
    states = env.gear_states()
    where = {k: P.gear_location(st) for k, st in states.items()}
    hidden = P.covered(states)  # a part under another one (a spacer under its gear) is not knocked off
    on_shafts = [k for k in env.task.gears if where[k].place == "shaft" and k not in hidden]
    on_table = [k for k in env.task.gears if where[k].place == "table"]
    kinds = [kind for kind, gears in (("knock", on_shafts), ("move", on_table)) if gears]
    if not kinds:
        return ""
    kind = kinds[int(rng.integers(len(kinds)))]
    candidates = on_shafts if kind == "knock" else on_table
    gear = candidates[int(rng.integers(len(candidates)))]
    pose = free_table_pose(env, gear, rng)
    if pose is None:
        return ""
    x, y, yaw = pose
    before = env.gear_states()[gear].pos
    env.set_gear_pose(gear, (x, y, 0.0), yaw)
    label = C.PARTS[gear].label
    if kind == "knock":
        shaft = C.shaft_label(str(where[gear].shaft))
        return f"the {label} was knocked off the {shaft} onto the table at ({x:.3f}, {y:.3f}) m"
    return (
        f"the {label} was moved on the table from ({before[0]:.3f}, {before[1]:.3f}) to ({x:.3f}, {y:.3f}) m"
    )


@dataclass(frozen=True)
class DisturbEvent:
    """One disturbance that happened.

    Attributes:
        iteration: the iteration index it came before.
        note: what `disturb` said.
    """

    iteration: int
    note: str


class DisturbSchedule:
    """When an episode's disturbances come: ``max_events`` distinct iterations drawn from the seed.

    The iterations are drawn uniformly from ``first_iteration..last_iteration`` (inclusive) when the
    schedule is made; the events' own draws continue the same generator. An event whose iteration
    comes when there is nothing to disturb waits for the next call.

    Args:
        seed: the episode's seed (mixed with `DISTURB_STREAM`).
        max_events: how many disturbances the episode gets (0: none).
        first_iteration: the earliest iteration index an event may come before.
        last_iteration: the latest.

    Raises:
        ConfigError: an empty range, or a negative number of events or more than iterations in it
            (`MAX_EVENTS` with the default range).
    """

    def __init__(
        self,
        seed: int,
        max_events: int = 1,
        first_iteration: int = FIRST_ITERATION,
        last_iteration: int = LAST_ITERATION,
    ) -> None:
        if not 0 <= first_iteration <= last_iteration:
            raise ConfigError(
                f"need 0 <= first_iteration <= last_iteration, got {first_iteration}..{last_iteration}"
            )
        span = last_iteration - first_iteration + 1
        if not 0 <= max_events <= span:
            raise ConfigError(
                f"disturbances per episode must be in [0, {span}] (at most one before each iteration "
                f"{first_iteration}..{last_iteration}), got {max_events}"
            )
        self.seed = seed
        self.max_events = max_events
        self.rng = np.random.default_rng((seed, DISTURB_STREAM))
        drawn = self.rng.choice(
            np.arange(first_iteration, last_iteration + 1), size=max_events, replace=False
        )
        self.iterations: tuple[int, ...] = tuple(sorted(int(i) for i in drawn))
        """The iteration indices the events are due at, ascending."""
        self.events: list[DisturbEvent] = []
        """The disturbances that happened, in order."""

    def maybe(self, env: GearAssemblyEnv, iteration: int) -> str | None:
        """Disturb ``env`` if an event is due at ``iteration`` (or overdue); its note, or None.

        Args:
            env: the environment.
            iteration: the 0-based index of the iteration about to start.
        """
        if len(self.events) >= len(self.iterations) or iteration < self.iterations[len(self.events)]:
            return None
        note = disturb(env, self.rng)
        if not note:
            return None
        self.events.append(DisturbEvent(iteration, note))
        return note
