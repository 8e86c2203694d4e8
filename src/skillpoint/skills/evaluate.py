"""Evaluate a primitive from the post-Move start distribution on held-out seeds (learned vs scripted)."""

from __future__ import annotations

import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from skillpoint.errors import ConfigError, SkillpointError
from skillpoint.parallel import Job, run_jobs
from skillpoint.seeds import DEV_SEED
from skillpoint.sim import constants as C
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv
from skillpoint.sim.oracle import SimTruth
from skillpoint.skills.base import Skill
from skillpoint.skills.handover import HandoverError, HandoverNoise, check_start_kind, start_skill
from skillpoint.skills.outcome import skill_outcome

HELD_OUT_SEED = DEV_SEED
"""Evaluation seeds start here, at the first development seed (`skillpoint.seeds`): demonstrations
come from the train split, so evaluation scenes are unseen."""


@dataclass
class SkillTrials:
    """Outcomes of one skill on a list of seeds.

    Attributes:
        name: row label.
        start: the start kind the trials began from (`skillpoint.skills.handover.START_KINDS`).
        seeds: the env seeds tried (set-up failures are left out and listed in ``skipped``).
        success: one bool per seed in ``seeds``.
        notes: the outcome sentence per seed.
        skipped: seeds whose set-up the expert could not do (not counted).
        errors: seeds whose trial raised or lost its worker process (counted as failures; the
            note says why).
    """

    name: str
    start: str = "handover"
    seeds: list[int] = field(default_factory=list)
    success: list[bool] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    skipped: list[int] = field(default_factory=list)
    errors: list[int] = field(default_factory=list)

    @property
    def k(self) -> int:
        """Successes."""
        return int(sum(self.success))

    @property
    def n(self) -> int:
        """Trials counted."""
        return len(self.success)


def evaluate_skill(
    skill_name: str,
    skills: dict[str, Skill],
    episodes: int,
    task: str = "gear-3-shuffled",
    first_seed: int = HELD_OUT_SEED,
    noise: HandoverNoise | None = None,
    image_size: int = 96,
    on_trial: Callable[[str, int, bool], None] | None = None,
    workers: int = 1,
    ray: str | None = None,
    starts: tuple[str, ...] = ("handover",),
) -> dict[str, SkillTrials]:
    """Run each skill in ``skills`` (row label -> skill) from the same start states.

    Every row sees the same seeds and the same handover noise: the start state is rebuilt from the
    seed for each row, and torch's global RNG (a policy's sampling noise) is seeded from the env seed
    before each trial, so a row's outcomes do not depend on which rows ran before it, nor on which
    process ran it: each (row, seed) trial is one job (`skillpoint.parallel`), and the rows
    are filled in seed order whatever order the trials finish in.

    A trial that raises (or whose worker process dies twice) is a failed trial whose note starts
    with ``error:``, and its seed is listed in ``errors``.

    Args:
        skill_name: the primitive (``pick``, ``place``, ``insert``).
        skills: row label -> skill. With ``workers`` > 1 or Ray each trial gets a pickled copy (a
            worker keeps the first copy of each row for the run, so a `LearnedSkill` loads its policy
            once per worker); pass skills whose policy is not loaded yet.
        episodes: seeds per row, ``first_seed`` onwards.
        task: the task variant the scenes are drawn from.
        first_seed: the first env seed.
        noise: the Move-target noise (default `HandoverNoise()`).
        image_size: policy camera size (square), pixels.
        on_trial: called with (row, seed, success) after each counted trial, in the order they finish.
        workers: trials run at once in local worker processes (1: in this process, in order).
        ray: a Ray cluster address (``local`` starts one here, ``auto`` finds a running one; also
            ``$RAY_ADDRESS``) to run the trials on instead.
        starts: the start kinds (`skillpoint.skills.handover.START_KINDS`); every row runs from each
            kind on the same seeds. With one kind the result is keyed by the row label, with several
            by `row_key` (``"label / kind"``).

    Raises:
        SkillpointError: every trial of a row failed with an error (e.g. an unreadable checkpoint);
            the message quotes the first.
        ConfigError: ``workers`` < 1, or the Ray cluster cannot be reached.
    """
    noise = noise or HandoverNoise()
    for kind in starts:
        check_start_kind(skill_name, kind)
    if workers < 1:  # before anything is created (run_jobs checks only once it is iterated)
        raise ConfigError(f"workers must be >= 1, got {workers}")
    run = uuid.uuid4().hex
    # This process's env is the one the trials run in when they run here (workers=1).
    _TRIALS[run] = _TrialWorker(_make_env(task, image_size))
    jobs = [
        Job(
            "skillpoint.skills.evaluate:run_trial_job",
            {
                "run": run,
                "label": label,
                "skill": skill,
                "skill_name": skill_name,
                "seed": first_seed + i,
                "task": task,
                "noise": noise,
                "image_size": image_size,
                "start": kind,
            },
            (row_key(label, kind, starts), first_seed + i),
        )
        for i in range(episodes)
        for kind in starts
        for label, skill in skills.items()
    ]
    finished: dict[tuple[str, int], dict[str, Any]] = {}
    try:
        for job, result in run_jobs(jobs, workers=workers, ray=ray):
            key, seed = job.key
            finished[key, seed] = result
            if on_trial is not None and not result.get("skipped"):
                on_trial(key, seed, bool(result.get("success")))
    finally:
        _release(run)
    results = {
        row_key(label, kind, starts): SkillTrials(row_key(label, kind, starts), kind)
        for kind in starts
        for label in skills
    }
    for i in range(episodes):  # seed order, as a serial run fills them
        seed = first_seed + i
        for key, trials in results.items():
            result = finished[key, seed]
            if result.get("skipped"):
                trials.skipped.append(seed)
                continue
            trials.seeds.append(seed)
            if "error" in result:
                trials.errors.append(seed)
                trials.success.append(False)
                trials.notes.append(f"error: {result['error']}")
            else:
                trials.success.append(bool(result["success"]))
                trials.notes.append(str(result["note"]))
    for trials in results.values():
        if trials.errors and len(trials.errors) == trials.n:
            first = trials.notes[0].removeprefix("error: ")
            raise SkillpointError(
                f"every trial of {trials.name!r} failed with an error; "
                f"the first (seed {trials.seeds[0]}): {first}"
            )
    return results


