"""Demonstrations and policies: ``skillpoint collect``, ``train`` and ``data merge|export``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from skillpoint.cli.app import (
    app,
    data_app,
    progress_columns,
)
from skillpoint.cli.options import (
    MoveNoiseOpt,
    OutDir,
    RayOpt,
    StartOpt,
    TaskOpt,
    WorkersOpt,
    move_noise,
    options_from,
    start_kinds,
)
from skillpoint.errors import SkillpointError
from skillpoint.policy.config import TrainConfig

# --- learned skills -----------------------------------------------------------------------------


@app.command()
@options_from(
    "config",
    TrainConfig,
    names={"num_threads": "--threads"},
    exclude=("lowdim_dims", "action_dim", "image_shape"),  # resolved from the data
    prepare=lambda v: v.update({("policy", "lowdim_dims"): (1,) * len(v[("policy", "lowdim_keys")])}),
)
def train(
    data: Annotated[
        str,
        typer.Option(
            "--data",
            help="Demonstration store (zarr) from skillpoint collect, or lerobot:DIR for a local "
            "LeRobotDataset v3.0.",
        ),
    ],
    out: OutDir,
    config: TrainConfig,
    key_map: Annotated[
        str,
        typer.Option(
            "--map",
            help="For --data lerobot:DIR: LEROBOT_KEY=OUR_KEY,... e.g. observation.images.top=front,"
            "observation.state[0:4]=ee_pose. Not needed for a dataset skillpoint exported.",
        ),
    ] = "",
    progress: Annotated[bool, typer.Option(help="Show a progress bar.")] = True,
) -> None:
    """Train a Diffusion Policy (DiT denoiser) on demonstrations; --out then loads as a checkpoint."""
    from skillpoint.data.lerobot import parse_key_map
    from skillpoint.policy.train import train_policy

    typer.echo(train_policy(data, out, config, progress=progress, key_map=parse_key_map(key_map) or None))


@data_app.command("merge")
def data_merge(
    out: OutDir,
    stores: Annotated[
        list[Path], typer.Argument(help="The stores to merge, in order (same skill and cameras).")
    ],
) -> None:
    """Merge demonstration stores into a new one (e.g. demonstrations and corrective data)."""
    from skillpoint.data.store import merge_stores

    try:
        merged = merge_stores(out, stores)
    except SkillpointError as exc:
        raise typer.BadParameter(str(exc)) from None
    typer.echo(
        f"{merged.path}: {merged.n_episodes} episodes, {merged.n_steps} steps from {len(stores)} stores"
    )


@data_app.command("export")
def data_export(
    data: Annotated[Path, typer.Option("--data", help="Demonstration store (zarr) from skillpoint collect.")],
    out: OutDir,
    format: Annotated[str, typer.Option("--format", help="Output format: lerobot (LeRobotDataset v3.0).")] = (
        "lerobot"
    ),
    task: Annotated[
        str, typer.Option(help="LeRobot task string of every episode (default: '<skill> (<task>)').")
    ] = "",
    robot_type: Annotated[str, typer.Option(help="LeRobot robot_type.")] = "skillpoint",
    codec: Annotated[
        str,
        typer.Option(
            help="Camera video codec: h264 (closer to the images) or libsvtav1 (LeRobot's default, smaller)."
        ),
    ] = "h264",
    overwrite: Annotated[bool, typer.Option(help="Replace an existing --out.")] = False,
) -> None:
    """Export a demonstration store for other tools (LeRobotDataset v3.0: parquet + mp4)."""
    from skillpoint.errors import ConfigError

    if format != "lerobot":
        raise ConfigError(f"unknown format {format!r}; valid: lerobot")
    from skillpoint.data.lerobot import export_lerobot

    path = export_lerobot(
        data, out, task=task or None, robot_type=robot_type, codec=codec, overwrite=overwrite
    )
    typer.echo(f"wrote a LeRobotDataset v3.0 at {path}")


# --- demonstrations -----------------------------------------------------------------------------


@app.command()
def collect(
    skill: Annotated[str, typer.Option(help="pick | place | insert, or task (whole assemblies).")],
    out: OutDir,
    episodes: Annotated[int, typer.Option(help="Successful episodes the store should hold.")] = 10,
    seed: Annotated[int, typer.Option(help="Env seed of the first episode.")] = 0,
    task: TaskOpt = "gear-3-shuffled",
    image_size: Annotated[int, typer.Option(help="Policy camera size (square), pixels.")] = 96,
    noise_xy: Annotated[
        float, typer.Option(help="+- Move-target noise in x and y, metres (--noise sets it with the yaw).")
    ] = 0.02,
    noise: MoveNoiseOpt = None,
    start: StartOpt = None,
    search_fraction: Annotated[
        float,
        typer.Option(
            help="insert: share of demonstrations whose expert aims 3-6 mm off the shaft, is blocked on "
            "its tip and finds it with a force-guided spiral search."
        ),
    ] = 0.0,
    corrective: Annotated[
        Path | None,
        typer.Option(
            help="pick/insert: a checkpoint of this skill's policy; record corrective data (one DAgger "
            "round): the policy acts 4-12 steps, the expert finishes from there, only the expert's "
            "steps are recorded. Merge with the demonstrations: skillpoint data merge."
        ),
    ] = None,
    workers: WorkersOpt = 1,
    ray: RayOpt = None,
) -> None:
    """Record scripted-expert demonstrations into a zarr store (resumes an existing one)."""
    from rich.progress import Progress

    from skillpoint.data.collect import CollectConfig
    from skillpoint.data.collect import collect as run_collect

    config = CollectConfig(
        skill=skill,  # type: ignore[arg-type]  (validated by CollectConfig)
        episodes=episodes,
        seed=seed,
        task=task,
        image_size=image_size,
        noise=move_noise(noise, noise_xy),
        search_fraction=search_fraction,
        starts=start_kinds(skill, start),
        corrective=str(corrective) if corrective is not None else "",
    )
    columns = progress_columns(f"collect {skill}")
    passed_over: dict[str, list[int]] = {"skipped": [], "failed": [], "unstable": []}
    with Progress(*columns) as progress:
        bar = progress.add_task(skill, total=episodes)
        store = run_collect(
            out,
            config,
            on_episode=lambda n, total: progress.update(bar, completed=n),
            workers=workers,
            ray=ray,
            on_skip=lambda seed, outcome, _reason: passed_over[outcome].append(seed),
        )
        progress.update(bar, completed=store.n_episodes)
    line = f"{store.path}: {store.n_episodes} episodes, {store.n_steps} steps"
    if any(passed_over.values()):
        unstable = passed_over["unstable"]
        line += (
            f"; candidate seeds passed over: {len(passed_over['skipped'])} set-up skipped, "
            f"{len(passed_over['failed'])} failed, {len(unstable)} unstable"
        )
        if unstable:
            line += f" (seeds {', '.join(map(str, unstable))})"
    typer.echo(line)
