"""Experiment 1 of the paper: primitive selection on scene packs (``skillpoint bench select``).

Scene packs (exported from the simulator, or a user's real photo packs in the same format) x columns
(a pointer and a reasoner, e.g. ``oracle`` + ``openai:gpt-4.1``) x trials. Each trial runs Stage 1,
marking and Stage 2 on one pack (`skillpoint.decide.decide_pack`) and scores the decision against the
pack's ``accept`` (`skillpoint.scenepack.score_decision`). A reasoner that gives no valid decision
counts as wrong, with its error recorded. The table is the paper's Table 1: rows are the packs'
``environment`` ("sim", "real-1", ...), columns are (pointer + reasoner) x the packs' ``question``
(Pick, Insert), cells ``k/n (p%)`` with the Wilson 95 % interval; its model and its renderings are
`skillpoint.bench.select_table`, this module is the loop that fills it (`run_select`).

The output directory::

    bench.json      what it holds: each column's settings, each pack's digest (refuses a mismatch)
    trials.jsonl    one line per finished trial, appended as it finishes (the resume log)
    results.json    config, per-cell k/n and interval, every trial of this request
    table.md        the table as Markdown
    traces/<column>/<pack>/trial-NN/   marked images, prompt, model replies, decision.json

Resume: trials are keyed by (column, pack, trial index). A rerun into the same ``--out`` skips the
trials already in ``trials.jsonl`` and runs the rest, so an interrupted bench continues where it
stopped and ``--trials 10`` after ``--trials 5`` runs only trials 5-9. Columns and packs may be added
to an existing output directory; a column whose settings differ from the stored ones under the same
name (another server, votes, effort, point format, ...) or a pack whose files changed is refused.

An unreachable model server (or a missing API key or extra) does not stop the bench: that column is
marked unavailable with the server's message, its remaining trials are skipped, the other columns
run, and a rerun retries the skipped trials.
"""

from __future__ import annotations

import hashlib
import logging
import re
import zlib
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from contextlib import closing
from dataclasses import dataclass, field, replace
from functools import partial
from pathlib import Path
from typing import Any

from skillpoint.bench.select_table import FORMAT, SelectResults, markdown_table, render_table
from skillpoint.bench.trials import TrialLog, output_lock, settings_diff, stored_settings, write_json
from skillpoint.decide import PackDecision, PackStages, decide_pack, write_pack_decision
from skillpoint.errors import BackendUnavailableError, ConfigError, MissingExtraError
from skillpoint.perception.learned_pointer import LABEL as LEARNED_LABEL
from skillpoint.scenepack import ScenePackSpec, find_scene_packs, load_pack_cell, load_scene_pack, read_spec
from skillpoint.stages import POINTERS, REASONERS, StageOptions, split_pointer
from skillpoint.types import IMAGE_NAMES
from skillpoint.vlm.profiles import is_reasoning_model
from skillpoint.vlm.secrets import scrub_env

log = logging.getLogger(__name__)

BENCH_FILE = "bench.json"
TRIALS_FILE = "trials.jsonl"
RESULTS_FILE = "results.json"
TABLE_FILE = "table.md"
TRACES_DIR = "traces"

BASELINES: dict[str, str] = {
    "rule": "baseline: geometric rule on the marker table, no model",
    "oracle": "baseline: the pack's accepted answer (upper bound), no model",
}
"""Reasoners that are not VLMs, with how the table and JSON describe them."""


