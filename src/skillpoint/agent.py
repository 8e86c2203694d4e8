"""The assembly loop (the paper's Algorithm 1).

``init``, then per iteration: observe the three images -> Stage 1 (pointer) -> the identity check ->
marking -> Stage 2 (reasoner) -> locate the chosen marker in 3-D -> Move there with the skill's
z-offset -> run the skill -> judge its outcome from what the robot observes -> record. The loop ends
when the reasoner says ``done`` and the observations agree, the iteration budget is spent, or it is
stuck. A failed skill, an invalid decision, a refused ``done`` or a refused target is recorded and
shown to the reasoner in the history, so it can re-plan. The same invalid decision twice in a row is
not retried as it is: the robot goes back to ``init`` (which opens the gripper) and looks again; a
third time ends the episode as ``stuck`` with the reason. A skill that failed on a part is attempted
differently the next time (`skillpoint.retry`: a pick looks closer with the wrist camera, goes back
to ``init`` first, turns its approach), and refused once every approach has failed in a row.
Everything an iteration produced goes to the `Recorder` as soon as it exists, so a run that fails
half-way still leaves its trace.

The agent touches the world only through `skillpoint.robot.Robot`, and its geometry only through
the robot's `skillpoint.cell.Cell`. Whether a skill worked, what the gripper holds afterwards and
whether the task is done comes from a `Judge`: by default the `ObservedJudge`, which reads the finger
opening and the depth image before and after against the cell's part table. Other judges may
witness (`witnesses`: in simulation the simulator's `SimJudge`): their answers are recorded beside
the decision judge's, never used to decide, and one of them may score the episode (``scorer``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from contextlib import AbstractContextManager
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

import numpy as np

from skillpoint.control import CLOSE, OPEN, StepCallback, drive, hold, move_to
from skillpoint.decision_point import IdentityChecker, decide, perceive, timing_into
from skillpoint.errors import BackendUnavailableError, DecisionError, SkillpointError, WorkspaceError
from skillpoint.perception.calibration import CameraCorrection, register_camera
from skillpoint.perception.closer import CloserConfig, CloserLook, hover_pose, relocate
from skillpoint.perception.fusion import capture
from skillpoint.perception.identity import IdentityCheck
from skillpoint.perception.locate import LocateFn, depth_locate, segment_locate
from skillpoint.perception.pointing import Pointer
from skillpoint.primitives import PRIMITIVES
from skillpoint.reasoning import Reasoner, render_prompt
from skillpoint.reasoning.rule import match
from skillpoint.retry import Approach, approach_for
from skillpoint.robot import Robot
from skillpoint.skills.base import Evidence, Skill, SkillOutcome
from skillpoint.skills.move import approach_pose, move
from skillpoint.skills.observed import ObservedJudge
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
        check_identity: check every Stage-1 point on an image with depth against the object it lands
            on (`skillpoint.perception.identity`): a point on another part is moved to the named one,
            or dropped when that part is not seen.
        confirm_done: accept ``done`` only when the judge sees every part at its goal; otherwise the
            answer is refused (an invalid decision that says what is not assembled).
        depth_frames: how many frames of the scene camera every capture fuses (their per-pixel
            median, `skillpoint.perception.fusion`); 0: one on an exact camera, `NOISY_DEPTH_FRAMES`
            when the cell states camera noise (`skillpoint.cell.Cell.camera_noise`).
        register_camera: at the episode's first capture, register the camera against the cell's table
            and fixtures and correct its model for the rest of the episode
            (`skillpoint.perception.calibration`).
        look_again: on a camera with stated noise, a judge's reading that could not tell
            (`SkillOutcome.certain` False: the part not seen, a level that fits no part) is read
            again from a new capture, up to this many times, before the loop acts on it (an exact
            camera would show the same image again).
        vary_retries: after a failed skill on a part, attempt it differently the next time
            (`skillpoint.retry`: look closer, back to init first, another approach yaw), and refuse
            it once every approach has failed in a row.
        closer_look: when a pick re-locates its part from the wrist camera's close-up
            (`skillpoint.perception.closer`): ``retry`` (the attempts `skillpoint.retry` says),
            ``always`` (every pick), ``never``.
    """

    max_iterations: int = 12
    park_before_observe: bool = True
    depth_window_px: int = 6
    max_repeats: int = 2
    check_identity: bool = True
    confirm_done: bool = True
    depth_frames: int = 0
    register_camera: bool = True
    look_again: int = 1
    vary_retries: bool = True
    closer_look: Literal["retry", "always", "never"] = "retry"

    def __post_init__(self) -> None:
        if not 1 <= self.max_iterations <= 200:
            raise ValueError(f"max_iterations must be in [1, 200], got {self.max_iterations}")
        if not 0 <= self.depth_window_px <= 50:
            raise ValueError(f"depth_window_px must be in [0, 50], got {self.depth_window_px}")
        if not 1 <= self.max_repeats <= 10:
            raise ValueError(f"max_repeats must be in [1, 10], got {self.max_repeats}")
        if not 0 <= self.depth_frames <= 30:
            raise ValueError(f"depth_frames must be in [0, 30], got {self.depth_frames}")
        if not 0 <= self.look_again <= 5:
            raise ValueError(f"look_again must be in [0, 5], got {self.look_again}")
        if self.closer_look not in ("retry", "always", "never"):
            raise ValueError(f"closer_look must be retry, always or never, got {self.closer_look!r}")


