"""`skillpoint demo`: the whole pipeline on a fresh machine, offline, on the built-in defaults.

1. Record 10 scripted demonstrations per primitive the task uses (pick, insert) in the simulator, each
   starting where the loop hands over after Move (gripper near the target with noise).
2. Train one Diffusion Policy per primitive for the paper's 500 steps.
3. Run the loop on a 3-gear task with the ``oracle`` pointer, the ``rule`` reasoner (both offline
   baselines, not VLMs) and the learned skills, once with perfect points and once under the
   pointing-error model (points anywhere inside each part's mask, 10 % of names missed: what a real
   pointing VLM does); write each run's trace, video and HTML report.

Every stage is cached under the output directory: a second run reuses the demonstrations and
checkpoints and only runs the loop again. ``fast`` is a smoke version (2 demonstrations, 20 training
steps, small images) that exercises every stage in about a minute; its policies are not expected to
assemble anything.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from skillpoint.agent import AgentConfig
from skillpoint.data.collect import CollectConfig, collect
from skillpoint.policy.config import DiffusionPolicyConfig, TrainConfig
from skillpoint.runs import RunConfig, run_episode
from skillpoint.stages import StageOptions
from skillpoint.types import EpisodeResult

SKILL_POLICY = DiffusionPolicyConfig()
"""The primitives' policy: the default config (three cameras; absolute and skill-relative pose,
finger opening and wrench)."""


@dataclass(frozen=True)
class DemoConfig:
    """What the demo runs.

    Attributes:
        out: where every artefact goes (data/, ckpt/, run/).
        episodes: demonstrations per primitive.
        train_steps: optimisation steps per primitive.
        batch_size: samples per optimisation step.
        image_size: policy camera size (square).
        task: the task the loop runs.
        seed: the loop's episode seed (a held-out seed, not one the demonstrations used).
        skills: the primitives recorded and trained: the ones the gear tasks use (``place`` is
            trained the same way with ``skillpoint collect --skill place`` and ``skillpoint train``).
        scene_size: scene camera size of the loop's VLM images.
        max_iterations: the loop's iteration budget.
        policy: the primitives' policy architecture.
        point_noise: the pointing-error conditions the loop runs under, one episode each (on the
            same seed): the first writes ``run/``, each other one ``run-<condition>/``.
    """

    out: Path = Path("artifacts/demo")
    episodes: int = 10
    train_steps: int = 500
    batch_size: int = 64
    image_size: int = 96
    task: str = "gear-3"
    seed: int = 100_000
    skills: tuple[str, ...] = ("pick", "insert")
    scene_size: int = 512
    max_iterations: int = 12
    policy: DiffusionPolicyConfig = SKILL_POLICY
    point_noise: tuple[str, ...] = ("perfect", "mask+miss=0.1")

    def run_dir(self, point_noise: str) -> Path:
        """Where the loop's episode under ``point_noise`` is written."""
        if point_noise == self.point_noise[0]:
            return Path(self.out) / "run"
        return Path(self.out) / f"run-{point_noise.replace('=', '').replace('+', '-')}"

    @classmethod
    def fast(cls, out: Path = Path("artifacts/demo-fast")) -> DemoConfig:
        """The smoke version: every stage, tiny budgets."""
        small = dataclasses.replace(
            SKILL_POLICY, resnet_width=8, d_model=64, n_layers=2, num_inference_steps=5
        )
        return cls(
            out=out,
            episodes=2,
            train_steps=20,
            batch_size=16,
            image_size=64,
            scene_size=256,
            max_iterations=4,
            policy=small,
        )


def run_demo(config: DemoConfig, echo: Callable[[str], None] = print) -> list[EpisodeResult]:
    """Run (or resume) the demo; returns the loop's episode results, one per pointing-error condition."""
    out = Path(config.out)
    for skill in config.skills:
        store = collect(
            out / "data" / f"{skill}.zarr",
            CollectConfig(skill=skill, episodes=config.episodes, image_size=config.image_size),  # type: ignore[arg-type]
            on_episode=lambda n, total, skill=skill: echo(f"collect {skill}: {n}/{total} demonstrations"),
        )
        echo(f"collect {skill}: {store.n_episodes} demonstrations in {store.path}")
    for skill in config.skills:
        from skillpoint.policy.train import train_policy

        ckpt = train_policy(
            out / "data" / f"{skill}.zarr",
            out / "ckpt" / skill,
            TrainConfig(policy=config.policy, steps=config.train_steps, batch_size=config.batch_size),
        )
        echo(f"train {skill}: checkpoint {ckpt}")
    results = []
    for point_noise in config.point_noise:
        stages = StageOptions(pointer="oracle", reasoner="rule", point_noise=point_noise)
        run_cfg = RunConfig(
            task=config.task,
            seed=config.seed,
            stages=stages,
            skills=f"learned:{out / 'ckpt'}",
            agent=AgentConfig(max_iterations=config.max_iterations),
            scene_size=config.scene_size,
        )
        echo(f"run: {config.task} seed {config.seed}, {stages.label()} (baselines), learned skills")
        run_dir = config.run_dir(point_noise)
        result = run_episode(run_cfg, run_dir, echo=echo)
        verdict = "assembled" if result.success else "not assembled"
        parts = ", ".join(f"{k} {'seated' if v else 'not seated'}" for k, v in result.part_status.items())
        echo(f"{verdict} ({parts}); report: {run_dir / 'report.html'}")
        results.append(result)
    return results
