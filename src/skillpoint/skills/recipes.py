"""Named skill recipes: how the three primitives' demonstrations are recorded and their policies trained.

A recipe names, per primitive, the demonstrations (how many, from which start kinds,
`skillpoint.skills.handover.START_KINDS`), the policy and the training budget.
`train_recipe` records them with the scripted expert and trains one Diffusion Policy per
primitive into ``<out>/ckpt/<skill>`` (``--skills learned:<out>/ckpt`` then runs them in the loop),
timing each stage; everything it made is reused on a rerun, so an interrupted run resumes.

- ``paper``: the paper's budget, 10 demonstrations x 500 steps per primitive from the ``handover``
  start (what `make demo` trains).
- ``broad``: pick and place from starts that cover what the loop meets (the gear seated on a wrong
  shaft, on a shaft's tip, beside a part; a crowded spot), +-10 deg of approach yaw, more
  demonstrations and steps, and a policy that reads the wrist camera alone, its features at 12x12
  and unshifted; the paper's insert, which is the better one from the loop's near-exact hand-over
  (docs/SKILLS.md has the measurements behind each choice).

The time of every stage goes to ``<out>/recipe.json`` with the recipe itself.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from skillpoint.data.collect import CollectConfig, collect
from skillpoint.errors import ConfigError, PolicyError
from skillpoint.parallel import Job, run_jobs
from skillpoint.policy.config import DiffusionPolicyConfig, TrainConfig
from skillpoint.skills.handover import HandoverNoise

SKILLS: tuple[str, ...] = ("pick", "insert", "place")

PAPER_POLICY = DiffusionPolicyConfig(d_model=128, feature_input_size=128)
"""The primitives' policy in the paper recipe: the default config (three cameras, the default frozen
pretrained trunk; absolute and skill-relative pose, finger opening and wrench) with a narrower
denoiser (128 wide, not 256) and the trunk's input at 128 px (an 8x8 feature map, not 12x12 at 192):
the sizes that keep `make demo` within 10 minutes on a 2-core CPU without AVX-512
(docs/PERFORMANCE.md)."""


@dataclass(frozen=True)
class SkillPlan:
    """How one primitive is made.

    Attributes:
        episodes: demonstrations.
        starts: the start kinds they are drawn from (uniformly; a kind named twice weighs double).
        steps: optimisation steps.
        policy: the policy architecture.
        noise: the Move-target noise the demonstrations start from.
    """

    episodes: int
    starts: tuple[str, ...] = ("handover",)
    steps: int = 500
    policy: DiffusionPolicyConfig = PAPER_POLICY
    noise: HandoverNoise = field(default_factory=HandoverNoise)

    def describe(self) -> str:
        """``100 x 2000 from handover, seated``."""
        return f"{self.episodes} x {self.steps} from {', '.join(dict.fromkeys(self.starts))}"


@dataclass(frozen=True)
class SkillRecipe:
    """How one set of primitives is made: a `SkillPlan` per primitive and what they share.

    Attributes:
        name: the recipe's name (``skillpoint skills train --recipe NAME``).
        summary: one line on what it is.
        plans: primitive -> its plan.
        batch_size: samples per optimisation step.
        image_size: policy camera size (square), pixels.
        search_fraction: the share of insert demonstrations that show the expert's spiral search.
        skills: the primitives made.
        seed: the first env seed of the demonstrations (train split).
    """

    name: str
    summary: str
    plans: Mapping[str, SkillPlan]
    batch_size: int = 48
    image_size: int = 96
    search_fraction: float = 0.3
    skills: tuple[str, ...] = SKILLS
    seed: int = 0

    def __post_init__(self) -> None:
        unknown = sorted(set(self.skills) - set(SKILLS))
        if unknown:
            raise ConfigError(f"unknown primitives {unknown}; a recipe makes {', '.join(SKILLS)}")
        missing = [s for s in self.skills if s not in self.plans]
        if missing:
            raise ConfigError(f"recipe {self.name!r} gives no plan for {missing}")

    def collect_config(self, skill: str) -> CollectConfig:
        """What `collect` records for ``skill`` (validated: start kinds, seeds, sizes)."""
        plan = self.plans[skill]
        return CollectConfig(
            skill=skill,  # type: ignore[arg-type]
            episodes=plan.episodes,
            seed=self.seed,
            image_size=self.image_size,
            noise=plan.noise,
            search_fraction=self.search_fraction if skill == "insert" else 0.0,
            starts=tuple(plan.starts),
        )

    def train_config(self, skill: str, num_threads: int = 1) -> TrainConfig:
        """How ``skill``'s policy is trained."""
        plan = self.plans[skill]
        return TrainConfig(
            policy=plan.policy, steps=plan.steps, batch_size=self.batch_size, num_threads=num_threads
        )

    def with_skills(self, skills: tuple[str, ...]) -> SkillRecipe:
        """The recipe for only ``skills``."""
        return dataclasses.replace(self, skills=tuple(s for s in self.skills if s in skills))

    def to_json(self) -> dict[str, Any]:
        """JSON-ready form (written beside the checkpoints)."""
        data = dataclasses.asdict(self)
        data["plans"] = {
            k: {**dataclasses.asdict(p), "policy": p.policy.to_dict(), "starts": list(p.starts)}
            for k, p in self.plans.items()
        }
        return data

    def describe(self) -> str:
        """``paper: 10 demonstrations x 500 steps per primitive (handover starts)``, or per primitive."""
        plans = [self.plans[s] for s in self.skills]
        first = plans[0]
        if all((p.episodes, p.steps, p.starts) == (first.episodes, first.steps, first.starts) for p in plans):
            kinds = ", ".join(dict.fromkeys(first.starts))
            return (
                f"{self.name}: {first.episodes} demonstrations x {first.steps} steps per primitive "
                f"({kinds} starts)"
            )
        each = "; ".join(f"{s} {self.plans[s].describe()}" for s in self.skills)
        return f"{self.name}: demonstrations x steps: {each}"


