"""The paper's tables and plots in one command: ``skillpoint bench paper --split test --out DIR``.

It runs, each part resumable (a rerun into the same ``DIR`` runs only what is missing):

1. **Experiment 1** (primitive selection): scene packs of every task at the scripted expert's decision
   points (``DIR/packs/<task>``, seeds from the split), scored by the rule reasoner over the oracle
   pointer and, with ``pointer``, the learned one, under every pointing-error condition
   (``DIR/select/<task>/<condition>``, `skillpoint.bench.select`).
2. **Experiment 2** (execution): per task and pointer, the loop with the learned skills under every
   condition, and the monolithic policy's row when given (``DIR/execute/<task>-<pointer>``,
   `skillpoint.bench.execute`).

Then it writes ``DIR/results.json`` (every row, k/n with its Wilson 95 % interval, what it reads of
the simulator), ``DIR/table.md`` (the tables as docs/EXPERIMENTS.md shows them) and two plots:
``success_vs_pointing_error.png`` (full-task success per task against the condition, one line per
pointer, Wilson intervals as error bars) and ``skills_and_judges.png`` (per-skill success and the
observed judge's agreement with the simulator's).
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from skillpoint.agent import AgentConfig
from skillpoint.bench.execute import ExecuteConfig, Row, run_execute
from skillpoint.bench.packs import export_scene_packs
from skillpoint.bench.select import SelectConfig, run_select, slug
from skillpoint.bench.trials import write_json
from skillpoint.errors import ConfigError
from skillpoint.perception.noise import PointNoise
from skillpoint.seeds import Split, check_range, start_of
from skillpoint.sim.tasks import TASKS
from skillpoint.stages import StageOptions
from skillpoint.stats import format_rate, wilson_interval

PAPER_TASKS = ("gear-3", "gear-3-misplaced", "gear-3-stacked", "gear-3-distractor")
PAPER_CONDITIONS = ("perfect", "8", "8+confusion=0.1", "mask+miss=0.1+confusion=0.1")
PLOTS = ("success_vs_pointing_error.png", "skills_and_judges.png")


@dataclass(frozen=True)
class PaperConfig:
    """What ``bench paper`` runs.

    Attributes:
        skills: ``learned:DIR``, the skills of the proposed system (Experiment 2), or None for the
            scripted skills (an upper bound that reads the simulator; labelled as such).
        pointer: the learned pointer's checkpoint (``learned:DIR``), a second pointer beside the
            oracle in both experiments; None: the oracle only.
        monolithic: whole-task policy checkpoints, one baseline row per task each.
        split: the seeds (`skillpoint.seeds`): ``test`` for the final tables, ``dev`` to try it.
        episodes: Experiment-2 episodes per row.
        packs: Experiment-1 scene packs per task.
        tasks: the task variants.
        conditions: the pointing-error conditions (`PointNoise.parse` specs).
        scene_size: the scene camera's size (VLM images and packs).
        agent: the loop's settings.
    """

    skills: str | None = None
    pointer: str | None = None
    monolithic: tuple[str, ...] = ()
    split: Split = "test"
    episodes: int = 50
    packs: int = 20
    tasks: tuple[str, ...] = PAPER_TASKS
    conditions: tuple[str, ...] = PAPER_CONDITIONS
    scene_size: int = 256
    agent: AgentConfig = field(default_factory=AgentConfig)

    def __post_init__(self) -> None:
        unknown = [t for t in self.tasks if t not in TASKS]
        if unknown:
            raise ConfigError(f"unknown tasks {unknown}; known: {', '.join(TASKS)}")
        if not self.tasks or not self.conditions:
            raise ConfigError("give at least one task and one pointing-error condition")
        for c in self.conditions:
            PointNoise.parse(c)  # a bad spec is refused before anything runs
        if self.pointer is not None and not self.pointer.startswith("learned:"):
            raise ConfigError(f"pointer must be learned:DIR (the oracle always runs), got {self.pointer!r}")
        if self.episodes < 1 or self.packs < 1:
            raise ConfigError(f"episodes and packs must be >= 1, got {self.episodes}, {self.packs}")
        check_range(start_of(self.split), max(self.episodes, self.packs), self.split)

    @property
    def pointers(self) -> tuple[str, ...]:
        """Stage-1 pointers, the oracle first."""
        return ("oracle",) if self.pointer is None else ("oracle", self.pointer)

    def pointer_name(self, pointer: str) -> str:
        """``oracle`` or ``learned`` (a folder and plot name)."""
        return pointer.split(":", 1)[0]

    def execute_config(self, task: str, pointer: str) -> ExecuteConfig:
        """Experiment 2 of one task and pointer: the loop's rows, and the monolithic with the oracle."""
        return ExecuteConfig(
            task=task,
            episodes=self.episodes,
            split=self.split,
            stages=StageOptions(pointer=pointer),
            noises=self.conditions,
            skills=self.skills,
            monolithic=self.monolithic if pointer == "oracle" else (),
            scripted=self.skills is None,
            agent=self.agent,
            scene_size=self.scene_size,
        )