@dataclass(frozen=True)
class ReasonerSpec:
    """A Stage-2 choice of one column: a reasoner name and, for ``openai``, a model.

    Attributes:
        name: a key of `skillpoint.stages.REASONERS`.
        model: the model id (``openai`` only); None takes the bench's ``--model``.
    """

    name: str
    model: str | None = None

    def __post_init__(self) -> None:
        if self.name not in REASONERS:
            raise ConfigError(f"unknown reasoner {self.name!r}; valid: {', '.join(REASONERS)}")
        if self.model is not None and self.name != "openai":
            raise ConfigError(f"reasoner {self.name!r} takes no model (got {self.model!r}); only openai does")
        if self.model is not None and not self.model.strip():
            raise ConfigError("an empty model id; write openai:MODEL, e.g. openai:gpt-4.1")

    @classmethod
    def parse(cls, text: str) -> ReasonerSpec:
        """Read ``NAME`` or ``NAME:MODEL`` (split at the first colon: ``openai:qwen2.5vl:7b`` works).

        Raises:
            ConfigError: an unknown name, or a model for a reasoner that takes none.
        """
        name, sep, model = text.strip().partition(":")
        return cls(name, model if sep else None)

    def __str__(self) -> str:
        return self.name if self.model is None else f"{self.name}:{self.model}"


@dataclass(frozen=True)
class Column:
    """One column group of the table: a pointer and a reasoner with their resolved settings.

    Attributes:
        id: the name in the table, JSON and trace paths, e.g. ``oracle+openai:gpt-4.1``.
        options: the resolved stage options of every trial in this column.
        check_identity: check the points against the depth, as the loop does
            (`skillpoint.decision_point`), on every pack with depth and a cell file.
    """

    id: str
    options: StageOptions
    check_identity: bool = True

    @property
    def baseline(self) -> bool:
        """Whether a baseline answered: a Stage 2 without a model, or points from the simulator's masks.

        That is the ``rule`` or ``oracle`` reasoner, or Stage 1's points redrawn in the simulator's
        masks (``mask`` noise). Ground-truth points under a model's reasoning are the experiment's own
        setting (the paper's), and the description says so.
        """
        return self.options.reasoner in BASELINES or self.options.noise.mode == "mask"

    @property
    def description(self) -> str:
        """What the column is, in words (baselines say so)."""
        o = self.options
        stage1 = "ground-truth points" if o.pointer == "oracle" else f"{o.pointer} pointer"
        if o.pointer == "learned":
            stage1 = LEARNED_LABEL
        if o.pointer in ("openai", "molmo", "learned") and o.settings()["pointer_model"]:
            stage1 += f" ({o.settings()['pointer_model']})"
        if o.reasoner in BASELINES:
            stage2 = f"{o.reasoner} {BASELINES[o.reasoner]}"
        elif o.uses_model:
            stage2 = f"VLM {o.model}" + (f" at {o.base_url}" if o.base_url else "")
        else:
            stage2 = f"reasoner {o.reasoner}"
        return f"{stage1}; {stage2}"

    def header(self) -> str:
        """The column group's name as the table prints it, with its pointing-error condition.

        E.g. ``oracle+rule (gauss 8 px) [baseline]``: the id alone does not say the condition, and two
        benches of one column under two conditions must not print the same table.
        """
        head = f"{self.id} ({self.options.noise_label()})"
        return f"{head} [baseline]" if self.baseline else head

    def to_json(self) -> dict[str, Any]:
        """The column in ``results.json`` and ``bench.json``."""
        return {
            "id": self.id,
            "baseline": self.baseline,
            "description": self.description,
            "settings": {**self.options.settings(), "check_identity": self.check_identity},
        }


