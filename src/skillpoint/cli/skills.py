"""The primitives' skills: ``skillpoint eval-skill`` and ``skillpoint skills recipes|train``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from skillpoint.cli.app import (
    app,
    skills_app,
)
from skillpoint.cli.options import (
    MoveNoiseOpt,
    OutDir,
    RayOpt,
    SplitOpt,
    StartOpt,
    TaskOpt,
    WorkersOpt,
    move_noise,
    start_kinds,
)
from skillpoint.errors import SkillpointError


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
