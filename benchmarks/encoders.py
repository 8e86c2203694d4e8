"""The encoder ablation: training time, skill success and inference time per image encoder.

    python benchmarks/encoders.py --episodes 30 --out artifacts/bench-encoders \
        --encoder resnet18 --encoder efficientnet-lite0@128 --encoder efficientnet-lite0@192 \
        --encoder dinov2-s14@112

For each encoder (``NAME[@INPUT_SIZE]``) and each primitive: record 10 scripted demonstrations (seeds
0..; cached under --out, shared by every encoder), train 500 steps (the paper's budget) with the
demo's policy settings and that encoder, and measure:

- the training wall time, features included (a frozen encoder's are computed on the first run and
  read from the cache after: both are printed);
- success from the post-Move start (+-2 cm x/y, +-1 cm z, +-5 deg yaw) on held-out seeds
  (100000..), k/n with the Wilson interval;
- the policy's chunk time at inference (batch 1, one action chunk: the trunk on 3 cameras x 2
  frames and 10 DDIM steps), median of 20.

Prints one table; writes --out/encoders.json. Experiment 2 per encoder is a `bench execute` run
on each row's checkpoints (the command is printed).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import time
from pathlib import Path

import numpy as np
import torch
from rich.console import Console
from rich.table import Table

from skillpoint.data.collect import CollectConfig, collect
from skillpoint.demo import SKILL_POLICY, DemoConfig
from skillpoint.policy import load_policy
from skillpoint.policy.config import TrainConfig
from skillpoint.policy.features import cache_root
from skillpoint.policy.train import train_policy
from skillpoint.skills.evaluate import evaluate_skill
from skillpoint.skills.learned import LearnedSkill
from skillpoint.stats import format_rate, median


def parse(spec: str) -> tuple[str, int]:
    name, _, size = spec.partition("@")
    return name, int(size) if size else 0


def chunk_ms(ckpt: Path, repeats: int = 20) -> float:
    policy = load_policy(ckpt)
    cfg = policy.config
    h, w = cfg.image_shape
    rng = np.random.default_rng(0)
    obs = {
        k: torch.from_numpy(rng.integers(0, 255, (1, cfg.n_obs_steps, 3, h, w), dtype=np.uint8))
        for k in cfg.image_keys
    }
    obs |= {
        k: torch.zeros(1, cfg.n_obs_steps, d) for k, d in zip(cfg.lowdim_keys, cfg.lowdim_dims, strict=True)
    }
    policy.predict_action_chunk(obs)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        policy.predict_action_chunk(obs)
        times.append((time.perf_counter() - t) * 1e3)
    return median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--encoder", action="append", required=True, help="NAME[@INPUT_SIZE]; repeatable")
    parser.add_argument("--skills", nargs="+", default=["pick", "insert", "place"])
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--out", type=Path, default=Path("artifacts/bench-encoders"))
    parser.add_argument("--workers", type=int, default=1, help="evaluation episodes run at once")
    args = parser.parse_args()
    demo = DemoConfig()
    console = Console()
    rows = []
    for spec in args.encoder:
        name, size = parse(spec)
        policy = dataclasses.replace(SKILL_POLICY, encoder=name, feature_input_size=size)
        row = {"encoder": spec}
        for skill in args.skills:
            store = collect(
                args.out / "data" / f"{skill}.zarr",
                CollectConfig(
                    skill=skill,  # type: ignore[arg-type]
                    episodes=demo.episodes,
                    search_fraction=demo.search_fraction if skill == "insert" else 0.0,
                ),
                workers=args.workers,
            )
            ckpt = args.out / "ckpt" / spec / skill
            shutil.rmtree(ckpt, ignore_errors=True)
            shutil.rmtree(cache_root(store.path), ignore_errors=True)  # the first run computes features
            t = time.perf_counter()
            train_policy(store.path, ckpt, TrainConfig(policy=policy), progress=False)
            first = time.perf_counter() - t
            if policy.frozen_encoder:  # again, features read from the cache
                shutil.rmtree(ckpt)
                t = time.perf_counter()
                train_policy(store.path, ckpt, TrainConfig(policy=policy), progress=False)
                cached = time.perf_counter() - t
            else:
                cached = first
            trials = evaluate_skill(
                skill, {spec: LearnedSkill(skill, ckpt)}, args.episodes, workers=args.workers
            )[spec]
            row[skill] = {"k": trials.k, "n": trials.n, "train_s": first, "train_cached_s": cached}
            console.print(
                f"{spec} {skill}: {format_rate(trials.k, trials.n, interval=True)}, "
                f"train {first:.0f} s ({cached:.0f} s with the cache)"
            )
        row["chunk_ms"] = chunk_ms(args.out / "ckpt" / spec / args.skills[0])
        rows.append(row)
    table = Table(title=f"encoders, {args.episodes} held-out starts per skill, load {os.getloadavg()[0]:.1f}")
    table.add_column("encoder")
    for skill in args.skills:
        table.add_column(f"{skill} (+-2 cm)")
    table.add_column("train 500 steps, s (features cached)")
    table.add_column("chunk ms")
    for row in rows:
        train = " / ".join(f"{row[s]['train_s']:.0f} ({row[s]['train_cached_s']:.0f})" for s in args.skills)
        table.add_row(
            row["encoder"],
            *(format_rate(row[s]["k"], row[s]["n"], interval=True) for s in args.skills),
            train,
            f"{row['chunk_ms']:.0f}",
        )
    console.print(table)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "encoders.json").write_text(json.dumps(rows, indent=2) + "\n")
    for row in rows:
        console.print(
            f"Experiment 2 for {row['encoder']}: skillpoint bench execute --task gear-3 --episodes 50 "
            f"--skills learned:{args.out / 'ckpt' / row['encoder']} --no-scripted --point-noise perfect "
            f"--point-noise 8 --workers 2 --out {args.out / 'exp2' / row['encoder']}"
        )


if __name__ == "__main__":
    main()