def run_paper(
    config: PaperConfig,
    out: str | Path,
    workers: int = 1,
    ray: str | None = None,
    echo: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Run (or continue) both experiments into ``out``; write results.json, table.md and the plots."""
    out = Path(out)
    say = echo or (lambda _line: None)
    t0 = time.perf_counter()
    selection = _experiment_1(config, out, say)
    execution = []
    for task in config.tasks:
        for pointer in config.pointers:
            where = out / "execute" / f"{task}-{config.pointer_name(pointer)}"
            say(f"experiment 2: {task}, {config.pointer_name(pointer)} pointer -> {where}")
            rows = run_execute(config.execute_config(task, pointer), where, workers=workers, ray=ray)
            execution += [_execution_row(task, config.pointer_name(pointer), r) for r in rows]
    results = {
        "split": config.split,
        "first_seed": start_of(config.split),
        "episodes": config.episodes,
        "packs": config.packs,
        "tasks": list(config.tasks),
        "conditions": list(config.conditions),
        "pointers": [config.pointer_name(p) for p in config.pointers],
        "skills": config.skills or "scripted",
        "selection": selection,
        "execution": execution,
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    write_json(out / "results.json", results)
    (out / "table.md").write_text(markdown(results))
    plot(results, out)
    say(f"results: {out / 'results.json'}, {out / 'table.md'}, " + ", ".join(str(out / p) for p in PLOTS))
    return results


def _experiment_1(config: PaperConfig, out: Path, say: Callable[[str], None]) -> list[dict[str, Any]]:
    """Scene packs per task, then the rule reasoner over each pointer per condition; one row per cell."""
    for task in config.tasks:
        packs = out / "packs" / task
        if not (packs / "done").is_file():  # exported in one go; a half export is redone
            say(f"experiment 1: {config.packs} scene packs of {task} -> {packs}")
            export_scene_packs(
                task, config.packs, packs, first_seed=start_of(config.split), image_size=config.scene_size
            )
            (packs / "done").write_text("")
    rows = []
    for task, condition in itertools.product(config.tasks, config.conditions):
        where = out / "select" / task / slug(condition)
        say(f"experiment 1: {task}, pointing error {condition} -> {where}")
        select = SelectConfig(
            packs=(out / "packs" / task,),
            pointers=tuple(config.pointers),
            reasoners=("rule",),
            trials=1,  # the rule reasoner is deterministic; a VLM column is `bench select`'s, with trials
            stages=StageOptions(point_noise=condition),
        )
        results = run_select(select, where)
        for column in results.columns:
            for env in results.environments:
                for question in results.questions:
                    cell = results.cell(env, column.id, question)
                    if cell is None:
                        continue
                    rows.append(
                        {
                            "task": task,
                            "environment": env,
                            "pointer": column.options.pointer,
                            "column": column.id,
                            "condition": column.options.noise_label(),
                            "question": question,
                            "baseline": column.baseline,
                            **cell.to_json(),
                        }
                    )
    return rows


def _execution_row(task: str, pointer: str, row: Row) -> dict[str, Any]:
    summary = row.summary()
    return {"task": task, "pointer": pointer, **summary}


def markdown(results: dict[str, Any]) -> str:
    """The two experiments as Markdown tables (what docs/EXPERIMENTS.md shows)."""
    lines = [
        f"# The paper's tables ({results['split']} seeds from {results['first_seed']}; "
        f"skills: {results['skills']})",
        "",
        "## Experiment 1: primitive selection (rule reasoner)",
        "",
        "| task | scenes | pointer | pointing error | question | correct [Wilson 95 %] |",
        "|---|---|---|---|---|---|",
    ]
    for r in results["selection"]:
        lines.append(
            f"| {r['task']} | {r['environment']} | {r['column']}{' (baseline)' if r['baseline'] else ''} | "
            f"{r['condition']} | {r['question']} | {r['text']} |"
        )
    lines += [
        "",
        "## Experiment 2: execution",
        "",
        "| task | system | full task [Wilson 95 %] | per skill: success | judge agreement "
        "| reads the simulator |",
        "|---|---|---|---|---|---|",
    ]
    for r in results["execution"]:
        per = (r.get("judges") or {}).get("skills", {})
        skills = ", ".join(f"{s} {c['sim_success']}/{c['n']}" for s, c in per.items())
        agree = ", ".join(f"{s} {c['agree']}/{c['n']}" for s, c in per.items())
        truth = "; ".join(r.get("reads_truth") or []) or "nothing"
        rate = format_rate(r["k"], r["n"], interval=True) if r["n"] else "-"
        lines.append(f"| {r['task']} | {r['row']} | {rate} | {skills or '-'} | {agree or '-'} | {truth} |")
    return "\n".join(lines) + "\n"


def plot(results: dict[str, Any], out: Path) -> list[Path]:
    """Write `PLOTS` into ``out`` (matplotlib, no display): success against pointing error, skills."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:  # the plots extra
        raise ConfigError('the plots need matplotlib: pip install -e ".[plots]"') from exc
    paths = []
    tasks = results["tasks"]
    conditions = [PointNoise.parse(c).label() for c in results["conditions"]]
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.2 * len(tasks), 3.8), sharey=True, squeeze=False)
    for ax, task in zip(axes[0], tasks, strict=True):
        rows = [r for r in results["execution"] if r["task"] == task and r.get("system") != "monolithic"]
        for pointer in results["pointers"]:
            mine = [r for r in rows if r["pointer"] == pointer]
            xs, ys, lo, hi = [], [], [], []
            for i, condition in enumerate(results["conditions"]):
                match = [
                    r for r in mine if r.get("point_noise") == PointNoise.parse(condition).spec() and r["n"]
                ]
                if not match:
                    continue
                r = match[0]
                p = r["k"] / r["n"]
                a, b = wilson_interval(r["k"], r["n"])
                xs.append(i)
                ys.append(p)
                lo.append(p - a)
                hi.append(b - p)
            if xs:
                ax.errorbar(xs, ys, yerr=[lo, hi], marker="o", capsize=3, label=f"{pointer} pointer")
        for r in results["execution"]:
            if r["task"] == task and r.get("system") == "monolithic" and r["n"]:
                ax.axhline(r["k"] / r["n"], color="grey", linestyle="--", label="monolithic policy")
        ax.set_title(task)
        ax.set_xticks(range(len(conditions)), conditions, rotation=30, ha="right", fontsize=8)
        ax.set_ylim(-0.03, 1.03)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("full task success (Wilson 95 %)")
    axes[0][0].legend(fontsize=8, loc="lower left")
    fig.suptitle(f"Experiment 2: {results['split']} seeds, {results['episodes']} episodes a point")
    fig.tight_layout()
    paths.append(out / PLOTS[0])
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    skills = sorted({s for r in results["execution"] for s in (r.get("judges") or {}).get("skills", {})})
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), squeeze=False)
    names, success, agree = [], [], []
    for r in results["execution"]:
        per = (r.get("judges") or {}).get("skills", {})
        if not per:
            continue
        names.append(f"{r['task']}\n{r['pointer']}, {r.get('point_noise_label', '')}")
        success.append([_rate(per.get(s), "sim_success") for s in skills])
        agree.append([_rate(per.get(s), "agree") for s in skills])
    for ax, values, title in (
        (axes[0][0], success, "skill success (simulator)"),
        (axes[0][1], agree, "observed judge agrees"),
    ):
        width = 0.8 / max(1, len(skills))
        for j, skill in enumerate(skills):
            ax.bar([i + j * width for i in range(len(names))], [v[j] for v in values], width, label=skill)
        ax.set_xticks(
            [i + 0.4 - width / 2 for i in range(len(names))], names, rotation=60, ha="right", fontsize=6
        )
        ax.set_ylim(0, 1.05)
        ax.set_title(title)
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    paths.append(out / PLOTS[1])
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths


def _rate(counts: dict[str, int] | None, key: str) -> float:
    if not counts or not counts["n"]:
        return 0.0
    return counts.get(key, 0) / counts["n"]


__all__ = ["PAPER_CONDITIONS", "PAPER_TASKS", "PLOTS", "PaperConfig", "markdown", "plot", "run_paper"]
