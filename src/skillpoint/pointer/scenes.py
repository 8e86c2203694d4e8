"""Labelled Stage-1 images from the simulator: what the ``learned`` pointer trains and is scored on.

One *scene* is one episode seed of one task variant. Its layout (part poses, goal assignment, colour
and light jitter, table spots) comes from the seed, as in every other bench. A scene gives:

- its **object** and **goal** images (one each: they depend on the layout only);
- up to ``currents`` **current** images: the state at reset, then states along the scripted
  expert's run of the whole task (``ScriptedExpert.task``: re-planned pick, place and insert), at
  control steps drawn from the seed in ``[MIN_EXPERT_STEP, expert_steps]``. The run moves the
  gripper over the table, grasps parts and carries them, seats them one by one (the spacer ring
  under its gear), so these images show the gripper out of its parking pose, parts held, parts
  seated, and the assembled cell. Draws past the end of a shorter run give its final (assembled)
  state once, so a scene may have fewer current images.

Each image carries its labels: the ground-truth pixel of every name asked on it
(`skillpoint.sim.views.SceneViews.ground_truth_points`; a part hidden under another has none) and
the visible mask of every name (`skillpoint.sim.views.SceneViews.part_masks`; a table spot's is its
tape square). Images are rendered at ``image_size`` straight from the scene camera, as the benches
render them.
"""

from __future__ import annotations

import logging
import zlib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass

import numpy as np

from skillpoint.control import drive
from skillpoint.errors import SimulationError
from skillpoint.perception.pointing import inside, names_for_image
from skillpoint.pointer.config import MIN_EXPERT_STEP, SceneSet
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv
from skillpoint.sim.expert import ScriptedExpert
from skillpoint.sim.oracle import SimTruth
from skillpoint.types import ImageName, SceneImages

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LabelledImage:
    """One Stage-1 image with its labels.

    Attributes:
        task: the task variant.
        seed: the episode seed.
        kind: ``object``, ``current`` or ``goal``.
        step: the expert's control step it was taken at (0: reset; object and goal images: 0).
        image: (H, W, 3) uint8 pixels.
        names: the names asked on this image (objects; and locations on current and goal).
        points: name -> the ground-truth pixel (u, v), for the names that have one on the image.
        masks: name -> (H, W) bool visible mask.
        held: the label of the part in the gripper (current images), or None.
    """

    task: str
    seed: int
    kind: ImageName
    step: int
    image: np.ndarray
    names: tuple[str, ...]
    points: Mapping[str, tuple[float, float]]
    masks: Mapping[str, np.ndarray]
    held: str | None = None


@dataclass(frozen=True)
class LabelledScene:
    """One episode seed: its object and goal images and its current images.

    Attributes:
        task: the task variant.
        seed: the episode seed.
        objects: the part names (asked on every image).
        locations: the place names (asked on current and goal).
        object: the object image.
        goal: the goal image.
        currents: the current images, in step order.
    """

    task: str
    seed: int
    objects: tuple[str, ...]
    locations: tuple[str, ...]
    object: LabelledImage
    goal: LabelledImage
    currents: tuple[LabelledImage, ...]

    def images(self) -> Iterator[LabelledImage]:
        """Every image of the scene: object, goal, then the currents."""
        yield self.object
        yield self.goal
        yield from self.currents

    def image_sets(self) -> Iterator[SceneImages]:
        """One `SceneImages` per current image (with this scene's object and goal images)."""
        for current in self.currents:
            yield SceneImages(
                images={"object": self.object.image, "current": current.image, "goal": self.goal.image}
            )


def capture_steps(task: str, seed: int, currents: int, expert_steps: int) -> tuple[int, ...]:
    """The control steps a scene's current images are taken at: 0 (reset), then drawn from the seed."""
    if currents <= 1:
        return (0,)
    rng = np.random.default_rng([seed, zlib.crc32(task.encode())])
    drawn = rng.choice(np.arange(MIN_EXPERT_STEP, expert_steps + 1), size=currents - 1, replace=False)
    return (0, *sorted(int(s) for s in drawn))