@dataclass(frozen=True)
class SelectConfig:
    """What experiment 1 runs.

    Attributes:
        packs: scene-pack roots (each is searched recursively; a root may itself be a pack).
        pointers: Stage-1 names (keys of `skillpoint.stages.POINTERS`).
        reasoners: Stage-2 choices (`ReasonerSpec`, or ``"NAME[:MODEL]"`` strings).
        trials: trials per pack and column (VLMs are stochastic; baselines are still counted).
        stages: the model, server, sampling and cache options shared by every column; its
            ``pointer``, ``reasoner`` and ``model`` are set per column.
        workers: trials run at once (model requests are slow; baselines gain nothing).
        check_identity: check Stage 1's points against the depth as the loop does, on every pack
            with depth and a cell file (``--no-check-identity``: score the pointer's raw points).
    """

    packs: tuple[Path, ...]
    pointers: tuple[str, ...] = ("oracle",)
    reasoners: tuple[ReasonerSpec, ...] = (ReasonerSpec("rule"),)
    trials: int = 10
    stages: StageOptions = field(default_factory=StageOptions)
    workers: int = 1
    check_identity: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "packs", tuple(Path(p) for p in self.packs))
        object.__setattr__(
            self,
            "reasoners",
            tuple(r if isinstance(r, ReasonerSpec) else ReasonerSpec.parse(r) for r in self.reasoners),
        )
        object.__setattr__(self, "pointers", tuple(self.pointers))
        if not self.packs:
            raise ConfigError("no scene-pack roots; give at least one --packs DIR")
        if not self.pointers:
            raise ConfigError(f"no pointer; give at least one --pointer ({', '.join(POINTERS)})")
        if not self.reasoners:
            raise ConfigError(f"no reasoner; give at least one --reasoner ({', '.join(REASONERS)})")
        unknown = [p for p in self.pointers if split_pointer(p)[0] not in POINTERS]
        if unknown:
            raise ConfigError(f"unknown pointers {unknown}; valid: {', '.join(POINTERS)}")
        if self.trials < 1:
            raise ConfigError(f"trials must be >= 1, got {self.trials}")
        if self.workers < 1:
            raise ConfigError(f"workers must be >= 1, got {self.workers}")
        ids = [c.id for c in self.columns()]
        dupes = sorted({i for i in ids if ids.count(i) > 1})
        if dupes:
            raise ConfigError(f"columns given twice: {dupes}; give each pointer and reasoner once")

    def columns(self) -> tuple[Column, ...]:
        """Every (pointer, reasoner) combination, pointers outermost, with resolved options.

        The ``openai`` reasoner's model is the spec's, else ``stages.model``; the effort applies to
        reasoning models only. The ``openai`` pointer's model is ``stages.pointer_model``, else
        ``stages.model``, in every column.
        """
        base = self.stages
        columns = []
        for pointer in self.pointers:
            for spec in self.reasoners:
                model = spec.model or base.model
                is_vlm = spec.name == "openai"
                options = replace(
                    base,
                    pointer=pointer,
                    reasoner=spec.name,
                    model=model,
                    pointer_model=base.pointer_model or (base.model if pointer == "openai" else None),
                    reasoning_effort=base.reasoning_effort if is_vlm and is_reasoning_model(model) else None,
                )
                stage1 = pointer
                if pointer in ("openai", "molmo") and options.settings()["pointer_model"]:
                    stage1 = f"{pointer}:{options.settings()['pointer_model']}"
                stage2 = f"openai:{model}" if is_vlm else spec.name
                columns.append(Column(f"{stage1}+{stage2}", options, self.check_identity))
        return tuple(columns)


@dataclass(frozen=True)
class PackRef:
    """A scene pack in the bench.

    Attributes:
        id: ``<root name>/<path under the root>``: the pack's name in the JSON and trace paths.
        path: its directory.
        spec: its ``scene.json``.
        digest: SHA-256 of ``scene.json`` and the three images (a changed pack is detected).
    """

    id: str
    path: Path
    spec: ScenePackSpec
    digest: str

    @property
    def environment(self) -> str:
        """The table row it counts in."""
        return self.spec.environment

    @property
    def question(self) -> str:
        """The decision point (the table sub-column): ``pick``, ``insert``, ..."""
        return self.spec.question


def _digest(directory: Path, spec: ScenePackSpec) -> str:
    h = hashlib.sha256()
    for name in ("scene.json", *(getattr(spec.images, n) for n in IMAGE_NAMES)):
        h.update(name.encode("utf-8") + b"\0")
        h.update((directory / name).read_bytes())
    return h.hexdigest()


