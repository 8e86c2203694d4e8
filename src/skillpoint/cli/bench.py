"""The experiments: ``skillpoint decide`` (one scene pack) and ``skillpoint bench select|execute|paper``."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer

from skillpoint.agent import AgentConfig
from skillpoint.cli.app import (
    CHECK_IDENTITY_HELP,
    STAGE_NAMES,
    app,
    bench_app,
    link_options,
    loop_options,
    progress_columns,
    stage_options,
)
from skillpoint.cli.options import (
    CalibErrorOpt,
    CameraOpt,
    DisturbOpt,
    OutDir,
    RayOpt,
    RerunOpt,
    SceneSizeOpt,
    SplitOpt,
    TaskOpt,
    WorkersOpt,
    options_from,
)
from skillpoint.remote.link import RobotLink
from skillpoint.stages import StageOptions


@app.command()
@stage_options
def decide(
    scene: Annotated[Path, typer.Option("--scene", help="Scene pack directory (three images + scene.json).")],
    stages: StageOptions,
    out: Annotated[
        Path | None, typer.Option("--out", help="Output directory (default: SCENE/decision).")
    ] = None,
    check_identity: Annotated[bool, typer.Option(help=CHECK_IDENTITY_HELP)] = True,
) -> None:
    """Run the loop's Stage 1, identity check, marking and Stage 2 on one scene pack; write the record."""
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    from skillpoint.decide import PackStages, decide_pack, write_pack_decision
    from skillpoint.scenepack import load_pack_cell, load_scene_pack

    spec, images = load_scene_pack(scene)
    built = PackStages(stages).build(spec, directory=scene)
    cell = load_pack_cell(scene, spec) if check_identity else None
    result = decide_pack(spec, images, built.pointer, built.reasoner, cell)
    record = write_pack_decision(out or scene / "decision", result, scene=str(scene), **stages.settings())
    marked, points, decision = result.scene, result.points, result.decision
    error, correct = result.error, result.correct

    console = Console()
    table = Table("id", "image", "label", "kind", "u", "v", title=f"markers ({scene})")
    for m in marked.markers:
        table.add_row(str(m.id), m.image, m.label, m.kind, f"{m.u:.0f}", f"{m.v:.0f}")
    console.print(table)
    for check in result.identity:  # what the identity check changed, as the loop's trace says
        what = f"{check.label} on {check.image} {check.action}"
        console.print(f"identity check: {what} ({escape(check.reason)})")
    if points.missing:
        console.print(f"not found: {', '.join(f'{i}/{n}' for i, n in points.missing)}")
    if decision is None:
        console.print(f"[red]no decision[/red]: {escape(error or '')}")
    else:
        labels = {m.id: m.label for m in marked.markers}
        args = ", ".join(
            f"{i} ({labels.get(i, '?')})" for i in (decision.object_id, decision.target_id) if i is not None
        )
        console.print(f"decision: [bold]{decision.skill}[/bold]({args})  {escape(decision.rationale)}")
    console.print(f"correct: {correct}   written: {record.parent}")


# --- experiment 1: primitive selection ---------------------------------------------------------


@bench_app.command("select")
@options_from("stages", StageOptions, names=STAGE_NAMES, exclude=("pointer", "reasoner"))
def bench_select(
    packs: Annotated[
        list[Path], typer.Option("--packs", help="Scene-pack root (searched recursively); repeat for more.")
    ],
    out: OutDir,
    stages: StageOptions,
    pointer: Annotated[
        list[str] | None,
        typer.Option("--pointer", help="Stage 1: oracle | molmo | openai | learned:DIR; repeatable."),
    ] = None,
    reasoner: Annotated[
        list[str] | None,
        typer.Option(
            "--reasoner",
            help="Stage 2: rule | oracle | openai | openai:MODEL; repeat for one column group each.",
        ),
    ] = None,
    trials: Annotated[int, typer.Option(help="Trials per pack and column.")] = 10,
    workers: Annotated[int, typer.Option(help="Trials run at once (for slow model servers).")] = 1,
    check_identity: Annotated[bool, typer.Option(help=CHECK_IDENTITY_HELP)] = True,
) -> None:
    """Experiment 1: score pointer + reasoner choices on scene packs (the paper's Table 1); resumes."""
    from rich.console import Console
    from rich.markup import escape
    from rich.progress import Progress

    from skillpoint.bench.select import RESULTS_FILE, SelectConfig, render_table, run_select

    config = SelectConfig(
        packs=tuple(packs),
        pointers=tuple(pointer or ("oracle",)),
        reasoners=tuple(reasoner or ("rule",)),  # type: ignore[arg-type]  (parsed by SelectConfig)
        trials=trials,
        workers=workers,
        stages=stages,
        check_identity=check_identity,
    )
    console = Console()
    columns = progress_columns("bench select")
    try:
        with Progress(*columns, console=console, transient=True) as progress:
            bar = progress.add_task("trials", total=None)
            results = run_select(
                config,
                out,
                on_trial=lambda _r, done, total: progress.update(bar, completed=done, total=total),
            )
    except KeyboardInterrupt:
        console.print(
            f"interrupted: finished trials are kept in {out}; rerun the same command to continue",
            soft_wrap=True,
        )
        raise typer.Exit(130) from None
    console.print(render_table(results))
    for column, reason in results.unavailable.items():
        console.print(
            f"[red]{escape(column)} unavailable[/red], its remaining trials skipped: {escape(reason)}",
            soft_wrap=True,
        )
    done = len(results.records)
    console.print(f"{done}/{results.expected} trials finished; written: {out / RESULTS_FILE}", soft_wrap=True)
    if not results.complete:
        console.print("rerun the same command to run the missing trials")
        raise typer.Exit(1)