NOISY_DEPTH_FRAMES = 5
"""Frames fused per capture on a camera with stated noise (docs/SIM.md: locate error vs frames)."""


class Judge(Protocol):
    """Says whether a skill worked, what the gripper holds, and whether the task is done.

    `skillpoint.skills.observed.ObservedJudge` (the robot's observations) and
    `skillpoint.skills.outcome.SimJudge` (the simulator's truth, a witness and scorer) are the two.
    """

    name: str

    def skill_outcome(
        self,
        skill: str,
        intended: str | None,
        held_before: str | None,
        target: str | None,
        evidence: Evidence,
    ) -> SkillOutcome:
        """The outcome of ``skill`` meant to act on ``intended`` (at ``target``), holding ``held_before``."""
        ...

    def task_status(
        self, images: SceneImages, markers: Mapping[str, str] | None = None
    ) -> tuple[bool, dict[str, bool]]:
        """(task success, part label -> at its goal) now; ``markers``: the goal markers' shafts."""
        ...


@dataclass(eq=False)
class IterationTrace:
    """Everything one iteration produced, handed to the `Recorder` (filled in as the step runs).

    Attributes:
        iteration: 0-based index.
        images: the raw Stage-1 images.
        pointing: Stage 1's result, after the identity check.
        identity: what the identity check changed (moved or dropped points).
        scene: the marked scene.
        prompt: the Stage-2 prompt (the one sent, for a model reasoner; else the one it would get).
        decision: Stage 2's answer (None when it failed).
        attempts: raw model texts of a failed decision.
        failed_calls: the model calls of a failed decision.
        event: what the world did to the scene before this iteration (a disturbance), if anything.
        judges: each judge's outcome of the skill (the decision judge first, then the witnesses).
        seen: what the decision judge saw after the skill (the observed cell, in words).
        looks: how many more captures the judge took because a reading could not tell
            (`AgentConfig.look_again`).
        camera: the camera registration of the episode's first capture (`CameraCorrection`), if any.
        approach: how this attempt differed from the failed ones before it on the same part, and
            why (`skillpoint.retry`); empty for a first attempt.
        closer: what the wrist camera's closer look found, if the loop looked.
        record: the step record (outcome, target, timings, tokens).
        trajectory: (T, 4) tool-centre-point poses during Move and the skill.
    """

    iteration: int
    images: SceneImages | None = None
    pointing: PointingResult | None = None
    identity: tuple[IdentityCheck, ...] = ()
    scene: MarkedScene | None = None
    prompt: str = ""
    decision: Decision | None = None
    attempts: tuple[str, ...] = ()
    failed_calls: tuple[ModelCall, ...] = ()
    event: str | None = None
    judges: dict[str, SkillOutcome] = field(default_factory=dict)
    seen: str = ""
    looks: int = 0
    camera: CameraCorrection | None = None
    approach: str = ""
    closer: CloserLook | None = None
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