def discover_packs(roots: Iterable[str | Path]) -> list[PackRef]:
    """Every scene pack under the roots, validated, in root order then path order.

    Raises:
        ConfigError: a root is missing or holds no pack, or two packs would share an id (roots with
            the same directory name).
        ScenePackError: a ``scene.json`` is invalid (the file and field are named).
    """
    packs: list[PackRef] = []
    seen: dict[Path, str] = {}
    for root in map(Path, roots):
        if not root.is_dir():
            raise ConfigError(f"--packs {root}: no such directory")
        found = find_scene_packs(root)
        if not found:
            raise ConfigError(
                f"--packs {root}: no scene packs (directories with scene.json); export some with "
                f"`skillpoint scenes export --task gear-3-shuffled --count 40 --out {root}`"
            )
        prefix = root.resolve().name or "packs"
        for directory in found:
            resolved = directory.resolve()
            if resolved in seen:
                continue  # the same pack reached through two roots
            rel = directory.relative_to(root).as_posix()
            pack_id = prefix if rel == "." else f"{prefix}/{rel}"
            clash = next((p for p in packs if p.id == pack_id), None)
            if clash is not None:
                raise ConfigError(
                    f"packs {clash.path} and {directory} would both be named {pack_id!r}; "
                    "give pack roots with different directory names"
                )
            spec = read_spec(directory)
            seen[resolved] = pack_id
            packs.append(PackRef(pack_id, directory, spec, _digest(directory, spec)))
    return packs


def slug(text: str) -> str:
    """A directory name for a column id (``openai:Qwen/Qwen2.5-VL`` -> ``openai_Qwen_Qwen2.5-VL``)."""
    return re.sub(r"[^A-Za-z0-9._+-]+", "_", text).strip("_") or "column"


TrialKey = tuple[str, str, int]
"""(column id, pack id, trial index)."""


def _key(record: Mapping[str, Any]) -> TrialKey:
    return (str(record["column"]), str(record["pack"]), int(record["trial"]))


def _open_output(out: Path, columns: Sequence[Column], packs: Sequence[PackRef]) -> TrialLog[TrialKey]:
    """Create ``bench.json`` or check the request against it; add new columns and packs.

    A column or pack without a finished trial takes the new settings or files.

    Returns:
        The trial log of ``out``.

    Raises:
        ConfigError: a column id with other settings, a pack id with other files, or a log without
            its ``bench.json``.
    """
    path = out / BENCH_FILE
    state: dict[str, Any] = stored_settings(out, BENCH_FILE, TRIALS_FILE) or {
        "format": FORMAT,
        "experiment": "select",
        "columns": {},
        "packs": {},
    }
    if state.get("experiment") != "select" or state.get("format") != FORMAT:
        raise ConfigError(f"{out} holds another bench (see {path}); use a new --out")
    trial_log = TrialLog(out / TRIALS_FILE, _key)
    logged_columns = {c for c, _, _ in trial_log.records}
    logged_packs = {p for _, p, _ in trial_log.records}
    problems = []
    for column in columns:
        stored = state["columns"].get(column.id)
        now = column.options.settings()
        if stored is not None and stored != now and column.id in logged_columns:
            problems.append(f"column {column.id} was run with other settings ({settings_diff(stored, now)})")
        state["columns"][column.id] = now
    for pack in packs:
        stored = state["packs"].get(pack.id)
        if stored is not None and stored["digest"] != pack.digest and pack.id in logged_packs:
            problems.append(f"pack {pack.id} ({pack.path}) changed since it was benched")
        state["packs"][pack.id] = {"path": str(pack.path), "digest": pack.digest}
    if problems:
        raise ConfigError(
            f"{out} already holds trials that this run would not reproduce: {'; '.join(problems)}. "
            "Use a new --out, or rerun with the stored settings (see bench.json)"
        )
    write_json(path, state)
    return trial_log