def _label(
    env: GearAssemblyEnv, seed: int, kind: ImageName, step: int, names: tuple[str, ...]
) -> LabelledImage:
    """The image ``kind`` of the env's state now, with its ground-truth pixels and visible masks."""
    size = env.config.scene_size
    pixels = env.scene_images().images[kind]
    truth = SimTruth(env)
    table = truth.ground_truth_points()[kind]
    points = {
        n: (float(table[n][0]), float(table[n][1]))
        for n in names
        if n in table and inside(table[n][0], table[n][1], size[0], size[1])
    }
    masks = truth.part_masks(kind, names)
    held = truth.held_label() if kind == "current" else None
    return LabelledImage(env.task.name, seed, kind, step, pixels.copy(), names, points, masks, held)


def _scene(env: GearAssemblyEnv, task: str, seed: int, config: SceneSet) -> LabelledScene:
    env.reset(seed=seed)
    objects, locations = env.object_labels(), env.location_labels()

    def names(kind: ImageName) -> tuple[str, ...]:
        return names_for_image(kind, objects, locations)

    obj, goal = _label(env, seed, "object", 0, names("object")), _label(env, seed, "goal", 0, names("goal"))
    steps = capture_steps(task, seed, config.currents, config.expert_steps)
    currents = [_label(env, seed, "current", 0, names("current"))]
    wanted = set(steps[1:])
    taken = [0]

    def on_step(_: dict) -> None:
        taken[0] += 1
        if taken[0] in wanted:
            currents.append(_label(env, seed, "current", taken[0], names("current")))

    if wanted:
        try:
            drive(env, ScriptedExpert(env).task(), on_step=on_step, max_steps=max(wanted))
        except SimulationError as exc:  # keep what was taken; the seed's layout is still labelled
            log.warning("%s seed %d: the expert's run stopped at step %d (%s)", task, seed, taken[0], exc)
        else:
            if taken[0] < max(wanted):  # the expert finished first: the assembled state, once
                currents.append(_label(env, seed, "current", taken[0], names("current")))
    return LabelledScene(task, seed, objects, locations, obj, goal, tuple(currents))


def _render_task(config: SceneSet, task: str, seeds: range) -> Iterator[LabelledScene]:
    size = (config.image_size, config.image_size)
    env = GearAssemblyEnv(EnvConfig(task=task, scene_size=size, render_policy_cameras=False))
    try:
        for seed in seeds:
            yield _scene(env, task, seed, config)
    finally:
        env.close()


def render_scenes_job(config: dict, task: str, first: int, count: int) -> dict:
    """One worker's share of `render_scenes`: ``count`` scenes of ``task`` from seed ``first``."""
    scene_set = SceneSet(**config)  # its __post_init__ makes the task list a tuple
    return {"scenes": list(_render_task(scene_set, task, range(first, first + count)))}


def render_scenes(config: SceneSet, workers: int = 1) -> Iterator[LabelledScene]:
    """Render the labelled scenes of ``config``, task by task, seed by seed.

    Args:
        config: which scenes.
        workers: local processes rendering at once (`skillpoint.parallel`, one env each); every
            scene depends on its task and seed alone, so the scenes and their order are the same
            for any count. With 1, one env per task renders in this process and scenes are yielded
            as they come; with more, each task's seeds are cut into ``workers`` chunks and the
            scenes are yielded in order once their chunk is done.

    Raises:
        SimulationError: a worker's chunk failed (its error).
    """
    seeds = range(config.first_seed, config.first_seed + config.scenes)
    if workers <= 1:
        for task in config.tasks:
            yield from _render_task(config, task, seeds)
        return
    from skillpoint.parallel import Job, run_jobs

    per = -(-len(seeds) // workers)  # ceil: each task's seeds in at most ``workers`` chunks
    jobs = [
        Job(
            "skillpoint.pointer.scenes:render_scenes_job",
            {"config": config.to_dict(), "task": task, "first": chunk.start, "count": len(chunk)},
            key=(t, chunk.start),
        )
        for t, task in enumerate(config.tasks)
        for chunk in (seeds[i : i + per] for i in range(0, len(seeds), per))
    ]
    done: dict[tuple, list[LabelledScene]] = {}
    order = iter([job.key for job in jobs])  # the jobs are in (task, seed) order
    wanted = next(order, None)
    for job, result in run_jobs(jobs, workers=workers):
        if "error" in result:
            where = f"{job.args['task']} from seed {job.args['first']}"
            raise SimulationError(f"rendering {where}: {result['error']}")
        done[job.key] = result["scenes"]
        while wanted is not None and wanted in done:
            yield from done.pop(wanted)
            wanted = next(order, None)