def _outcome_dict(outcome: SkillOutcome) -> dict[str, Any]:
    return {
        "success": outcome.success,
        "note": outcome.note,
        "holding": outcome.holding,
        "location": outcome.location,
        "certain": outcome.certain,
    }


class _Iteration:
    """One iteration's trace and bookkeeping: timings, and the labels its decision names."""

    def __init__(self, index: int) -> None:
        self.trace = IterationTrace(index)
        self.timings: dict[str, float] = {}
        self.object_label: str | None = None
        self.target_label: str | None = None
        self.skill = "(invalid)"

    def timed(self, stage: str) -> AbstractContextManager[None]:
        """Add the wall time of the ``with`` block to this iteration's ``stage``."""
        return timing_into(self.timings)(stage)

    def decided(self, decision: Decision, scene: MarkedScene) -> None:
        """Record Stage 2's answer and the labels of the markers it names."""
        self.trace.decision = decision
        self.skill = decision.skill
        if decision.object_id is not None:
            self.object_label = scene.marker(decision.object_id).label
        if decision.target_id is not None:
            self.target_label = scene.marker(decision.target_id).label

    def failed_decision(self, exc: DecisionError, scene: MarkedScene, context: DecisionContext) -> None:
        """Record a reasoner that gave no valid answer (its attempts and calls)."""
        self.trace.attempts, self.trace.failed_calls = exc.attempts, tuple(exc.calls)
        self.trace.prompt = exc.calls[0].prompt if exc.calls else render_prompt(scene, context)

    def record(
        self,
        outcome: Outcome,
        note: str,
        point: np.ndarray | None,
        location: str | None,
    ) -> tuple[HistoryEntry, StepRecord]:
        """The history entry and step record this iteration ends with."""
        trace = self.trace
        error = None if outcome in ("success", "skipped") else (note or None)
        entry = HistoryEntry(
            trace.iteration, self.skill, self.object_label, self.target_label, outcome, note, location
        )
        calls = trace.calls()
        record = StepRecord(
            iteration=trace.iteration,
            decision=trace.decision,
            object_label=self.object_label,
            target_label=self.target_label,
            target_world=None if point is None else np.asarray(point, float),
            outcome=outcome,
            error=error,
            timings_s=dict(self.timings),
            tokens=_tokens((*calls["pointing"], *calls["reasoning"])),
            judges={name: _outcome_dict(o) for name, o in trace.judges.items()},
            identity=tuple(c.to_dict() for c in trace.identity),
        )
        trace.record = record
        return entry, record