def _record(column: Column, pack: PackRef, trial: int, result: PackDecision, trace: str) -> dict[str, Any]:
    d = result.decision
    decision = None
    if d is not None:
        labels = result.labels()
        decision = {
            "skill": d.skill,
            "object_id": d.object_id,
            "target_id": d.target_id,
            "object_label": labels["object"],
            "target_label": labels["target"],
            "rationale": d.rationale,
        }
    return {
        "column": column.id,
        "pack": pack.id,
        "trial": trial,
        "path": str(pack.path),
        "environment": pack.environment,
        "question": pack.question,
        "baseline": column.baseline,
        "decision": decision,
        "correct": result.correct,
        "error": result.error,
        "missing": [list(m) for m in result.points.missing],
        "latency_s": round(result.latency_s, 4),
        "timings_s": dict(result.timings_s),
        "tokens": dict(result.tokens),
        "calls": sum(len(c) for c in result.calls.values()),
        "cached_calls": sum(c.cached for cs in result.calls.values() for c in cs),
        "trace": trace,
    }


_UNAVAILABLE = (BackendUnavailableError, MissingExtraError, ConfigError)
"""Errors of a model backend at request time (unreachable, no key, extra missing): skip its column."""

OnTrial = Callable[[dict[str, Any], int, int], None]
"""Progress callback: (the finished trial's record, trials finished, trials requested)."""


def run_select(config: SelectConfig, out: str | Path, on_trial: OnTrial | None = None) -> SelectResults:
    """Run experiment 1, resuming the trials already in ``out``.

    Trials run trial-major (every column and pack at trial 0, then trial 1, ...), so an interrupted
    bench has even coverage. Each finished trial's trace is written, then its record appended to
    ``trials.jsonl``; ``results.json`` and ``table.md`` are rewritten at the end, also when the run
    is interrupted (KeyboardInterrupt propagates after that).

    Args:
        config: packs, columns and trials.
        out: the output directory.
        on_trial: called after each finished trial.

    Returns:
        The table's trials (earlier runs' included) and the columns skipped as unavailable.

    Raises:
        ConfigError: the request does not match what ``out`` already holds, a pack lacks what a
            column needs (ground-truth points for the oracle pointer), an option is invalid, or
            another bench is running into ``out`` (`skillpoint.bench.trials.output_lock`).
        ScenePackError: a pack is invalid.
    """
    out = Path(out)
    packs = discover_packs(config.packs)
    columns = config.columns()
    stages = {c.id: PackStages(c.options) for c in columns}
    for column in columns:  # refuse a pack a column cannot run on before any trial runs
        for pack in packs:
            try:
                stages[column.id].build(pack.spec, directory=pack.path)
            except ConfigError as exc:
                raise ConfigError(f"column {column.id} cannot run on pack {pack.path}: {exc}") from None
    with output_lock(out, "bench select"):  # one bench per --out, from opening the log to results
        trial_log = _open_output(out, columns, packs)
        jobs = [
            (t, column, pack)
            for t in range(config.trials)
            for column in columns
            for pack in packs
            if (column.id, pack.id, t) not in trial_log
        ]
        total = len(columns) * len(packs) * config.trials
        unavailable: dict[str, str] = {}  # column id -> why its remaining trials are skipped
        run = partial(_run_trial, stages=stages, out=out, unavailable=unavailable)
        try:
            with closing(_as_finished(run, jobs, config.workers)) as finished:
                for record in finished:
                    if record is None:  # its column is unavailable
                        continue
                    trial_log.append(record)
                    if on_trial is not None:
                        on_trial(record, _count(trial_log, columns, packs, config.trials), total)
        finally:
            results = _results(config, columns, packs, trial_log, unavailable)
            write_json(out / RESULTS_FILE, results.to_json())
            (out / TABLE_FILE).write_text(scrub_env(markdown_table(results)), encoding="utf-8")
        return results


Job = tuple[int, Column, PackRef]
"""One trial to run: (trial index, column, pack)."""


