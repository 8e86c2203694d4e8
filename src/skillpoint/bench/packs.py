"""The scene packs of Experiment 1 from the simulator: the expert's decision points.

On the plain tasks every gear goes from the table onto its shaft, and the points are the expert's pick
and insert decisions. On tasks with misplaced gears (`gear-3-misplaced`) or a spacer ring
(`gear-3-stacked`) the expert re-plans before every skill, and the points are every question it meets:
the take-off-first pick, the spacer-first pick, the ``place`` of a part whose goal is taken, the
insert, and ``done`` at the end.

Each pack is one decision point on disk (`skillpoint.scenepack`): the three images, the names, what
the gripper holds, the accepted answers and the ground-truth points, so the ``oracle`` pointer and
reasoner can run on it and a model's answer can be scored.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from skillpoint.control import drive
from skillpoint.scenepack import Accept, ScenePackSpec, write_scene_pack
from skillpoint.sim import constants as C
from skillpoint.sim import predicates as P
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv
from skillpoint.sim.expert import CLOSE, OPEN, ScriptedExpert
from skillpoint.sim.oracle import SimTruth, sensible_picks


def _decision_points(env: GearAssemblyEnv) -> Iterator[tuple[str, str, str | None]]:
    """Drive the expert through the assembly and stop at every pick and insert decision point.

    Yields (question, gear, held gear) with the gripper back at its home pose (out of the scene
    camera's way), so the current image shows the whole cell; the caller snapshots the state.
    """
    assert env.layout is not None
    expert = ScriptedExpert(env)
    drive(env, expert.init())
    for gear in sorted(env.layout.assignment, key=lambda k: -C.PARTS[k].tip_radius):
        shaft = env.layout.assignment[gear]
        yield "pick", gear, None
        drive(env, expert.move_to(expert.pick_hover(gear), grip=OPEN))
        drive(env, expert.pick(gear))
        drive(env, expert.move_to(np.asarray(C.HOME_POSE), grip=CLOSE))
        if SimTruth(env).held_part() != gear:
            return  # the expert dropped it; the rest of this episode is not a clean decision point
        yield "insert", gear, gear
        drive(env, expert.move_to(expert.insert_hover(shaft), grip=CLOSE))
        drive(env, expert.insert(gear, shaft))
        drive(env, expert.init())


def _accept_for(env: GearAssemblyEnv, question: str, held: str | None) -> Accept:
    """What counts as a right answer at a planned decision point."""
    assert env.layout is not None
    states = env.gear_states()
    assignment = env.layout.assignment
    if question == "done":
        return Accept(skill=["done"], object=None, target=None)
    if question == "insert":
        assert held is not None
        return Accept(skill=["insert"], object=None, target=[C.shaft_label(assignment[held])])
    if question == "place":
        spots = P.free_spots(env.table_spots(), states, ignore=held)
        return Accept(skill=["place"], object=None, target=list(spots))
    # pick: any part not on its goal (at its goal level), except one on the table whose goal is taken
    # or waits for the part under it (it would only go down on a spot again), or one under another
    ok = [C.PARTS[k].label for k in sensible_picks(states, assignment, env.layout.under)]
    return Accept(skill=["pick"], object=ok, target=None)


def _planned_decision_points(env: GearAssemblyEnv) -> Iterator[tuple[str, str | None, str | None]]:
    """The re-planning expert's decision points: (question, gear, held gear), gripper at home."""
    expert = ScriptedExpert(env)
    drive(env, expert.init())
    for _ in range(16):
        step = expert.plan()
        held = SimTruth(env).held_part()
        yield step.skill, step.gear, held
        if step.skill == "done" or (step.skill == "place" and step.target is None):
            return
        drive(env, expert.run_step(step))
        if step.skill == "pick":
            drive(env, expert.move_to(np.asarray(C.HOME_POSE), grip=CLOSE))
            if SimTruth(env).held_part() != step.gear:
                return  # the expert dropped it: not a clean decision point any more
        else:
            drive(env, expert.init())


def export_scene_packs(
    task: str,
    count: int,
    out: Path,
    first_seed: int = 0,
    image_size: int = 512,
    questions: tuple[str, ...] = ("pick", "insert", "place", "done"),
) -> list[Path]:
    """Write ``count`` scene packs at the expert's decision points.

    Episodes use seeds ``first_seed, first_seed + 1, ...``. On the plain tasks each gives one pick and
    one insert pack per gear: a pick accepts every gear not yet seated on its goal shaft (any order
    assembles the cell), an insert only the held gear's goal shaft. On tasks with misplaced gears the
    points follow the re-planning expert (`_accept_for` says what each accepts): pick, place (any
    free table spot), insert and done.

    Returns:
        The pack directories, named ``<task>-s<seed>-<step>-<question>``.
    """
    if count < 1:
        raise ValueError(f"count must be >= 1, got {count}")
    env = GearAssemblyEnv(
        EnvConfig(task=task, scene_size=(image_size, image_size), render_policy_cameras=False)
    )
    packs: list[Path] = []
    try:
        seed = first_seed
        while len(packs) < count:
            env.reset(seed=seed)
            assert env.layout is not None
            planned = env.task.misplaced or env.task.stacked
            points_of = _planned_decision_points(env) if planned else _decision_points(env)
            for step, (question, gear, held) in enumerate(points_of):
                if question not in questions:
                    continue
                info = env.task_info()
                if planned:
                    accept = _accept_for(env, question, held)
                elif question == "pick":
                    open_gears = [k for k, g in info["gears"].items() if not g["seated"]]
                    accept = Accept(
                        skill=["pick"], object=[C.PARTS[k].label for k in open_gears], target=None
                    )
                else:
                    assert gear is not None
                    accept = Accept(
                        skill=["insert"], object=None, target=[C.shaft_label(env.layout.assignment[gear])]
                    )
                points = env.ground_truth_points()
                spec = ScenePackSpec(
                    environment="sim",
                    instruction=env.instruction(),
                    objects=list(env.object_labels()),
                    locations=list(env.location_labels()),
                    spots=list(env.spot_labels()),
                    under=[list(pair) for pair in env.stack_order()],
                    holding=C.PARTS[held].label if held else None,
                    question=question,
                    accept=accept,
                    points={k: {label: tuple(uv) for label, uv in v.items()} for k, v in points.items()},
                    metadata={"task": task, "seed": seed, "step": step, "assignment": env.layout.assignment},
                )
                directory = out / f"{task}-s{seed:04d}-{step:02d}-{question}"
                truth = SimTruth(env)
                masks = {image: truth.part_masks(image) for image in ("object", "current", "goal")}
                write_scene_pack(directory, spec, env.scene_images(), masks=masks, cell=env.cell())
                packs.append(directory)
                if len(packs) == count:
                    break
            seed += 1
    finally:
        env.close()
    return packs
