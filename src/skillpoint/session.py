"""One way an episode gets its robot: a `Session`, in this process (`SimSession`) or served.

A session is what ``skillpoint run``, ``bench execute`` and ``demo`` hold for the episodes they run:

- `Session.start` readies the robot for an episode (a simulator resets to the seed) and returns the
  episode's seed;
- `Session.robot` is what the loop drives (`skillpoint.robot.Robot`);
- `Session.truth` is what there is of the simulator's truth (None on a real cell), for the oracles
  and the scorer, and `Session.sim_judge` the simulator's judge on it;
- `Session.skills` loads a skills spec, `Session.disturbances` the seeded disturbance hook;
- `Session.meta` says what a run's records say about the robot, `Session.close` lets it go.

`SimSession` calls the simulator directly; `skillpoint.remote.loop.RemoteSession` speaks the wire to
a served one. `session_agent` builds the loop on either, so the two paths share every line but the
transport.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

from skillpoint.agent import AgentConfig, AssemblyAgent, Recorder
from skillpoint.errors import ConfigError
from skillpoint.robot import Robot
from skillpoint.sensor import CameraSetup
from skillpoint.skills.base import Skill
from skillpoint.stages import StageOptions, build_agent

if TYPE_CHECKING:
    from skillpoint.sim.disturb import DisturbSchedule
    from skillpoint.sim.env import GearAssemblyEnv


class Session(Protocol):
    """The robot of a command's episodes, what truth there is, the skills and the disturbances."""

    @property
    def robot(self) -> Robot:
        """What the loop drives."""
        ...

    @property
    def truth(self) -> Any:
        """The simulator's truth (`skillpoint.sim.oracle.SimTruth` or its privileged channel), or None."""
        ...

    def start(
        self,
        *,
        task: str | None = None,
        scene_size: int | None = None,
        needs: Sequence[str] = (),
        seed: int | None = None,
    ) -> int:
        """Ready the robot for an episode (reset a simulator to ``seed``); the episode's seed."""
        ...

    def skills(self, spec: str) -> dict[str, Skill]:
        """The skills of ``spec`` (``scripted`` or ``learned:DIR``)."""
        ...

    def sim_judge(self) -> Any:
        """The simulator's judge (a witness and the scorer), or None where there is no simulator."""
        ...

    def disturbances(self, seed: int, events: int) -> Callable[[int], str | None] | None:
        """The agent's hook for ``events`` seeded disturbances (None for none)."""
        ...

    def meta(self) -> dict[str, Any]:
        """What a run's records say about the robot (a served one's address and server; {} in process)."""
        ...

    def close(self) -> None:
        """Let the robot go; idempotent."""
        ...


def shared_env(
    envs: dict[int, Any], task: str, scene_size: int, policy_size: int, camera: CameraSetup
) -> GearAssemblyEnv:
    """The env of ``envs`` at ``policy_size``, built the first time (one env per size, shared)."""
    if policy_size not in envs:
        from skillpoint.sim.env import EnvConfig, GearAssemblyEnv

        envs[policy_size] = GearAssemblyEnv(
            EnvConfig(
                task=task,
                scene_size=(scene_size, scene_size),
                policy_size=(policy_size, policy_size),
                camera=camera,
            )
        )
    return envs[policy_size]


def begin_episode(
    session: Session, skills: str, *, seed: int | None, disturb: int, **start: Any
) -> tuple[int, dict[str, Skill], Callable[[int], str | None] | None]:
    """Start ``session``'s robot for an episode: (its seed, the skills, the disturbance hook).

    The one order every episode keeps, in process and served: start (a simulator resets), the skills,
    torch's RNG seeded from the episode's seed (a learned skill's sampling noise: same seed, same
    episode), then the seeded disturbances. ``start``: `Session.start`'s ``task``, ``scene_size`` and
    ``needs``.
    """
    import torch

    seed = session.start(seed=seed, **start)
    loaded = session.skills(skills)
    torch.manual_seed(seed)
    return seed, loaded, session.disturbances(seed, disturb)