@bench_app.command("execute")
@options_from("stages", StageOptions, names=STAGE_NAMES, exclude=("point_noise",))
@loop_options
@link_options
def bench_execute(
    out: OutDir,
    stages: StageOptions,
    loop: AgentConfig,
    link: RobotLink,
    task: TaskOpt = "gear-3",
    episodes: Annotated[int, typer.Option(help="Episodes per row (seeds from --first-seed).")] = 50,
    split: SplitOpt = "dev",
    first_seed: Annotated[
        int | None,
        typer.Option(help="Seed of the first episode (default: the split's first); inside --split."),
    ] = None,
    skills: Annotated[str | None, typer.Option(help="learned:DIR for the proposed system's row.")] = None,
    monolithic: Annotated[
        list[str] | None,
        typer.Option(
            help="Whole-task policy checkpoint, CKPT or NAME=CKPT (a baseline row each); repeatable."
        ),
    ] = None,
    scripted: Annotated[bool, typer.Option(help="Include the scripted-skills upper bound.")] = True,
    point_noise: Annotated[
        list[str] | None,
        typer.Option(
            help="Pointing-error condition, one set of rows each; repeatable: perfect | STD_PX | mask, "
            "optionally +miss=R +confusion=R (e.g. --point-noise perfect --point-noise 8 "
            "--point-noise mask+miss=0.1)."
        ),
    ] = None,
    scene_size: SceneSizeOpt = 512,
    camera: CameraOpt = "ideal",
    calib_error: CalibErrorOpt = None,
    disturb: DisturbOpt = 0,
    workers: WorkersOpt = 1,
    ray: RayOpt = None,
    rerun: RerunOpt = None,
) -> None:
    """Experiment 2: full-task and per-gear success of reasoner + learned skills vs a monolithic policy."""
    from rich.console import Console
    from rich.progress import Progress

    from skillpoint.bench.execute import ExecuteConfig, render_judges, render_table, run_execute
    from skillpoint.sensor import CameraSetup

    config = ExecuteConfig(
        camera=CameraSetup.parse(camera, calib_error),
        split=split,
        first_seed=first_seed,
        task=task,
        episodes=episodes,
        stages=stages,
        noises=tuple(point_noise or ("perfect",)),
        skills=skills,
        monolithic=tuple(monolithic or ()),
        scripted=scripted,
        agent=loop,
        scene_size=scene_size,
        disturb=disturb,
        link=link,
        rerun=rerun,
    )
    total = episodes * len(config.rows())
    columns = progress_columns("bench execute")
    started, ran = time.perf_counter(), 0
    with Progress(*columns) as progress:
        bar = progress.add_task("episodes", total=total)

        def finished(*_: object) -> None:
            nonlocal ran
            ran += 1
            progress.advance(bar)

        rows = run_execute(config, out, on_episode=finished, workers=workers, ray=ray)
        progress.update(bar, completed=sum(r.n for r in rows))
    minutes, seconds = divmod(round(time.perf_counter() - started), 60)
    where = f"{workers} worker{'s' if workers != 1 else ''}" if ray is None else f"Ray ({ray})"
    typer.echo(f"ran {ran} episode{'s' if ran != 1 else ''} in {minutes} min {seconds} s on {where}")
    title = (
        f"Experiment 2 ({task}, {config.split} seeds {config.first_seed}..{config.first_seed + episodes - 1})"
    )
    Console().print(render_table(rows, title))
    judges = render_judges(rows)
    if judges is not None:
        Console().print(judges)
    typer.echo(f"results: {out / 'results.json'}")


@bench_app.command("paper")
@loop_options
def bench_paper(
    out: OutDir,
    loop: AgentConfig,
    split: SplitOpt = "test",
    skills: Annotated[
        str | None,
        typer.Option(help="learned:DIR, the proposed system's skills (default: scripted, an upper bound)."),
    ] = None,
    pointer: Annotated[
        str | None,
        typer.Option(help="learned:DIR, the learned pointer beside the oracle (both experiments)."),
    ] = None,
    monolithic: Annotated[
        list[str] | None,
        typer.Option(help="Whole-task policy checkpoint (a baseline row per task); repeatable."),
    ] = None,
    episodes: Annotated[int, typer.Option(help="Experiment-2 episodes per row.")] = 50,
    packs: Annotated[int, typer.Option(help="Experiment-1 scene packs per task.")] = 20,
    task: Annotated[
        list[str] | None, typer.Option(help="Task variant; repeatable (default the paper's four).")
    ] = None,
    point_noise: Annotated[
        list[str] | None,
        typer.Option(
            help="Pointing-error condition; repeatable (default perfect, 8, 8+confusion=0.1, "
            "mask+miss=0.1+confusion=0.1)."
        ),
    ] = None,
    scene_size: SceneSizeOpt = 256,
    workers: WorkersOpt = 1,
    ray: RayOpt = None,
) -> None:
    """Both experiments, every table and plot of docs/EXPERIMENTS.md, from one command (resumable)."""
    from skillpoint.bench.paper import PAPER_CONDITIONS, PAPER_TASKS, PaperConfig, run_paper

    config = PaperConfig(
        skills=skills,
        pointer=pointer,
        monolithic=tuple(monolithic or ()),
        split=split,  # type: ignore[arg-type]  (checked by SplitOpt)
        episodes=episodes,
        packs=packs,
        tasks=tuple(task or PAPER_TASKS),
        conditions=tuple(point_noise or PAPER_CONDITIONS),
        scene_size=scene_size,
        agent=loop,
    )
    results = run_paper(config, out, workers=workers, ray=ray, echo=typer.echo)
    typer.echo(f"took {results['wall_s']:.0f} s; tables: {out / 'table.md'}")
