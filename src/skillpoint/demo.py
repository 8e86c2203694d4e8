"""`skillpoint demo`: the whole pipeline on a fresh machine, offline, on the built-in defaults.

1. Record 10 scripted demonstrations per primitive (pick, place, insert) in the simulator, each
   starting where the loop hands over after Move (gripper near the target with noise); a share of
   the insert demonstrations aim off and show the force-guided search for the shaft.
2. Train one Diffusion Policy per primitive for the paper's 500 steps (the ``paper`` skill recipe,
   `skillpoint.skills.recipes`), on a frozen pretrained image
   trunk whose features of every stored frame are computed once (`skillpoint.policy.features`).
3. Run the loop on two tasks with the ``oracle`` pointer, the ``rule`` reasoner (both offline
   baselines, not VLMs), the observed judge and the learned skills: ``gear-3`` (three gears onto
   three shafts) and ``gear-3-misplaced`` (a gear starts on another gear's shaft: it comes off, and
   goes down on a table spot while its own shaft is taken), each once with perfect points and once
   under the pointing-error model (points anywhere inside each part's mask, 10 % of names missed:
   what a real pointing VLM does); write each run's trace, video and HTML report. The four episodes
   run two at a time.

Every stage is cached under the output directory: a second run reuses the demonstrations, the feature
cache and the checkpoints and only runs the loop again. ``fast`` is a smoke version (2
demonstrations, 20 training steps, small images) that exercises every stage in about a minute; its
policies are not expected to assemble anything, and its episodes end "not assembled".
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from skillpoint.agent import AgentConfig
from skillpoint.parallel import Job, run_jobs
from skillpoint.policy.config import DiffusionPolicyConfig
from skillpoint.runs import RunConfig, run_episode
from skillpoint.sensor import CameraSetup
from skillpoint.skills.recipes import PAPER_POLICY, SkillPlan, SkillRecipe, train_recipe
from skillpoint.stages import StageOptions

SKILL_POLICY = PAPER_POLICY
"""The primitives' policy of the demo: the paper recipe's (`skillpoint.skills.recipes.PAPER_POLICY`).
The skill success rates in docs/SKILLS.md name the sizes they were measured with."""


@dataclass(frozen=True)
class DemoConfig:
    """What the demo runs.

    Attributes:
        out: where every artefact goes (data/, ckpt/, run*/).
        episodes: demonstrations per primitive.
        train_steps: optimisation steps per primitive.
        batch_size: samples per optimisation step: 48, not Diffusion Policy's 64, which on a 2-core
            CPU without AVX-512 takes the demo past 10 minutes (10 min 31 s measured, 8 min 32 s with
            48; with 32, 7 min 52 s, the learned pick failed on a gear seated on a shaft;
            docs/PERFORMANCE.md).
        image_size: policy camera size (square).
        task: the main task the loop runs.
        seed: the loop's episode seed (a held-out seed, not one the demonstrations used).
        skills: the primitives recorded and trained; with ``place`` the loop also runs ``place_task``.
        place_task: the task run besides ``task`` when ``place`` is trained (one that needs it).
        search_fraction: the share of insert demonstrations whose expert aims off and searches for
            the shaft (`skillpoint.data.collect.CollectConfig.search_fraction`).
        scene_size: scene camera size of the loop's VLM images.
        max_iterations: the loop's iteration budget.
        policy: the primitives' policy architecture.
        point_noise: the pointing-error conditions the loop runs under, one episode each (on the
            same seed): the first writes ``run/``, each other one ``run-<condition>/``.
        workers: demonstrations recorded, and episodes run, this many at a time (worker processes).
        camera: the simulated scene camera of the loop's episodes (`skillpoint.sensor.CameraSetup`);
            the demonstrations are recorded with the exact one (the expert reads no camera).
        train_workers: primitives trained at once, one process and one torch thread each. On two cores
            three one-thread trainings make 5.1 steps/s between them, one two-thread training 3.9
            (the denoiser's small matmuls do not split well over threads).
        recipe_name: the name the demo's skills go by (`recipe`): ``paper`` for the defaults.
    """

    out: Path = Path("artifacts/demo")
    episodes: int = 10
    train_steps: int = 500
    batch_size: int = 48
    image_size: int = 96
    task: str = "gear-3"
    seed: int = 100_000
    skills: tuple[str, ...] = ("pick", "insert", "place")
    place_task: str = "gear-3-misplaced"
    search_fraction: float = 0.3
    scene_size: int = 512
    max_iterations: int = 12
    policy: DiffusionPolicyConfig = SKILL_POLICY
    point_noise: tuple[str, ...] = ("perfect", "mask+miss=0.1")
    workers: int = 2
    train_workers: int = 3
    camera: CameraSetup = field(default_factory=CameraSetup)
    recipe_name: str = "paper"

    @property
    def recipe(self) -> SkillRecipe:
        """The skill recipe these settings make (the paper's: `skillpoint.skills.recipes.RECIPES`)."""
        return SkillRecipe(
            self.recipe_name,
            f"the demo's: {self.episodes} demonstrations x {self.train_steps} steps per primitive",
            plans=dict.fromkeys(
                self.skills, SkillPlan(self.episodes, steps=self.train_steps, policy=self.policy)
            ),
            batch_size=self.batch_size,
            image_size=self.image_size,
            search_fraction=self.search_fraction,
            skills=self.skills,
        )

    @property
    def tasks(self) -> tuple[str, ...]:
        """The tasks the loop runs: ``task``, and ``place_task`` when ``place`` is trained."""
        return (self.task, self.place_task) if "place" in self.skills else (self.task,)

    def without_place(self) -> DemoConfig:
        """The shorter demo: pick and insert only, on ``task`` only."""
        return dataclasses.replace(self, skills=tuple(s for s in self.skills if s != "place"))

    def run_dir(self, point_noise: str, task: str | None = None) -> Path:
        """Where the loop's episode of ``task`` (default: ``self.task``) under ``point_noise`` goes.

        ``run/`` for the main task's first condition, else ``run[-<task>][-<condition>]/``.
        """
        parts = [] if task in (None, self.task) else [str(task)]
        if point_noise != self.point_noise[0]:
            parts.append(point_noise.replace("=", "").replace("+", "-"))
        return Path(self.out) / "-".join(["run", *parts])

    def run_config(self, task: str, point_noise: str) -> RunConfig:
        """One of the loop's episodes."""
        return RunConfig(
            task=task,
            seed=self.seed,
            stages=StageOptions(pointer="oracle", reasoner="rule", point_noise=point_noise),
            skills=f"learned:{Path(self.out) / 'ckpt'}",
            agent=AgentConfig(max_iterations=self.max_iterations),
            scene_size=self.scene_size,
            camera=self.camera,
        )

    @classmethod
    def fast(cls, out: Path = Path("artifacts/demo-fast")) -> DemoConfig:
        """The smoke version: every stage, tiny budgets."""
        small = dataclasses.replace(
            SKILL_POLICY, resnet_width=8, d_model=64, n_layers=2, num_inference_steps=5, feature_input_size=64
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
            recipe_name="smoke",
        )


def run_demo_episode_job(config: DemoConfig, task: str, point_noise: str) -> dict[str, Any]:
    """One of the demo's loop episodes, in whichever process runs it (a `skillpoint.parallel.Job`)."""
    result = run_episode(config.run_config(task, point_noise), config.run_dir(point_noise, task))
    return {
        "success": result.success,
        "ended_by": result.ended_by,
        "iterations": len(result.steps),
        "parts": dict(result.part_status),
    }


def run_demo(config: DemoConfig, echo: Callable[[str], None] = print) -> list[dict[str, Any]]:
    """Run (or resume) the demo: `demo_skills`, then the loop on each task and condition.

    Returns:
        The loop's episodes (success, how they ended, iterations, parts), one per task and
        pointing-error condition (tasks outer).
    """
    demo_skills(config, echo)
    return demo_episodes(config, echo)


def demo_skills(config: DemoConfig, echo: Callable[[str], None] = print) -> None:
    """Record the demonstrations and train one policy per primitive; what ``config.out`` holds is reused.

    The skills are `DemoConfig.recipe`, made by `skillpoint.skills.recipes.train_recipe`.
    """
    echo(f"skills: recipe {config.recipe.describe()}")
    train_recipe(
        config.recipe, config.out, workers=config.workers, train_workers=config.train_workers, echo=echo
    )


def demo_episodes(config: DemoConfig, echo: Callable[[str], None] = print) -> list[dict[str, Any]]:
    """The demo's loop episodes with the skills `demo_skills` trained (`run_demo`'s return value)."""
    episodes = [(task, noise) for task in config.tasks for noise in config.point_noise]
    for task, noise in episodes:
        stages = config.run_config(task, noise).stages
        echo(
            f"run: {task} seed {config.seed}, {stages.label()} (baselines), camera {config.camera.label()}, "
            f"learned skills (recipe {config.recipe_name})"
        )
    jobs = [
        Job("skillpoint.demo:run_demo_episode_job", {"config": config, "task": t, "point_noise": n}, (t, n))
        for t, n in episodes
    ]
    done: dict[tuple[str, str], dict[str, Any]] = {}
    camera = f"camera {config.camera.label()}"
    for job, result in run_jobs(jobs, workers=config.workers):
        task, noise = job.key
        done[task, noise] = result
        run_dir = config.run_dir(noise, task)
        if "error" in result:
            echo(f"{task} ({noise}, {camera}): failed: {result['error']}; report: {run_dir / 'report.html'}")
            continue
        verdict = "assembled" if result["success"] else "not assembled"
        parts = ", ".join(f"{k} {'seated' if v else 'not seated'}" for k, v in result["parts"].items())
        echo(
            f"{task} ({noise}, {camera}): {verdict} in {result['iterations']} iterations ({parts}); "
            f"report: {run_dir / 'report.html'}"
        )
    if config.train_steps < 500:
        echo("(a smoke run: its policies were trained for a few steps, not expected to assemble)")
    return [done[key] for key in episodes]
