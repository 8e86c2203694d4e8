"""The simulator's truth over the privileged channel: for oracles, the sim judge, resets and scripted skills.

PRIVILEGED. Nothing here is what a robot knows: it is what the served simulator knows
(`skillpoint.sim.oracle.SimTruth` on the server's second socket, `skillpoint.remote.server.PrivilegedSim`).
A run opens this channel only when it uses one of these, and names it in its trace:

- `PrivilegedTruth`: the ``oracle`` pointer's pixels and masks, the ``oracle`` reasoner's answer,
  the ``true`` locate's points (`skillpoint.stages.GroundTruth`), episode resets, disturbances;
- `PrivilegedSimJudge`: the simulator's judge (a witness beside the observed judge, the benches'
  scorer, ``--judge sim``), which runs on the server;
- `PrivilegedScriptedSkill`: the scripted expert. Its decisions read the true part poses, so they are
  made on the server (``scripted_begin`` / ``scripted_next``); its actions come back here and are
  sent through the robot channel like a learned skill's, so the safety layer, the trace and the video
  see them. One more round trip per step, and the honest split: truth on the privileged channel,
  motion on the robot's;
- `PrivilegedDisturbances`: the seeded disturbances of an episode (teleports, server side).

The decision path with model stages, learned skills and the observed judge uses none of them.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from typing import Any

import numpy as np

from skillpoint.control import StepCallback
from skillpoint.errors import ConfigError
from skillpoint.remote.client import RemoteRobot
from skillpoint.remote.wire import Channel
from skillpoint.robot import Robot
from skillpoint.skills.base import Evidence, SkillOutcome, SkillRun, execute
from skillpoint.types import DecisionContext


class PrivilegedTruth:
    """The served simulator's truth (see the module docstring); one socket, opened on first use.

    Args:
        robot: a connected `RemoteRobot` whose server serves a privileged channel.

    Raises:
        ConfigError: the server serves no privileged channel.
    """

    def __init__(self, robot: RemoteRobot) -> None:
        served = robot.served
        if served is None or served.privileged is None:
            raise ConfigError(
                f"the robot at {robot.address} serves no privileged channel (a real cell has none; a "
                "simulated one is served with it unless --no-privileged)"
            )
        self.address = served.privileged
        self.robot = robot
        self._channel = Channel(
            self.address, robot.timeout_s, f"robot {robot.address} (privileged channel {self.address})"
        )

    def _call(self, op: str, **args: Any) -> Any:
        if self._channel.server_id != self.robot.server_id:  # one session: the robot channel's handshake
            # A new server instance: a fresh socket. The old one may still hold the drop of its
            # predecessor's connection, seen before the reconnect, and would refuse the request.
            self._channel.reset()
            self._channel.server_id, self._channel.down = self.robot.server_id, None
        return self._channel.request(op, args)

    def close(self) -> None:
        """Close the socket; idempotent."""
        self._channel.close()

    # ------------------------------------------------------------------ `skillpoint.stages.GroundTruth`
    def ground_truth_points(self) -> dict[str, dict[str, tuple[float, float]]]:
        """``{image: {label: (u, v)}}`` of the current state."""
        table = self._call("ground_truth_points")
        return {image: {k: (float(u), float(v)) for k, (u, v) in pts.items()} for image, pts in table.items()}

    def part_masks(self, image: str, labels: Sequence[str] = ()) -> Mapping[str, np.ndarray]:
        """Label -> (H, W) bool visible mask in a Stage-1 image."""
        return dict(self._call("part_masks", image=image, labels=tuple(labels)))

    def answer(self, context: DecisionContext) -> tuple[str, str | None, str | None]:
        """The ground-truth next decision for what the agent holds."""
        return self.next_step_answer(context.holding)

    def next_step_answer(self, holding: str | None) -> tuple[str, str | None, str | None]:
        """The ground-truth next decision in labels."""
        skill, obj, target = self._call("next_step_answer", holding=holding)
        return str(skill), obj, target

    def true_point(self, label: str) -> np.ndarray:
        """(3,) where the thing called ``label`` really is (KeyError: nothing is called that)."""
        return np.asarray(self._call("true_point", label=label), np.float64)

    # ------------------------------------------------------------------ the simulator's judge and set-ups
    def task_status(self) -> tuple[bool, dict[str, bool]]:
        """(task success, part label -> seated on its goal) now."""
        ok, parts = self._call("task_status")
        return bool(ok), {str(k): bool(v) for k, v in parts.items()}

    def skill_outcome(
        self, skill: str, intended: str | None, held_before: str | None, target: str | None
    ) -> SkillOutcome:
        """The simulator's judgement of the skill just run."""
        return self._call(
            "skill_outcome", skill=skill, intended=intended, held_before=held_before, target=target
        )

    def reset(self, seed: int) -> None:
        """A new episode of the served task from ``seed`` (refused while the emergency stop is engaged)."""
        self._call("reset", seed=int(seed))

    def scripted_actions(self, skill: str) -> Iterator[np.ndarray]:
        """The scripted expert's actions for ``skill``, decided on the server one step at a time."""
        self._call("scripted_begin", skill=skill)
        while (action := self._call("scripted_next")) is not None:
            yield action

    def policy_cameras(self, render: bool) -> None:
        """Whether the served simulator renders its policy cameras (off for the scripted expert)."""
        self._call("policy_cameras", render=bool(render))

    def disturb_begin(self, seed: int, events: int) -> None:
        """Seeded disturbances for this episode (0: none)."""
        self._call("disturb_begin", seed=int(seed), events=int(events))

    def disturb(self, iteration: int) -> str | None:
        """Disturb the served cell before ``iteration`` if an event is due; its note, or None."""
        return self._call("disturb", iteration=int(iteration))


