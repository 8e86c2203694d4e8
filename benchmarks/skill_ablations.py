"""Ablations of the learned primitives at the paper's budget (10 demonstrations, 500 steps).

    python benchmarks/skill_ablations.py --data artifacts/demo/data --base artifacts/demo/ckpt \
        --skills pick insert --episodes 50

Each variant changes one setting of the default skill policy and is scored from the post-Move start
distribution (+-2 cm x/y) on held-out seeds 100000.., beside the unchanged checkpoint in --base:

- ``no-crop``: no random-crop augmentation (``crop_ratio=1.0``); retrained on the same demonstrations.
- ``act-4``, ``act-2``: 4 or 2 executed actions per 16-action chunk instead of 8 (more re-planning);
  evaluation only, the --base checkpoint.

Checkpoints of retrained variants are cached under --out. Prints k/n with Wilson 95 % intervals.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

from rich.console import Console

from skillpoint.demo import SKILL_POLICY
from skillpoint.policy import load_policy
from skillpoint.policy.config import TrainConfig
from skillpoint.policy.train import train_policy
from skillpoint.skills.evaluate import HELD_OUT_SEED, evaluate_skill, trials_table
from skillpoint.skills.learned import LearnedSkill

TRAIN_VARIANTS = {"no-crop": {"crop_ratio": 1.0}}
EVAL_VARIANTS = {"act-4": {"n_action_steps": 4}, "act-2": {"n_action_steps": 2}}


def with_eval_overrides(skill: str, ckpt: Path, overrides: dict) -> LearnedSkill:
    """The checkpoint as a skill, its policy config changed where only inference reads it."""
    policy = load_policy(ckpt)
    policy.config = dataclasses.replace(policy.config, **overrides)
    return LearnedSkill(skill, ckpt, _policy=policy)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path("artifacts/demo/data"), help="SKILL.zarr stores")
    parser.add_argument("--base", type=Path, default=Path("artifacts/demo/ckpt"), help="SKILL checkpoints")
    parser.add_argument("--skills", nargs="+", default=["pick", "insert"])
    parser.add_argument("--variants", nargs="+", default=[*TRAIN_VARIANTS, *EVAL_VARIANTS])
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--threads", type=int, default=0, help="torch threads for training (0: all cores)")
    parser.add_argument("--out", type=Path, default=Path("artifacts/bench-ablations"))
    args = parser.parse_args()
    unknown = set(args.variants) - set(TRAIN_VARIANTS) - set(EVAL_VARIANTS)
    if unknown:
        parser.error(f"unknown variants {sorted(unknown)}; known: {[*TRAIN_VARIANTS, *EVAL_VARIANTS]}")
    console = Console()
    results: dict[str, dict] = {}
    for skill in args.skills:
        base = args.base / skill
        rows: dict[str, LearnedSkill] = {"default (10 demos x 500 steps)": LearnedSkill(skill, base)}
        for name in args.variants:
            if name in TRAIN_VARIANTS:
                policy = dataclasses.replace(SKILL_POLICY, **TRAIN_VARIANTS[name])
                config = TrainConfig(policy=policy, steps=500, num_threads=args.threads)
                out = args.out / "ckpt" / f"{skill}-{name}"
                ckpt = train_policy(args.data / f"{skill}.zarr", out, config)
                rows[name] = LearnedSkill(skill, ckpt)
            else:
                rows[name] = with_eval_overrides(skill, base, EVAL_VARIANTS[name])
        trials = evaluate_skill(skill, rows, args.episodes)  # type: ignore[arg-type]
        results[skill] = {label: dataclasses.asdict(t) for label, t in trials.items()}
        title = f"{skill}: held-out seeds {HELD_OUT_SEED}..{HELD_OUT_SEED + args.episodes - 1}, +-2 cm start"
        console.print(trials_table(trials, title, first_column="variant"))
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "ablations.json"  # merged per skill, so one run per skill can share --out
    merged = {**(json.loads(path.read_text()) if path.exists() else {}), **results}
    path.write_text(json.dumps(merged, indent=2) + "\n")


if __name__ == "__main__":
    main()
