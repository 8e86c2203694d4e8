"""``skillpoint pointer train|eval``: the learned Stage-1 pointer."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from skillpoint.cli.app import (
    pointer_app,
)
from skillpoint.cli.options import (
    OutDir,
    options_from,
)
from skillpoint.pointer.config import PointerEvalConfig, PointerTrainConfig
from skillpoint.stages import StageOptions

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
