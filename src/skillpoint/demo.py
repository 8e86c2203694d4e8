"""`skillpoint demo`: the whole pipeline on a fresh machine, offline, on the built-in defaults.

1. Record 10 scripted demonstrations per primitive the task uses (pick, insert) in the simulator, each
   starting where the loop hands over after Move (gripper near the target with noise).
2. Train one Diffusion Policy per primitive for the paper's 500 steps.
3. Run the loop on a 3-gear task with the ``oracle`` pointer, the ``rule`` reasoner (both offline
   baselines, not VLMs) and the learned skills, once with perfect points and once under the
   pointing-error model (points anywhere inside each part's mask, 10 % of names missed: what a real
   pointing VLM does); write each run's trace, video and HTML report.

With ``place`` among the skills (``skillpoint demo --place``) the third primitive is recorded and
trained the same way, and the loop also runs ``gear-3-misplaced`` (a gear starts on another gear's
shaft and is taken off, put down on a table spot when its own shaft is taken) under the same
conditions. It is not in the default set for time: a third 500-step training is another ~10 minutes
on a 2-core CPU without bf16 (README, "What `make demo` does").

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
        skills: the primitives recorded and trained: pick and insert (what ``task`` uses); with
            ``place`` the loop also runs ``place_task``.
        place_task: the task run besides ``task`` when ``place`` is trained (one that needs it).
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
    place_task: str = "gear-3-misplaced"
    scene_size: int = 512
    max_iterations: int = 12
    policy: DiffusionPolicyConfig = SKILL_POLICY
    point_noise: tuple[str, ...] = ("perfect", "mask+miss=0.1")

    @property
    def tasks(self) -> tuple[str, ...]:
        """The tasks the loop runs: ``task``, and ``place_task`` when ``place`` is trained."""
        return (self.task, self.place_task) if "place" in self.skills else (self.task,)

    def with_place(self) -> DemoConfig:
        """The same demo with ``place`` recorded, trained and run (on ``place_task``)."""
        skills = self.skills if "place" in self.skills else (*self.skills, "place")
        return dataclasses.replace(self, skills=skills)

    def run_dir(self, point_noise: str, task: str | None = None) -> Path:
        """Where the loop's episode of ``task`` (default: ``self.task``) under ``point_noise`` goes.

        ``run/`` for the main task's first condition, else ``run[-<task>][-<condition>]/``.
        """
        parts = [] if task in (None, self.task) else [str(task)]
        if point_noise != self.point_noise[0]:
            parts.append(point_noise.replace("=", "").replace("+", "-"))
        return Path(self.out) / "-".join(["run", *parts])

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
    """Run (or resume) the demo.

    Returns:
        The loop's episode results, one per task and pointing-error condition (tasks outer).
    """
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
    for task in config.tasks:
        for point_noise in config.point_noise:
            stages = StageOptions(pointer="oracle", reasoner="rule", point_noise=point_noise)
            run_cfg = RunConfig(
                task=task,
                seed=config.seed,
                stages=stages,
                skills=f"learned:{out / 'ckpt'}",
                agent=AgentConfig(max_iterations=config.max_iterations),
                scene_size=config.scene_size,
            )
            echo(f"run: {task} seed {config.seed}, {stages.label()} (baselines), learned skills")
            run_dir = config.run_dir(point_noise, task)
            result = run_episode(run_cfg, run_dir, echo=echo)
            verdict = "assembled" if result.success else "not assembled"
            parts = ", ".join(f"{k} {'seated' if v else 'not seated'}" for k, v in result.part_status.items())
            echo(f"{verdict} ({parts}); report: {run_dir / 'report.html'}")
            results.append(result)
    return results
