"""Scripted expert success: pick and insert from the post-Move start distribution, and the full task.

    python benchmarks/expert.py --seeds 50

Rows: pick and insert (from the loop's handover with Move noise), the full task on ``--task``, the full
task on ``gear-3-misplaced`` (one gear on another's goal shaft, or a swapped pair: the expert takes it
off and inserts it, or puts it down on a table spot first), and ``gear-3`` with one disturbance
(`skillpoint.sim.disturb.DisturbSchedule`, seeded per episode: a gear knocked off its shaft or moved
on the table before a skill between the 3rd and the 7th) after which the expert re-plans from the
state it finds; ``gear-3-stacked`` (a spacer ring onto one gear's shaft before that gear), from its
start and with that gear already put on its shaft without the spacer (the expert must take it off
again). Prints k/n with Wilson 95 % intervals. Seeds 0..N-1; the same seeds for every row.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from rich.console import Console
from rich.table import Table

from skillpoint.control import drive
from skillpoint.sim import constants as C
from skillpoint.sim.disturb import DisturbSchedule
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


def _case(layout_starts: dict[str, str], schedule: DisturbSchedule | None) -> str:
    """What kind of episode this was, for the per-case counts."""
    if schedule is not None:
        notes = " ".join(e.note for e in schedule.events)
        return (
            "knocked off a shaft" if "knocked off" in notes else "moved on the table" if notes else "no event"
        )
    return {0: "nothing misplaced", 1: "one misplaced gear", 2: "swapped pair"}[len(layout_starts)]


def task_trials(
    seeds: range,
    task: str,
    disturbed: bool = False,
    cases: dict[str, list[bool]] | None = None,
    gear_first: bool = False,
) -> tuple[int, int, list[float], list[str]]:
    """The expert's whole task per seed; ``disturbed``: one scheduled disturbance mid-task.

    ``cases`` collects, per kind of episode (the misplaced case, or the disturbance's kind), the
    successes. ``gear_first`` (stacked tasks): the gear that goes on the spacer starts seated on its
    goal shaft, on the plate, with the spacer still on the table.
    """
    env = GearAssemblyEnv(EnvConfig(task=task, render_policy_cameras=False))
    ok, times, failures = 0, [], []
    try:
        for seed in seeds:
            env.reset(seed=seed)
            assert env.layout is not None
            for upper in env.layout.under.values() if gear_first else ():
                x, y = C.SHAFT_X[C.SHAFT_KEYS.index(env.layout.assignment[upper])], C.SHAFT_Y
                env.set_gear_pose(upper, (x, y, C.PLATE_TOP_Z), 0.0)
            expert = ScriptedExpert(env)
            schedule = DisturbSchedule(seed) if disturbed else None
            between = None if schedule is None else (lambda i, s=schedule: s.maybe(env, i))
            t = time.perf_counter()
            drive(env, expert.task(between=between), max_steps=1500)
            times.append(time.perf_counter() - t)
            info = env.task_info()
            success = info["is_success"]
            ok += success
            what = f"starts with {dict(env.layout.initial_shafts)} on shafts, under {env.layout.under}"
            if schedule is not None:
                what = (
                    "; ".join(f"before skill {e.iteration}: {e.note}" for e in schedule.events) or "no event"
                )
            if cases is not None:
                cases.setdefault(_case(env.layout.initial_shafts, schedule), []).append(success)
            if not success:
                failures.append(f"seed {seed}: {what}: {info['gears']}")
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
    cases: dict[str, list[bool]] = {}
    rows = {
        "pick (from Move + noise)": skill_trials("pick", seeds, args.task, noise),
        "insert (from Move + noise)": skill_trials("insert", seeds, args.task, noise),
        f"full task ({args.task})": task_trials(seeds, args.task),
        "full task (gear-3-misplaced)": task_trials(seeds, "gear-3-misplaced", cases=cases),
        "full task (gear-3, one disturbance, re-planned)": task_trials(
            seeds, "gear-3", disturbed=True, cases=cases
        ),
        "full task (gear-3-stacked)": task_trials(seeds, "gear-3-stacked"),
        "full task (gear-3-stacked, its gear put on first)": task_trials(
            seeds, "gear-3-stacked", gear_first=True
        ),
    }
    table = Table(title=f"Scripted expert, seeds 0..{args.seeds - 1}, noise {noise}")
    table.add_column("trial")
    table.add_column("success k/n (%) [Wilson 95%]")
    table.add_column("median wall s / trial (no rendering)")
    for name, (k, n, times, _) in rows.items():
        table.add_row(name, format_rate(k, n, interval=True), f"{median(times):.2f}" if times else "-")
    console = Console()
    console.print(table)
    for case, results in cases.items():
        console.print(f"{case}: {format_rate(sum(results), len(results))}")
    for name, (*_, failures) in rows.items():
        for f in failures:
            console.print(f"[yellow]{name}[/]: {f}")


if __name__ == "__main__":
    main()
