"""The assembly loop (the paper's Algorithm 1).

``init``, then per iteration: observe the three images -> Stage 1 (pointer) -> marking -> Stage 2
(reasoner) -> locate the chosen marker in 3-D -> Move there with the skill's z-offset -> run the skill
-> record. The loop ends when the reasoner says ``done`` or the iteration budget is spent. A failed
skill, an invalid decision or a refused target is recorded and shown to the reasoner in the history,
so it can re-plan. Everything an iteration produced goes to the `Recorder` as soon as it exists, so a
run that fails half-way still leaves its trace.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from skillpoint.decide import StageOptions
from skillpoint.errors import BackendUnavailableError, DecisionError, WorkspaceError
from skillpoint.geometry import surface_depth
from skillpoint.perception import mark
from skillpoint.perception.pointing import Pointer
from skillpoint.reasoning import Reasoner, render_prompt
from skillpoint.sim import constants as C
from skillpoint.sim.env import GearAssemblyEnv
from skillpoint.sim.expert import CLOSE, OPEN, ScriptedExpert
from skillpoint.skills.base import Skill, StepCallback
from skillpoint.skills.move import approach_pose, move
from skillpoint.skills.outcome import gripper_holds_something
from skillpoint.types import (
    Decision,
    DecisionContext,
    EpisodeResult,
    HistoryEntry,
    MarkedScene,
    Marker,
    ModelCall,
    PointingResult,
    SceneImages,
    StepRecord,
)

LocateFn = Callable[[Marker, SceneImages], np.ndarray]
"""Marker + the images it was drawn on -> (3,) world point."""


@dataclass(frozen=True)
class AgentConfig:
    """Settings of the loop.

    Attributes:
        max_iterations: iteration budget (each decision counts, valid or not).
        park_before_observe: move the gripper to its home pose (top-right, out of the way) before
            taking the scene image, so the camera sees every part; what it holds stays held.
        depth_window_px: half-size of the window in which the marker's surface depth is read.
    """

    max_iterations: int = 12
    park_before_observe: bool = True
    depth_window_px: int = 6

    def __post_init__(self) -> None:
        if not 1 <= self.max_iterations <= 200:
            raise ValueError(f"max_iterations must be in [1, 200], got {self.max_iterations}")
        if not 0 <= self.depth_window_px <= 50:
            raise ValueError(f"depth_window_px must be in [0, 50], got {self.depth_window_px}")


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
    record: StepRecord | None = None
    trajectory: list[np.ndarray] = field(default_factory=list)

    def calls(self) -> dict[str, tuple[ModelCall, ...]]:
        """Model calls by stage."""
        return {
            "pointing": self.pointing.calls if self.pointing else (),
            "reasoning": self.decision.calls if self.decision else (),
        }


class Recorder(Protocol):
    """Receives the loop's artefacts as they are produced (`skillpoint.report.trace.TraceWriter`)."""

    def on_iteration(self, trace: IterationTrace) -> None:
        """One iteration finished (successfully or not)."""
        ...

    def on_frame(self, env: GearAssemblyEnv) -> None:
        """One control step happened (for the episode video)."""
        ...

    def on_end(self, result: EpisodeResult) -> None:
        """The episode ended."""
        ...


def depth_locate(window_px: int = 6) -> LocateFn:
    """Locate a marker by back-projecting its pixel with the surface depth around it."""

    def locate(marker: Marker, images: SceneImages) -> np.ndarray:
        if images.depth is None or images.camera is None:
            raise WorkspaceError(
                "the current image has no depth or camera: the marker cannot be located in 3-D"
            )
        d = surface_depth(images.depth, marker.u, marker.v, window=window_px)
        return images.camera.pixel_to_world((marker.u, marker.v), d)[0]

    return locate


def _tokens(calls: tuple[ModelCall, ...]) -> dict[str, int]:
    out: dict[str, int] = {}
    for c in calls:
        for k, v in c.usage.items():
            out[k] = out.get(k, 0) + int(v)
    return out