class SimSession:
    """The simulated cell in this process, for the episodes of one skills spec.

    The env is built once at the skills' policy-camera size and reset for every episode. Sessions
    may share their envs (``envs``, one per size: a bench worker's), each setting whether its skills
    read the policy cameras.

    Args:
        task: the task variant.
        scene_size: the scene camera's size (the VLM images).
        skills: ``scripted`` or ``learned:DIR``; loaded now, so a missing checkpoint is named before
            anything is built.
        camera: the scene camera's noise profile and calibration error.
        envs: policy size -> env, shared with other sessions (their owner closes them); None: this
            session's own, closed with it.
    """

    def __init__(
        self,
        task: str,
        scene_size: int,
        skills: str = "scripted",
        camera: CameraSetup | None = None,
        envs: dict[int, Any] | None = None,
    ) -> None:
        from skillpoint.skills import load_skills, skills_image_size

        self.task = task
        self.scene_size = scene_size
        self.camera = camera or CameraSetup()
        self.spec = skills
        self._skills = load_skills(skills)  # a missing checkpoint is named with the commands that make it
        self.policy_size = skills_image_size(skills)
        self._owns_envs = envs is None
        self._envs: dict[int, Any] = {} if envs is None else envs
        self._truth: Any = None

    @property
    def env(self) -> Any:
        """The env (`skillpoint.sim.env.GearAssemblyEnv`) at the skills' policy size, built once."""
        return shared_env(self._envs, self.task, self.scene_size, self.policy_size, self.camera)

    @property
    def robot(self) -> Robot:
        """The env: the simulator is its own robot."""
        return self.env

    @property
    def truth(self) -> Any:
        """The env's `skillpoint.sim.oracle.SimTruth`."""
        from skillpoint.sim.oracle import SimTruth

        if self._truth is None:  # the env is built once, at the session's one policy size
            self._truth = SimTruth(self.env)
        return self._truth

    def start(
        self,
        *,
        task: str | None = None,
        scene_size: int | None = None,
        needs: Sequence[str] = (),
        seed: int | None = None,
    ) -> int:
        """Reset the env to ``seed`` (0 when None); the simulator serves every need.

        Its policy cameras are rendered only when the session's skills read them (scripted skills
        read none).
        """
        from skillpoint.skills import skills_read_cameras

        if task not in (None, self.task) or scene_size not in (None, self.scene_size):
            raise ConfigError(
                f"this session simulates {self.task} at {self.scene_size} px, not {task} at {scene_size}"
            )
        env = self.env
        env.render_policy_cameras = skills_read_cameras(self.spec)
        seed = 0 if seed is None else int(seed)
        env.reset(seed=seed)
        return seed

    def skills(self, spec: str) -> dict[str, Skill]:
        """The session's skills (loaded when it was made).

        Raises:
            ConfigError: ``spec`` is not the session's.
        """
        if spec != self.spec:
            raise ConfigError(f"this session runs the skills {self.spec!r}, not {spec!r}")
        return self._skills

    def sim_judge(self) -> Any:
        """The simulator's `skillpoint.skills.outcome.SimJudge`."""
        from skillpoint.skills.outcome import SimJudge

        return SimJudge(self.truth)

    def disturbances(self, seed: int, events: int) -> DisturbHook | None:
        """``events`` seeded disturbances of the env (`disturbances`)."""
        return disturbances(self.env, seed, events)

    def meta(self) -> dict[str, Any]:
        """What ``run.json`` says of the robot: nothing, in process."""
        return {}

    def close(self) -> None:
        """Close the env(s) this session built (shared ones are their owner's)."""
        if self._owns_envs:
            for env in self._envs.values():
                env.close()
            self._envs.clear()


def check_disturb(events: int) -> None:
    """Refuse a number of disturbances per episode that `DisturbSchedule` cannot give.

    Raises:
        ConfigError: ``events`` is negative or above `skillpoint.sim.disturb.MAX_EVENTS` (5).
    """
    if events == 0:  # always allowed
        return
    from skillpoint.sim.constants import DISTURB_MAX_EVENTS as MAX_EVENTS  # no MuJoCo to say so

    if not 0 <= events <= MAX_EVENTS:
        raise ConfigError(
            f"disturb must be in [0, {MAX_EVENTS}] (disturbances per episode, at most one before each "
            f"of iterations 2..6), got {events}"
        )


def disturbances(env: GearAssemblyEnv, seed: int, events: int) -> DisturbHook | None:
    """The agent's ``events`` hook: ``events`` seeded disturbances of ``env`` (None for none).

    The hook's ``schedule.events`` are the disturbances that happened.

    Raises:
        ConfigError: ``events`` is out of range (`check_disturb`).
    """
    check_disturb(events)
    if events == 0:
        return None
    from skillpoint.sim.disturb import DisturbSchedule

    return DisturbHook(env, DisturbSchedule(seed, max_events=events))


@dataclass(frozen=True)
class DisturbHook:
    """``schedule.maybe(env, iteration)`` as the agent's ``events`` hook."""

    env: GearAssemblyEnv
    schedule: DisturbSchedule

    def __call__(self, iteration: int) -> str | None:
        """Disturb before ``iteration`` if an event is due; its note, or None."""
        return self.schedule.maybe(self.env, iteration)

    def notes(self) -> list[str]:
        """What the disturbances did, in order."""
        return [e.note for e in self.schedule.events]


def session_agent(
    session: Session,
    options: StageOptions,
    skills: dict[str, Skill],
    config: AgentConfig,
    recorder: Recorder | None = None,
    events: Callable[[int], str | None] | None = None,
    seed: int = 0,
    robot: Robot | None = None,
) -> AssemblyAgent:
    """The loop on a session's robot: its stages, its judge, the simulator (if any) as witness and scorer.

    The decision judge is the `ObservedJudge` of the robot's cell (``options.judge == "observed"``) or,
    as a labelled baseline, the simulator's judge; the simulator witnesses every skill (both answers are
    recorded) and scores the episode; without a simulator the observed judge decides and scores.
    ``robot``: what the loop sees of the session's robot (e.g. with a cell file and photos,
    `skillpoint.robot.WithCell`); default the robot itself.
    """
    truth = session.truth
    return build_agent(
        robot or session.robot,
        options,
        skills,
        config,
        truth=truth,
        sim_judge=session.sim_judge() if truth is not None else None,
        recorder=recorder,
        events=events,
        seed=seed,
    )
