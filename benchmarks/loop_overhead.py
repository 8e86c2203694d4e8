"""Per-iteration overhead of the loop, excluding model time: render, mark, prompt, locate (both modes).

    python benchmarks/loop_overhead.py --repeats 30

Renders the current image and depth (the goal and object images are rendered once per episode and
cached), projects the ground-truth points (the oracle pointer's work, ~zero model time), draws the
markers, renders the Stage-2 prompt a model would receive, and locates the chosen marker with
the depth image: the segment locate (the default: the objects found in the depth image) and the
depth locate (the seed's). Prints medians (ms) per stage and their sum.
"""

from __future__ import annotations

import argparse
import os
import time

from rich.console import Console
from rich.table import Table

from skillpoint.perception import OraclePointer, mark
from skillpoint.perception.locate import depth_locate, segment_locate
from skillpoint.reasoning import render_prompt
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv
from skillpoint.stats import median
from skillpoint.types import DecisionContext


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--scene-size", type=int, default=512)
    args = parser.parse_args()
    size = (args.scene_size, args.scene_size)
    env = GearAssemblyEnv(EnvConfig(task="gear-3", scene_size=size, render_policy_cameras=False))
    env.reset(seed=0)
    env.scene_images()  # goal and object images: once per episode
    pointer = OraclePointer(env.ground_truth_points)
    depth, segment = depth_locate(), segment_locate()
    context = DecisionContext(env.instruction(), env.object_labels(), env.location_labels())
    times: dict[str, list[float]] = {
        k: []
        for k in ("render current + depth", "point (oracle)", "mark", "prompt", "locate (segment, default)")
    }
    depth_ms: list[float] = []  # the seed's locate, beside the default (not in the total)
    for i in range(args.repeats):
        env.step(env.action_space.sample() * 0.1)  # a new state: the current image must be rendered again
        t0 = time.perf_counter()
        images = env.scene_images()
        t1 = time.perf_counter()
        points = pointer.point(images, context.objects, context.locations)
        t2 = time.perf_counter()
        scene = mark(images, points, context.objects, context.locations)
        t3 = time.perf_counter()
        render_prompt(scene, context)
        t4 = time.perf_counter()
        marker = scene.in_image("current")[i % 3]
        segment(marker, scene)  # a new scene: its objects are found again
        t5 = time.perf_counter()
        depth(marker, scene)
        depth_ms.append((time.perf_counter() - t5) * 1e3)
        for key, dt in zip(times, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4), strict=True):
            dt_ms = dt * 1e3
            times[key].append(dt_ms)
    env.close()
    table = Table(
        title=f"loop overhead per iteration, {args.repeats} repeats, scene {size[0]}x{size[1]} (median ms)"
    )
    table.add_column("stage")
    table.add_column("median ms", justify="right")
    total = [sum(v[i] for v in times.values()) for i in range(args.repeats)]
    for key, values in times.items():
        table.add_row(key, f"{median(values):.1f}")
    table.add_row("[bold]total[/]", f"[bold]{median(total):.1f}[/]")
    table.add_row("locate (depth, `--locate depth`; not in the total)", f"{median(depth_ms):.1f}")
    Console().print(f"load average {os.getloadavg()}")
    Console().print(table)


if __name__ == "__main__":
    main()
