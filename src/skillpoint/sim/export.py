"""Write what the simulator sees to disk: the three VLM images, the policy cameras and ground truth."""

from __future__ import annotations

import json
from pathlib import Path

from PIL import Image

from skillpoint.sim import constants as C
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv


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
