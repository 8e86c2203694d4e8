"""Per-iteration overhead of the loop, excluding model time: render, point, check, mark, locate, judge.

    python benchmarks/loop_overhead.py --repeats 30
    python benchmarks/loop_overhead.py --repeats 30 --camera d435   # a RealSense-like camera

Observes the current image and depth (the judge's capture after the last skill, which the loop reuses
since nothing moved in between; the goal and object images, and the goal's depth map read against
the cell, are once per episode), projects the ground-truth points (the oracle pointer's
work, ~zero model time), checks every point against the object it lands on (the identity check:
the depth image's objects are found here, once per image), draws the markers, renders the Stage-2
prompt a model would receive, locates the chosen marker (the segment locate: the same objects), and,
after a step of the arm (the skill), captures and reads the cell as the observed judge does: the
objects it finds are the next iteration's identity check's. The depth locate (the
seed's) is timed beside it, out of the total. Prints medians (ms) per stage and their sum.

With ``--camera`` the scene camera has that profile's noise (`skillpoint.sim.rgbd`): each capture
fuses the loop's frames (`skillpoint.agent.NOISY_DEPTH_FRAMES`) and the perception takes its noisy
path; the judge's capture after the skill is timed apart from its reading.
"""

from __future__ import annotations

import argparse
import os
import time

from rich.console import Console
from rich.table import Table

from skillpoint.agent import NOISY_DEPTH_FRAMES
from skillpoint.perception import OraclePointer, mark
from skillpoint.perception.fusion import capture
from skillpoint.perception.identity import check_identity
from skillpoint.perception.locate import depth_locate, segment_locate
from skillpoint.reasoning import render_prompt
from skillpoint.sensor import CameraSetup
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv
from skillpoint.skills.observed import ObservedJudge
from skillpoint.stats import median
from skillpoint.types import DecisionContext

STAGES = (
    "observe (the judge's capture: nothing moved since)",
    "point (oracle)",
    "identity check",
    "mark",
    "prompt",
    "locate (segment, default)",
    "capture after the skill",
    "judge (read the cell)",
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--scene-size", type=int, default=512)
    parser.add_argument("--camera", default="ideal", help="ideal | d435 | d405")
    args = parser.parse_args()
    size = (args.scene_size, args.scene_size)
    setup = CameraSetup.parse(args.camera)
    frames = 1 if setup.noise.exact else NOISY_DEPTH_FRAMES
    env = GearAssemblyEnv(
        EnvConfig(task="gear-3", scene_size=size, render_policy_cameras=False, camera=setup)
    )
    env.reset(seed=0)
    cell = env.cell()
    judge = ObservedJudge(cell)
    first = capture(env, frames)  # goal and object images: once per episode, and the goal's reading
    goal_view = judge.view(first, "goal")
    pointer = OraclePointer(env.ground_truth_points)
    depth, segment = depth_locate(), segment_locate(cell=cell)
    context = DecisionContext(env.instruction(), env.object_labels(), env.location_labels())
    times: dict[str, list[float]] = {k: [] for k in STAGES}
    depth_ms: list[float] = []  # the seed's locate, beside the default (not in the total)
    after = capture(env, frames)  # the first observation; after it, the judge's capture of each skill
    judge.view(after)
    for i in range(args.repeats):
        t = [time.perf_counter()]
        images = after  # the loop observes the judge's last capture (the arm parked, nothing moved)
        t.append(time.perf_counter())
        points = pointer.point(images, context.objects, context.locations)
        t.append(time.perf_counter())
        points, _ = check_identity(
            points, {"current": judge.view(images), "goal": goal_view}, images.camera, cell
        )
        t.append(time.perf_counter())
        scene = mark(images, points, context.objects, context.locations)
        t.append(time.perf_counter())
        render_prompt(scene, context)
        t.append(time.perf_counter())
        marker = scene.in_image("current")[i % 3]
        segment(marker, scene)
        t.append(time.perf_counter())
        env.step(env.action_space.sample() * 0.1)  # the skill: a new state, rendered again
        after = capture(env, frames)  # the judge's capture after the skill
        t.append(time.perf_counter())
        judge.view(after)  # and its reading: its objects found again
        t.append(time.perf_counter())
        t5 = time.perf_counter()
        depth(marker, scene)
        depth_ms.append((time.perf_counter() - t5) * 1e3)
        for key, a, b in zip(STAGES, t, t[1:], strict=False):
            times[key].append((b - a) * 1e3)
    env.close()
    table = Table(
        title=f"loop overhead per iteration, {args.repeats} repeats, scene {size[0]}x{size[1]}, camera "
        f"{setup.label()} ({frames} frame{'s' if frames > 1 else ''} per capture; median ms)"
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
