"""The assembly loop (the paper's Algorithm 1).

``init``, then per iteration: observe the three images -> Stage 1 (pointer) -> marking -> Stage 2
(reasoner) -> locate the chosen marker in 3-D -> Move there with the skill's z-offset -> run the skill
-> judge its outcome -> record. The loop ends when the reasoner says ``done``, the iteration budget is
spent, or it is stuck. A failed skill, an invalid decision or a refused target is recorded and shown to
the reasoner in the history, so it can re-plan. The same invalid decision twice in a row is not
retried as it is: the robot goes back to ``init`` (which opens the gripper) and looks again; a third
time ends the episode as ``stuck`` with the reason. Everything an iteration produced goes to the
`Recorder` as soon as it exists, so a run that fails half-way still leaves its trace.

The agent touches the world only through `skillpoint.robot.Robot`. Whether a skill worked, and what
the gripper holds afterwards, comes from a `Judge` (in simulation the simulator's success checks,
`skillpoint.skills.outcome.SimJudge`): the agent's ``holding`` is the judge's answer, so the agent,
the reasoners' context and the ground-truth reasoner share one truth.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

import numpy as np

from skillpoint.control import CLOSE, OPEN, StepCallback, drive, hold, move_to
from skillpoint.errors import BackendUnavailableError, DecisionError, SkillpointError, WorkspaceError
from skillpoint.perception import mark
from skillpoint.perception.locate import LocateFn, depth_locate, segment_locate
from skillpoint.perception.pointing import Pointer
from skillpoint.reasoning import Reasoner, render_prompt
from skillpoint.robot import Robot
from skillpoint.sim import constants as C
from skillpoint.skills.base import Skill, SkillOutcome
from skillpoint.skills.move import approach_pose, move
from skillpoint.types import (
    Decision,
    DecisionContext,
    EpisodeResult,
    HistoryEntry,
    MarkedScene,
    ModelCall,
    Outcome,
    PointingResult,
    SceneImages,
    StepRecord,
)


@dataclass(frozen=True)
class AgentConfig:
    """Settings of the loop.

    Attributes:
        max_iterations: iteration budget (each decision counts, valid or not).
        park_before_observe: move the gripper to its home pose (top-right, out of the way) before
            taking the scene image, so the camera sees every part; what it holds stays held.
        depth_window_px: half-size of the window in which the marker's surface depth is read.
        max_repeats: the same invalid decision this many times in a row sends the robot back to
            ``init`` to look again; once more after that ends the episode as ``stuck``.
    """

    max_iterations: int = 12
    park_before_observe: bool = True
    depth_window_px: int = 6
    max_repeats: int = 2

    def __post_init__(self) -> None:
        if not 1 <= self.max_iterations <= 200:
            raise ValueError(f"max_iterations must be in [1, 200], got {self.max_iterations}")
        if not 0 <= self.depth_window_px <= 50:
            raise ValueError(f"depth_window_px must be in [0, 50], got {self.depth_window_px}")
        if not 1 <= self.max_repeats <= 10:
            raise ValueError(f"max_repeats must be in [1, 10], got {self.max_repeats}")


class Judge(Protocol):
    """Says whether a skill worked and what the gripper holds (`skillpoint.skills.outcome.SimJudge`)."""

    def skill_outcome(
        self, skill: str, intended: str | None, held_before: str | None, target: str | None = None
    ) -> SkillOutcome:
        """The outcome of ``skill`` meant to act on ``intended`` (at ``target``), holding ``held_before``."""
        ...

    def task_status(self) -> tuple[bool, dict[str, bool]]:
        """(task success, part label -> at its goal) now."""
        ...


@dataclass(eq=False)
class IterationTrace:
    """Everything one iteration produced, handed to the `Recorder` (filled in as the step runs).

    Attributes:
        iteration: 0-based index.
        images: the raw Stage-1 images.
        pointing: Stage 1's result.
        scene: the marked scene.
        prompt: the Stage-2 prompt (the one sent, for a model reasoner; else the one it would get).
        decision: Stage 2's answer (None when it failed).
        attempts: raw model texts of a failed decision.
        failed_calls: the model calls of a failed decision.
        event: what the world did to the scene before this iteration (a disturbance), if anything.
        record: the step record (outcome, target, timings, tokens).
        trajectory: (T, 4) tool-centre-point poses during Move and the skill.
    """

    iteration: int
    images: SceneImages | None = None
    pointing: PointingResult | None = None
    scene: MarkedScene | None = None
    prompt: str = ""
    decision: Decision | None = None
    attempts: tuple[str, ...] = ()
    failed_calls: tuple[ModelCall, ...] = ()
    event: str | None = None
    record: StepRecord | None = None
    trajectory: list[np.ndarray] = field(default_factory=list)

    def calls(self) -> dict[str, tuple[ModelCall, ...]]:
        """Model calls by stage (a failed decision's calls included)."""
        return {
            "pointing": self.pointing.calls if self.pointing else (),
            "reasoning": self.decision.calls if self.decision else self.failed_calls,
        }


class Recorder(Protocol):
    """Receives the loop's artefacts as they are produced (`skillpoint.report.trace.TraceWriter`)."""

    def on_iteration(self, trace: IterationTrace) -> None:
        """One iteration finished (successfully or not)."""
        ...

    def on_frame(self, robot: Robot) -> None:
        """One control step happened (for the episode video)."""
        ...

    def on_end(self, result: EpisodeResult) -> None:
        """The episode ended."""
        ...


def _tokens(calls: tuple[ModelCall, ...]) -> dict[str, int]:
    out: dict[str, int] = {}
    for c in calls:
        for k, v in c.usage.items():
            out[k] = out.get(k, 0) + int(v)
    return out


@contextmanager
def _timed(timings: dict[str, float], stage: str) -> Iterator[None]:
    """Add the wall time of the ``with`` block to ``timings[stage]``."""
    t = time.perf_counter()
    try:
        yield
    finally:
        timings[stage] = timings.get(stage, 0.0) + time.perf_counter() - t


class _Iteration:
    """One iteration's bookkeeping: its trace, timings, and the labels its decision names."""

    def __init__(self, index: int) -> None:
        self.trace = IterationTrace(index)
        self.timings: dict[str, float] = {}
        self.object_label: str | None = None
        self.target_label: str | None = None
        self.skill = "(invalid)"


class AssemblyAgent:
    """Runs Algorithm 1 on a `Robot` with a pointer, a reasoner and per-primitive skills.

    Args:
        robot: the world (a reset `skillpoint.sim.env.GearAssemblyEnv`, or a real robot).
        pointer: Stage 1.
        reasoner: Stage 2.
        skills: primitive name -> skill (``pick``, ``place``, ``insert``).
        config: loop settings.
        locate: marker -> world point of the part or shaft a pick or insert acts on; defaults to the
            object the marker lands on in the depth image (`skillpoint.perception.locate.segment_locate`).
            A place target (a free surface point) is located by its depth alone.
        recorder: receives every artefact as it is produced.
        judge: skill outcomes and task status; None: the simulator's checks (the robot must be the
            simulator then).
        events: called with the iteration index before each iteration; may change the world (a
            disturbance: a seated gear knocked off) and returns what it did, which goes to the trace
            (not to the reasoner: the loop has to notice it from the images).
    """

    def __init__(
        self,
        robot: Robot,
        pointer: Pointer,
        reasoner: Reasoner,
        skills: dict[str, Skill],
        config: AgentConfig | None = None,
        locate: LocateFn | None = None,
        recorder: Recorder | None = None,
        judge: Judge | None = None,
        events: Callable[[int], str | None] | None = None,
    ) -> None:
        from skillpoint.skills.outcome import sim_judge

        self.robot = robot
        self.pointer = pointer
        self.reasoner = reasoner
        self.skills = skills
        self.config = config or AgentConfig()
        self.locate = locate or segment_locate(window_px=self.config.depth_window_px)
        self._surface = depth_locate(self.config.depth_window_px)
        self.recorder = recorder
        self.judge = judge or sim_judge(robot)
        self.events = events
        self.history: list[HistoryEntry] = []
        self.holding: str | None = None
        self._steps: list[StepRecord] = []
        self._invalid_streak: tuple[str, int] = ("", 0)  # the latest invalid note, times in a row

    # ------------------------------------------------------------------ motions
    def _on_step(self, trace: IterationTrace | None) -> StepCallback | None:
        if trace is None and self.recorder is None:
            return None

        def callback(step: dict[str, Any]) -> None:
            if trace is not None:
                trace.trajectory.append(self.robot.tcp_pose())
            if self.recorder is not None:
                self.recorder.on_frame(self.robot)

        return callback

    def _grip(self) -> float:
        return CLOSE if self.holding is not None else OPEN

    def _init(self, trace: IterationTrace | None) -> None:
        """``init``: open the gripper and go home; nothing is held afterwards."""
        drive(self.robot, hold(4, OPEN), self._on_step(trace))
        drive(self.robot, move_to(self.robot, np.asarray(C.HOME_POSE), OPEN), self._on_step(trace))
        self.holding = None

    def _park(self, trace: IterationTrace) -> None:
        home = np.asarray(C.HOME_POSE)
        if np.linalg.norm(self.robot.tcp_pose()[:3] - home[:3]) > 0.01:
            drive(self.robot, move_to(self.robot, home, self._grip()), self._on_step(trace))

    # ------------------------------------------------------------------ loop
    def run(self) -> EpisodeResult:
        """Run until ``done``, the budget or stuck; returns the result (also given to the recorder)."""
        self._init(None)  # skill = init()
        self._steps = []
        ended_by: Literal["done", "budget", "error", "stuck"] = "budget"
        for it in range(self.config.max_iterations):
            step = _Iteration(it)
            try:
                if self.events is not None:
                    step.trace.event = self.events(it) or None
                ended = self._iteration(step)
            except BackendUnavailableError as exc:
                # The model server is gone: stop, keeping everything recorded so far.
                step.trace.failed_calls = tuple(exc.calls)
                if step.trace.scene is not None and not step.trace.prompt:
                    step.trace.prompt = render_prompt(step.trace.scene, self._context())
                self._finish(step, "invalid", f"model server unavailable: {exc}")
                ended = "error"
            except SkillpointError as exc:
                # The world or a skill failed (unstable physics, a policy that outputs NaN, a checkpoint
                # that does not fit the cameras): end the episode with the reason, keep the trace.
                self._finish(step, "failed", f"{type(exc).__name__}: {exc}")
                ended = "error"
            if ended is not None:
                ended_by = ended
                break
        success, parts = self.judge.task_status()
        result = EpisodeResult(
            success=success, steps=tuple(self._steps), ended_by=ended_by, part_status=parts
        )
        if self.recorder is not None:
            self.recorder.on_end(result)
        return result

    def _context(self) -> DecisionContext:
        return DecisionContext(
            instruction=self.robot.instruction(),
            objects=self.robot.object_labels(),
            locations=self.robot.location_labels(),
            holding=self.holding,
            history=tuple(self.history),
            spots=self.robot.spot_labels(),
            under=self.robot.stack_order(),
        )

    def _finish(
        self,
        step: _Iteration,
        outcome: Outcome,
        note: str = "",
        point: np.ndarray | None = None,
        location: str | None = None,
    ) -> None:
        """Write the iteration's history entry and step record, and hand its trace to the recorder."""
        trace = step.trace
        if outcome != "invalid":
            self._invalid_streak = ("", 0)
        error = None if outcome in ("success", "skipped") else (note or None)
        self.history.append(
            HistoryEntry(
                trace.iteration, step.skill, step.object_label, step.target_label, outcome, note, location
            )
        )
        calls = trace.calls()
        record = StepRecord(
            iteration=trace.iteration,
            decision=trace.decision,
            object_label=step.object_label,
            target_label=step.target_label,
            target_world=None if point is None else np.asarray(point, float),
            outcome=outcome,
            error=error,
            timings_s=dict(step.timings),
            tokens=_tokens((*calls["pointing"], *calls["reasoning"])),
        )
        trace.record = record
        self._steps.append(record)
        if self.recorder is not None:
            self.recorder.on_iteration(trace)

    def _iteration(self, step: _Iteration) -> Literal["done", "stuck"] | None:
        """One iteration; returns how the episode ended, or None to go on."""
        trace, timings = step.trace, step.timings
        with _timed(timings, "observe"):
            if self.config.park_before_observe:
                self._park(trace)
            images = trace.images = self.robot.scene_images()
        context = self._context()
        with _timed(timings, "pointing"):
            trace.pointing = self.pointer.point(images, context.objects, context.locations)
        with _timed(timings, "marking"):
            scene = trace.scene = mark(images, trace.pointing, context.objects, context.locations)

        try:
            with _timed(timings, "reasoning"):
                decision = self.reasoner.decide(scene, context)
        except DecisionError as exc:
            trace.attempts, trace.failed_calls = exc.attempts, tuple(exc.calls)
            trace.prompt = exc.calls[0].prompt if exc.calls else render_prompt(scene, context)
            return self._invalid(step, str(exc))
        trace.decision = decision
        trace.prompt = decision.calls[0].prompt if decision.calls else render_prompt(scene, context)
        step.skill = decision.skill
        if decision.object_id is not None:
            step.object_label = scene.marker(decision.object_id).label
        if decision.target_id is not None:
            step.target_label = scene.marker(decision.target_id).label

        if decision.skill == "done":
            self._finish(step, "skipped", "declared done")
            return "done"
        if decision.skill == "init":
            with _timed(timings, "skill"):
                self._init(trace)
            self._finish(step, "success", "back at the start pose")
            return None
        skill = self.skills.get(decision.skill)
        if skill is None:
            return self._invalid(
                step, f"no executor for skill {decision.skill!r}; available: {', '.join(self.skills)}"
            )

        marker_id = decision.object_id if decision.skill == "pick" else decision.target_id
        # pick and insert act on an object (a part, a shaft); place on a free surface point
        locate = self.locate if decision.skill != "place" else self._surface
        try:
            with _timed(timings, "locate"):
                assert marker_id is not None  # validated: pick needs object_id, place/insert target_id
                point = locate(scene.marker(marker_id), scene)
                pose = approach_pose(decision.skill, point, yaw=self.robot.tcp_pose()[3])
        except WorkspaceError as exc:
            self._finish(step, "refused", str(exc))
            return None
        with _timed(timings, "move"):
            move(self.robot, pose, self._grip(), on_step=self._on_step(trace))
        with _timed(timings, "skill"):
            skill.run(self.robot, on_step=self._on_step(trace))
        intended = step.object_label if decision.skill == "pick" else self.holding
        moved = self.holding
        target = step.target_label if decision.skill == "place" else None
        outcome = self.judge.skill_outcome(decision.skill, intended, self.holding, target)
        self.holding = outcome.holding
        if decision.skill != "pick":
            step.object_label = moved  # the part a place or insert moved is the one that was held
        result = "success" if outcome.success else "failed"
        self._finish(step, result, outcome.note, point, outcome.location)
        return None

    def _invalid(self, step: _Iteration, note: str) -> Literal["stuck"] | None:
        """Record an invalid decision; repeated, go back to ``init`` and look again, or end stuck."""
        last, n = self._invalid_streak
        repeats = n + 1 if note == last else 1
        self._invalid_streak = (note, repeats)
        if repeats > self.config.max_repeats:
            self._finish(
                step, "invalid", f"{note} (the same invalid decision {repeats} times in a row: stuck)"
            )
            return "stuck"
        if repeats == self.config.max_repeats:
            with _timed(step.timings, "skill"):
                self._init(step.trace)  # open the gripper, go home, look again next iteration
            self._finish(step, "invalid", f"{note} (the same invalid decision {repeats} times: back to init)")
            return None
        self._finish(step, "invalid", note)
        return None
