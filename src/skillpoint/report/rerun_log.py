"""A run as a Rerun recording (``--rerun FILE.rrd``): the episode on one timeline, in the Rerun viewer.

Robot-learning users inspect episodes in Rerun (LeRobot's dataset viewer is built on it). A
`RerunRecorder` is a `skillpoint.agent.Recorder` that logs, as the loop produces them:

| entity | what | when |
|---|---|---|
| ``run`` | what was run (``run.json``'s fields) | once, static |
| ``stage1/{object,current,goal}`` | the three Stage-1 images with their numbered markers | each iteration |
| ``stage1/{image}/markers`` | the markers as 2-D points, labelled ``id: name`` | each iteration |
| ``decision`` | the skill, its object and target, the rationale (or the error) | each iteration |
| ``world/target`` | the located 3-D point Move went to (world frame, m) | each iteration |
| ``world/tcp_path`` | the tool-centre point's path during Move and the skill | each iteration |
| ``judges/{name}`` | each judge's verdict on the skill (decision judge and witnesses) | each iteration |
| ``robot/tcp`` | the tool-centre point (world frame, m) | each control step |
| ``robot/finger_opening_m`` | the distance between the finger pads (m) | each control step |
| ``policy/{wrist,front,side}`` | the policy cameras (when rendered) | every ``policy_every`` steps |
| ``episode`` | how the episode ended | at the end |

Two timelines: ``control_step`` (every entity) and ``iteration`` (the loop's iteration the entity
belongs to). The file is written as the run goes (Rerun's file sink), so a run that stops half-way
leaves what it logged. Open it with ``rerun FILE.rrd`` (the viewer ships with ``rerun-sdk``, the
optional ``rerun`` extra: ``pip install -e ".[rerun]"``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from skillpoint.errors import ConfigError

if TYPE_CHECKING:
    from skillpoint.agent import IterationTrace, Recorder
    from skillpoint.robot import Robot
    from skillpoint.types import EpisodeResult

POLICY_CAMERAS = ("wrist", "front", "side")
ENTITIES = (
    "run",
    "stage1/object",
    "stage1/current",
    "stage1/goal",
    "decision",
    "world/target",
    "world/tcp_path",
    "robot/tcp",
    "robot/finger_opening_m",
    "episode",
)
"""The entities every run with at least one decided iteration logs (``judges/*``, ``policy/*`` and
``stage1/*/markers`` besides, when there is something to log)."""


def require_rerun() -> Any:
    """The ``rerun`` module; `ConfigError` saying how to install it when it is not."""
    try:
        import rerun as rr
    except ImportError as exc:  # an optional extra
        raise ConfigError(
            'writing a Rerun recording needs rerun-sdk: pip install -e ".[rerun]" (or pip install rerun-sdk)'
        ) from exc
    return rr


class RerunRecorder:
    """Log an episode to a Rerun ``.rrd`` file, passing everything on to ``inner`` as well.

    Args:
        path: the ``.rrd`` file (its folder is created; an existing file is replaced).
        meta: what was run (``run.json``'s fields), logged once.
        inner: the recorder the loop would have had otherwise (the trace writer), or None.
        policy_every: log the policy cameras every this many control steps (0: never); each costs
            one render of the three policy cameras.
    """

    def __init__(
        self,
        path: str | Path,
        meta: dict[str, Any],
        inner: Recorder | None = None,
        policy_every: int = 5,
    ) -> None:
        rr = require_rerun()
        self._rr = rr
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.inner = inner
        self.policy_every = policy_every
        name = f"{meta.get('task', 'run')} seed {meta.get('seed', '?')}"
        self.rec = rr.RecordingStream("skillpoint", recording_id=f"{name} {id(self)}")
        self.rec.save(self.path)
        self.rec.send_recording_name(name)
        self._step = 0
        self._iteration = 0
        self._time()
        text = json.dumps(meta, indent=2, default=str)
        self.rec.log("run", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)

    def _time(self) -> None:
        self.rec.set_time("control_step", sequence=self._step)
        self.rec.set_time("iteration", sequence=self._iteration)

    # ------------------------------------------------------------------ Recorder
    def on_iteration(self, trace: IterationTrace) -> None:
        """Log one iteration's images, decision, target, path and verdicts; then pass it on."""
        if self.rec is not None:  # closed: pass on only
            self._log_iteration(trace)
        if self.inner is not None:
            self.inner.on_iteration(trace)

    def on_frame(self, robot: Robot) -> None:
        """Log the tool-centre point and the finger opening (and now and then the policy cameras)."""
        if self.rec is not None:
            self._log_frame(robot)
        if self.inner is not None:
            self.inner.on_frame(robot)

    def on_end(self, result: EpisodeResult) -> None:
        """Log how the episode ended and close the file; then pass it on."""
        if self.rec is not None:
            verdict = "assembled" if result.success else "not assembled"
            parts = ", ".join(f"{k} {'seated' if v else 'not seated'}" for k, v in result.part_status.items())
            self._time()
            self.rec.log("episode", self._rr.TextLog(f"{verdict} (ended by {result.ended_by}): {parts}"))
            self.close()
        if self.inner is not None:
            self.inner.on_end(result)

    def _log_iteration(self, trace: IterationTrace) -> None:
        rr = self._rr
        self._iteration = trace.iteration
        self._time()
        if trace.scene is not None:
            for image, pixels in trace.scene.images.items():
                self.rec.log(f"stage1/{image}", rr.Image(np.asarray(pixels)))
                markers = trace.scene.in_image(image)
                if markers:
                    self.rec.log(
                        f"stage1/{image}/markers",
                        rr.Points2D(
                            [(m.u, m.v) for m in markers], labels=[f"{m.id}: {m.label}" for m in markers]
                        ),
                    )
        record = trace.record
        d = trace.decision
        if d is not None and record is not None:
            text = f"[{trace.iteration}] {d.skill}({record.object_label}, {record.target_label}) "
            text += f"-> {record.outcome}: {d.rationale}"
            self.rec.log("decision", rr.TextLog(text, level=rr.TextLogLevel.INFO))
        elif d is not None:
            text = f"{d.skill}(object {d.object_id}, target {d.target_id}): {d.rationale}"
            self.rec.log("decision", rr.TextLog(text, level=rr.TextLogLevel.INFO))
        elif record is not None and record.error:
            self.rec.log(
                "decision", rr.TextLog(f"[{trace.iteration}] {record.error}", level=rr.TextLogLevel.WARN)
            )
        if record is not None and record.target_world is not None:
            label = record.object_label if d is not None and d.skill == "pick" else record.target_label
            self.rec.log(
                "world/target", rr.Points3D([np.asarray(record.target_world, float)], labels=[str(label)])
            )
        if trace.trajectory:
            path = np.asarray(trace.trajectory, float).reshape(-1, 4)[:, :3]
            self.rec.log("world/tcp_path", rr.LineStrips3D([path]))
        for name, outcome in trace.judges.items():
            verdict = "success" if outcome.success else "failure"
            level = rr.TextLogLevel.INFO if outcome.success else rr.TextLogLevel.WARN
            self.rec.log(
                f"judges/{name}", rr.TextLog(f"[{trace.iteration}] {verdict}: {outcome.note}", level=level)
            )
        self._iteration = trace.iteration + 1  # control steps from here on belong to the next one

    def _log_frame(self, robot: Robot) -> None:
        rr = self._rr
        self._step += 1
        self._time()
        self.rec.log("robot/tcp", rr.Points3D([np.asarray(robot.tcp_pose(), float)[:3]]))
        self.rec.log("robot/finger_opening_m", rr.Scalars(float(robot.gripper_opening())))
        if self.policy_every and self._step % self.policy_every == 0:
            obs = robot.policy_observation()
            for camera in POLICY_CAMERAS:
                pixels = obs.get(camera)
                if pixels is not None and np.asarray(pixels).any():  # all zero: not rendered
                    self.rec.log(f"policy/{camera}", rr.Image(np.asarray(pixels)))

    def close(self) -> None:
        """Flush and close the file (idempotent); what was logged stays readable."""
        if self.rec is not None:
            self.rec.flush()
            self.rec.disconnect()
            self.rec = None  # type: ignore[assignment]


def read_entities(path: str | Path) -> set[str]:
    """The entity paths a ``.rrd`` file holds (without the leading ``/``), read back with Rerun."""
    rr = require_rerun()
    store = rr.chunk.RrdReader(str(path)).stream().collect()
    return {p.lstrip("/") for p in store.schema().entity_paths()}


__all__ = ["ENTITIES", "RerunRecorder", "read_entities", "require_rerun"]
