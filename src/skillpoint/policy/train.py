"""Train a Diffusion Policy on demonstrations: one explicit loop, checkpoints, resume.

The demonstrations are a zarr store or a local LeRobotDataset v3.0 (``lerobot:DIR``), both opened by
`skillpoint.data.dataset.open_demos`.

Output directory layout::

    <out>/model.safetensors, config.json       the latest checkpoint (EMA weights): load_policy(<out>)
    <out>/checkpoints/step_000250/              periodic checkpoints, each with training_state.pt
    <out>/train_config.json                     the resolved TrainConfig
    <out>/metrics.jsonl                         one line per log_every steps: step, loss, lr, ...

A run is seeded (initialisation, batch indices, crops, noise and dropout) and, on the same machine
and thread count, repeatable: the same seed gives the same loss curve, also across a resume, since a
checkpoint keeps the RNG states with the optimiser, scheduler and raw (non-EMA) weights.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from diffusers.optimization import get_scheduler
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from skillpoint.data.dataset import DemoSource, SequenceDataset, open_demos, split_episodes
from skillpoint.data.store import ACTION_KEY
from skillpoint.errors import CheckpointError, ConfigError
from skillpoint.policy.checkpoint import (
    CONFIG_NAME,
    WEIGHTS_NAME,
    load_policy,
    read_checkpoint_config,
    save_policy,
)
from skillpoint.policy.config import DiffusionPolicyConfig, TrainConfig
from skillpoint.policy.diffusion import DiffusionPolicy
from skillpoint.policy.ema import EMA
from skillpoint.policy.encoders import build_trunk
from skillpoint.policy.features import cached_features

STATE_NAME = "training_state.pt"
CHECKPOINTS_DIR = "checkpoints"


def resolve_policy_config(config: DiffusionPolicyConfig, store: DemoSource) -> DiffusionPolicyConfig:
    """Fill the data-dependent fields (low-dim sizes, action size, image shape) from the data.

    Raises:
        DatasetError: the store lacks a key the config names, or its cameras differ in size.
        ConfigError: the resolved config is invalid (e.g. the crop does not fit the images).
    """
    missing = [k for k in (*config.image_keys, *config.lowdim_keys, ACTION_KEY) if k not in store.keys]
    if missing:
        raise ConfigError(
            f"{store.path} has no {missing}; it has {list(store.keys)}. "
            "Set image_keys / lowdim_keys to keys it has"
        )
    shapes = {store.shape(k)[:2] for k in config.image_keys}
    if len(shapes) != 1:
        raise ConfigError(f"the cameras {config.image_keys} must share one image size; got {sorted(shapes)}")
    (image_shape,) = shapes
    return dataclasses.replace(
        config,
        lowdim_dims=tuple(math.prod(store.shape(k)) for k in config.lowdim_keys),
        action_dim=math.prod(store.shape(ACTION_KEY)),
        image_shape=tuple(image_shape),
    )


def select_device(name: str) -> torch.device:
    """``auto`` -> cuda when available, else cpu."""
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda" and not torch.cuda.is_available():
        raise ConfigError("device='cuda' but torch sees no CUDA device; use --device cpu")
    return torch.device(name)


def native_bf16(device: torch.device) -> bool:
    """Whether ``device`` computes bfloat16 natively (then autocast to bf16 speeds training up)."""
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    try:
        flags = Path("/proc/cpuinfo").read_text().split()
    except OSError:  # not Linux: stay in fp32
        return False
    return "avx512_bf16" in flags or "amx_bf16" in flags


def latest_checkpoint(out_dir: str | Path) -> Path | None:
    """The newest complete periodic checkpoint under ``<out>/checkpoints``, or None."""
    root = Path(out_dir) / CHECKPOINTS_DIR
    done = [
        d
        for d in root.glob("step_*")
        if d.name[5:].isdigit() and all((d / n).is_file() for n in (WEIGHTS_NAME, CONFIG_NAME, STATE_NAME))
    ]
    return max(done, key=lambda d: int(d.name[5:]), default=None)


def train_policy(
    data_path: str | Path,
    out_dir: str | Path,
    config: TrainConfig | None = None,
    progress: bool = True,
    key_map: Mapping[str, str] | None = None,
) -> Path:
    """Train (or resume training) a policy on one set of demonstrations.

    Args:
        data_path: the zarr store written by ``skillpoint collect``, or ``lerobot:DIR`` for a local
            LeRobotDataset v3.0 directory.
        out_dir: the run directory; its top level holds the latest checkpoint.
        config: the training config (defaults: the paper's 500 steps).
        progress: show a progress bar.
        key_map: for ``lerobot:DIR``, ``{LeRobot key: skillpoint key}`` over the dataset's own
            mapping (`skillpoint.data.lerobot`), e.g. ``{"observation.state[0:4]": "ee_pose"}``; a
            dataset skillpoint exported needs none. Recorded in each checkpoint's ``extra["data"]``.

    Returns:
        ``out_dir``, which `load_policy` loads.

    Raises:
        DatasetError: the store is missing or unusable.
        CheckpointError: ``out_dir`` holds a run that does not match this data or policy config.
    """
    cfg = config or TrainConfig()
    out = Path(out_dir)
    torch.set_num_threads(cfg.num_threads or os.cpu_count() or 1)
    device = select_device(cfg.device)
    if cfg.precision == "auto":
        cfg = dataclasses.replace(cfg, precision="bf16" if native_bf16(device) else "fp32")
    autocast = dict(device_type=device.type, dtype=torch.bfloat16, enabled=cfg.precision == "bf16")

    needed = (*cfg.policy.image_keys, *cfg.policy.lowdim_keys, ACTION_KEY)
    store = open_demos(data_path, key_map, keys=needed)
    policy_cfg = resolve_policy_config(cfg.policy, store)
    cfg = dataclasses.replace(cfg, policy=policy_cfg)
    train_eps, val_eps = split_episodes(store.n_episodes, cfg.val_fraction, cfg.seed)
    data_kw = dict(
        image_keys=policy_cfg.image_keys,
        lowdim_keys=policy_cfg.lowdim_keys,
        n_obs_steps=policy_cfg.n_obs_steps,
        horizon=policy_cfg.horizon,
        n_action_steps=policy_cfg.n_action_steps,
    )
    # A frozen trunk never changes: its features of every stored frame are computed once (or read
    # from the cache beside the data) and training never runs the image network.
    trunk, features, cache_info = None, None, None
    if policy_cfg.frozen_encoder:
        trunk = build_trunk(policy_cfg).to(device)
        features, cache_info = cached_features(
            store.path,
            trunk,
            {k: store.read(k) for k in policy_cfg.image_keys},
            store.episode_ends,
            echo=(lambda m: print(m, flush=True)) if progress else None,
        )
        data_kw["features"] = features
    dataset = SequenceDataset(store, episodes=train_eps, **data_kw)
    val_dataset = SequenceDataset(store, episodes=val_eps, **data_kw) if val_eps else None
    data_id = {"path": str(store.path.resolve()), "episodes": store.n_episodes, "steps": store.n_steps}
    if key_map:
        data_id["key_map"] = dict(key_map)

    torch.manual_seed(cfg.seed)
    batch_rng = torch.Generator().manual_seed(cfg.seed)
    policy = DiffusionPolicy(policy_cfg, dataset.frame_stats(), trunk=trunk).to(device).train()
    ema = EMA(policy, power=cfg.ema_power, max_decay=cfg.ema_max_decay)
    params = [p for p in policy.parameters() if p.requires_grad]
    optimizer = torch.optim.AdamW(
        params,
        lr=cfg.lr,
        betas=cfg.betas,
        weight_decay=cfg.weight_decay,
        fused=device.type in ("cpu", "cuda"),
    )
    lr_schedule = get_scheduler(
        cfg.lr_schedule, optimizer, num_warmup_steps=cfg.warmup_steps, num_training_steps=cfg.steps
    )

    start = 0
    resume_from = latest_checkpoint(out) if cfg.resume else None
    if resume_from is None and latest_checkpoint(out) is not None:
        raise CheckpointError(
            f"{out} already holds a run; resume it (drop --no-resume) or choose another --out"
        )
    if resume_from is not None:
        start = _restore(
            resume_from, policy, ema, optimizer, lr_schedule, batch_rng, policy_cfg, data_id, device
        )
    out.mkdir(parents=True, exist_ok=True)
    (out / "train_config.json").write_text(json.dumps(cfg.to_dict(), indent=2) + "\n")
    metrics_path = out / "metrics.jsonl"
    _truncate_metrics(metrics_path, start)
    if start >= cfg.steps:  # already trained; make sure <out> holds the latest checkpoint
        if resume_from is not None:
            save_policy(ema.averaged, out, extra=read_checkpoint_config(resume_from)["extra"])
        return out

    bar = Progress(
        TextColumn("[bold]train[/] {task.fields[skill]}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("loss {task.fields[loss]:.4f}  {task.fields[its]:.2f} it/s"),
        TimeRemainingColumn(),
        disable=not progress,
    )
    task = bar.add_task(
        "train", total=cfg.steps, completed=start, skill=store.skill, loss=float("nan"), its=0.0
    )
    tic, tic_step = time.perf_counter(), start
    with bar:
        for step in range(start, cfg.steps):
            idx = torch.randint(len(dataset), (cfg.batch_size,), generator=batch_rng)  # (B,) with replacement
            batch = {k: v.to(device, non_blocking=True) for k, v in dataset.get_batch(idx).items()}
            with torch.autocast(**autocast):
                loss, metrics = policy(batch)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            lr_schedule.step()
            ema.update(policy)

            done = step + 1
            its = (done - tic_step) / max(time.perf_counter() - tic, 1e-9)
            bar.update(task, completed=done, loss=metrics["loss"], its=its)
            if done % cfg.log_every == 0 or done == cfg.steps:
                line = {"step": done, **metrics, "lr": lr_schedule.get_last_lr()[0], "it_s": its}
                with metrics_path.open("a") as f:
                    f.write(json.dumps(line) + "\n")
            if done % cfg.save_every == 0 or done == cfg.steps:
                extra: dict[str, Any] = {"step": done, "data": data_id, "train": cfg.to_dict()}
                if cache_info is not None:
                    extra["feature_cache"] = cache_info.to_dict()
                if val_dataset is not None:
                    with torch.autocast(**autocast):
                        extra["val_loss"] = validation_loss(ema.averaged, val_dataset, cfg.batch_size, device)
                _save(out, done, policy, ema, optimizer, lr_schedule, batch_rng, extra, cfg.keep_last)
    return out


@torch.no_grad()
def validation_loss(
    policy: DiffusionPolicy,
    dataset: SequenceDataset,
    batch_size: int,
    device: torch.device,
    n_batches: int = 4,
) -> float:
    """Mean denoising loss on held-out episodes, with fixed noise so checkpoints compare."""
    with torch.random.fork_rng(devices=[device] if device.type == "cuda" else []):
        torch.manual_seed(0)
        idx = torch.arange(len(dataset))[: batch_size * n_batches]
        losses = [
            policy({k: v.to(device) for k, v in dataset.get_batch(chunk).items()})[0].item()
            for chunk in idx.split(batch_size)
        ]
    return sum(losses) / len(losses)


def _save(
    out: Path,
    step: int,
    policy: DiffusionPolicy,
    ema: EMA,
    optimizer: torch.optim.Optimizer,
    lr_schedule: torch.optim.lr_scheduler.LRScheduler,
    batch_rng: torch.Generator,
    extra: dict[str, Any],
    keep_last: int,
) -> None:
    """Write ``checkpoints/step_N`` (EMA weights + training state) atomically, then the top-level copy."""
    root = out / CHECKPOINTS_DIR
    final, tmp = root / f"step_{step:06d}", root / f".step_{step:06d}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    save_policy(ema.averaged, tmp, extra=extra)
    state = {
        "step": step,
        "model": policy.state_dict(),
        "optimizer": optimizer.state_dict(),
        "lr_schedule": lr_schedule.state_dict(),
        "ema_step": ema.step,
        "rng_cpu": torch.get_rng_state(),
        "rng_cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
        "rng_batch": batch_rng.get_state(),
    }
    torch.save(state, tmp / STATE_NAME)
    shutil.rmtree(final, ignore_errors=True)
    os.replace(tmp, final)
    save_policy(ema.averaged, out, extra=extra)  # <out> itself always loads as the latest checkpoint
    periodic = sorted((d for d in root.glob("step_*") if d.name[5:].isdigit()), key=lambda d: int(d.name[5:]))
    for old in periodic[:-keep_last]:
        shutil.rmtree(old, ignore_errors=True)


def _restore(
    directory: Path,
    policy: DiffusionPolicy,
    ema: EMA,
    optimizer: torch.optim.Optimizer,
    lr_schedule: torch.optim.lr_scheduler.LRScheduler,
    batch_rng: torch.Generator,
    policy_cfg: DiffusionPolicyConfig,
    data_id: dict[str, Any],
    device: torch.device,
) -> int:
    """Load a periodic checkpoint into the training objects; returns its step."""
    meta = read_checkpoint_config(directory)
    try:
        saved_cfg = DiffusionPolicyConfig.from_dict(meta["policy"])
    except (ConfigError, TypeError) as exc:
        raise CheckpointError(f"{directory} holds a policy config this version cannot read: {exc}") from exc
    if saved_cfg != policy_cfg:
        changed = sorted(k for k, v in policy_cfg.to_dict().items() if getattr(saved_cfg, k) != v)
        raise CheckpointError(
            f"{directory} was trained with another policy config (differs in {changed}); "
            "use the same settings to resume, or another --out"
        )
    saved_data = meta.get("extra", {}).get("data", {})
    if saved_data and (saved_data.get("episodes"), saved_data.get("steps")) != (
        data_id["episodes"],
        data_id["steps"],
    ):
        raise CheckpointError(
            f"{directory} was trained on {saved_data.get('episodes')} episodes / "
            f"{saved_data.get('steps')} steps, "
            f"the store now has {data_id['episodes']} / {data_id['steps']}; train into another --out"
        )
    try:
        state = torch.load(directory / STATE_NAME, map_location=device, weights_only=True)
        ema.averaged.load_state_dict(load_policy(directory, device=device).state_dict())
        policy.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        lr_schedule.load_state_dict(state["lr_schedule"])
    except (OSError, RuntimeError, KeyError, ValueError) as exc:
        raise CheckpointError(
            f"cannot resume from {directory}: {exc}; delete it to resume from an earlier one"
        ) from exc
    ema.step = int(state["ema_step"])
    torch.set_rng_state(state["rng_cpu"].cpu())
    if state["rng_cuda"] and torch.cuda.is_available():
        torch.cuda.set_rng_state_all([s.cpu() for s in state["rng_cuda"]])
    batch_rng.set_state(state["rng_batch"].cpu())
    return int(state["step"])


def _truncate_metrics(path: Path, step: int) -> None:
    """Drop metric lines past ``step`` (written after the checkpoint a resumed run restarts from)."""
    if not path.is_file():
        return
    lines = [line for line in path.read_text().splitlines() if line.strip()]
    kept = [line for line in lines if json.loads(line).get("step", 0) <= step]
    path.write_text("".join(line + "\n" for line in kept))