def row_key(label: str, kind: str, starts: tuple[str, ...]) -> str:
    """The key of a row's trials from one start kind: the label alone when there is one kind."""
    return label if len(starts) == 1 else f"{label} / {kind}"


@dataclass
class _TrialWorker:
    """What one process keeps for the evaluation run it works on: the env and each row's skill."""

    env: GearAssemblyEnv
    skills: dict[str, Skill] = field(default_factory=dict)


_TRIALS: dict[str, _TrialWorker] = {}
"""Evaluation run id -> this process's env and skills (a worker keeps them between trials)."""


def _make_env(task: str, image_size: int) -> GearAssemblyEnv:
    return GearAssemblyEnv(EnvConfig(task=task, policy_size=(image_size, image_size), scene_size=(64, 64)))


def _release(run: str) -> None:
    """Close this process's env of ``run``."""
    worker = _TRIALS.pop(run, None)
    if worker is not None:
        worker.env.close()


def run_trial_job(
    run: str,
    label: str,
    skill: Skill,
    skill_name: str,
    seed: int,
    task: str,
    noise: HandoverNoise,
    image_size: int,
    start: str = "handover",
) -> dict[str, Any]:
    """One trial of row ``label`` from start kind ``start`` on ``seed`` (a `Job` target).

    It runs in whichever process the job lands on.

    Returns:
        ``{"skipped": True}`` when the expert could not set the start state up, else
        ``{"success": bool, "note": str}``.
    """
    if run not in _TRIALS:
        for old in list(_TRIALS):  # a long-lived (Ray) worker's earlier run is over
            _release(old)
        _TRIALS[run] = _TrialWorker(_make_env(task, image_size))
    worker = _TRIALS[run]
    skill = worker.skills.setdefault(label, skill)  # the first copy, whose policy is loaded
    env = worker.env
    env.reset(seed=seed)
    try:
        start = start_skill(env, skill_name, np.random.default_rng([7, seed]), noise, kind=start)
    except HandoverError:
        return {"skipped": True}
    torch.manual_seed(seed)
    skill.run(env)
    part = C.PARTS[start.gear].label
    result = skill_outcome(SimTruth(env), skill_name, intended=part, held_before=part)
    return {"success": bool(result.success), "note": result.note}


def trials_table(trials: dict[str, SkillTrials], title: str, first_column: str = "skill") -> Any:
    """A `rich.table.Table` of each row's success, k/n (%) with its Wilson 95 % interval."""
    from rich.table import Table

    from skillpoint.stats import format_rate

    table = Table(title=title)
    table.add_column(first_column, overflow="fold")  # a checkpoint path is folded, never cut
    table.add_column("start")
    table.add_column("success k/n (%) [Wilson 95%]")
    table.add_column("skipped set-ups")
    for t in trials.values():
        label = t.name.removesuffix(f" / {t.start}")
        table.add_row(label, t.start, format_rate(t.k, t.n, interval=True), str(len(t.skipped)))
    return table