class PrivilegedSimJudge:
    """The simulator's `SimJudge`, run on the server (PRIVILEGED: a witness and scorer, a baseline judge).

    Args:
        truth: the privileged channel.
    """

    name = "sim"

    def __init__(self, truth: PrivilegedTruth) -> None:
        self.truth = truth

    def skill_outcome(
        self,
        skill: str,
        intended: str | None,
        held_before: str | None,
        target: str | None = None,
        evidence: Evidence | None = None,
    ) -> SkillOutcome:
        """The simulator's outcome of ``skill`` (it ignores the evidence: it reads the true state)."""
        return self.truth.skill_outcome(skill, intended, held_before, target)

    def task_status(self, images: object = None, markers: object = None) -> tuple[bool, dict[str, bool]]:
        """(task success, part label -> seated on its goal), from the simulator's state."""
        return self.truth.task_status()


class PrivilegedScriptedSkill:
    """The scripted expert as a skill of a served simulator (PRIVILEGED: its decisions read the truth).

    Args:
        name: the primitive.
        truth: the privileged channel that decides the actions.
    """

    def __init__(self, name: str, truth: PrivilegedTruth) -> None:
        self.name = name
        self.truth = truth

    def run(self, robot: Robot, on_step: StepCallback | None = None) -> SkillRun:
        """The expert's actions for this primitive, each sent through ``robot`` (the robot channel)."""
        return execute(robot, self.truth.scripted_actions(self.name), on_step)


class PrivilegedDisturbances:
    """The agent's ``events`` hook: seeded disturbances of the served simulator (PRIVILEGED).

    Args:
        truth: the privileged channel.
        seed: the episode seed (the schedule's draws).
        events: disturbances per episode (1-5).
    """

    def __init__(self, truth: PrivilegedTruth, seed: int, events: int) -> None:
        self.truth = truth
        self._notes: list[str] = []
        truth.disturb_begin(seed, events)

    def __call__(self, iteration: int) -> str | None:
        """Disturb before ``iteration`` if an event is due; its note, or None."""
        note = self.truth.disturb(iteration)
        if note:
            self._notes.append(note)
        return note

    def notes(self) -> list[str]:
        """What the disturbances did, in order."""
        return list(self._notes)


def privileged_needs(
    pointer: str, reasoner: str, locate: str, noise_mode: str, judge: str, skills: str, disturb: int
) -> list[str]:
    """What in a run's configuration reads the simulator's truth (empty: nothing does)."""
    needs = []
    if pointer == "oracle":
        needs.append("the oracle pointer")
    if reasoner == "oracle":
        needs.append("the oracle reasoner")
    if locate == "true":
        needs.append("the true locate")
    if noise_mode == "mask":
        needs.append("the mask point noise")
    if judge == "sim":
        needs.append("the sim judge")
    if skills == "scripted":
        needs.append("scripted skills")
    if disturb:
        needs.append("disturbances")
    return needs
