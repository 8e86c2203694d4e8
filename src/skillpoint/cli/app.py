"""The Typer application, its sub-apps, the entry point and the option groups every command shares."""

from __future__ import annotations

import sys
from typing import Any

import typer

from skillpoint.agent import AgentConfig
from skillpoint.cli.options import (
    options_from,
)
from skillpoint.errors import SkillpointError
from skillpoint.remote.link import RobotLink
from skillpoint.stages import StageOptions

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
data_app = typer.Typer(help="Demonstration datasets: export for other tools.", no_args_is_help=True)
sim_app = typer.Typer(help="The simulated cell: describe it as a real cell would.", no_args_is_help=True)
app.add_typer(scenes_app, name="scenes")
app.add_typer(sim_app, name="sim")
app.add_typer(bench_app, name="bench")
app.add_typer(data_app, name="data")
robot_app = typer.Typer(
    help="Serve a robot cell over the network (the Robot protocol behind the server's safety limits); "
    "stop it, resume it, ask its status.",
    no_args_is_help=True,
)
app.add_typer(robot_app, name="robot")
cell_app = typer.Typer(
    help="A cell file against the cell: is the camera's calibration good enough?", no_args_is_help=True
)
app.add_typer(cell_app, name="cell")
pointer_app = typer.Typer(
    help="The learned Stage-1 pointer: train it on the cell's own labels, score it on held-out scenes.",
    no_args_is_help=True,
)
app.add_typer(pointer_app, name="pointer")
skills_app = typer.Typer(
    help="The primitives' skills: record and train all three from a named recipe.", no_args_is_help=True
)
app.add_typer(skills_app, name="skills")


def _fail(message: str, code: int) -> None:
    """Print one ``error:`` line on stderr (credentials scrubbed) and exit with ``code``."""
    from skillpoint.vlm.secrets import scrub_env

    typer.secho(f"error: {scrub_env(message)}", fg=typer.colors.RED, err=True)
    sys.exit(code)


def main(argv: list[str] | None = None) -> None:
    """Console-script entry point.

    Every error a user can cause ends in exactly one ``error: ...`` line on stderr and exit status 2:
    a bad option value (click's usage errors included), a missing file, a model server that cannot be
    used. Ctrl-C exits 130 (the commands that write results keep what finished).
    """
    try:  # typer >= 0.19 vendors click as typer._click; older releases use click itself
        from typer._click import exceptions as click
    except ImportError:  # pragma: no cover
        from click import exceptions as click

    terminated = _SigtermAsInterrupt()
    try:
        with terminated:
            code = app(args=argv, standalone_mode=False)
    except SkillpointError as exc:
        _fail(str(exc), 2)
    except click.NoArgsIsHelpError as exc:
        typer.echo(exc.format_message())
        sys.exit(0)
    except click.UsageError as exc:
        where = f" (see '{exc.ctx.command_path} --help')" if exc.ctx is not None else ""
        _fail(exc.format_message() + where, 2)
    except click.ClickException as exc:
        _fail(exc.format_message(), exc.exit_code or 2)
    except (KeyboardInterrupt, typer.Abort):
        code = 130
    if code == 130 and terminated.seen:  # the same handling as Ctrl-C, its own status
        typer.echo("terminated (SIGTERM)", err=True)
        sys.exit(143)
    if code == 130:  # typer turns Ctrl-C into Exit(130) itself
        typer.echo("interrupted", err=True)
    sys.exit(code if isinstance(code, int) else 0)


class _SigtermAsInterrupt:
    """While a command runs, SIGTERM raises `skillpoint.errors.Terminated` (a `KeyboardInterrupt`).

    So ``kill``, ``systemd stop`` or ``docker stop`` get what Ctrl-C gets: a served robot held, the trace
    kept, a bench's finished episodes kept. ``seen`` says whether it came. The previous handler is put
    back afterwards; off the main thread (where no handler can be set) nothing changes.
    """

    def __init__(self) -> None:
        self.seen = False
        self._previous: Any = None

    def _raise(self, signum: int, frame: Any) -> None:
        from skillpoint.errors import Terminated

        self.seen = True
        raise Terminated(f"signal {signum}")

    def __enter__(self) -> _SigtermAsInterrupt:
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGTERM, self._raise)
        return self

    def __exit__(self, *exc: object) -> None:
        import signal

        if self._previous is not None:
            signal.signal(signal.SIGTERM, self._previous)
            self._previous = None


# The commands live in the sibling modules, one per sub-app. Keep each one thin: parse options,
# call the stage.


# --- option groups, declared once from the config dataclasses ----------------------------------

STAGE_NAMES = {"timeout_s": "--timeout", "cache_dir": "--cache"}
"""Option names that differ from ``--field-name``."""
stage_options = options_from("stages", StageOptions, names=STAGE_NAMES)
"""Stage 1 / Stage 2 choices, model servers, sampling and cache (`skillpoint.stages.StageOptions`)."""
loop_options = options_from("loop", AgentConfig)
"""The loop's settings (`skillpoint.agent.AgentConfig`)."""
link_options = options_from("link", RobotLink, names={"robot_timeout_s": "--robot-timeout"})
"""The robot a command drives: in process, or served (`skillpoint.remote.RobotLink`)."""

CHECK_IDENTITY_HELP = (
    "Check Stage 1's points against the pack's depth as the loop does (skillpoint.decision_point), "
    "on a pack with depth and a cell file (scenes export writes both)."
)
"""``--check-identity`` of ``decide`` and ``bench select``."""


def progress_columns(label: str) -> tuple[Any, ...]:
    """The progress bar of a long command: its label, the bar, finished / total, the time elapsed."""
    from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn

    return (TextColumn(label), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
