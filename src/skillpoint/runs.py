"""One traced run of the loop in the simulator: what `skillpoint run`, the demo and the benches call.

With a robot link (``--robot tcp://HOST:PORT``) the same loop and trace run against a served robot
(`skillpoint.remote`); nothing of the simulator is imported on that path.
"""

from __future__ import annotations

import platform
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from skillpoint import __version__
from skillpoint.agent import AgentConfig, IterationTrace, Recorder
from skillpoint.cell import load_cell
from skillpoint.errors import ConfigError
from skillpoint.photos import Photos, load_photos
from skillpoint.remote.link import RobotLink
from skillpoint.report.rerun_log import RerunRecorder, require_rerun
from skillpoint.report.trace import RUN_FILES, TraceWriter, held_run
from skillpoint.robot import Robot, WithCell
from skillpoint.seeds import DEV_SEED, split_of
from skillpoint.sensor import CAMERA_WHERE_SERVED, CameraSetup
from skillpoint.session import Session, SimSession, begin_episode, check_disturb, session_agent
from skillpoint.stages import StageOptions
from skillpoint.types import EpisodeResult


@dataclass(frozen=True)
class RunConfig:
    """One episode of the loop.

    Attributes:
        task: simulated task variant; None: gear-3, or with a robot link the served robot's.
        seed: episode seed; None: the first development seed (`skillpoint.seeds.DEV_SEED`, 100000), or
            with a robot link the served episode as it is (a seed resets the served simulator to it,
            over its privileged channel). ``run.json`` says which split it is from.
        stages: Stage-1/Stage-2 choices and model settings.
        skills: ``scripted`` or ``learned:DIR``.
        agent: loop settings.
        scene_size: scene camera size (square) for the VLM images.
        video_size: episode video size (square), 0 for no video.
        disturb: disturbances between iterations (`skillpoint.sim.disturb.DisturbSchedule`, seeded
            by the episode seed): a seated gear knocked off, or a table gear moved; 0: none.
        cell_file: a cell file whose geometry the loop uses instead of the robot's own
            (`skillpoint.cell.load_cell`).
        object_image: a photo of the parts alone, used instead of the robot's object image.
        goal_image: a photo of the assembled cell from the scene camera, instead of the robot's.
        goal_depth: the goal's depth map (``.npy`` metres or 16-bit PNG millimetres, same camera).
        link: the robot: the simulator in this process, or one served at an address.
        camera: the simulated scene camera's noise profile and calibration error (in process only:
            a served simulator's is set where it is served).
        rerun: also log the episode to this Rerun ``.rrd`` file (`skillpoint.report.rerun_log`).
    """

    task: str | None = "gear-3"
    seed: int | None = DEV_SEED
    stages: StageOptions = field(default_factory=StageOptions)
    skills: str = "scripted"
    agent: AgentConfig = field(default_factory=AgentConfig)
    scene_size: int = 512
    video_size: int = 320
    disturb: int = 0
    cell_file: Path | None = None
    object_image: Path | None = None
    goal_image: Path | None = None
    goal_depth: Path | None = None
    link: RobotLink = field(default_factory=RobotLink)
    camera: CameraSetup = field(default_factory=CameraSetup)
    rerun: Path | None = None

    def __post_init__(self) -> None:
        check_disturb(self.disturb)
        if self.rerun is not None:
            require_rerun()  # refused now, before anything is built or moves
        if self.link.remote and not self.camera.ideal:
            raise ConfigError(CAMERA_WHERE_SERVED)
        if not self.link.remote:  # in process, nothing is served to take the task or seed from
            object.__setattr__(self, "task", self.task or "gear-3")
            object.__setattr__(self, "seed", DEV_SEED if self.seed is None else self.seed)

    def meta(self) -> dict[str, Any]:
        """What ``run.json`` records."""
        return {
            "task": self.task,
            "seed": self.seed,
            "split": None if self.seed is None else split_of(self.seed),  # skillpoint.seeds
            **self.stages.settings(),
            "skills": self.skills,
            "max_iterations": self.agent.max_iterations,
            "scene_size": self.scene_size,
            "disturb": self.disturb,
            "camera": self.camera.to_dict(),
            **{
                k: str(getattr(self, k))
                for k in ("cell_file", "object_image", "goal_image", "goal_depth", "rerun")
                if getattr(self, k) is not None
            },
            "skillpoint": __version__,
            "python": platform.python_version(),
        }


class _Echo:
    """Forwards to a `TraceWriter` and reports each iteration as a line (progress while it runs)."""

    def __init__(self, writer: TraceWriter, echo: Callable[[str], None]) -> None:
        self.writer, self.echo = writer, echo

    def on_iteration(self, trace: IterationTrace) -> None:
        self.writer.on_iteration(trace)
        r = trace.record
        if r is None:
            return
        d = r.decision
        what = (
            f"{d.skill}({r.object_label or ''}{' -> ' + r.target_label if r.target_label else ''})"
            if d
            else "-"
        )
        tail = f": {r.error}" if r.error else ""
        self.echo(f"[{r.iteration + 1}] {what} {r.outcome}{tail}")

    def on_frame(self, robot: Robot) -> None:
        self.writer.on_frame(robot)

    def on_end(self, result: EpisodeResult) -> None:
        self.writer.on_end(result)


