"""Learned vs scripted success per primitive, from the post-Move start distribution, on held-out seeds.

    python benchmarks/skills.py --episodes 50 --out artifacts/bench-skills [--workers 2 | --ray local]

For each primitive: record demonstrations with the scripted expert (seeds 0..), train the default
skill policy, and run it on held-out seeds (100000..) beside the scripted expert on the same seeds
and start states. Rows: 10 demonstrations x 500 steps (the paper's budget) and 50 x 2000. Data and
checkpoints are cached under --out, so a re-run only evaluates. Prints k/n with Wilson 95 % intervals.
Collection and evaluation run on --workers local processes or on Ray (--ray), with the same results.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

from rich.console import Console

from skillpoint.data.collect import CollectConfig, collect
from skillpoint.demo import SKILL_POLICY
from skillpoint.policy.config import TrainConfig
from skillpoint.policy.train import train_policy
from skillpoint.skills.evaluate import HELD_OUT_SEED, evaluate_skill, trials_table
from skillpoint.skills.learned import LearnedSkill
from skillpoint.skills.scripted import ScriptedSkill

BUDGETS = ((10, 500), (50, 2000))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=50, help="held-out evaluation episodes per row")
    parser.add_argument("--skills", nargs="+", default=["pick", "insert", "place"])
    parser.add_argument("--budgets", nargs="+", default=[f"{d}x{s}" for d, s in BUDGETS], help="DEMOSxSTEPS")
    parser.add_argument("--out", type=Path, default=Path("artifacts/bench-skills"))
    parser.add_argument("--threads", type=int, default=0, help="torch threads for training (0: all cores)")
    parser.add_argument("--workers", type=int, default=1, help="episodes and trials run at once, locally")
    parser.add_argument("--ray", default=None, help="Ray cluster for them: ADDRESS, auto, or local")
    args = parser.parse_args()
    console = Console()
    results: dict[str, dict] = {}
    for skill in args.skills:
        rows: dict[str, object] = {"scripted expert": ScriptedSkill(skill)}
        for budget in args.budgets:
            demos, steps = (int(x) for x in budget.split("x"))
            data = collect(
                args.out / "data" / f"{skill}-{demos}.zarr",
                CollectConfig(skill=skill, episodes=demos),
                workers=args.workers,
                ray=args.ray,
            )
            t = time.perf_counter()
            ckpt = train_policy(
                data.path,
                args.out / "ckpt" / f"{skill}-{demos}x{steps}",
                TrainConfig(policy=SKILL_POLICY, steps=steps, num_threads=args.threads),
            )
            console.print(f"{skill}: {demos} demos x {steps} steps ready ({time.perf_counter() - t:.0f} s)")
            rows[f"learned, {demos} demos x {steps} steps"] = LearnedSkill(skill, ckpt)
        trials = evaluate_skill(skill, rows, args.episodes, workers=args.workers, ray=args.ray)  # type: ignore[arg-type]
        results[skill] = {label: dataclasses.asdict(t) for label, t in trials.items()}
        title = f"{skill}: held-out seeds {HELD_OUT_SEED}..{HELD_OUT_SEED + args.episodes - 1}"
        console.print(trials_table(trials, title, first_column="skill"))
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "skills.json"  # merged per skill, so one run per skill can share --out
    merged = {**(json.loads(path.read_text()) if path.exists() else {}), **results}
    path.write_text(json.dumps(merged, indent=2) + "\n")


if __name__ == "__main__":
    main()
