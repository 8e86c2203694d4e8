"""Simulator speed: physics steps/s, rendered frames/s per camera and size, real-time factor at 10 Hz.

    python benchmarks/sim_speed.py

Medians over repeats, on whatever this machine is doing (check `uptime`); prints a table.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported

import mujoco
import numpy as np
from rich.console import Console
from rich.table import Table

from skillpoint.sim import constants as C
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv
from skillpoint.sim.expert import ScriptedExpert
from skillpoint.stats import median


def timed(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30)
    args = parser.parse_args()
    console = Console()
    console.print(f"load average: {os.getloadavg()}  MUJOCO_GL={os.environ.get('MUJOCO_GL')}")

    env = GearAssemblyEnv(EnvConfig(task="gear-3", render_policy_cameras=False))
    env.reset(seed=0)
    expert = ScriptedExpert(env)
    # Mid-task state with contacts: hold a gear over its shaft.
    for part in (expert.move_to(expert.pick_hover("large"), grip=-1), expert.pick("large")):
        for a in part:
            env.step(a)
    m, d = env.model, env.data
    n_sub = 500
    t_phys = timed(lambda: [mujoco.mj_step(m, d) for _ in range(n_sub)], max(3, args.repeats // 5))
    rows = [
        (
            "physics",
            f"mj_step x{n_sub}",
            f"{n_sub / t_phys:,.0f} steps/s",
            f"{t_phys / n_sub * 1e3:.3f} ms/step",
        )
    ]

    for cam, size in [
        ("scene", (512, 512)),
        ("scene", (256, 256)),
        ("wrist", (96, 96)),
        ("front", (96, 96)),
        ("side", (96, 96)),
    ]:
        t = timed(lambda cam=cam, size=size: env.render_camera(cam, size), args.repeats)
        shadows = "shadows" if cam == C.SCENE_CAMERA else "no shadows"
        rows.append(
            (
                "render",
                f"{cam} {size[0]}x{size[1]} ({shadows})",
                f"{1 / t:,.0f} frames/s",
                f"{t * 1e3:.2f} ms",
            )
        )
    t_depth = timed(lambda: env.render_camera("scene", (512, 512), depth=True), args.repeats)
    rows.append(("render", "scene 512x512 depth", f"{1 / t_depth:,.0f} frames/s", f"{t_depth * 1e3:.2f} ms"))
    env.views.clear()
    t_vlm = timed(lambda: (env.views.clear(), env.scene_images()), max(3, args.repeats // 5))
    rows.append(
        (
            "render",
            "scene_images(): object+current+goal+depth",
            f"{1 / t_vlm:,.1f} sets/s",
            f"{t_vlm * 1e3:.1f} ms",
        )
    )
    env.close()

    for render in (False, True):
        env = GearAssemblyEnv(EnvConfig(task="gear-3", render_policy_cameras=render))
        env.reset(seed=1)
        rng = np.random.default_rng(0)
        actions = rng.uniform(-0.3, 0.3, (args.repeats * 3, 5)).astype(np.float32)
        t = timed(lambda env=env, actions=actions: [env.step(a) for a in actions], 1) / len(actions)
        what = "env.step at 10 Hz with wrist+front+side 96x96" if render else "env.step at 10 Hz, no images"
        rows.append(("control", what, f"{1 / t:,.0f} steps/s", f"real-time factor {0.1 / t:.1f}x"))
        env.close()

    table = Table(title="skillpoint simulator speed (median)")
    for col in ("what", "case", "rate", "time"):
        table.add_column(col)
    for row in rows:
        table.add_row(*row)
    console.print(table)


if __name__ == "__main__":
    main()