BROAD_POLICY = dataclasses.replace(
    PAPER_POLICY, image_keys=("wrist",), feature_shift=0, feature_input_size=192
)
"""The broad recipe's pick and place policy: the wrist camera alone, its features at 12x12 (192 px)
and never shifted (docs/SKILLS.md, "What limits the learned pick")."""
BROAD_NOISE = HandoverNoise(yaw_rad=math.radians(10.0))

RECIPES: dict[str, SkillRecipe] = {
    "paper": SkillRecipe(
        "paper",
        "the paper's budget: 10 demonstrations x 500 steps per primitive, handover starts",
        plans=dict.fromkeys(SKILLS, SkillPlan(10)),
    ),
    "broad": SkillRecipe(
        "broad",
        "pick and place from every start kind, more demonstrations and steps, the wrist camera alone; "
        "the paper's insert",
        plans={
            "pick": SkillPlan(
                100, ("handover", "handover", "seated", "tip", "beside"), 2000, BROAD_POLICY, BROAD_NOISE
            ),
            # the paper's insert: from the loop's near-exact hand-over it inserts 20/20 where the
            # wrist-only one trained on 60 broad starts inserts 13/20 (docs/SKILLS.md)
            "insert": SkillPlan(10),
            "place": SkillPlan(30, ("handover", "crowded"), 2000, BROAD_POLICY, BROAD_NOISE),
        },
    ),
}
"""The named recipes (the module docstring)."""


def get_recipe(name: str) -> SkillRecipe:
    """The recipe called ``name``.

    Raises:
        ConfigError: no such recipe; the message lists them.
    """
    if name not in RECIPES:
        raise ConfigError(f"unknown recipe {name!r}; recipes: {', '.join(RECIPES)}")
    return RECIPES[name]


TRAIN_JOB = "skillpoint.skills.recipes:train_skill_job"


def train_skill_job(recipe: SkillRecipe, out: str, skill: str) -> dict[str, Any]:
    """Train one primitive on one torch thread, in whichever process runs it (a `Job` target)."""
    from skillpoint.policy.train import train_policy

    began = time.perf_counter()
    root = Path(out)
    ckpt = train_policy(
        root / "data" / f"{skill}.zarr", root / "ckpt" / skill, recipe.train_config(skill), progress=False
    )
    return {"checkpoint": str(ckpt), "seconds": time.perf_counter() - began}


def train_recipe(
    recipe: SkillRecipe,
    out: str | Path,
    workers: int = 2,
    train_workers: int = 3,
    echo: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Record the recipe's demonstrations and train its primitives into ``out`` (resuming).

    Args:
        recipe: what to make.
        out: ``data/<skill>.zarr``, ``ckpt/<skill>`` and ``recipe.json`` go here.
        workers: demonstrations recorded at once (worker processes).
        train_workers: primitives trained at once, one process and one torch thread each (on two
            cores three one-thread trainings make more steps per second between them than one
            two-thread training: docs/PERFORMANCE.md).
        echo: where progress lines go.

    Returns:
        The content of ``recipe.json``: the recipe, the checkpoints, and the seconds per stage.

    Raises:
        PolicyError: a primitive's training failed (the message names it and why).
    """
    root = Path(out)
    root.mkdir(parents=True, exist_ok=True)
    seconds: dict[str, float] = {}
    began = time.perf_counter()
    for skill in recipe.skills:
        t0 = time.perf_counter()
        config = recipe.collect_config(skill)
        store = collect(
            root / "data" / f"{skill}.zarr",
            config,
            on_episode=lambda n, total, skill=skill: echo(f"collect {skill}: {n}/{total} demonstrations"),
            workers=workers,
        )
        seconds[f"collect {skill}"] = time.perf_counter() - t0
        echo(
            f"collect {skill}: {store.n_episodes} demonstrations in {store.path} "
            f"({seconds[f'collect {skill}']:.0f} s)"
        )
    t0 = time.perf_counter()
    jobs = [Job(TRAIN_JOB, {"recipe": recipe, "out": str(root), "skill": s}, (s,)) for s in recipe.skills]
    checkpoints: dict[str, str] = {}
    for job, result in run_jobs(jobs, workers=min(train_workers, len(jobs))):
        skill = job.key[0]
        if "error" in result:
            raise PolicyError(f"training the {skill} policy failed: {result['error']}")
        checkpoints[skill] = result["checkpoint"]
        seconds[f"train {skill}"] = result["seconds"]
        echo(f"train {skill}: checkpoint {result['checkpoint']} ({result['seconds']:.0f} s)")
    seconds["train (wall)"] = time.perf_counter() - t0
    seconds["total"] = time.perf_counter() - began
    summary = {"recipe": recipe.to_json(), "checkpoints": checkpoints, "seconds": seconds}
    (root / "recipe.json").write_text(json.dumps(summary, indent=2))
    echo(
        f"recipe {recipe.name}: {seconds['total'] / 60:.1f} min in all "
        f"(training {seconds['train (wall)'] / 60:.1f} min); skills: learned:{root / 'ckpt'}"
    )
    return summary