class AssemblyAgent:
    """Runs Algorithm 1 on a `GearAssemblyEnv` with a pointer, a reasoner and per-primitive skills.

    Args:
        env: a reset environment.
        pointer: Stage 1.
        reasoner: Stage 2.
        skills: primitive name -> skill (``pick``, ``place``, ``insert``).
        config: loop settings.
        locate: marker -> world point; defaults to depth back-projection (`depth_locate`).
        recorder: receives every artefact as it is produced.
    """

    def __init__(
        self,
        env: GearAssemblyEnv,
        pointer: Pointer,
        reasoner: Reasoner,
        skills: dict[str, Skill],
        config: AgentConfig | None = None,
        locate: LocateFn | None = None,
        recorder: Recorder | None = None,
    ) -> None:
        self.env = env
        self.pointer = pointer
        self.reasoner = reasoner
        self.skills = skills
        self.config = config or AgentConfig()
        self.locate = locate or depth_locate(self.config.depth_window_px)
        self.recorder = recorder
        self.history: list[HistoryEntry] = []
        self.holding: str | None = None

    # ------------------------------------------------------------------ motions
    def _on_step(self, trace: IterationTrace) -> StepCallback:
        def callback(step: dict[str, Any]) -> None:
            trace.trajectory.append(self.env.tcp_pose())
            if self.recorder is not None:
                self.recorder.on_frame(self.env)

        return callback

    def _drive(self, actions: Any, trace: IterationTrace | None) -> None:
        cb = self._on_step(trace) if trace is not None else None
        for a in actions:
            obs, _, _, _, info = self.env.step(a)
            if cb is not None:
                cb({"obs": obs, "action": a, "info": info})

    def _park(self, trace: IterationTrace | None) -> None:
        grip = CLOSE if self.holding is not None else OPEN
        home = np.asarray(C.HOME_POSE)
        if np.linalg.norm(self.env.tcp_pose()[:3] - home[:3]) > 0.01:
            self._drive(ScriptedExpert(self.env).move_to(home, grip=grip), trace)

    # ------------------------------------------------------------------ loop
    def run(self) -> EpisodeResult:
        """Run until ``done`` or the budget; returns the episode result (also given to the recorder)."""
        env = self.env
        self._drive(ScriptedExpert(env).init(), None)  # skill = init()
        steps: list[StepRecord] = []
        ended_by = "budget"
        for it in range(self.config.max_iterations):
            trace = IterationTrace(it)
            try:
                record, finished = self._iteration(it, trace)
            except BackendUnavailableError as exc:
                # The model server is gone: stop, keeping everything recorded so far.
                record = StepRecord(it, trace.decision, None, None, None, "invalid", error=str(exc))
                finished, ended_by = True, "error"
            trace.record = record
            steps.append(record)
            if self.recorder is not None:
                self.recorder.on_iteration(trace)
            if finished:
                ended_by = "done" if ended_by != "error" else ended_by
                break
        info = env.task_info()
        result = EpisodeResult(
            success=bool(info["is_success"]),
            steps=tuple(steps),
            ended_by=ended_by,  # type: ignore[arg-type]
            part_status={g["label"]: bool(g["seated"]) for g in info["gears"].values()},
        )
        if self.recorder is not None:
            self.recorder.on_end(result)
        return result

    def _context(self) -> DecisionContext:
        return DecisionContext(
            instruction=self.env.instruction(),
            objects=self.env.object_labels(),
            locations=self.env.location_labels(),
            holding=self.holding,
            history=tuple(self.history),
        )

    def _iteration(self, it: int, trace: IterationTrace) -> tuple[StepRecord, bool]:
        """One iteration; returns its record and whether the loop is finished."""
        timings: dict[str, float] = {}
        t = time.perf_counter()
        if self.config.park_before_observe:
            self._park(trace)
        images = self.env.scene_images()
        trace.images = images
        timings["observe"] = time.perf_counter() - t

        context = self._context()
        t = time.perf_counter()
        trace.pointing = self.pointer.point(images, context.objects, context.locations)
        timings["pointing"] = time.perf_counter() - t
        t = time.perf_counter()
        scene = mark(images, trace.pointing, context.objects, context.locations)
        trace.scene = scene
        timings["marking"] = time.perf_counter() - t

        t = time.perf_counter()
        try:
            decision = self.reasoner.decide(scene, context)
        except DecisionError as exc:
            timings["reasoning"] = time.perf_counter() - t
            trace.attempts = exc.attempts
            trace.prompt = render_prompt(scene, context)
            self.history.append(HistoryEntry(it, "(invalid)", None, None, "invalid", str(exc)))
            return self._record(it, None, None, None, None, "invalid", str(exc), timings, trace), False
        timings["reasoning"] = time.perf_counter() - t
        trace.decision = decision
        trace.prompt = decision.calls[0].prompt if decision.calls else render_prompt(scene, context)
        obj = scene.marker(decision.object_id).label if decision.object_id is not None else None
        tgt = scene.marker(decision.target_id).label if decision.target_id is not None else None

        if decision.skill == "done":
            self.history.append(HistoryEntry(it, "done", None, None, "skipped", "declared done"))
            return self._record(it, decision, obj, tgt, None, "skipped", None, timings, trace), True
        if decision.skill == "init":
            t = time.perf_counter()
            self._drive(ScriptedExpert(self.env).init(), trace)
            self.holding = None  # init opens the gripper
            timings["skill"] = time.perf_counter() - t
            self.history.append(HistoryEntry(it, "init", None, None, "success", "back at the start pose"))
            return self._record(it, decision, obj, tgt, None, "success", None, timings, trace), False

        skill = self.skills.get(decision.skill)
        if skill is None:
            note = f"no executor for skill {decision.skill!r}; available: {', '.join(self.skills)}"
            self.history.append(HistoryEntry(it, decision.skill, obj, tgt, "invalid", note))
            return self._record(it, decision, obj, tgt, None, "invalid", note, timings, trace), False

        marker_id = decision.object_id if decision.skill == "pick" else decision.target_id
        t = time.perf_counter()
        try:
            point = self.locate(scene.marker(marker_id), images)
            pose = approach_pose(decision.skill, point, yaw=self.env.tcp_pose()[3])
        except WorkspaceError as exc:
            timings["locate"] = time.perf_counter() - t
            self.history.append(HistoryEntry(it, decision.skill, obj, tgt, "refused", str(exc)))
            return self._record(it, decision, obj, tgt, None, "refused", str(exc), timings, trace), False
        timings["locate"] = time.perf_counter() - t

        t = time.perf_counter()
        move(self.env, pose, on_step=self._on_step(trace))
        timings["move"] = time.perf_counter() - t
        t = time.perf_counter()
        result = skill.run(self.env, on_step=self._on_step(trace))
        timings["skill"] = time.perf_counter() - t

        # What the gripper holds afterwards, from the gripper itself (closed fingers held apart).
        if not gripper_holds_something(self.env):
            self.holding = None
        elif decision.skill == "pick":
            self.holding = obj
        outcome = "success" if result.success else "failed"
        self.history.append(HistoryEntry(it, decision.skill, obj, tgt, outcome, result.note))
        error = None if result.success else result.note
        return self._record(it, decision, obj, tgt, point, outcome, error, timings, trace), False

    def _record(
        self,
        it: int,
        decision: Decision | None,
        obj: str | None,
        tgt: str | None,
        point: np.ndarray | None,
        outcome: str,
        error: str | None,
        timings: dict[str, float],
        trace: IterationTrace,
    ) -> StepRecord:
        calls = (*(trace.pointing.calls if trace.pointing else ()), *(decision.calls if decision else ()))
        return StepRecord(
            iteration=it,
            decision=decision,
            object_label=obj,
            target_label=tgt,
            target_world=None if point is None else np.asarray(point, float),
            outcome=outcome,  # type: ignore[arg-type]
            error=error,
            timings_s=timings,
            tokens=_tokens(calls),
        )


