"""The loop on a served robot: the session a command holds, the agent it builds, and how a robot fault ends.

`RemoteSession` (a `skillpoint.session.Session`) is what ``skillpoint run --robot`` and ``bench
execute --robot`` hold: the `RemoteRobot`, its privileged channel when the configuration reads the
simulator's truth or the server offers it for scoring (never for the decision path of model stages and
learned skills), and the skills. `skillpoint.session.session_agent` builds the loop on it as on the
in-process `SimSession`: the same stages and judges, with the simulator's judge (a witness and the
scorer) on the privileged channel.

A robot fault (`RobotError`: the server killed, silent, restarted, or refusing a motion) ends the
episode with ``ended_by: "error"``; the agent records it in the iteration it hit, and `fault_result`
makes the result from what was recorded when the fault escapes the agent (its first motion, or the
final look at the cell), adding an iteration that names the fault if none does. `RobotRecorder` keeps
the step records for that, and writes what the server's safety layer limited into the trace.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from skillpoint.agent import IterationTrace, Recorder
from skillpoint.errors import ConfigError
from skillpoint.remote.client import RemoteRobot
from skillpoint.remote.link import RobotLink
from skillpoint.remote.privileged import (
    PrivilegedDisturbances,
    PrivilegedScriptedSkill,
    PrivilegedSimJudge,
    PrivilegedTruth,
    privileged_needs,
)
from skillpoint.robot import Robot
from skillpoint.skills import SKILL_SPECS, load_skills, parse_skills_spec, skills_read_cameras
from skillpoint.skills.base import Skill
from skillpoint.stages import StageOptions
from skillpoint.types import EpisodeResult, StepRecord


def needs_of(options: StageOptions, skills: str, disturb: int) -> list[str]:
    """What of a run reads the simulator's truth (the privileged channel), in words."""
    return privileged_needs(
        options.pointer, options.reasoner, options.locate, options.noise.mode, options.judge, skills, disturb
    )


class RemoteSession:
    """A served robot for one command (see the module docstring).

    Args:
        link: the robot's address and timeout.
    """

    def __init__(self, link: RobotLink) -> None:
        self.link = link
        self.robot = RemoteRobot(link)
        self.truth: PrivilegedTruth | None = None
        """The privileged channel (None: not opened)."""
        self._skills: dict[str, dict[str, Skill]] = {}

    def start(
        self,
        *,
        task: str | None = None,
        scene_size: int | None = None,
        needs: Sequence[str] = (),
        seed: int | None = None,
    ) -> int:
        """Handshake, check what is served, open the privileged channel if needed or offered, reset.

        Args:
            task: the task the command is for (None: whatever is served).
            scene_size: the scene camera size it is for (None: whatever is served).
            needs: what of the command reads the simulator's truth (`needs_of`).
            seed: reset the served simulator to this seed (privileged); None: the episode as served.

        Returns:
            The episode's seed (the served one when ``seed`` is None; 0 for a robot without one).

        Raises:
            RobotError: the robot cannot be reached or refused the handshake (or the reset).
            ConfigError: it serves another task or scene size, or no privileged channel for ``needs``.
        """
        robot = self.robot
        robot.connect()
        served = robot.served
        assert served is not None
        where = f"the robot at {robot.address}"
        if task is not None and served.task is not None and task != served.task:
            raise ConfigError(
                f"{where} serves the task {served.task}; this run asks for {task}: leave --task out, "
                f"or serve {task}"
            )
        if scene_size is not None and served.scene_size is not None and scene_size != served.scene_size:
            raise ConfigError(
                f"{where} renders {served.scene_size}-px scene images; this run asks for {scene_size}: pass "
                f"--scene-size {served.scene_size}, or serve with --scene-size {scene_size}"
            )
        if seed is not None:
            needs = [*needs, "a reset to --seed"]
        if needs and served.privileged is None:
            raise ConfigError(
                f"{', '.join(needs)} read the simulator's truth, and {where} serves no privileged channel "
                "(a real cell has none): use model stages (--pointer molmo|openai, --reasoner "
                "openai|rule), learned skills and the observed judge, or serve the simulator with its "
                "privileged channel"
            )
        if served.privileged is not None and self.truth is None:
            self.truth = PrivilegedTruth(robot)
        if seed is not None:
            assert self.truth is not None
            self.truth.reset(seed)
            return int(seed)
        return int(served.seed or 0)

    def skills(self, spec: str) -> dict[str, Skill]:
        """The skills of ``spec``: the scripted expert (privileged channel), or learned checkpoints here."""
        kind, _ = parse_skills_spec(spec)
        if self.truth is not None:  # a served simulator renders the policy cameras for learned skills only
            self.truth.policy_cameras(skills_read_cameras(spec))
        if kind == "scripted":
            if self.truth is None:
                raise ConfigError(
                    "scripted skills read the simulator's truth: they need a privileged channel"
                )
            return {name: PrivilegedScriptedSkill(name, self.truth) for name in SKILL_SPECS}
        if spec not in self._skills:
            self._skills[spec] = load_skills(spec)  # a missing checkpoint is named with its command
        return self._skills[spec]

    def sim_judge(self) -> PrivilegedSimJudge | None:
        """The served simulator's judge on the privileged channel (server side), or None without one."""
        return PrivilegedSimJudge(self.truth) if self.truth is not None else None

    def disturbances(self, seed: int, events: int) -> PrivilegedDisturbances | None:
        """The agent's ``events`` hook for ``events`` disturbances (None for none)."""
        if not events:
            return None
        if self.truth is None:
            raise ConfigError("disturbances move the simulator's parts: they need a privileged channel")
        return PrivilegedDisturbances(self.truth, seed, events)

    def meta(self) -> dict[str, Any]:
        """What ``run.json`` and a bench's records say about the robot."""
        served = self.robot.served
        return {
            "address": self.robot.address,
            "timeout_s": self.link.robot_timeout_s,
            **(served.to_dict() if served is not None else {}),
            "privileged_channel": "open" if self.truth is not None else "closed",
        }

    def close(self) -> None:
        """Release the robot (the server holds it) and close both channels; idempotent."""
        if self.truth is not None:
            self.truth.close()
        self.robot.close()


