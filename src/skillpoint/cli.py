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
