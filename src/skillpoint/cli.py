"""The `skillpoint` command line.

Each command imports its stage lazily, so `skillpoint --help` starts fast and a command only needs the
dependencies it uses; the option groups (stage choices and model settings, loop settings, training
settings) are declared once, from the config dataclasses' fields (`skillpoint.cli_options`). Errors a
user can cause (`SkillpointError`) print one clear line and exit 2.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from skillpoint.agent import AgentConfig
from skillpoint.cli_options import (
    AddressArg,
    CalibErrorOpt,
    CameraOpt,
    DisturbOpt,
    MoveNoiseOpt,
    OutDir,
    RayOpt,
    RerunOpt,
    SceneSizeOpt,
    SkillsOpt,
    SplitOpt,
    StartOpt,
    TaskOpt,
    WorkersOpt,
    known_task,
    move_noise,
    options_from,
    start_kinds,
)
from skillpoint.errors import SkillpointError
from skillpoint.pointer.config import PointerEvalConfig, PointerTrainConfig
from skillpoint.policy.config import TrainConfig
from skillpoint.remote.link import RobotLink
from skillpoint.remote.server import ServeConfig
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


# Commands are added below, grouped by stage. Keep each one thin: parse options, call the stage.


# --- option groups, declared once from the config dataclasses ----------------------------------

STAGE_NAMES = {"timeout_s": "--timeout", "cache_dir": "--cache"}
"""Option names that differ from ``--field-name``."""
stage_options = options_from("stages", StageOptions, names=STAGE_NAMES)
"""Stage 1 / Stage 2 choices, model servers, sampling and cache (`skillpoint.stages.StageOptions`)."""
loop_options = options_from("loop", AgentConfig)
"""The loop's settings (`skillpoint.agent.AgentConfig`)."""
link_options = options_from("link", RobotLink, names={"robot_timeout_s": "--robot-timeout"})
"""The robot a command drives: in process, or served (`skillpoint.remote.RobotLink`)."""


# --- Stage 1 and Stage 2 on one scene pack ------------------------------------------------------


