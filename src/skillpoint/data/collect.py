"""Record scripted-expert demonstrations in the simulator into a `DemoStore`.

A primitive's episode (``pick``, ``place``, ``insert``) starts where the loop hands over to the skill
(`skillpoint.skills.handover`): Move has brought the gripper near the target with the skill's
z-offset plus noise, which the demonstration then corrects. ``task`` records whole assemblies from
reset, for the monolithic baseline. Each control step stores the observation *before* the action:
``wrist``/``front``/``side`` images, ``ee_pose``, ``ee_pose_rel`` (pose minus the episode's first
pose), ``gripper``, ``wrench`` and ``action``.

Episodes are tried on consecutive env seeds from ``seed``, skipping seeds whose set-up the expert
could not do, dropping demonstrations that failed, and skipping seeds whose physics went unstable
(a `SimulationError` in the set-up or the demonstration: logged as a warning with its reason, never
recorded). Every candidate passed over is reported to ``on_skip``. Collection resumes: an existing
store with the same settings is continued after its last seed, and an interrupted run loses no
finished episode (the store commits whole episodes only). Candidate episodes may be recorded on
worker processes or Ray (``workers``, ``ray``); they are committed in seed order, so the store is the
serial one.
"""

from __future__ import annotations

import logging
import uuid
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from skillpoint.control import drive
from skillpoint.data.store import DemoStore
from skillpoint.errors import ConfigError, SimulationError, SkillpointError
from skillpoint.parallel import Job, run_jobs
from skillpoint.policy.view import policy_frame
from skillpoint.seeds import SPLITS, split_of
from skillpoint.sim import constants as C
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv
from skillpoint.sim.expert import ScriptedExpert
from skillpoint.sim.oracle import SimTruth
from skillpoint.skills.handover import HandoverError, HandoverNoise, check_start_kind, start_skill
from skillpoint.skills.outcome import nearest_shaft, skill_outcome
from skillpoint.skills.scripted import expert_actions, padded
from skillpoint.skills.spec import get_skill_spec

log = logging.getLogger(__name__)

