"""Parallel episodes: `bench execute` wall time in this process, on local workers and on a local Ray.

    python benchmarks/parallel_speed.py --episodes 10 --workers 1 2 --ray-cpus 2

Runs the same `bench execute` on the same held-out seeds once per mode, each into its own
temporary directory: the learned row with ``learned:artifacts/demo/ckpt`` when that checkpoint
exists, else the scripted row (``--skills learned:DIR`` or ``scripted`` chooses); ``--workers N``
local processes (1: this process) and, unless ``--ray-cpus 0``, a private local Ray instance with
that many CPUs. Every job runs on one torch thread in every mode (`skillpoint.parallel`), so
the speed-up is that of running episodes side by side. Prints each mode's wall time (Ray's start-up
apart), the speed-up over the first mode, and whether every logged field but ``wall_s`` equals the
first mode's. Measure on a quiet machine (the load average is printed first).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from skillpoint.bench.execute import ExecuteConfig, run_execute

DEMO_SKILLS = Path("artifacts/demo/ckpt")


def episodes(out: Path) -> dict[tuple[str, int], dict[str, Any]]:
    """(row, seed) -> the logged episode without its wall time."""
    records = map(json.loads, (out / "episodes.jsonl").read_text().splitlines())
    return {(r["row"], r["seed"]): {k: v for k, v in r.items() if k != "wall_s"} for r in records}


def timed_run(config: ExecuteConfig, out: Path, workers: int = 1, ray: str | None = None) -> float:
    """Wall seconds of one `run_execute` into ``out``."""
    t = time.perf_counter()
    run_execute(config, out, workers=workers, ray=ray)
    return time.perf_counter() - t


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=10, help="held-out episodes (seeds 100000..)")
    parser.add_argument("--task", default="gear-3")
    parser.add_argument(
        "--skills",
        default=None,
        help=f"learned:DIR or scripted (default learned:{DEMO_SKILLS} if it exists, else scripted)",
    )
    parser.add_argument("--scene-size", type=int, default=256, help="scene camera size, pixels")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="local worker counts")
    parser.add_argument("--ray-cpus", type=int, default=2, help="CPUs of the local Ray (0: no Ray run)")
    args = parser.parse_args()
    console = Console()
    console.print(f"load average: {os.getloadavg()}  cores: {os.cpu_count()}")

    if args.skills is None:
        args.skills = f"learned:{DEMO_SKILLS}" if (DEMO_SKILLS / "pick").is_dir() else "scripted"
    skills = None if args.skills == "scripted" else args.skills
    config = ExecuteConfig(
        task=args.task,
        episodes=args.episodes,
        skills=skills,
        scripted=skills is None,
        scene_size=args.scene_size,
    )
    console.print(f"bench execute: {config.rows()[0]} on {args.task}, {args.episodes} episodes")

    runs: list[tuple[str, float, dict]] = []  # (mode, wall s, episodes)
    with tempfile.TemporaryDirectory(prefix="parallel-speed-") as tmp:
        for workers in args.workers:
            out = Path(tmp) / f"workers-{workers}"
            wall = timed_run(config, out, workers=workers)
            mode = "this process" if workers == 1 else f"{workers} local workers"
            runs.append((mode, wall, episodes(out)))
            console.print(f"{mode}: {wall:.1f} s")
        ray_start = None
        if args.ray_cpus > 0:
            import ray

            t = time.perf_counter()
            ray.init(num_cpus=args.ray_cpus, include_dashboard=False, log_to_driver=False)
            ray_start = time.perf_counter() - t
            try:
                out = Path(tmp) / "ray"
                wall = timed_run(config, out, ray="local")  # the instance just started is used
                runs.append((f"local Ray, {args.ray_cpus} CPUs", wall, episodes(out)))
                console.print(f"local Ray: {wall:.1f} s (+ {ray_start:.1f} s to start it)")
            finally:
                ray.shutdown()

    first_mode, first_wall, first_episodes = runs[0]
    table = Table(
        title=f"bench execute, {args.episodes} episodes ({'learned' if skills else 'scripted'} skills)"
    )
    for col in ("mode", "wall s", f"speed-up vs {first_mode}", f"same outcomes as {first_mode}"):
        table.add_column(col)
    for mode, wall, logged in runs:
        same = "yes" if logged == first_episodes else "NO"
        table.add_row(mode, f"{wall:.1f}", f"{first_wall / wall:.2f}x", same)
    console.print(table)
    if ray_start is not None:
        console.print(f"Ray's start-up ({ray_start:.1f} s) is not in its wall time.")


if __name__ == "__main__":
    main()