def _run_trial(
    job: Job, *, stages: Mapping[str, PackStages], out: Path, unavailable: dict[str, str]
) -> dict[str, Any] | None:
    """Run one trial and write its trace; its record for ``trials.jsonl``.

    Returns:
        The record, or None when its column is unavailable: its model backend failed at request time,
        in this trial or an earlier one (``unavailable``, shared by the workers, says why).
    """
    t, column, pack = job
    if column.id in unavailable:
        return None
    spec, images = load_scene_pack(pack.path)
    cell = load_pack_cell(pack.path, spec) if column.check_identity else None
    stage = stages[column.id]
    try:
        built = stage.build(spec, t, seed=zlib.crc32(f"{pack.id}/{t}".encode()), directory=pack.path)
        result = decide_pack(spec, images, built.pointer, built.reasoner, cell)
    except _UNAVAILABLE as exc:
        if column.id not in unavailable:
            unavailable[column.id] = str(exc)
            log.info("column %s unavailable, its remaining trials are skipped: %s", column.id, exc)
        return None
    trace = Path(TRACES_DIR, slug(column.id), pack.id, f"trial-{t:02d}").as_posix()
    write_pack_decision(
        out / trace,
        result,
        column=column.id,
        pack=pack.id,
        scene=str(pack.path),
        trial=t,
        environment=pack.environment,
        baseline=column.baseline,
        **column.options.settings(),
    )
    return _record(column, pack, t, result, trace)


def _as_finished(
    run: Callable[[Job], dict[str, Any] | None], jobs: Sequence[Job], workers: int
) -> Iterator[dict[str, Any] | None]:
    """Each job's result as it finishes: one at a time in this thread, or ``workers`` at once.

    One worker runs the jobs here, in order, so Ctrl-C stops the trial in flight at once. More run on
    a thread pool (model requests are slow); when the caller stops (closes this generator, or a job
    raises), the jobs not yet started are cancelled.
    """
    if workers == 1:
        yield from map(run, jobs)
        return
    pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="bench")
    try:
        pending = {pool.submit(run, job) for job in jobs}
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                yield future.result()
    finally:
        pool.shutdown(wait=False, cancel_futures=True)


def _count(trial_log: TrialLog, columns: Sequence[Column], packs: Sequence[PackRef], trials: int) -> int:
    ids = {c.id for c in columns}
    pack_ids = {p.id for p in packs}
    return sum(1 for c, p, t in trial_log.records if c in ids and p in pack_ids and t < trials)


def _results(
    config: SelectConfig,
    columns: tuple[Column, ...],
    packs: Sequence[PackRef],
    trial_log: TrialLog,
    unavailable: Mapping[str, str],
) -> SelectResults:
    ids = {c.id for c in columns}
    pack_ids = {p.id for p in packs}
    records = tuple(
        r for (c, p, t), r in trial_log.records.items() if c in ids and p in pack_ids and t < config.trials
    )
    request = {
        "packs": [str(p) for p in config.packs],
        "pointers": list(config.pointers),
        "reasoners": [str(r) for r in config.reasoners],
        "trials": config.trials,
        "workers": config.workers,
        "timeout_s": config.stages.timeout_s,
        "cache_dir": None if config.stages.cache_dir is None else str(config.stages.cache_dir),
        "cache_mode": config.stages.cache_mode,
        "pack_list": [
            {"id": p.id, "path": str(p.path), "environment": p.environment, "question": p.question}
            for p in packs
        ],
    }
    return SelectResults(
        columns=columns,
        packs=tuple(packs),
        trials_per_pack=config.trials,
        records=records,
        unavailable=dict(unavailable),
        config=request,
    )


__all__ = [
    "BASELINES",
    "BENCH_FILE",
    "FORMAT",
    "RESULTS_FILE",
    "TABLE_FILE",
    "TRACES_DIR",
    "TRIALS_FILE",
    "Column",
    "OnTrial",
    "PackRef",
    "ReasonerSpec",
    "SelectConfig",
    "SelectResults",
    "TrialKey",
    "TrialLog",
    "discover_packs",
    "markdown_table",
    "render_table",
    "run_select",
    "slug",
]
