"""Named task variants and the per-episode variation drawn from the seed.

A task variant fixes what the model contains (which gears, a distractor or not), how goals are
assigned and how the episode starts; `sample_layout` draws one episode: initial gear poses on the table
(no overlap, reachable), the goal assignment (which gear goes on which shaft), colour and lighting
jitter, the distractor's pose, and for the variants that need them gears that start seated on another
gear's goal shaft (``misplaced``), named free table spots to put a gear down on (``table_spots``), and
for ``stacked`` which gear's shaft takes the spacer ring first (`EpisodeLayout.under`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from skillpoint.sim import constants as C

INSTRUCTION = "Assemble the gears onto the shafts of the base plate as shown in the goal image."


@dataclass(frozen=True)
class TaskSpec:
    """One named task variant.

    Attributes:
        name: registry name, e.g. ``gear-3``.
        description: one line for `skillpoint tasks`.
        gears: part keys in the scene, all of them to be assembled: gears, and for ``stacked`` the
            spacer ring (``"spacer"``, last).
        shuffled: draw the gear -> shaft assignment from the seed; otherwise the canonical one.
        distractor: put a spacer block on the table that is not part of the task.
        misplaced: start with gears seated on other gears' goal shafts, drawn per episode, about half
            each: one misplaced gear whose own goal shaft is free, or two gears swapped on each other's
            goal shafts (one must be put down on the table before the other can go home).
        table_spots: how many named free table spots (``table spot A``, ...) each episode offers as
            places to put a gear down (0: none; at most ``len(SPOT_NAMES)``).
        stacked: the spacer ring must go onto one gear's goal shaft (drawn per episode) before that
            gear: the order is a real dependency (a gear inserted first blocks the spacer).
    """

    name: str
    description: str
    gears: tuple[str, ...]
    shuffled: bool = False
    distractor: bool = False
    misplaced: bool = False
    table_spots: int = 0
    stacked: bool = False

    def __post_init__(self) -> None:
        if not 0 <= self.table_spots <= len(SPOT_NAMES):
            raise ValueError(f"table_spots must be in [0, {len(SPOT_NAMES)}], got {self.table_spots}")
        if self.misplaced and len(self.gears) < 2:
            raise ValueError("a misplaced variant needs at least two gears (one on another's shaft)")
        if self.stacked != ("spacer" in self.gears) or (self.stacked and self.gears[-1] != "spacer"):
            raise ValueError("a stacked variant lists the spacer last in gears, and only it has one")

    @property
    def gear_keys(self) -> tuple[str, ...]:
        """The gears alone (``gears`` without the spacer ring)."""
        return tuple(k for k in self.gears if k != "spacer")

    def canonical_assignment(self) -> dict[str, str]:
        """Gear key -> shaft key: small/medium/large on left/middle/right; a single gear on the middle."""
        if len(self.gears) == 1:
            return {self.gears[0]: "middle"}
        order = [k for k in C.GEARS if k in self.gear_keys]
        shafts = C.SHAFT_KEYS if len(order) == 3 else ("left", "right")
        return dict(zip(order, shafts, strict=True))


SPOT_NAMES = ("A", "B", "C")
"""Letters of the named table spots, in the order `EpisodeLayout.table_spots` lists them."""


def spot_label(name: str) -> str:
    """Pointer label of a table spot (``"A"`` -> ``"table spot A"``)."""
    return f"table spot {name}"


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
    "gear-3-misplaced": TaskSpec(
        "gear-3-misplaced",
        "gear-3-shuffled starting with one gear seated on another's goal shaft, or two gears swapped "
        "(one must be put down on a free table spot first); three named table spots",
        ("small", "medium", "large"),
        shuffled=True,
        misplaced=True,
        table_spots=3,
    ),
    "gear-3-stacked": TaskSpec(
        "gear-3-stacked",
        "gear-3-shuffled with a spacer ring that must go onto one gear's shaft before that gear (drawn "
        "per episode); two named table spots",
        ("small", "medium", "large", "spacer"),
        shuffled=True,
        table_spots=2,
        stacked=True,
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
        gear_poses: gear key -> (x, y, yaw) where it starts: on the table, or for a gear in
            ``initial_shafts`` centred on that shaft.
        assignment: gear key -> goal shaft key.
        colours: gear key -> RGBA after jitter.
        light_scale: multiplier on the key light's diffuse intensity.
        light_dir: direction of the key light.
        distractor_pose: (x, y, yaw) of the spacer block, or None.
        object_order: gear keys from left to right in the object image.
        initial_shafts: gear key -> the shaft it starts seated on (only gears that start on a shaft;
            empty for every variant but ``misplaced``).
        table_spots: spot label (``table spot A``, ...) -> (x, y) of a free place on the table, in
            `SPOT_NAMES` order (empty unless the variant has ``table_spots``).
        under: lower part key -> the part that goes on top of it on the same shaft (``stacked``:
            ``{"spacer": gear}``; the spacer's goal shaft is that gear's).
    """

    gear_poses: dict[str, tuple[float, float, float]]
    assignment: dict[str, str]
    colours: dict[str, tuple[float, float, float, float]]
    light_scale: float
    light_dir: tuple[float, float, float]
    distractor_pose: tuple[float, float, float] | None
    object_order: tuple[str, ...]
    initial_shafts: dict[str, str] = field(default_factory=dict)
    table_spots: dict[str, tuple[float, float]] = field(default_factory=dict)
    under: dict[str, str] = field(default_factory=dict)


