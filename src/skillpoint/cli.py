"""The `skillpoint` command line.

Each command imports its stage lazily, so `skillpoint --help` starts fast and a command only needs the
dependencies it uses. Errors a user can cause (`SkillpointError`) print one clear line and exit 2.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from skillpoint.errors import SkillpointError

app = typer.Typer(
    name="skillpoint",
    help="VLM-driven skill selection for robotic assembly.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)
scenes_app = typer.Typer(
    help="Render and export scenes of the simulated assembly cell.", no_args_is_help=True
)
bench_app = typer.Typer(
    help="The paper's experiments: primitive selection and execution.", no_args_is_help=True
)
app.add_typer(scenes_app, name="scenes")
app.add_typer(bench_app, name="bench")


def main() -> None:
    """Console-script entry point."""
    try:
        app()
    except SkillpointError as exc:
        typer.secho(f"error: {exc}", fg=typer.colors.RED, err=True)
        sys.exit(2)


# Commands are added below, grouped by stage. Keep each one thin: parse options, call the stage.

OutDir = Annotated[Path, typer.Option("--out", help="Output directory.")]


# --- the simulated world ------------------------------------------------------------------------


@app.command()
def tasks() -> None:
    """List the simulated task variants."""
    from rich.console import Console
    from rich.table import Table

    from skillpoint.sim.tasks import TASKS

    table = Table("task", "gears", "goal assignment", "distractor", "description")
    for spec in TASKS.values():
        table.add_row(
            spec.name,
            ", ".join(spec.gears),
            "drawn per episode" if spec.shuffled else "fixed",
            "yes" if spec.distractor else "no",
            spec.description,
        )
    Console().print(table)


@scenes_app.command("render")
def scenes_render(
    out: OutDir,
    task: Annotated[str, typer.Option(help="Task variant (see `skillpoint tasks`).")] = "gear-3",
    seed: Annotated[int, typer.Option(help="Episode seed.")] = 0,
    scene_size: Annotated[int, typer.Option(help="Scene camera size (square), pixels.")] = 512,
    policy_size: Annotated[int, typer.Option(help="Policy camera size (square), pixels.")] = 96,
) -> None:
    """Save the three VLM images (object, current, goal), the policy cameras and ground-truth points."""
    from skillpoint.sim.export import render_scene
    from skillpoint.sim.tasks import get_task

    try:
        get_task(task)
    except KeyError as exc:
        raise typer.BadParameter(str(exc.args[0]), param_hint="--task") from None
    for path in render_scene(task, seed, out, scene_size=scene_size, policy_size=policy_size):
        typer.echo(path)


# --- learned skills -----------------------------------------------------------------------------


@app.command()
def train(
    data: Annotated[Path, typer.Option("--data", help="Demonstration store (zarr) from skillpoint collect.")],
    out: OutDir,
    steps: Annotated[int, typer.Option(help="Optimisation steps (the paper: 500).")] = 500,
    batch_size: Annotated[int, typer.Option(help="Samples per step.")] = 64,
    lr: Annotated[float, typer.Option(help="Peak AdamW learning rate.")] = 1e-4,
    seed: Annotated[int, typer.Option(help="Seed of init, batches, crops, noise and dropout.")] = 0,
    encoder: Annotated[str, typer.Option(help="Image encoder: resnet18 | dino.")] = "resnet18",
    dino_model: Annotated[str, typer.Option(help="DINO weights (HF id or dir) for --encoder dino.")] = "",
    lowdim_keys: Annotated[str, typer.Option(help="Comma-separated state keys.")] = "ee_pose,gripper,wrench",
    image_keys: Annotated[str, typer.Option(help="Comma-separated cameras.")] = "wrist,front,side",
    save_every: Annotated[int, typer.Option(help="Checkpoint every this many steps.")] = 250,
    val_fraction: Annotated[float, typer.Option(help="Episodes held out for a val loss.")] = 0.0,
    device: Annotated[str, typer.Option(help="auto | cpu | cuda.")] = "auto",
    threads: Annotated[int, typer.Option(help="torch CPU threads (0: one per core).")] = 0,
    resume: Annotated[bool, typer.Option(help="Resume from the latest checkpoint in --out.")] = True,
    progress: Annotated[bool, typer.Option(help="Show a progress bar.")] = True,
) -> None:
    """Train a Diffusion Policy (DiT denoiser) on demonstrations; --out then loads as a checkpoint."""
    from skillpoint.policy.config import DiffusionPolicyConfig, TrainConfig
    from skillpoint.policy.train import train_policy

    def keys(text: str) -> tuple[str, ...]:
        return tuple(k.strip() for k in text.split(",") if k.strip())

    policy = DiffusionPolicyConfig(
        image_keys=keys(image_keys),
        lowdim_keys=keys(lowdim_keys),
        lowdim_dims=(1,) * len(keys(lowdim_keys)),  # resolved from the data
        encoder=encoder,  # type: ignore[arg-type]
        dino_model=dino_model,
    )
    config = TrainConfig(
        policy=policy,
        steps=steps,
        batch_size=batch_size,
        lr=lr,
        seed=seed,
        save_every=save_every,
        val_fraction=val_fraction,
        device=device,  # type: ignore[arg-type]
        num_threads=threads,
        resume=resume,
    )
    typer.echo(train_policy(data, out, config, progress=progress))
