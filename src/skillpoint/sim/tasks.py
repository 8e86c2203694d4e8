"""Named task variants and the per-episode variation drawn from the seed.

A task variant fixes what the model contains (which gears, a distractor or not) and how goals are
assigned; `sample_layout` draws one episode: initial gear poses on the table (no overlap, reachable),
the goal assignment (which gear goes on which shaft), colour and lighting jitter, the distractor's pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from skillpoint.sim import constants as C

INSTRUCTION = "Assemble the gears onto the shafts of the base plate as shown in the goal image."


@dataclass(frozen=True)
class TaskSpec:
    """One named task variant.

    Attributes:
        name: registry name, e.g. ``gear-3``.
        description: one line for `skillpoint tasks`.
        gears: gear keys in the scene (all of them are to be assembled).
        shuffled: draw the gear -> shaft assignment from the seed; otherwise the canonical one.
        distractor: put a spacer block on the table that is not part of the task.
    """

    name: str
    description: str
    gears: tuple[str, ...]
    shuffled: bool = False
    distractor: bool = False

    def canonical_assignment(self) -> dict[str, str]:
        """Gear key -> shaft key: small/medium/large on left/middle/right; a single gear on the middle."""
        if len(self.gears) == 1:
            return {self.gears[0]: "middle"}
        order = [k for k in C.GEARS if k in self.gears]
        shafts = C.SHAFT_KEYS if len(order) == 3 else ("left", "right")
        return dict(zip(order, shafts, strict=True))


TASKS: dict[str, TaskSpec] = {
    "gear-1": TaskSpec("gear-1", "one medium gear onto the middle shaft", ("medium",)),
    "gear-2": TaskSpec("gear-2", "small and large gear onto the left and right shafts", ("small", "large")),
    "gear-3": TaskSpec(
        "gear-3", "three gears, small/medium/large onto left/middle/right", ("small", "medium", "large")
    ),
    "gear-3-shuffled": TaskSpec(
        "gear-3-shuffled",
        "three gears, the gear -> shaft assignment drawn per episode",
        ("small", "medium", "large"),
        shuffled=True,
    ),
    "gear-3-distractor": TaskSpec(
        "gear-3-distractor",
        "gear-3-shuffled with a spacer block on the table that is not part of the task",
        ("small", "medium", "large"),
        shuffled=True,
        distractor=True,
    ),
}


def get_task(name: str) -> TaskSpec:
    """Look up a task variant; the error lists the valid names."""
    try:
        return TASKS[name]
    except KeyError:
        raise KeyError(f"unknown task {name!r}; valid: {', '.join(TASKS)}") from None


@dataclass(frozen=True)
class EpisodeLayout:
    """Everything that varies between episodes of one task.

    Attributes:
        gear_poses: gear key -> (x, y, yaw) on the table.
        assignment: gear key -> goal shaft key.
        colours: gear key -> RGBA after jitter.
        light_scale: multiplier on the key light's diffuse intensity.
        light_dir: direction of the key light.
        distractor_pose: (x, y, yaw) of the spacer block, or None.
        object_order: gear keys from left to right in the object image.
    """

    gear_poses: dict[str, tuple[float, float, float]]
    assignment: dict[str, str]
    colours: dict[str, tuple[float, float, float, float]]
    light_scale: float
    light_dir: tuple[float, float, float]
    distractor_pose: tuple[float, float, float] | None
    object_order: tuple[str, ...]


def _footprint(key: str) -> float:
    return C.GEARS[key].tip_radius if key in C.GEARS else math.hypot(*C.DISTRACTOR_HALF[:2])


def sample_layout(task: TaskSpec, rng: np.random.Generator, max_tries: int = 1000) -> EpisodeLayout:
    """Draw one episode's variation.

    Gears (and the distractor) are placed by rejection sampling in the spawn area in front of the base
    plate, at least 15 mm apart rim to rim, so the gripper's fingers fit between them.
    """
    items = list(task.gears) + (["distractor"] if task.distractor else [])
    placed: dict[str, tuple[float, float, float]] = {}
    lo, hi = np.asarray(C.SPAWN_LOW), np.asarray(C.SPAWN_HIGH)
    for key in items:
        r = _footprint(key)
        for _ in range(max_tries):
            x, y = rng.uniform(lo + r, hi - r)
            if all(
                math.hypot(x - px, y - py) > r + _footprint(k) + 0.015 for k, (px, py, _) in placed.items()
            ):
                placed[key] = (float(x), float(y), float(rng.uniform(-math.pi, math.pi)))
                break
        else:  # pragma: no cover - the spawn area is far larger than three gears
            raise RuntimeError(f"could not place {key} without overlap in {max_tries} tries")

    if task.shuffled:
        shafts = list(rng.permutation(C.SHAFT_KEYS))[: len(task.gears)]
        assignment = dict(zip(task.gears, shafts, strict=True))
    else:
        assignment = task.canonical_assignment()

    colours = {}
    for key in task.gears:
        base = np.asarray(C.GEARS[key].rgba[:3])
        rgb = np.clip(base + rng.uniform(-0.06, 0.06, 3), 0.0, 1.0)
        colours[key] = (*map(float, rgb), 1.0)
    d = np.array([-0.1, 0.15, -1.0]) + rng.uniform(-0.12, 0.12, 3) * np.array([1, 1, 0])
    d /= np.linalg.norm(d)
    return EpisodeLayout(
        gear_poses={k: placed[k] for k in task.gears},
        assignment=assignment,
        colours=colours,
        light_scale=float(rng.uniform(0.8, 1.15)),
        light_dir=tuple(map(float, d)),
        distractor_pose=placed.get("distractor"),
        object_order=tuple(rng.permutation(task.gears)),
    )
