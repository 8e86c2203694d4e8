"""Evaluate a primitive from the post-Move start distribution on held-out seeds (learned vs scripted)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from skillpoint.sim import constants as C
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv
from skillpoint.sim.oracle import SimTruth
from skillpoint.skills.base import Skill
from skillpoint.skills.handover import HandoverError, HandoverNoise, start_skill
from skillpoint.skills.outcome import skill_outcome

HELD_OUT_SEED = 100_000
"""Evaluation seeds start here; demonstrations use small seeds, so evaluation scenes are unseen."""


@dataclass
class SkillTrials:
    """Outcomes of one skill on a list of seeds.

    Attributes:
        name: row label.
        seeds: the env seeds tried (set-up failures are left out and listed in ``skipped``).
        success: one bool per seed in ``seeds``.
        notes: the outcome sentence per seed.
        skipped: seeds whose set-up the expert could not do (not counted).
    """

    name: str
    seeds: list[int] = field(default_factory=list)
    success: list[bool] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    skipped: list[int] = field(default_factory=list)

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
) -> dict[str, SkillTrials]:
    """Run each skill in ``skills`` (row label -> skill) from the same start states.

    Every row sees the same seeds and the same handover noise: the start state is rebuilt from the
    seed for each row, and torch's global RNG (a policy's sampling noise) is seeded from the env seed
    before each trial, so a row's outcomes do not depend on which rows ran before it.
    """
    noise = noise or HandoverNoise()
    env = GearAssemblyEnv(EnvConfig(task=task, policy_size=(image_size, image_size), scene_size=(64, 64)))
    results = {label: SkillTrials(label) for label in skills}
    try:
        for i in range(episodes):
            seed = first_seed + i
            for label, skill in skills.items():
                env.reset(seed=seed)
                try:
                    start = start_skill(env, skill_name, np.random.default_rng([7, seed]), noise)
                except HandoverError:
                    results[label].skipped.append(seed)
                    continue
                torch.manual_seed(seed)
                skill.run(env)
                part = C.GEARS[start.gear].label
                result = skill_outcome(SimTruth(env), skill_name, intended=part, held_before=part)
                trials = results[label]
                trials.seeds.append(seed)
                trials.success.append(result.success)
                trials.notes.append(result.note)
                if on_trial is not None:
                    on_trial(label, seed, result.success)
    finally:
        env.close()
    return results


def trials_table(trials: dict[str, SkillTrials], title: str, first_column: str = "skill") -> Any:
    """A `rich.table.Table` of each row's success, k/n (%) with its Wilson 95 % interval."""
    from rich.table import Table

    from skillpoint.stats import format_rate

    table = Table(title=title)
    table.add_column(first_column)
    table.add_column("success k/n (%) [Wilson 95%]")
    for label, t in trials.items():
        table.add_row(label, format_rate(t.k, t.n, interval=True))
    return table
