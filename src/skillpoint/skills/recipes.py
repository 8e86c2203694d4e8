"""Named skill recipes: how the three primitives' demonstrations are recorded and their policies trained.

A recipe names, per primitive, the demonstrations (how many, from which start kinds,
`skillpoint.skills.handover.START_KINDS`), the policy and the training budget.
`train_recipe` records them with the scripted expert and trains one Diffusion Policy per
primitive into ``<out>/ckpt/<skill>`` (``--skills learned:<out>/ckpt`` then runs them in the loop),
timing each stage; everything it made is reused on a rerun, so an interrupted run resumes.

- ``paper``: the paper's budget, 10 demonstrations x 500 steps per primitive from the ``handover``
  start (what `make demo` trains).
- ``broad``: starts that cover what the loop meets (the gear seated on a wrong shaft, on a shaft's
  tip, beside a part; an off-centre grasp; a crowded spot), +-10 deg of approach yaw, more
  demonstrations and steps, and a policy that reads the wrist camera alone, its features at 12x12
  and unshifted (docs/SKILLS.md has the measurements behind each choice).

The time of every stage goes to ``<out>/recipe.json`` with the recipe itself.
"""

from __future__ import annotations

import dataclasses
import json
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
class SkillRecipe:
    """How one set of primitives is made.

    Attributes:
        name: the recipe's name (``skillpoint skills train --recipe NAME``).
        summary: one line on what it is.
        episodes: demonstrations per primitive.
        starts: primitive -> the start kinds its demonstrations are drawn from (uniformly; a kind
            named twice weighs double); a primitive not named starts from ``handover``.
        train_steps: optimisation steps per primitive.
        batch_size: samples per step.
        policy: the policy architecture (the same for every primitive).
        image_size: policy camera size (square), pixels.
        search_fraction: the share of insert demonstrations that show the expert's spiral search.
        noise: the Move-target noise the demonstrations start from.
        skills: the primitives made.
        seed: the first env seed of the demonstrations (train split).
    """

    name: str
    summary: str
    episodes: Mapping[str, int]
    starts: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    train_steps: int = 500
    batch_size: int = 48
    policy: DiffusionPolicyConfig = PAPER_POLICY
    image_size: int = 96
    search_fraction: float = 0.3
    noise: HandoverNoise = field(default_factory=HandoverNoise)
    skills: tuple[str, ...] = SKILLS
    seed: int = 0

    def __post_init__(self) -> None:
        unknown = sorted(set(self.skills) - set(SKILLS))
        if unknown:
            raise ConfigError(f"unknown primitives {unknown}; a recipe makes {', '.join(SKILLS)}")
        missing = [s for s in self.skills if s not in self.episodes]
        if missing:
            raise ConfigError(f"recipe {self.name!r} gives no demonstration count for {missing}")

    def collect_config(self, skill: str) -> CollectConfig:
        """What `collect` records for ``skill`` (validated: start kinds, seeds, sizes)."""
        return CollectConfig(
            skill=skill,  # type: ignore[arg-type]
            episodes=self.episodes[skill],
            seed=self.seed,
            image_size=self.image_size,
            noise=self.noise,
            search_fraction=self.search_fraction if skill == "insert" else 0.0,
            starts=tuple(self.starts.get(skill, ("handover",))),
        )

    def train_config(self, num_threads: int = 1) -> TrainConfig:
        """How each primitive's policy is trained."""
        return TrainConfig(
            policy=self.policy, steps=self.train_steps, batch_size=self.batch_size, num_threads=num_threads
        )

    def with_skills(self, skills: tuple[str, ...]) -> SkillRecipe:
        """The recipe for only ``skills``."""
        return dataclasses.replace(self, skills=tuple(s for s in self.skills if s in skills))

    def to_json(self) -> dict[str, Any]:
        """JSON-ready form (written beside the checkpoints)."""
        data = dataclasses.asdict(self)
        data["policy"] = self.policy.to_dict()
        data["starts"] = {k: list(v) for k, v in self.starts.items()}
        return data

    def describe(self) -> str:
        """``paper: 10 demonstrations x 500 steps per primitive (handover starts)``."""
        counts = sorted({self.episodes[s] for s in self.skills})
        kinds = sorted({k for s in self.skills for k in self.starts.get(s, ("handover",))})
        n, kinds_text = "/".join(map(str, counts)), ", ".join(kinds)
        return (
            f"{self.name}: {n} demonstrations x {self.train_steps} steps per primitive ({kinds_text} starts)"
        )


RECIPES: dict[str, SkillRecipe] = {
    "paper": SkillRecipe(
        "paper",
        "the paper's budget: 10 demonstrations x 500 steps per primitive, handover starts",
        episodes={"pick": 10, "insert": 10, "place": 10},
    ),
    "broad": SkillRecipe(
        "broad",
        "starts that cover what the loop meets, more demonstrations and steps, the wrist camera alone",
        episodes={"pick": 100, "insert": 60, "place": 30},
        starts={
            "pick": ("handover", "handover", "seated", "tip", "beside"),
            "insert": ("handover", "offcentre"),
            "place": ("handover", "crowded"),
        },
        train_steps=2000,
        policy=dataclasses.replace(
            PAPER_POLICY, image_keys=("wrist",), feature_shift=0, feature_input_size=192
        ),
        noise=HandoverNoise(yaw_rad=0.1745),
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
        root / "data" / f"{skill}.zarr", root / "ckpt" / skill, recipe.train_config(), progress=False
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
    jobs = [
        Job(
            "skillpoint.skills.recipes:train_skill_job",
            {"recipe": recipe, "out": str(root), "skill": s},
            (s,),
        )
        for s in recipe.skills
    ]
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
