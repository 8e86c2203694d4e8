"""Record scripted-expert demonstrations in the simulator into a `DemoStore`.

A primitive's episode (``pick``, ``place``, ``insert``) starts where the loop hands over to the skill
(`skillpoint.skills.handover`): Move has brought the gripper near the target with the skill's
z-offset plus noise, which the demonstration then corrects. ``task`` records whole assemblies from
reset, for the monolithic baseline. Each control step stores the observation *before* the action:
``wrist``/``front``/``side`` images, ``ee_pose``, ``ee_pose_rel`` (pose minus the episode's first
pose), ``gripper``, ``wrench`` and ``action``.

Episode ``i`` uses env seed ``seed + i`` (skipping seeds whose set-up the expert could not do).
Collection resumes: an existing store with the same settings is continued after its last seed, and an
interrupted run loses no finished episode (the store commits whole episodes only).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from skillpoint.control import drive
from skillpoint.data.store import DemoStore, EpisodeWriter
from skillpoint.errors import ConfigError
from skillpoint.policy.view import policy_frame
from skillpoint.sim import constants as C
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv
from skillpoint.sim.expert import ScriptedExpert
from skillpoint.sim.oracle import SimTruth
from skillpoint.skills.handover import HandoverError, HandoverNoise, start_skill
from skillpoint.skills.outcome import skill_outcome
from skillpoint.skills.scripted import expert_actions, padded
from skillpoint.skills.spec import get_skill_spec

CollectSkill = Literal["pick", "place", "insert", "task"]
TASK_MAX_STEPS = 400


@dataclass(frozen=True)
class CollectConfig:
    """What to record.

    Attributes:
        skill: a primitive with a learned policy (``pick``, ``place``, ``insert``) or ``task``.
        episodes: number of successful episodes the store should hold.
        seed: env seed of the first episode.
        task: the simulated task variant scenes are drawn from.
        image_size: policy camera size (square), pixels.
        noise: the Move-target noise the skill must correct (ignored for ``task``).
        max_pre_assembled: up to this many other gears are assembled before a primitive's episode.
    """

    skill: CollectSkill = "pick"
    episodes: int = 10
    seed: int = 0
    task: str = "gear-3-shuffled"
    image_size: int = 96
    noise: HandoverNoise = field(default_factory=HandoverNoise)
    max_pre_assembled: int = 2

    def __post_init__(self) -> None:
        if self.skill not in ("pick", "place", "insert", "task"):
            raise ConfigError(f"skill must be one of pick, place, insert, task; got {self.skill!r}")
        if not 1 <= self.episodes <= 100_000:
            raise ConfigError(f"episodes must be in [1, 100000], got {self.episodes}")
        if not 16 <= self.image_size <= 512:
            raise ConfigError(f"image_size must be in [16, 512], got {self.image_size}")

    def to_json(self) -> dict:
        """The resolved config stored with the demonstrations.

        ``episodes`` is left out: the store counts its own episodes, and asking for more resumes it.
        """
        data = asdict(self)
        data.pop("episodes")
        data["noise"] = asdict(self.noise)
        return data


def _episode(
    env: GearAssemblyEnv, config: CollectConfig, rng: np.random.Generator
) -> tuple[Iterator[np.ndarray], str | None]:
    """Set up one episode; returns its actions and the gear a primitive acts on."""
    if config.skill == "task":
        return ScriptedExpert(env).task(), None
    start = start_skill(env, config.skill, rng, config.noise, config.max_pre_assembled)
    return padded(expert_actions(env, config.skill), get_skill_spec(config.skill).steps, env), start.gear


def _succeeded(env: GearAssemblyEnv, config: CollectConfig, gear: str | None) -> bool:
    if config.skill == "task":
        return bool(env.task_info()["is_success"])
    part = C.GEARS[gear].label if gear is not None else None
    return skill_outcome(SimTruth(env), config.skill, intended=part, held_before=part).success


def _record(
    env: GearAssemblyEnv, actions: Iterator[np.ndarray], writer: EpisodeWriter, max_steps: int | None
) -> None:
    """Drive ``env`` through ``actions``, storing each action with the observation it was chosen on."""
    before = env.policy_observation()
    start_pose = before["ee_pose"].astype(np.float64)

    def record(step: dict) -> None:
        nonlocal before
        writer.add_step(policy_frame(before, start_pose), action=np.asarray(step["action"], np.float32))
        before = step["obs"]

    drive(env, actions, record, max_steps=max_steps)


def collect(
    out: str | Path,
    config: CollectConfig,
    on_episode: Callable[[int, int], None] | None = None,
) -> DemoStore:
    """Record ``config.episodes`` successful episodes into the store at ``out`` (resuming it).

    Args:
        out: store directory, e.g. ``data/pick.zarr``.
        config: what to record.
        on_episode: called with (episodes in the store, episodes wanted) after each commit.

    Returns:
        The store, opened for appending.
    """
    env = GearAssemblyEnv(
        EnvConfig(task=config.task, policy_size=(config.image_size, config.image_size), scene_size=(64, 64))
    )
    try:
        env.reset(seed=config.seed)
        cameras = {c: env.camera_model(c).to_dict() for c in C.POLICY_CAMERAS}
        store = DemoStore.open_or_create(
            out,
            task=config.task,
            skill=config.skill,
            cameras=cameras,
            control_hz=env.config.control_hz,
            config=config.to_json(),
        )
        seeds = store.episode_seeds
        next_seed = int(seeds.max()) + 1 if len(seeds) else config.seed
        while store.n_episodes < config.episodes:
            seed, next_seed = next_seed, next_seed + 1
            env.reset(seed=seed)
            rng = np.random.default_rng([config.seed, seed])
            try:
                actions, gear = _episode(env, config, rng)
            except HandoverError:
                continue
            writer = store.episode_writer(seed=seed)
            _record(env, actions, writer, max_steps=TASK_MAX_STEPS if config.skill == "task" else None)
            if _succeeded(env, config, gear):
                writer.commit()
                if on_episode is not None:
                    on_episode(store.n_episodes, config.episodes)
            else:
                writer.discard()
        return store
    finally:
        env.close()
