"""Scripted expert success: pick and insert from the post-Move start distribution, and the full task.

    python benchmarks/expert.py --seeds 50

Prints k/n with Wilson 95 % intervals. Seeds 0..N-1; the same seeds for every row.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from rich.console import Console
from rich.table import Table

from skillpoint.control import drive
from skillpoint.sim import constants as C
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv
from skillpoint.sim.expert import ScriptedExpert
from skillpoint.sim.oracle import SimTruth
from skillpoint.skills.handover import HandoverError, HandoverNoise, start_skill
from skillpoint.skills.outcome import skill_outcome
from skillpoint.skills.scripted import ScriptedSkill
from skillpoint.stats import format_rate, median


def skill_trials(
    skill: str, seeds: range, task: str, noise: HandoverNoise
) -> tuple[int, int, list[float], list[str]]:
    env = GearAssemblyEnv(EnvConfig(task=task, render_policy_cameras=False))
    ok, times, failures = 0, [], []
    try:
        for seed in seeds:
            env.reset(seed=seed)
            rng = np.random.default_rng(10_000 + seed)
            try:
                start = start_skill(env, skill, rng, noise)
            except HandoverError as exc:
                failures.append(f"seed {seed}: set-up failed: {exc}")
                continue
            t = time.perf_counter()
            ScriptedSkill(skill).run(env)
            times.append(time.perf_counter() - t)
            part = C.GEARS[start.gear].label
            result = skill_outcome(SimTruth(env), skill, intended=part, held_before=part)
            ok += result.success
            if not result.success:
                failures.append(f"seed {seed}: {result.note}")
    finally:
        env.close()
    return ok, len(seeds), times, failures


def task_trials(seeds: range, task: str) -> tuple[int, int, list[float], list[str]]:
    env = GearAssemblyEnv(EnvConfig(task=task, render_policy_cameras=False))
    ok, times, failures = 0, [], []
    try:
        for seed in seeds:
            env.reset(seed=seed)
            t = time.perf_counter()
            drive(env, ScriptedExpert(env).task(), max_steps=1200)
            times.append(time.perf_counter() - t)
            info = env.task_info()
            success = info["is_success"]
            ok += success
            if not success:
                failures.append(f"seed {seed}: {info['gears']}")
    finally:
        env.close()
    return ok, len(seeds), times, failures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=50)
    parser.add_argument("--task", default="gear-3-shuffled")
    args = parser.parse_args()
    seeds = range(args.seeds)
    noise = HandoverNoise()
    rows = {
        "pick (from Move + noise)": skill_trials("pick", seeds, args.task, noise),
        "insert (from Move + noise)": skill_trials("insert", seeds, args.task, noise),
        f"full task ({args.task})": task_trials(seeds, args.task),
    }
    table = Table(title=f"Scripted expert, seeds 0..{args.seeds - 1}, noise {noise}")
    table.add_column("trial")
    table.add_column("success k/n (%) [Wilson 95%]")
    table.add_column("median wall s / trial (no rendering)")
    for name, (k, n, times, _) in rows.items():
        table.add_row(name, format_rate(k, n, interval=True), f"{median(times):.2f}" if times else "-")
    console = Console()
    console.print(table)
    for name, (*_, failures) in rows.items():
        for f in failures:
            console.print(f"[yellow]{name}[/]: {f}")


if __name__ == "__main__":
    main()
