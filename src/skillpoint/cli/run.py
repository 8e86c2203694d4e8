"""One episode of the loop (``skillpoint run``) and the offline demo (``skillpoint demo``)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from skillpoint.agent import AgentConfig
from skillpoint.cli.app import (
    app,
    link_options,
    loop_options,
    stage_options,
)
from skillpoint.cli.options import (
    CalibErrorOpt,
    CameraOpt,
    DisturbOpt,
    OutDir,
    RerunOpt,
    SceneSizeOpt,
    SkillsOpt,
    known_task,
)
from skillpoint.remote.link import RobotLink
from skillpoint.stages import StageOptions

# --- the loop -----------------------------------------------------------------------------------


@app.command()
@stage_options
@loop_options
@link_options
def run(
    out: OutDir,
    stages: StageOptions,
    loop: AgentConfig,
    link: RobotLink,
    task: Annotated[
        str | None,
        typer.Option(
            help="Task variant (see `skillpoint tasks`); default gear-3, with --robot the served one.",
            callback=known_task,
        ),
    ] = None,
    seed: Annotated[
        int | None,
        typer.Option(
            help="Episode seed; default 100000, the first development seed (skillpoint.seeds). With "
            "--robot, the served episode as it is; a seed resets the served simulator to it (over its "
            "privileged channel)."
        ),
    ] = None,
    skills: SkillsOpt = "scripted",
    video_size: Annotated[int, typer.Option(help="Episode video size in pixels (0: no video).")] = 320,
    scene_size: SceneSizeOpt = 512,
    camera: CameraOpt = "ideal",
    calib_error: CalibErrorOpt = None,
    disturb: DisturbOpt = 0,
    overwrite: Annotated[
        bool,
        typer.Option(
            help="Replace a run already in --out. Without it an --out that holds a run is refused. "
            "Only the run's own files are removed (run.json, steps/, episode.mp4, episode.json, "
            "report.html); other files in --out stay."
        ),
    ] = False,
    cell: Annotated[
        Path | None,
        typer.Option(help="Cell file (TOML) whose geometry the loop uses instead of the robot's own."),
    ] = None,
    object_image: Annotated[
        Path | None, typer.Option(help="Photo of the parts alone, instead of the robot's object image.")
    ] = None,
    goal_image: Annotated[
        Path | None, typer.Option(help="Photo of the assembled cell from the scene camera.")
    ] = None,
    goal_depth: Annotated[
        Path | None,
        typer.Option(help="The goal's depth map, same camera: .npy metres or 16-bit PNG millimetres."),
    ] = None,
    rerun: RerunOpt = None,
) -> None:
    """Run the assembly loop once: trace, episode video and HTML report in --out.

    An --out that already holds a run is refused unless --overwrite.
    """
    from skillpoint.runs import RunConfig, run_episode
    from skillpoint.sensor import CameraSetup

    config = RunConfig(
        camera=CameraSetup.parse(camera, calib_error),
        task=task,
        seed=seed,
        stages=stages,
        skills=skills,
        agent=loop,
        video_size=video_size,
        scene_size=scene_size,
        disturb=disturb,
        cell_file=cell,
        object_image=object_image,
        goal_image=goal_image,
        goal_depth=goal_depth,
        link=link,
        rerun=rerun,
    )
    try:
        result = run_episode(config, out, echo=typer.echo, overwrite=overwrite)
    except KeyboardInterrupt as exc:  # Ctrl-C or SIGTERM: the robot was held, the trace is kept
        from skillpoint.errors import interruption

        held = " (a served robot was asked to hold)" if link.remote else ""
        typer.echo(f"{interruption(exc)}{held}; what it recorded: {out / 'report.html'}", err=True)
        raise
    verdict = "assembled" if result.success else "not assembled"
    typer.echo(f"{verdict} (ended by {result.ended_by}); report: {out / 'report.html'}")
    if result.ended_by == "error":  # a model server, the simulator or a skill failed: not a clean run
        raise typer.Exit(1)


@app.command()
def demo(
    fast: Annotated[
        bool, typer.Option(help="Smoke version: 2 demos, 20 training steps (about a minute).")
    ] = False,
    out: Annotated[
        Path | None, typer.Option(help="Artefact directory (default artifacts/demo[-fast]).")
    ] = None,
    place: Annotated[
        bool,
        typer.Option(
            help="Record, train and run `place` too (and the loop on gear-3-misplaced, which needs it); "
            "--no-place: pick and insert on gear-3 only."
        ),
    ] = True,
    camera: CameraOpt = "ideal",
    calib_error: CalibErrorOpt = None,
) -> None:
    """Collect demonstrations, train the primitives, run the loop offline; prints where the reports are."""
    import dataclasses

    from skillpoint.demo import DemoConfig, run_demo
    from skillpoint.sensor import CameraSetup

    config = DemoConfig.fast() if fast else DemoConfig()
    if not place:
        config = config.without_place()
    if out is not None:
        config = dataclasses.replace(config, out=out)
    config = dataclasses.replace(config, camera=CameraSetup.parse(camera, calib_error))
    run_demo(config, echo=typer.echo)
