"""The scene packs of Experiment 1 from the simulator: the expert's pick and insert decision points.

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
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv
from skillpoint.sim.expert import CLOSE, OPEN, ScriptedExpert
from skillpoint.sim.oracle import SimTruth


def _decision_points(env: GearAssemblyEnv) -> Iterator[tuple[str, str, str | None]]:
    """Drive the expert through the assembly and stop at every pick and insert decision point.

    Yields (question, gear, held gear) with the gripper back at its home pose (out of the scene
    camera's way), so the current image shows the whole cell; the caller snapshots the state.
    """
    assert env.layout is not None
    expert = ScriptedExpert(env)
    drive(env, expert.init())
    for gear in sorted(env.layout.assignment, key=lambda k: -C.GEARS[k].tip_radius):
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


def export_scene_packs(
    task: str,
    count: int,
    out: Path,
    first_seed: int = 0,
    image_size: int = 512,
    questions: tuple[str, ...] = ("pick", "insert"),
) -> list[Path]:
    """Write ``count`` scene packs at the expert's pick and insert decision points.

    Episodes use seeds ``first_seed, first_seed + 1, ...``; each gives up to one pick and one insert
    pack per gear. A pick question accepts every gear not yet seated on its goal shaft (any order
    assembles the cell); an insert question accepts only the held gear's goal shaft.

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
            for step, (question, gear, held) in enumerate(_decision_points(env)):
                if question not in questions:
                    continue
                info = env.task_info()
                if question == "pick":
                    open_gears = [k for k, g in info["gears"].items() if not g["seated"]]
                    accept = Accept(
                        skill=["pick"], object=[C.GEARS[k].label for k in open_gears], target=None
                    )
                else:
                    accept = Accept(
                        skill=["insert"], object=None, target=[C.shaft_label(env.layout.assignment[gear])]
                    )
                points = env.ground_truth_points()
                spec = ScenePackSpec(
                    environment="sim",
                    instruction=env.instruction(),
                    objects=list(env.object_labels()),
                    locations=list(env.location_labels()),
                    holding=C.GEARS[held].label if held else None,
                    question=question,
                    accept=accept,
                    points={k: {label: tuple(uv) for label, uv in v.items()} for k, v in points.items()},
                    metadata={"task": task, "seed": seed, "step": step, "assignment": env.layout.assignment},
                )
                directory = out / f"{task}-s{seed:04d}-{step:02d}-{question}"
                truth = SimTruth(env)
                masks = {image: truth.part_masks(image) for image in ("object", "current", "goal")}
                write_scene_pack(directory, spec, env.scene_images(), masks=masks)
                packs.append(directory)
                if len(packs) == count:
                    break
            seed += 1
    finally:
        env.close()
    return packs