CHECK_IDENTITY_HELP = (
    "Check Stage 1's points against the pack's depth as the loop does (skillpoint.decision_point), "
    "on a pack with depth and a cell file (scenes export writes both)."
)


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
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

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
    columns = (TextColumn("bench select"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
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


# --- the learned pointer -----------------------------------------------------------------------


@pointer_app.command("train")
@options_from("config", PointerTrainConfig, names={"num_threads": "--threads"})
def pointer_train(out: OutDir, config: PointerTrainConfig) -> None:
    """Render labelled scenes and train a pointing head on frozen features; writes a checkpoint to OUT."""
    from skillpoint.pointer.train import train_pointer

    result = train_pointer(config, out, progress=typer.echo)
    spent = ", ".join(f"{k.removesuffix('_s')} {v:.0f} s" for k, v in result.timings_s.items())
    typer.echo(
        f"trained a learned pointer of {len(result.names)} names on {result.images} images ({spent}); "
        f"written: {out}; use it with --pointer learned:{out}"
    )


@pointer_app.command("eval")
@options_from("config", PointerEvalConfig, names={"num_threads": "--threads"})
def pointer_eval(
    config: PointerEvalConfig,
    pointer: Annotated[
        list[str], typer.Option("--pointer", help="A learned pointer to score: learned:DIR; repeatable.")
    ],
    out: Annotated[Path | None, typer.Option("--out", help="Write the results as JSON here.")] = None,
    variants: Annotated[bool, typer.Option(help="Also print one line per task variant.")] = True,
) -> None:
    """Score learned pointers on held-out scenes beside the oracle + pointing-error rows."""
    import json

    from skillpoint.errors import ConfigError
    from skillpoint.pointer.evaluate import evaluate_pointers
    from skillpoint.stages import LEARNED_LABEL, ModelPool

    pool, pointers = ModelPool(), {}
    for spec in pointer:
        options = StageOptions(pointer=spec)
        if options.pointer != "learned" or options.pointer_model is None:
            raise ConfigError(f"pointer eval scores learned pointers (learned:DIR), got {spec!r}")
        learned = pool.learned(options.pointer_model)
        if config.threshold is not None:
            learned = learned.with_threshold(config.threshold)
        pointers[f"{LEARNED_LABEL} {options.pointer_model}"] = learned
    report = evaluate_pointers(config, pointers, progress=lambda line: typer.echo(line, err=True))
    for line in report.lines(variants):
        typer.echo(line)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(report.to_json(), indent=2) + "\n", encoding="utf-8")
        typer.echo(f"written: {out}")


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
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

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
    columns = (TextColumn(f"collect {skill}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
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


@app.command("eval-skill")
def eval_skill(
    skill: Annotated[str, typer.Option(help="pick | place | insert.")],
    ckpt: Annotated[Path, typer.Option(help="Checkpoint directory of the learned policy.")],
    episodes: Annotated[int, typer.Option(help="Held-out episodes per start kind (seeds 100000, ...).")] = 50,
    task: TaskOpt = "gear-3-shuffled",
    noise_xy: Annotated[
        float, typer.Option(help="+- Move-target noise in x and y, metres (--noise sets it with the yaw).")
    ] = 0.02,
    noise: MoveNoiseOpt = None,
    start: StartOpt = None,
    scripted: Annotated[bool, typer.Option(help="Also run the scripted expert on the same seeds.")] = True,
    out: Annotated[Path | None, typer.Option(help="Write per-seed results here (JSON).")] = None,
    split: SplitOpt = "dev",
    workers: WorkersOpt = 1,
    ray: RayOpt = None,
) -> None:
    """Success of a learned primitive from the post-Move start distribution, beside the scripted expert."""
    import json

    from rich.console import Console
    from rich.progress import Progress

    from skillpoint.policy.view import checkpoint_image_size
    from skillpoint.seeds import start_of
    from skillpoint.skills.evaluate import evaluate_skill, trials_table
    from skillpoint.skills.learned import LearnedSkill
    from skillpoint.skills.scripted import ScriptedSkill

    starts = start_kinds(skill, start)
    handover = move_noise(noise, noise_xy)
    first_seed = start_of(split)  # type: ignore[arg-type]
    image_size = checkpoint_image_size(ckpt)
    rows = {f"learned ({ckpt})": LearnedSkill(skill, ckpt)}
    if scripted:
        rows["scripted expert"] = ScriptedSkill(skill)
    with Progress() as progress:
        bar = progress.add_task(f"eval {skill}", total=episodes * len(rows) * len(starts))
        results = evaluate_skill(
            skill,
            rows,
            episodes,
            task=task,
            first_seed=first_seed,
            noise=handover,
            image_size=image_size,
            on_trial=lambda *_: progress.advance(bar),
            workers=workers,
            ray=ray,
            starts=starts,
        )
    title = f"{skill}: {split} seeds from {first_seed}, Move noise {handover.label()}"
    Console().print(trials_table(results, title))
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps({k: vars(v) for k, v in results.items()}, indent=2))


@skills_app.command("recipes")
def skills_recipes() -> None:
    """List the named skill recipes."""
    from skillpoint.skills.recipes import RECIPES

    for recipe in RECIPES.values():
        typer.echo(f"{recipe.describe()}\n    {recipe.summary}")


@skills_app.command("train")
def skills_train(
    out: OutDir,
    recipe: Annotated[
        str, typer.Option(help="The recipe (`skillpoint skills recipes` lists them).")
    ] = "paper",
    skill: Annotated[
        list[str] | None, typer.Option(help="Only this primitive (repeatable); default pick, insert, place.")
    ] = None,
    workers: WorkersOpt = 2,
) -> None:
    """Record demonstrations and train pick, insert and place from a recipe, timing each stage.

    Everything under --out is reused on a rerun (an interrupted run resumes). The checkpoints land in
    OUT/ckpt: run them in the loop with --skills learned:OUT/ckpt.
    """
    from skillpoint.skills.recipes import get_recipe, train_recipe

    try:
        chosen = get_recipe(recipe)
        if skill:
            chosen = chosen.with_skills(tuple(skill))
    except SkillpointError as exc:
        raise typer.BadParameter(str(exc), param_hint="--recipe/--skill") from None
    typer.echo(f"recipe {chosen.describe()}")
    train_recipe(chosen, out, workers=workers, echo=typer.echo)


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
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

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
    columns = (TextColumn("bench execute"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns) as progress:
        bar = progress.add_task("episodes", total=total)
        rows = run_execute(config, out, on_episode=lambda *_: progress.advance(bar), workers=workers, ray=ray)
        progress.update(bar, completed=sum(r.n for r in rows))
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
