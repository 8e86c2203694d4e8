"""A robot behind a server (``skillpoint robot serve|stop|resume|status``) and ``skillpoint cell check``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from skillpoint.cli.app import (
    cell_app,
    robot_app,
)
from skillpoint.cli.options import (
    AddressArg,
    CalibErrorOpt,
    CameraOpt,
    SceneSizeOpt,
    TaskOpt,
    options_from,
)
from skillpoint.remote.server import ServeConfig

# --- a robot behind a server ----------------------------------------------------------------------


@robot_app.command("serve")
@options_from("config", ServeConfig)
def robot_serve(
    config: ServeConfig,
    sim: Annotated[
        bool,
        typer.Option(
            "--sim",
            help="Serve the simulated cell (a real cell serves its driver with "
            "skillpoint.remote.server.RobotServer).",
        ),
    ] = False,
    task: TaskOpt = "gear-3",
    seed: Annotated[int, typer.Option(help="Seed of the first episode.")] = 0,
    scene_size: SceneSizeOpt = 512,
    policy_size: Annotated[int, typer.Option(help="Policy camera size (square), pixels.")] = 96,
    camera: CameraOpt = "ideal",
    calib_error: CalibErrorOpt = None,
) -> None:
    """Serve a robot's Robot protocol on --address until Ctrl-C (the simulator's truth: privileged)."""
    import logging
    import signal
    import threading

    from skillpoint.errors import ConfigError
    from skillpoint.remote.server import serve_sim

    if not sim:
        raise ConfigError(
            "only the simulated cell can be served from the command line (--sim); a real cell wraps its "
            "driver (a skillpoint.robot.Robot) in skillpoint.remote.server.RobotServer"
        )
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    from skillpoint.sensor import CameraSetup

    setup = CameraSetup.parse(camera, calib_error)
    server = serve_sim(task, seed, config, scene_size=scene_size, policy_size=policy_size, camera=setup)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())  # a clean hold and close on kill -TERM
    where = f"privileged channel on {config.privileged_at}" if config.privileged else "no privileged channel"
    server.serve(
        stop,
        on_ready=lambda: typer.echo(f"serving sim:{task} (seed {seed}) on {config.address}, {where}"),
    )


@robot_app.command("stop")
def robot_stop(address: AddressArg) -> None:
    """Emergency stop: the server holds the robot and refuses every motion until `robot resume`."""
    from skillpoint.remote.client import emergency_stop

    state = emergency_stop(address)
    typer.echo(
        f"emergency stop engaged on {address} (since {state['at']}): motion is refused until "
        f"'skillpoint robot resume {address}'"
    )


@robot_app.command("resume")
def robot_resume(address: AddressArg) -> None:
    """Release the emergency stop: the server accepts motion again."""
    from skillpoint.remote.client import resume

    was = resume(address)
    typer.echo(
        f"emergency stop released on {address}" if was else f"no emergency stop was engaged on {address}"
    )


@robot_app.command("status")
def robot_status(address: AddressArg) -> None:
    """The server's state: what it serves, emergency stop, holds, steps limited by its safety layer."""
    import json

    from skillpoint.remote.client import control

    typer.echo(json.dumps(control(address, "status"), indent=2))


@cell_app.command("check")
def cell_check(
    cell: Annotated[
        Path | None,
        typer.Option(help="The cell file to check (default: the robot's own cell, e.g. the simulator's)."),
    ] = None,
    robot: Annotated[
        str | None, typer.Option(help="A served robot's address (tcp://HOST:PORT); default: the simulator.")
    ] = None,
    task: TaskOpt = "gear-3",
    seed: Annotated[int, typer.Option(help="The simulated episode's seed.")] = 0,
    camera: CameraOpt = "ideal",
    calib_error: CalibErrorOpt = None,
    scene_size: SceneSizeOpt = 512,
    captures: Annotated[int, typer.Option(min=1, max=20, help="Parked captures registered.")] = 3,
    frames: Annotated[int, typer.Option(min=1, max=30, help="Depth frames fused per capture.")] = 5,
    json_out: Annotated[Path | None, typer.Option("--json", help="Also write the result as JSON.")] = None,
) -> None:
    """Park, capture, find the cell file's table and fixtures, report their offsets (mm); exit 1 if refused.

    The arm moves to the cell's home pose first. Without --robot the simulated cell is checked (its
    camera set by --camera and --calib-error); a served robot's camera is its own.
    """
    import json

    from rich.console import Console
    from rich.table import Table

    from skillpoint.cell import load_cell
    from skillpoint.cellcheck import check_cell
    from skillpoint.errors import ConfigError
    from skillpoint.sensor import CAMERA_WHERE_SERVED, CameraSetup

    setup = CameraSetup.parse(camera, calib_error)
    if robot is not None:
        if not setup.ideal:
            raise ConfigError(CAMERA_WHERE_SERVED)
        from skillpoint.remote.client import RemoteRobot

        bot = RemoteRobot(robot)
    else:
        from skillpoint.sim.env import EnvConfig, GearAssemblyEnv

        bot = GearAssemblyEnv(
            EnvConfig(
                task=task, scene_size=(scene_size, scene_size), render_policy_cameras=False, camera=setup
            )
        )
        bot.reset(seed=seed)
    try:
        bot.connect()
        target = load_cell(cell) if cell is not None else bot.cell()
        result = check_cell(bot, target, captures=captures, frames=frames)
    finally:
        bot.close()
    table = Table(title=f"cell check: {result.cell} ({captures} captures x {frames} frames)")
    for column in ("fixture", "offset before, mm", "after the correction, mm"):
        table.add_column(column)
    for label in target.shafts:
        before, after = result.before_m.get(label), result.after_m.get(label)
        table.add_row(
            label,
            "not seen" if before is None else f"{before * 1000:.1f}",
            "-" if after is None else f"{after * 1000:.1f}",
        )
    Console().print(table)
    if result.captures:
        typer.echo(result.captures[0].describe())
    if json_out is not None:
        json_out.write_text(json.dumps(result.to_dict(), indent=2) + "\n")
    if not result.ok:
        for problem in result.problems:
            typer.echo(f"refused: {problem}", err=True)
        raise typer.Exit(1)
    typer.echo(
        f"ok: every fixture within {result.config.max_residual_m * 1000:.0f} mm after the correction the "
        "loop applies"
    )