def instruction(task: TaskSpec, layout: EpisodeLayout | None) -> str:
    """The task in words: `INSTRUCTION`, plus the order the goal image cannot show (a hidden spacer)."""
    if layout is None or not layout.under:
        return INSTRUCTION
    notes = [
        f"The {C.PARTS[lower].label} goes onto the shaft of the {C.PARTS[upper].label} first, under it "
        f"(the goal image does not show it): put the {C.PARTS[upper].label} on only after it."
        for lower, upper in layout.under.items()
    ]
    return " ".join([INSTRUCTION, *notes])


def spot_area() -> tuple[np.ndarray, np.ndarray]:
    """(low, high) x, y corners of the area a table spot's centre is drawn in.

    The spawn area (in front of the plate, inside the workspace and the scene camera's view) shrunk by
    the largest gear's radius, so a gear put down on a spot stays inside the spawn area.
    """
    r = C.GEARS["large"].tip_radius
    return np.asarray(C.SPAWN_LOW) + r, np.asarray(C.SPAWN_HIGH) - r


def _footprint(key: str) -> float:
    return C.PARTS[key].footprint if key in C.PARTS else math.hypot(*C.DISTRACTOR_HALF[:2])


class _NoRoomError(RuntimeError):
    """No free place was found for a part or a table spot in a layout draw."""


def sample_layout(task: TaskSpec, rng: np.random.Generator, max_tries: int = 1000) -> EpisodeLayout:
    """Draw one episode's variation (`_sample_once`), again from the same generator if it is crowded.

    A draw that leaves no room for a table spot is drawn again, deterministic per seed; a draw that
    fits at once is the same as before this retry existed.
    """
    for _ in range(20):
        try:
            return _sample_once(task, rng, max_tries)
        except _NoRoomError:
            continue
    raise RuntimeError(f"no layout of {task.name} with room for every part and spot in 20 draws")


def _sample_once(task: TaskSpec, rng: np.random.Generator, max_tries: int) -> EpisodeLayout:
    """Draw one episode's variation.

    Gears (and the distractor) are placed by rejection sampling in the spawn area in front of the base
    plate, at least 15 mm apart rim to rim, so the gripper's fingers fit between them. The variants'
    extra draws (misplaced gears, table spots) come after every draw the other variants make, so those
    keep their layouts seed for seed.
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
        shafts = list(rng.permutation(C.SHAFT_KEYS))[: len(task.gear_keys)]
        assignment = dict(zip(task.gear_keys, shafts, strict=True))
    else:
        assignment = task.canonical_assignment()

    colours = {}
    for key in task.gears:
        base = np.asarray(C.PARTS[key].rgba[:3])
        rgb = np.clip(base + rng.uniform(-0.06, 0.06, 3), 0.0, 1.0)
        colours[key] = (*map(float, rgb), 1.0)
    d = np.array([-0.1, 0.15, -1.0]) + rng.uniform(-0.12, 0.12, 3) * np.array([1, 1, 0])
    d /= np.linalg.norm(d)
    light_scale = float(rng.uniform(0.8, 1.15))
    object_order = tuple(rng.permutation(task.gears))

    gear_poses = {k: placed[k] for k in task.gears}
    initial_shafts = _misplace(task, assignment, rng) if task.misplaced else {}
    under = {}
    if task.stacked:  # the spacer goes under one gear, on that gear's goal shaft
        upper = str(rng.choice(task.gear_keys))
        under = {"spacer": upper}
        assignment["spacer"] = assignment[upper]
    for key, shaft in initial_shafts.items():
        x, y = C.SHAFT_X[C.SHAFT_KEYS.index(shaft)], C.SHAFT_Y
        gear_poses[key] = (x, y, gear_poses[key][2])
    on_table = {k: gear_poses[k] for k in task.gears if k not in initial_shafts}
    if "distractor" in placed:
        on_table["distractor"] = placed["distractor"]
    spots = _table_spots(task.table_spots, on_table, rng, max_tries) if task.table_spots else {}
    return EpisodeLayout(
        gear_poses=gear_poses,
        assignment=assignment,
        colours=colours,
        light_scale=light_scale,
        light_dir=tuple(map(float, d)),
        distractor_pose=placed.get("distractor"),
        object_order=object_order,
        initial_shafts=initial_shafts,
        table_spots=spots,
        under=under,
    )


def _misplace(task: TaskSpec, assignment: dict[str, str], rng: np.random.Generator) -> dict[str, str]:
    """Which gears start seated on another gear's goal shaft: one (its own goal free) or a swapped pair."""
    swapped = bool(rng.random() < 0.5)
    first, second = (str(k) for k in rng.permutation(task.gear_keys)[:2])
    if swapped:
        return {first: str(assignment[second]), second: str(assignment[first])}
    return {first: str(assignment[second])}


def _table_spots(
    n: int,
    on_table: dict[str, tuple[float, float, float]],
    rng: np.random.Generator,
    max_tries: int,
) -> dict[str, tuple[float, float]]:
    """``n`` named spots in `spot_area`, clear of every part on the table and of each other."""
    lo, hi = spot_area()
    spots: dict[str, tuple[float, float]] = {}
    for name in SPOT_NAMES[:n]:
        for _ in range(max_tries):
            x, y = rng.uniform(lo, hi)
            clear = all(
                math.hypot(x - px, y - py) >= _footprint(k) + C.SPOT_CLEARANCE_M
                for k, (px, py, _) in on_table.items()
            )
            apart = all(math.hypot(x - sx, y - sy) >= C.SPOT_SPACING_M for sx, sy in spots.values())
            if clear and apart:
                spots[spot_label(name)] = (float(x), float(y))
                break
        else:
            raise _NoRoomError(f"could not find a free table spot {name} in {max_tries} tries")
    return spots
