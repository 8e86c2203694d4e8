"""Speed of the default Diffusion Policy on this machine: training step and action-chunk inference.

    python benchmarks/policy_speed.py                 # the default config, batch 64
    python benchmarks/policy_speed.py --steps 30 --repeats 50

Measures the training loop's body exactly as `skillpoint train` runs it (batch gather from an in-memory
store of 96x96 images from 3 cameras, forward, backward, fused AdamW step, LR schedule, EMA update)
after a few warm-up steps, and one `predict_action_chunk` at batch 1 (2 observation frames x 3 cameras)
with DDIM 10 and DDPM 100 steps. Prints medians as a Markdown table, with the load average, since the
CPU may be shared. Synthetic random data: speed does not depend on the pixels.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from diffusers.optimization import get_scheduler

from skillpoint.data.dataset import SequenceDataset
from skillpoint.data.store import DemoStore
from skillpoint.policy import DiffusionPolicy, DiffusionPolicyConfig, TrainConfig
from skillpoint.policy.ema import EMA
from skillpoint.policy.train import native_bf16


def synthetic_store(
    path: Path, cfg: DiffusionPolicyConfig, episodes: int = 10, length: int = 100
) -> DemoStore:
    rng = np.random.default_rng(0)
    h, w = cfg.image_shape
    store = DemoStore.create(
        path,
        task="bench",
        skill="pick",
        cameras={k: {"height": h, "width": w} for k in cfg.image_keys},
        control_hz=10,
    )
    for _ in range(episodes):
        steps = {k: rng.integers(0, 256, (length, h, w, 3), dtype=np.uint8) for k in cfg.image_keys}
        # Whatever low-dim keys the config names, with their sizes (ee_pose, ee_pose_rel, gripper, wrench).
        for key, dim in zip(cfg.lowdim_keys, cfg.lowdim_dims, strict=True):
            steps[key] = rng.normal(size=(length, dim)).astype(np.float32)
        steps["action"] = rng.uniform(-1, 1, (length, cfg.action_dim)).astype(np.float32)
        store.add_episode(steps)
    return store


def time_training(
    cfg: TrainConfig, dataset: SequenceDataset, warmup: int, steps: int, bf16: bool
) -> tuple[float, list[float]]:
    torch.manual_seed(0)
    policy = DiffusionPolicy(cfg.policy, dataset.frame_stats()).train()
    ema = EMA(policy, power=cfg.ema_power, max_decay=cfg.ema_max_decay)
    opt = torch.optim.AdamW(
        policy.parameters(), lr=cfg.lr, betas=cfg.betas, weight_decay=cfg.weight_decay, fused=True
    )
    sched = get_scheduler(
        cfg.lr_schedule, opt, num_warmup_steps=cfg.warmup_steps, num_training_steps=cfg.steps
    )
    rng = torch.Generator().manual_seed(0)
    times = []
    for _ in range(warmup + steps):
        tic = time.perf_counter()
        batch = dataset.get_batch(torch.randint(len(dataset), (cfg.batch_size,), generator=rng))
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            loss, _ = policy(batch)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        ema.update(policy)
        times.append(time.perf_counter() - tic)
    return times[0], times[warmup:]


def time_inference(policy: DiffusionPolicy, obs: dict, repeats: int) -> list[float]:
    policy.predict_action_chunk(obs)  # warm-up
    times = []
    for _ in range(repeats):
        tic = time.perf_counter()
        policy.predict_action_chunk(obs)
        times.append(time.perf_counter() - tic)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--batch-size", type=int, default=TrainConfig().batch_size)
    parser.add_argument("--warmup", type=int, default=5, help="training steps not timed (allocator, oneDNN)")
    parser.add_argument("--steps", type=int, default=20, help="timed training steps")
    parser.add_argument("--repeats", type=int, default=30, help="timed DDIM chunks (DDPM: a third)")
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: one per core)")
    parser.add_argument("--width", type=int, default=None, help="override resnet_width")
    parser.add_argument("--d-model", type=int, default=None)
    parser.add_argument("--layers", type=int, default=None)
    parser.add_argument("--precision", choices=["auto", "fp32", "bf16"], default=TrainConfig().precision)
    args = parser.parse_args()

    torch.set_num_threads(args.threads or os.cpu_count() or 1)
    overrides = {"resnet_width": args.width, "d_model": args.d_model, "n_layers": args.layers}
    policy_cfg = DiffusionPolicyConfig(**{k: v for k, v in overrides.items() if v is not None})
    cfg = TrainConfig(policy=policy_cfg, batch_size=args.batch_size)
    load_before = os.getloadavg()[0]

    with tempfile.TemporaryDirectory() as tmp:
        store = synthetic_store(Path(tmp) / "bench.zarr", policy_cfg)
        dataset = SequenceDataset(
            store,
            policy_cfg.image_keys,
            policy_cfg.lowdim_keys,
            policy_cfg.n_obs_steps,
            policy_cfg.horizon,
            policy_cfg.n_action_steps,
        )
        bf16 = args.precision == "bf16" or (args.precision == "auto" and native_bf16(torch.device("cpu")))
        first, train_times = time_training(cfg, dataset, args.warmup, args.steps, bf16)
        obs = {k: v[:1] for k, v in dataset.get_batch([0]).items() if k != "action"}

    torch.manual_seed(0)
    rows = []
    for sampler, n_steps, repeats in (("ddim", 10, args.repeats), ("ddpm", 100, max(3, args.repeats // 3))):
        pcfg = dataclasses.replace(policy_cfg, sampler=sampler, num_inference_steps=n_steps)
        policy = DiffusionPolicy(pcfg, dataset.frame_stats()).eval()
        rows.append((sampler.upper(), n_steps, time_inference(policy, obs, repeats)))

    n_params = sum(p.numel() for p in policy.parameters())
    step = statistics.median(train_times)
    print(
        f"# policy_speed: {platform.processor() or platform.machine()}, {torch.get_num_threads()} threads, "
        f"torch {torch.__version__}, load average {load_before:.2f} -> {os.getloadavg()[0]:.2f}"
    )
    print(
        f"# config: 3 cameras {policy_cfg.image_shape[0]}x{policy_cfg.image_shape[1]} (crop "
        f"{policy_cfg.crop_shape[0]}x{policy_cfg.crop_shape[1]}), {policy_cfg.n_obs_steps} obs steps, "
        f"horizon "
        f"{policy_cfg.horizon}, ResNet-18-GN width {policy_cfg.resnet_width}, DiT d={policy_cfg.d_model} x "
        f"{policy_cfg.n_layers}, {n_params / 1e6:.2f}M parameters"
    )
    print()
    print("| measurement | median | rate |")
    print("|---|---|---|")
    precision = "bf16 autocast" if bf16 else "fp32"
    print(
        f"| training step, batch {cfg.batch_size}, {precision} ({len(train_times)} steps) | {step:.3f} s "
        f"| {1 / step:.2f} it/s |"
    )
    print(f"| first training step (not in the median) | {first:.3f} s | |")
    for name, n_steps, times in rows:
        med = statistics.median(times)
        print(
            f"| action chunk, batch 1, fp32, {name} {n_steps} steps ({len(times)} runs) "
            f"| {1000 * med:.1f} ms "
            f"| {1 / med:.1f} chunks/s |"
        )


if __name__ == "__main__":
    main()
