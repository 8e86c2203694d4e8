"""The simulated cell: ``skillpoint tasks``, ``scenes render|export`` and ``sim cell-file``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from skillpoint.cli.app import (
    app,
    scenes_app,
    sim_app,
)
from skillpoint.cli.options import (
    CalibErrorOpt,
    CameraOpt,
    OutDir,
    TaskOpt,
)

# --- the simulated world ------------------------------------------------------------------------


@app.command()
def tasks() -> None:
    """List the simulated task variants."""
    from rich.console import Console
    from rich.table import Table

    from skillpoint.sim.tasks import TASKS

    rows = [
        (
            spec.name,
            ", ".join(spec.gears),
            "drawn per episode" if spec.shuffled else "fixed",
            "yes" if spec.distractor else "no",
            spec.description,
        )
        for spec in TASKS.values()
    ]
    console = Console()
    if not console.is_terminal:  # a pipe or a file: plain tab-separated lines, nothing cut
        for row in rows:
            typer.echo("\t".join(row))
        return
    table = Table("task", "gears", "goal assignment", "distractor", "description")
    table.columns[0].no_wrap = True  # a name the user types is never cut or folded
    table.columns[0].min_width = max(len(row[0]) for row in rows)
    for row in rows:
        table.add_row(*row)
    console.print(table)


@scenes_app.command("render")
def scenes_render(
    out: OutDir,
    task: TaskOpt = "gear-3",
    seed: Annotated[int, typer.Option(help="Episode seed.")] = 0,
    scene_size: Annotated[int, typer.Option(help="Scene camera size (square), pixels.")] = 512,
    policy_size: Annotated[int, typer.Option(help="Policy camera size (square), pixels.")] = 96,
) -> None:
    """Save the three VLM images (object, current, goal), the policy cameras and ground-truth points."""
    from skillpoint.sim.export import render_scene

    for path in render_scene(task, seed, out, scene_size=scene_size, policy_size=policy_size):
        typer.echo(path)


@sim_app.command("cell-file")
def sim_cell_file(
    out: Annotated[Path, typer.Option(help="The cell file to write (TOML).")],
    task: TaskOpt = "gear-3",
    seed: Annotated[int, typer.Option(help="Episode seed (the table spots are drawn per episode).")] = 0,
    scene_size: Annotated[int, typer.Option(help="Scene camera size (square), pixels.")] = 512,
    camera: CameraOpt = "ideal",
    calib_error: CalibErrorOpt = None,
) -> None:
    """Write the simulated cell's geometry as a cell file: what a real cell writes for its own.

    With --camera, the file states that camera's noise (its [camera.noise] table); with --calib-error,
    its camera model is off by that much (what `skillpoint cell check` is for).
    """
    from skillpoint.cell import save_cell
    from skillpoint.sensor import CameraSetup
    from skillpoint.sim.env import EnvConfig, GearAssemblyEnv

    env = GearAssemblyEnv(
        EnvConfig(
            task=task,
            scene_size=(scene_size, scene_size),
            render_policy_cameras=False,
            camera=CameraSetup.parse(camera, calib_error),
        )
    )
    try:
        env.reset(seed=seed)
        typer.echo(save_cell(env.cell(), out))
    finally:
        env.close()


@scenes_app.command("export")
def scenes_export(
    out: OutDir,
    task: TaskOpt = "gear-3",
    count: Annotated[int, typer.Option(help="Number of scene packs to write.")] = 20,
    seed: Annotated[int, typer.Option(help="Seed of the first episode.")] = 0,
    image_size: Annotated[int, typer.Option(help="Scene camera size (square), pixels.")] = 512,
) -> None:
    """Write scene packs (three images + scene.json + masks) at the expert's decision points."""
    from skillpoint.bench.packs import export_scene_packs

    packs = export_scene_packs(task, count, out, first_seed=seed, image_size=image_size)
    typer.echo(f"wrote {len(packs)} scene packs under {out}")