def run_episode(
    config: RunConfig,
    out: str | Path,
    echo: Callable[[str], None] | None = None,
    overwrite: bool = True,
) -> EpisodeResult:
    """Run one traced episode into ``out`` (trace, ``episode.mp4``, ``report.html``).

    The trace is written iteration by iteration; if the run stops with an error, the report is still
    built from what was recorded, and the error is raised. What an earlier run left in ``out``
    (`skillpoint.report.trace.RUN_FILES`) is replaced, never mixed into the new report; other files
    there are left alone.

    Args:
        config: the episode.
        out: the run directory.
        echo: called with one line per iteration as it ends.
        overwrite: replace a run already in ``out``; False refuses it (`skillpoint run` without
            ``--overwrite``).

    Raises:
        ConfigError: ``out`` holds a run and ``overwrite`` is false (nothing is changed).
    """
    held = None if overwrite else held_run(out)
    if held is not None:
        owned = ", ".join(f"{n}/" if n == "steps" else n for n in RUN_FILES)
        raise ConfigError(
            f"{out} already holds a run ({held}); use another --out, or --overwrite to replace it "
            f"(that removes only the run's own {owned})"
        )
    # a cell file and photos are read, and checked, before anything is built or moves
    cell = load_cell(config.cell_file) if config.cell_file is not None else None
    size = (config.scene_size, config.scene_size)
    photos = load_photos(config.object_image, config.goal_image, config.goal_depth, size)
    session = open_session(config)
    try:
        return _run(session, config, Path(out), echo, cell, photos)
    finally:
        session.close()


def open_session(config: RunConfig) -> Session:
    """The run's robot: the simulator in this process (`SimSession`), or the served one.

    Raises:
        CheckpointError: in process, a learned skill's checkpoint is missing (named with its command).
    """
    if config.link.remote:
        from skillpoint.remote.loop import RemoteSession

        return RemoteSession(config.link)
    assert config.task is not None  # set in process (`RunConfig.__post_init__`)
    return SimSession(config.task, config.scene_size, config.skills, config.camera)


def _logged(recorder: Recorder, config: RunConfig, meta: dict[str, Any]) -> Recorder:
    """``recorder``, logging to ``config.rerun`` as well when it is set (a `RerunRecorder`)."""
    return recorder if config.rerun is None else RerunRecorder(config.rerun, meta, inner=recorder)


def _run(
    session: Session,
    config: RunConfig,
    out: Path,
    echo: Callable[[str], None] | None,
    cell: Any,
    photos: Photos,
) -> EpisodeResult:
    """The traced episode on ``session``'s robot, in process or served: the same loop and trace.

    On a served robot a robot fault (`RobotError`) ends the episode with ``ended_by: "error"``, the
    fault named in the trace, the video and report kept; Ctrl-C or SIGTERM sends the robot a hold
    (final for this session: a step still on its way is refused), records the same, and re-raises. In
    process, Ctrl-C keeps the trace recorded so far and re-raises.
    """
    from skillpoint.errors import RobotError, interruption
    from skillpoint.remote.loop import RobotRecorder, fault_result, needs_of

    served = config.link.remote
    needs = needs_of(config.stages, config.skills, config.disturb) if served else ()
    seed, skills, events = begin_episode(
        session,
        config.skills,
        seed=config.seed,
        disturb=config.disturb,
        task=config.task,
        scene_size=config.scene_size,
        needs=needs,
    )
    meta = config.meta()
    if served:
        about = session.robot.served  # type: ignore[attr-defined]
        resolved = replace(config, task=(about.task if about else None) or config.task, seed=seed)
        meta = {**resolved.meta(), "robot": session.meta()}
    writer = TraceWriter(out, meta, video_size=(config.video_size,) * 2 if config.video_size else None)
    logged = _logged(_Echo(writer, echo) if echo else writer, config, meta)
    recorder = RobotRecorder(logged, session.robot, out, session.meta()) if served else logged  # type: ignore[arg-type]
    scorer = "sim" if session.truth is not None else "observed"
    try:
        given = cell is not None or any(
            x is not None for x in (photos.goal, photos.object, photos.goal_depth)
        )
        robot = WithCell(session.robot, cell, photos) if given else session.robot
        agent = session_agent(session, config.stages, skills, config.agent, recorder, events, seed, robot)
        if not served:
            return agent.run()
        assert isinstance(recorder, RobotRecorder)
        try:
            return agent.run()
        except RobotError as exc:  # it escaped the agent: its first motion, or the final look
            result = fault_result(recorder, f"RobotError: {exc}", scorer)
            recorder.on_end(result)
            return result
        except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM (`skillpoint.errors.Terminated`)
            why = f"{interruption(exc)} in the client"
            held = session.robot.hold(why)  # type: ignore[attr-defined]
            answer = "the server acknowledged a hold" if held else "a hold was sent, with no answer"
            message = f"RobotError: robot {session.robot.address}: {why}; {answer}"  # type: ignore[attr-defined]
            recorder.on_end(fault_result(recorder, message, scorer))
            raise
    finally:
        writer.close()
        if isinstance(logged, RerunRecorder):
            logged.close()