class AssemblyAgent:
    """Runs Algorithm 1 on a `Robot` with a pointer, a reasoner and per-primitive skills.

    Args:
        robot: the world (a reset `skillpoint.sim.env.GearAssemblyEnv`, or a real robot).
        pointer: Stage 1.
        reasoner: Stage 2.
        skills: primitive name -> skill (``pick``, ``place``, ``insert``).
        config: loop settings.
        locate: marker -> world point of the part or shaft a pick or insert acts on; defaults to the
            object the marker lands on in the depth image (`skillpoint.perception.locate.segment_locate`,
            with the cell's fixtures). A place target (a free surface point) is located by its depth.
        recorder: receives every artefact as it is produced.
        judge: decides skill outcomes, holding and ``done``; None: the `ObservedJudge` of the robot's cell.
        witnesses: judges whose answers are recorded beside the decision judge's, per skill and at the
            end (in simulation the simulator's `SimJudge`); they never decide.
        scorer: the judge whose final task status is the episode's ``success`` (None: ``judge``); the
            benches score with the simulator's.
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
        witnesses: Sequence[Judge] = (),
        scorer: Judge | None = None,
        events: Callable[[int], str | None] | None = None,
    ) -> None:
        self.robot = robot
        self.cell = robot.cell()
        self.pointer = pointer
        self.reasoner = reasoner
        self.skills = skills
        self.config = config or AgentConfig()
        self.locate = locate or segment_locate(window_px=self.config.depth_window_px, cell=self.cell)
        self._surface = depth_locate(self.config.depth_window_px)
        self.recorder = recorder
        self.judge: Judge = judge or ObservedJudge(self.cell)
        self.witnesses = tuple(witnesses)
        self.scorer = scorer or self.judge
        self._observer = self.judge if isinstance(self.judge, ObservedJudge) else ObservedJudge(self.cell)
        self._identity = IdentityChecker(self.cell, self._observer)  # shares the judge's views
        self.events = events
        self.history: list[HistoryEntry] = []
        self.holding: str | None = None
        self._steps: list[StepRecord] = []
        self._invalid_streak: tuple[str, int] = ("", 0)  # the latest invalid note, times in a row
        self._last_scene: MarkedScene | None = None
        frames = self.config.depth_frames
        self._frames = frames or (1 if self.cell.camera_noise.exact else NOISY_DEPTH_FRAMES)
        self._correction: CameraCorrection | None = None  # found at the first capture
        # the judge's last capture after a skill: the robot parked and nothing moved since, so the
        # next iteration observes it instead of capturing the same state again (`_observe`)
        self._seen_after: SceneImages | None = None
        self._failed: dict[tuple[str, str], int] = {}  # (skill, part) -> failed attempts in a row
        self._closer = CloserConfig()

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

    def _home(self) -> np.ndarray:
        return np.asarray(self.cell.home_pose, float)

    def _init(self, trace: IterationTrace | None) -> None:
        """``init``: open the gripper and go home; nothing is held afterwards."""
        drive(self.robot, hold(4, OPEN), self._on_step(trace))
        drive(self.robot, move_to(self.robot, self._home(), OPEN, self.cell.travel_z_m), self._on_step(trace))
        self.holding = None

    def _park(self, trace: IterationTrace, grip: float | None = None) -> None:
        """Out of the camera's view (home), keeping what is held (``grip``: the command to keep)."""
        home = self._home()
        if self.config.park_before_observe and np.linalg.norm(self.robot.tcp_pose()[:3] - home[:3]) > 0.01:
            grip = self._grip() if grip is None else grip
            drive(self.robot, move_to(self.robot, home, grip, self.cell.travel_z_m), self._on_step(trace))

    # ------------------------------------------------------------------ loop
    def run(self) -> EpisodeResult:
        """Run until ``done``, the budget or stuck; returns the result (also given to the recorder).

        The loop reads no policy camera, so the robot renders (or reads) none while the loop moves
        it; a learned skill selects its policy's own (`skillpoint.robot.Robot.select_cameras`).
        """
        previous = self.robot.select_cameras(())
        try:
            return self._run()
        finally:
            self.robot.select_cameras(previous)

    def _run(self) -> EpisodeResult:
        self._steps = []
        self._seen_after = None
        self._failed = {}
        ended_by: Literal["done", "budget", "error", "stuck"] = "budget"
        try:
            self._init(None)  # skill = init()
        except SkillpointError as exc:  # the robot failed before the first iteration (a robot fault)
            self._finish(_Iteration(0), "failed", f"{type(exc).__name__}: {exc} (at init)")
            return self._end("error", final=False)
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
        return self._end(ended_by)

    def _end(
        self, ended_by: Literal["done", "budget", "error", "stuck"], final: bool = True
    ) -> EpisodeResult:
        """The result (to the recorder too); ``final``: look at the cell a last time for the judges."""
        try:
            result = self._result(ended_by, final)
        except SkillpointError:  # the robot is gone: the episode is not judged assembled
            result = self._result("error", final=False)
        if self.recorder is not None:
            self.recorder.on_end(result)
        return result

    def _result(
        self, ended_by: Literal["done", "budget", "error", "stuck"], final: bool = True
    ) -> EpisodeResult:
        """Every judge's final task status; the scorer's is the episode's success (False unlooked)."""
        if not final:
            return EpisodeResult(False, tuple(self._steps), ended_by, {}, {}, self.scorer.name)
        images = self._capture()
        markers = self._goal_markers()
        judged = {}
        for judge in (self.judge, *self.witnesses):
            if judge.name not in judged:
                judged[judge.name] = judge.task_status(images, markers)
        success, parts = judged.get(self.scorer.name) or self.scorer.task_status(images, markers)
        return EpisodeResult(
            success=success,
            steps=tuple(self._steps),
            ended_by=ended_by,
            part_status=parts,
            judged={name: ok for name, (ok, _) in judged.items()},
            scored_by=self.scorer.name,
        )

    def _context(self) -> DecisionContext:
        """The Stage-2 context: the task in words, the cell's names, what is held, the history."""
        cell = self.cell
        return DecisionContext(
            instruction=self.robot.instruction(),
            objects=tuple(cell.parts),
            locations=(*cell.shafts, *cell.spots),
            holding=self.holding,
            history=tuple(self.history),
            spots=tuple(cell.spots),
            under=tuple(cell.stack_levels.items()),
        )

    def _finish(
        self,
        step: _Iteration,
        outcome: Outcome,
        note: str = "",
        point: np.ndarray | None = None,
        location: str | None = None,
    ) -> None:
        """End the iteration: its history entry and step record, and its trace to the recorder."""
        if outcome != "invalid":
            self._invalid_streak = ("", 0)
        entry, record = step.record(outcome, note, point, location)
        self.history.append(entry)
        self._steps.append(record)
        if self.recorder is not None:
            self.recorder.on_iteration(step.trace)

    def _iteration(self, step: _Iteration) -> Literal["done", "stuck"] | None:
        """One iteration of Algorithm 1; returns how the episode ended, or None to go on."""
        trace, context = step.trace, self._context()
        images = self._observe(step)  # I_object, I_current, I_goal (+ depth)
        # Stage 1, the names checked against what the depth shows, the markers (`decision_point`)
        checker = self._identity if self.config.check_identity else None
        seen = perceive(images, context, self.pointer, checker, step.timed)
        trace.pointing, trace.identity = seen.points, seen.identity
        scene = trace.scene = self._last_scene = seen.scene
        try:
            decision = decide(scene, context, self.reasoner, step.timed)  # Stage 2
        except DecisionError as exc:
            step.failed_decision(exc, scene, context)
            return self._invalid(step, str(exc))
        step.decided(decision, scene)
        trace.prompt = decision.calls[0].prompt if decision.calls else render_prompt(scene, context)

        primitive = PRIMITIVES.get(decision.skill)
        if primitive is None:  # a reasoner that skipped validation
            return self._invalid(
                step, f"unknown primitive {decision.skill!r}; valid: {', '.join(PRIMITIVES)}"
            )
        if primitive.loop == "done":
            return self._done(step, images)
        if primitive.loop == "init":
            with step.timed("skill"):
                self._init(trace)
            self._finish(step, "success", "back at the start pose")
            return None
        skill = self.skills.get(decision.skill)
        if skill is None:
            return self._invalid(
                step, f"no executor for skill {decision.skill!r}; available: {', '.join(self.skills)}"
            )
        part = (step.object_label if primitive.part == "marked" else self.holding) or ""
        failed = self._failed.get((decision.skill, part), 0) if self.config.vary_retries else 0
        approach = approach_for(decision.skill, failed)
        if approach is None:
            return self._invalid(
                step,
                f"{decision.skill} with the {part} failed {failed} times in a row, each attempt approached "
                "differently: choose another step",
            )
        if failed:
            why = approach.describe()
            trace.approach = f"attempt {failed + 1} after {failed} failed: {why}"
        if approach.init_first:
            with step.timed("skill"):
                self._init(trace)
        try:
            with step.timed("locate"):  # marker -> 3-D point (+ the skill's z-offset)
                point, pose = self._target(decision, scene, approach)
            closer = self.config.closer_look == "always" or (
                approach.closer and self.config.closer_look == "retry"
            )
            if closer and primitive.closer_look:
                with step.timed("closer"):
                    point, pose = self._look_closer(step, decision, point, pose, approach)
        except WorkspaceError as exc:
            self._finish(step, "refused", str(exc))
            return None
        with step.timed("move"):  # Move(ID_obj[, ID_target])
            move(
                self.robot, pose, self._grip(), self._on_step(trace), self._workspace(), self.cell.travel_z_m
            )
        with step.timed("skill"):  # pi_skill(I_cam, s_t)
            skill.run(self.robot, on_step=self._on_step(trace))
        with step.timed("judge"):
            outcome = self._judge(step, decision, images, point)
        if outcome.success:  # the part moved or was taken: every approach of it starts over
            self._failed = {k: n for k, n in self._failed.items() if k[1] != part}
        else:
            self._failed[decision.skill, part] = failed + 1
        self._finish(step, "success" if outcome.success else "failed", outcome.note, point, outcome.location)
        return None

    def _look_closer(
        self, step: _Iteration, decision: Decision, point: np.ndarray, pose: np.ndarray, approach: Approach
    ) -> tuple[np.ndarray, np.ndarray]:
        """Hover above ``point``, re-locate the part from the wrist camera; the new point and pose.

        A robot without that camera (or a view that shows no part there) keeps the located point.
        """
        cfg = self._closer
        move(
            self.robot,
            hover_pose(point, pose[3], cfg),
            self._grip(),
            self._on_step(step.trace),
            self._workspace(),
            self.cell.travel_z_m,
        )
        try:
            view = self.robot.camera_view(cfg.camera, (cfg.size, cfg.size))
        except (SkillpointError, KeyError, ValueError) as exc:
            look = CloserLook(None, np.asarray(point, float), f"no {cfg.camera} camera view ({exc}): kept")
        else:
            look = relocate(view, point, self.cell, cfg)
        step.trace.closer = look
        if look.point is None:
            return point, pose
        return look.point, self._pose(decision.skill, look.point, pose[3], approach)

    # ------------------------------------------------------------------ the stages around the models
    def _capture(self, trace: IterationTrace | None = None) -> SceneImages:
        """The Stage-1 images: the current depth fused from the configured frames, the camera corrected.

        The first capture of the episode registers the camera against the cell (`register_camera`);
        its correction goes to ``trace`` and applies to every capture after it.
        """
        images = capture(self.robot, self._frames)
        if images.depth is None or images.camera is None or not self.config.register_camera:
            return images
        if self._correction is None:
            self._correction = register_camera(images.depth, images.camera, self.cell, images.depth_frames)
            if trace is not None:
                trace.camera = self._correction
        if not self._correction.applied:
            return images
        return dataclasses.replace(images, camera=self._correction.apply(images.camera))

    def _observe(self, step: _Iteration) -> SceneImages:
        """The iteration's images: the judge's last capture if nothing moved since, else a new one.

        After a skill the judge parked the arm and captured; with no disturbance in between, that is
        the state the iteration sees (a second capture would show the same). Else: park, capture.
        """
        seen, self._seen_after = self._seen_after, None
        with step.timed("observe"):
            if seen is not None and step.trace.event is None:
                images = step.trace.images = seen
            else:
                self._park(step.trace)
                images = step.trace.images = self._capture(step.trace)
        return images

    def _workspace(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        return tuple(self.cell.workspace_low), tuple(self.cell.workspace_high)

    def _target(
        self, decision: Decision, scene: MarkedScene, approach: Approach
    ) -> tuple[np.ndarray, np.ndarray]:
        """The located 3-D point of the marker the skill acts on, and the pose Move goes to."""
        primitive = PRIMITIVES[decision.skill]
        marker_id = decision.object_id if primitive.moves_to == "object" else decision.target_id
        assert marker_id is not None  # validated: the primitive's marker ID is required
        # an object under the marker (a part's hub, a shaft's tip), or the free surface point it marks
        locate = self.locate if primitive.locate == "object" else self._surface
        point = locate(scene.marker(marker_id), scene)
        yaw = self.robot.tcp_pose()[3] + np.radians(approach.yaw_deg)
        return point, self._pose(decision.skill, point, yaw, approach)

    def _pose(self, skill: str, point: np.ndarray, yaw: float, approach: Approach) -> np.ndarray:
        """The pose Move goes to for ``skill`` at ``point``: its z-offset, raised by the approach's."""
        lifted = np.asarray(point, float) + np.array([0.0, 0.0, approach.dz_m])
        return approach_pose(skill, lifted, float(yaw), self._workspace())

    def _judge(
        self, step: _Iteration, decision: Decision, before: SceneImages, point: np.ndarray
    ) -> SkillOutcome:
        """Park, look again, and ask every judge what the skill did; the decision judge's answer counts."""
        # keep the fingers as the skill left them: closed on whatever they stopped on, else open
        self._park(step.trace, CLOSE if self._observer.closed(self.robot.gripper_opening()) else OPEN)
        primitive = PRIMITIVES[decision.skill]
        intended = step.object_label if primitive.part == "marked" else self.holding
        target = step.target_label if primitive.judged_target else None
        moved = self.holding
        again = 0 if self.cell.camera_noise.exact else self.config.look_again
        while True:
            evidence = Evidence(
                before=before,
                after=self._capture(),
                opening_m=float(self.robot.gripper_opening()),
                wrench=np.asarray(self.robot.wrench(), float),
                target=np.asarray(point, float),
            )
            step.trace.judges = {
                judge.name: judge.skill_outcome(decision.skill, intended, self.holding, target, evidence)
                for judge in (self.judge, *self.witnesses)
            }
            outcome = step.trace.judges[self.judge.name]
            if outcome.certain or step.trace.looks >= again:
                break
            step.trace.looks += 1  # the reading could not tell: a new capture, read again
        view = self._observer.view(evidence.after)
        step.trace.seen = view.describe() if view is not None else ""
        self._seen_after = evidence.after  # parked, nothing moves before the next iteration looks
        self.holding = outcome.holding
        if primitive.part == "held":
            step.object_label = moved  # the part a place or insert moved is the one that was held
        return outcome

    def _goal_markers(self) -> dict[str, str]:
        """Part label -> the shaft its goal-image marker is matched to (the goal without goal depth)."""
        if self._last_scene is None:
            return {}
        goal = self._last_scene.in_image("goal")
        parts = {m.label: m for m in goal if m.kind == "object"}
        shafts = {m.label: m for m in goal if m.kind == "location" and m.label in self.cell.shafts}
        return {p: s for p, s in match(parts, shafts).items() if s in self.cell.shafts}

    def _done(self, step: _Iteration, images: SceneImages) -> Literal["done", "stuck"] | None:
        """``done``: accepted when the judge sees the goal (or when confirming is off), else refused."""
        if self.config.confirm_done and self.holding is None:
            ok, _ = self.judge.task_status(images, self._goal_markers())
            if not ok:
                why = (
                    self._observer.explain(images, self._goal_markers()) or "the judge does not see the goal"
                )
                return self._invalid(step, f"done refused: the observations disagree ({why})")
        elif self.config.confirm_done:
            return self._invalid(step, f"done refused: the gripper still holds the {self.holding}")
        self._finish(step, "skipped", "declared done")
        return "done"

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
            with step.timed("skill"):
                self._init(step.trace)  # open the gripper, go home, look again next iteration
            self._finish(step, "invalid", f"{note} (the same invalid decision {repeats} times: back to init)")
            return None
        self._finish(step, "invalid", note)
        return None
