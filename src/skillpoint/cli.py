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