class RobotRecorder:
    """Forwards to a recorder; keeps the step records and writes the server's safety events per iteration.

    Each iteration whose motions the server's safety layer limited gets ``steps/NNN/robot.json``
    (``{"safety": [{"step", "notes"}, ...]}``) under ``out``, and ``episode.json`` a ``robot`` entry:
    the robot's address, the server, the privileged channel's state and every safety event.

    Args:
        inner: the recorder to forward to (None: none).
        robot: the served robot.
        out: the run directory (None: write nothing).
        meta: the ``robot`` entry's fields (`RemoteSession.meta`).
    """

    def __init__(
        self, inner: Recorder | None, robot: RemoteRobot, out: Path | None = None, meta: dict | None = None
    ) -> None:
        self.inner, self.robot, self.out, self.meta = inner, robot, out, dict(meta or {})
        self.records: list[StepRecord] = []
        self.safety: list[dict[str, Any]] = []

    def on_iteration(self, trace: IterationTrace) -> None:
        """Forward; keep the record; write the iteration's safety events."""
        if self.inner is not None:
            self.inner.on_iteration(trace)
        if trace.record is not None:
            self.records.append(trace.record)
        events = self.robot.take_safety_events()
        if events:
            events = [{"iteration": trace.iteration, **e} for e in events]
            self.safety += events
            if self.out is not None:
                path = self.out / "steps" / f"{trace.iteration:03d}" / "robot.json"
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_text(json.dumps({"safety": events}, indent=2) + "\n")

    def on_frame(self, robot: Robot) -> None:
        """Forward."""
        if self.inner is not None:
            self.inner.on_frame(robot)

    def on_end(self, result: EpisodeResult) -> None:
        """Forward; add the ``robot`` entry to ``episode.json``."""
        if self.inner is not None:
            self.inner.on_end(result)
        self.safety += [{"iteration": None, **e} for e in self.robot.take_safety_events()]
        episode = self.out / "episode.json" if self.out is not None else None
        if episode is not None and episode.is_file():
            body = json.loads(episode.read_text(encoding="utf-8"))
            body["robot"] = {**self.meta, "safety": self.safety}
            episode.write_text(json.dumps(body, indent=2) + "\n")


def fault_result(recorder: RobotRecorder, message: str, scored_by: str = "") -> EpisodeResult:
    """The result of an episode a robot fault ended, from what was recorded (see the module docstring).

    Args:
        recorder: the episode's recorder (its records so far).
        message: the fault (``RobotError: robot tcp://...: ...``); recorded as a failed iteration unless
            the last iteration already names a robot error.
        scored_by: the judge that would have scored it.
    """
    last = recorder.records[-1].error if recorder.records else None
    if not (last or "").startswith("RobotError"):
        trace = IterationTrace(len(recorder.records))
        trace.record = StepRecord(trace.iteration, None, None, None, None, "failed", message)
        recorder.on_iteration(trace)
    return EpisodeResult(success=False, steps=tuple(recorder.records), ended_by="error", scored_by=scored_by)