def sim_stages(
    env: GearAssemblyEnv, options: StageOptions | None = None
) -> tuple[Pointer, Reasoner, LocateFn]:
    """Build Stage 1, Stage 2 and the locate function for a simulated run.

    The ``oracle`` pointer projects the simulator's true part positions and locates a marker at the
    true position of what it labels; model pointers locate through the depth image. The ``oracle``
    reasoner answers from the simulator's task state (`next_step_answer`). Model backends take their
    server, model and sampling settings from ``options`` (as ``skillpoint decide`` does).

    Args:
        env: the environment the stages observe.
        options: the stage choices (default: ``oracle`` pointer, ``rule`` reasoner).
    """
    from skillpoint.perception import build_pointer
    from skillpoint.reasoning import build_reasoner
    from skillpoint.sim.env import next_step_answer, true_point

    o = options or StageOptions()
    stage1 = build_pointer(
        o.pointer,
        points=env.ground_truth_points,
        vlm=o.pointer_vlm(),
        point_format=o.point_format,
        molmo_model=o.pointer_model,
    )
    stage2 = build_reasoner(
        o.reasoner,
        vlm=o.reasoner_vlm(),
        votes=o.votes,
        max_reasks=o.max_reasks,
        answer=lambda _context: next_step_answer(env),
    )
    if o.pointer == "oracle":

        def locate(marker: Marker, images: SceneImages) -> np.ndarray:
            return true_point(env, marker.label)

        return stage1, stage2, locate
    return stage1, stage2, depth_locate()
