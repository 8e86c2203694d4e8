"""Write what the simulator sees to disk: rendered scenes, and scene packs at decision points."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from PIL import Image

from skillpoint.sim import constants as C
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv
from skillpoint.sim.expert import CLOSE, OPEN, ScriptedExpert


def render_scene(task: str, seed: int, out: Path, scene_size: int = 512, policy_size: int = 96) -> list[Path]:
    """Reset ``task`` with ``seed`` and save object/current/goal, the policy cameras and the points.

    Returns:
        The files written.
    """
    out.mkdir(parents=True, exist_ok=True)
    env = GearAssemblyEnv(
        EnvConfig(task=task, scene_size=(scene_size, scene_size), policy_size=(policy_size, policy_size))
    )
    try:
        obs, info = env.reset(seed=seed)
        written = []
        scene = env.scene_images()
        for name, img in scene.images.items():
            written.append(out / f"{name}.png")
            Image.fromarray(img).save(written[-1])
        for cam in C.POLICY_CAMERAS:
            written.append(out / f"{cam}.png")
            Image.fromarray(obs[cam]).save(written[-1])
        meta = {
            "task": task,
            "seed": seed,
            "points": env.ground_truth_points(),
            "assignment": env.layout.assignment if env.layout else {},
            "camera": env.camera_model(C.SCENE_CAMERA).to_dict(),
            "gears": info["gears"],
        }
        written.append(out / "scene_state.json")
        written[-1].write_text(json.dumps(meta, indent=2))
        return written
    finally:
        env.close()


def _decision_points(env: GearAssemblyEnv) -> Iterator[tuple[str, str, str | None]]:
    """Drive the expert through the assembly and stop at every pick and insert decision point.

    Yields (question, gear, held gear) with the gripper back at its home pose (out of the scene
    camera's way), so the current image shows the whole cell; the caller snapshots the state.
    """
    assert env.layout is not None
    expert = ScriptedExpert(env)
    for a in expert.init():
        env.step(a)
    for gear in sorted(env.layout.assignment, key=lambda k: -C.GEARS[k].tip_radius):
        shaft = env.layout.assignment[gear]
        yield "pick", gear, None
        for part in (expert.move_to(expert.pick_hover(gear), grip=OPEN), expert.pick(gear)):
            for a in part:
                env.step(a)
        for a in expert.move_to(np.asarray(C.HOME_POSE), grip=CLOSE):
            env.step(a)
        if env.held_gear() != gear:
            return  # the expert dropped it; the rest of this episode is not a clean decision point
        yield "insert", gear, gear
        for part in (expert.move_to(expert.insert_hover(shaft), grip=CLOSE), expert.insert(gear, shaft)):
            for a in part:
                env.step(a)
        for a in expert.init():
            env.step(a)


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
    from skillpoint.scenepack import Accept, ScenePackSpec, write_scene_pack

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
                write_scene_pack(directory, spec, env.scene_images())
                packs.append(directory)
                if len(packs) == count:
                    break
            seed += 1
    finally:
        env.close()
    return packs