CollectSkill = Literal["pick", "place", "insert", "task"]
TASK_MAX_STEPS = 400
Outcome = Literal["success", "skipped", "failed", "unstable"]
"""What became of a candidate seed: recorded, set-up skipped, demonstration failed, physics unstable."""
OnSkip = Callable[[int, Outcome, str], None]
"""Called with (seed, outcome, reason) for each candidate seed passed over, in seed order."""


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
        search_fraction: the share of ``insert`` demonstrations in which the expert aims the bore
            off the shaft by `search_aim_m` (as a real cell's perception would), so that the insert is
            blocked on the tip and the expert's force-guided spiral search finds the shaft: the
            demonstrations then show what to do from the state a misaligned learned insert meets.
        search_aim_m: (min, max) of that aim error, metres, in a random direction.
        starts: the start kinds the episodes begin from (`skillpoint.skills.handover.START_KINDS`),
            one drawn per candidate seed, uniformly (name a kind twice to weigh it double); the
            draw has its own stream, so a ``handover`` episode's scene is that of a handover-only
            collection on the same seed.
        corrective: a checkpoint of this skill's policy (pick or insert): corrective data, one
            DAgger round relabelled by the expert (sim only). From each start the policy acts first,
            for a number of steps drawn from `corrective_steps`; from the state it reached the
            expert finishes the skill, and only the expert's steps are recorded (their
            ``ee_pose_rel`` relative to the skill's start, as the policy saw it). A start from which
            the policy already holds the part is skipped.
        corrective_steps: (min, max) steps the policy acts before the expert takes over.
    """

    skill: CollectSkill = "pick"
    episodes: int = 10
    seed: int = 0
    task: str = "gear-3-shuffled"
    image_size: int = 96
    noise: HandoverNoise = field(default_factory=HandoverNoise)
    max_pre_assembled: int = 2
    search_fraction: float = 0.0
    search_aim_m: tuple[float, float] = (0.003, 0.006)
    starts: tuple[str, ...] = ("handover",)
    corrective: str = ""
    corrective_steps: tuple[int, int] = (4, 12)

    def __post_init__(self) -> None:
        if self.skill not in ("pick", "place", "insert", "task"):
            raise ConfigError(f"skill must be one of pick, place, insert, task; got {self.skill!r}")
        if not self.starts:
            raise ConfigError("starts must name at least one start kind, e.g. ('handover',)")
        if self.skill == "task" and set(self.starts) != {"handover"}:
            raise ConfigError("start kinds are a primitive's; a task episode starts from reset")
        for kind in self.starts:
            check_start_kind(self.skill, kind)
        if self.corrective and self.skill not in ("pick", "insert"):
            raise ConfigError(f"corrective data is for pick and insert, not {self.skill!r}")
        lo, hi = self.corrective_steps
        if not 1 <= lo <= hi < get_skill_spec("pick").steps:
            raise ConfigError(
                f"corrective_steps must be 1 <= min <= max < a pick's steps, got {self.corrective_steps}"
            )
        if not 1 <= self.episodes <= 100_000:
            raise ConfigError(f"episodes must be in [1, 100000], got {self.episodes}")
        train = SPLITS["train"]
        if self.seed not in train:  # demonstrations never come from a scene a bench evaluates on
            raise ConfigError(
                f"seed {self.seed} is in the {split_of(self.seed) or 'no'} split: demonstrations come from "
                f"the train split, {train.start}-{train.stop - 1} (skillpoint.seeds)"
            )
        if not 16 <= self.image_size <= 512:
            raise ConfigError(f"image_size must be in [16, 512], got {self.image_size}")
        if not 0.0 <= self.search_fraction <= 1.0:
            raise ConfigError(f"search_fraction must be in [0, 1], got {self.search_fraction}")
        lo, hi = self.search_aim_m
        if not 0.0 <= lo <= hi <= 0.009:
            raise ConfigError(f"search_aim_m must be 0 <= min <= max <= 9 mm, got {self.search_aim_m}")

    def to_json(self) -> dict:
        """The resolved config stored with the demonstrations.

        ``episodes`` is left out: the store counts its own episodes, and asking for more resumes it.
        """
        data = asdict(self)
        data.pop("episodes")
        data["noise"] = asdict(self.noise)
        if self.starts == ("handover",):  # a store recorded before start kinds existed resumes
            data.pop("starts")
        else:
            data["starts"] = list(self.starts)
        if not self.corrective:  # likewise for one recorded before corrective data
            data.pop("corrective")
            data.pop("corrective_steps")
        return data

    def start_kind(self, seed: int) -> str:
        """The start kind of the candidate episode on ``seed`` (its own random stream)."""
        if len(self.starts) == 1:
            return self.starts[0]
        return self.starts[int(np.random.default_rng([self.seed, seed, 1]).integers(len(self.starts)))]


def _episode(
    env: GearAssemblyEnv, config: CollectConfig, rng: np.random.Generator, kind: str = "handover"
) -> tuple[Iterator[np.ndarray], str | None, np.ndarray | None]:
    """Set up one episode from start ``kind``.

    Returns:
        Its actions, the gear a primitive acts on, and the pose ``ee_pose_rel`` is relative to when
        the actions take over mid-skill (corrective data; else None: the first recorded pose).
    """
    if config.skill == "task":
        return ScriptedExpert(env).task(), None, None
    start = start_skill(env, config.skill, rng, config.noise, config.max_pre_assembled, kind)
    if config.corrective:
        actions, start_pose = _corrected(env, config, start, rng)
        return actions, start.gear, start_pose
    aim = np.zeros(2)
    if config.skill == "insert" and config.search_fraction > 0:  # drawn after the start: seeds keep theirs
        search, angle, r = rng.random(), rng.uniform(0, 2 * np.pi), rng.uniform(*config.search_aim_m)
        if search < config.search_fraction:
            aim = r * np.array([np.cos(angle), np.sin(angle)])
    actions = expert_actions(env, config.skill, aim_offset_m=aim)
    return padded(actions, get_skill_spec(config.skill).steps, env), start.gear, None


_POLICIES: dict[str, Any] = {}
"""Checkpoint -> its loaded policy, in this process (corrective data)."""


def _corrected(
    env: GearAssemblyEnv, config: CollectConfig, start: Any, rng: np.random.Generator
) -> tuple[Iterator[np.ndarray], np.ndarray]:
    """Let ``config.corrective``'s policy act, then the expert take over (`CollectConfig.corrective`).

    Returns:
        The expert's actions from where the policy left the skill, and the skill's start pose.
    """
    import torch

    from skillpoint.policy import load_policy

    if config.corrective not in _POLICIES:
        _POLICIES[config.corrective] = load_policy(config.corrective)
    policy = _POLICIES[config.corrective]
    steps = int(rng.integers(config.corrective_steps[0], config.corrective_steps[1] + 1))
    policy.reset()
    torch.manual_seed(int(rng.integers(2**31)))
    latest = env.policy_observation()
    start_pose = latest["ee_pose"].astype(np.float64)

    def acted() -> Iterator[np.ndarray]:
        for _ in range(steps):
            yield np.clip(
                np.asarray(policy.select_action(policy_frame(latest, start_pose)), np.float32), -1, 1
            )

    def seen(step: dict) -> None:
        nonlocal latest
        latest = step["obs"]

    drive(env, acted(), seen)
    expert, held = ScriptedExpert(env), env.held_gear()
    if config.skill == "pick":
        if held == start.gear:
            raise HandoverError("the policy already holds the part: nothing to correct")
        actions = expert.pick(start.gear)
    else:
        if held != start.gear:
            raise HandoverError("the policy let go of the part: nothing to correct")
        actions = expert.insert(start.gear, nearest_shaft(start.target[:2]))
    return padded(actions, get_skill_spec(config.skill).steps - steps, env), start_pose


def _succeeded(env: GearAssemblyEnv, config: CollectConfig, gear: str | None) -> bool:
    if config.skill == "task":
        return bool(env.task_info()["is_success"])
    part = C.PARTS[gear].label if gear is not None else None
    return skill_outcome(SimTruth(env), config.skill, intended=part, held_before=part).success


Step = tuple[dict[str, np.ndarray], np.ndarray]
"""One recorded control step: the policy frame the action was chosen on, and the action."""


def _record(
    env: GearAssemblyEnv,
    actions: Iterator[np.ndarray],
    max_steps: int | None,
    start_pose: np.ndarray | None = None,
) -> list[Step]:
    """Drive ``env`` through ``actions``; returns each action with the observation it was chosen on.

    ``ee_pose_rel`` is relative to ``start_pose`` (the skill's start, when the actions take over
    mid-skill: corrective data), else to the first recorded pose.
    """
    before = env.policy_observation()
    if start_pose is None:
        start_pose = before["ee_pose"].astype(np.float64)
    steps: list[Step] = []

    def record(step: dict) -> None:
        nonlocal before
        frame = {k: np.array(v, copy=True) for k, v in policy_frame(before, start_pose).items()}
        steps.append((frame, np.asarray(step["action"], np.float32)))
        before = step["obs"]

    drive(env, actions, record, max_steps=max_steps)
    return steps


_ENVS: dict[str, GearAssemblyEnv] = {}
"""Collection run id -> this process's env (a worker keeps it between episodes)."""


def _make_env(config: CollectConfig) -> GearAssemblyEnv:
    return GearAssemblyEnv(
        EnvConfig(task=config.task, policy_size=(config.image_size, config.image_size), scene_size=(64, 64))
    )


def _release(run: str) -> None:
    env = _ENVS.pop(run, None)
    if env is not None:
        env.close()


def record_episode_job(run: str, config: CollectConfig, seed: int) -> dict[str, Any]:
    """Try one candidate episode on ``seed``, in whichever process runs it (a `Job` target).

    Seeded exactly as a serial collection seeds it: the env from ``seed``, the handover from
    ``(config.seed, seed)``.

    Returns:
        ``{"outcome": "skipped", "reason": ...}`` (the expert could not set it up),
        ``{"outcome": "failed", "reason": ...}`` (the demonstration did not succeed),
        ``{"outcome": "unstable", "reason": "SimulationError: ..."}`` (the physics went unstable in the
        set-up or the demonstration) or ``{"outcome": "success", "steps": [(frame, action), ...]}``.
    """
    if run not in _ENVS:
        for old in list(_ENVS):  # a long-lived (Ray) worker's earlier run is over
            _release(old)
        _ENVS[run] = _make_env(config)
    env = _ENVS[run]
    try:
        env.reset(seed=seed)
        rng = np.random.default_rng([config.seed, seed])
        try:
            actions, gear, start_pose = _episode(env, config, rng, config.start_kind(seed))
        except HandoverError as exc:
            return {"outcome": "skipped", "reason": str(exc)}
        max_steps = TASK_MAX_STEPS if config.skill == "task" else None
        steps = _record(env, actions, max_steps, start_pose)
    except SimulationError as exc:  # the env must be reset: the next candidate's reset does it
        return {"outcome": "unstable", "reason": f"{type(exc).__name__}: {exc}"}
    if not _succeeded(env, config, gear):
        return {"outcome": "failed", "reason": "the demonstration did not succeed"}
    return {"outcome": "success", "steps": steps}


def collect(
    out: str | Path,
    config: CollectConfig,
    on_episode: Callable[[int, int], None] | None = None,
    workers: int = 1,
    ray: str | None = None,
    on_skip: OnSkip | None = None,
) -> DemoStore:
    """Record ``config.episodes`` successful episodes into the store at ``out`` (resuming it).

    Candidate episodes are jobs (`skillpoint.parallel`), one per seed, on consecutive seeds
    after the store's last one; the results are committed in seed order (a seed that was skipped or
    failed is passed over) until the store holds ``config.episodes``, so a parallel collection writes
    the same store, bit for bit, as a serial one. With ``workers`` > 1 or Ray, seeds are tried in
    batches of at least ``workers``; candidates past the last one needed are dropped.

    Args:
        out: store directory, e.g. ``data/pick.zarr``.
        config: what to record.
        on_episode: called with (episodes in the store, episodes wanted) after each commit.
        workers: candidate episodes recorded at once in local worker processes (1: in this process).
        ray: a Ray cluster address (``local`` starts one here, ``auto`` finds a running one; also
            ``$RAY_ADDRESS``) to record them on instead.
        on_skip: called with (seed, outcome, reason) for each candidate passed over (``skipped``,
            ``failed`` or ``unstable``), in seed order; an unstable one is also logged as a warning.

    Returns:
        The store, opened for appending.

    Raises:
        SkillpointError: an episode raised (or lost its worker process twice); the episodes
            committed before it stay in the store.
        ConfigError: ``workers`` < 1, or the Ray cluster cannot be reached.
    """
    if workers < 1:  # before anything is created (run_jobs checks only once it is iterated)
        raise ConfigError(f"workers must be >= 1, got {workers}")
    run = uuid.uuid4().hex
    env = _ENVS[run] = _make_env(config)  # serial episodes run in this env, as they always did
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
            batch = range(next_seed, next_seed + max(config.episodes - store.n_episodes, workers))
            jobs = [
                Job(
                    "skillpoint.data.collect:record_episode_job",
                    {"run": run, "config": config, "seed": s},
                    (s,),
                )
                for s in batch
            ]
            done: dict[int, dict[str, Any]] = {}
            results = run_jobs(jobs, workers=workers, ray=ray)
            try:
                for job, result in results:
                    done[job.key[0]] = result
                    while next_seed in done and store.n_episodes < config.episodes:
                        outcome = _commit(store, next_seed, done.pop(next_seed), on_skip)
                        next_seed += 1
                        if outcome == "success" and on_episode is not None:
                            on_episode(store.n_episodes, config.episodes)
                    if store.n_episodes >= config.episodes:
                        break
            finally:
                results.close()  # drops the candidates not needed
        return store
    finally:
        _release(run)


def _commit(store: DemoStore, seed: int, result: dict[str, Any], on_skip: OnSkip | None) -> Outcome:
    """Write a successful candidate's steps to the store, step by step; report one passed over.

    Raises:
        SkillpointError: the candidate's job raised something other than a `SimulationError`.
    """
    if "error" in result:
        raise SkillpointError(
            f"the episode on seed {seed} failed ({result['error']}); the {store.n_episodes} "
            f"episode(s) before it are in {store.path}, and a rerun tries seed {seed} again"
        )
    outcome: Outcome = result["outcome"]
    if outcome != "success":
        if outcome == "unstable":
            log.warning("seed %d skipped, the physics went unstable: %s", seed, result["reason"])
        if on_skip is not None:
            on_skip(seed, outcome, result.get("reason", ""))
        return outcome
    writer = store.episode_writer(seed=seed)
    for frame, action in result["steps"]:
        writer.add_step(frame, action=action)
    writer.commit()
    return outcome
