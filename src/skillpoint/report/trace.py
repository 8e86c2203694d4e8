"""Write a run's trace as it happens: per iteration, everything that went into and came out of it.

Layout of a run directory::

    run.json                  what was run: task, seed, pointer, reasoner, skills, config, versions
    steps/000/                one directory per iteration
      raw_object.png ...      the three Stage-1 images as observed
      marked_object.png ...   the same with the numbered markers
      markers.json            the marker table (id, image, label, pixel, kind)
      prompt.txt              the Stage-2 prompt (sent, or what a non-model reasoner would get)
      responses.json          every model call (prompt, raw response, latency, tokens, cache hit)
      decision.json           the decision, its labels, outcome, 3-D target, timings, tokens, error
      trajectory.json         tool-centre-point poses during Move and the skill
    episode.mp4               the scene camera at 10 Hz over the whole episode
    episode.json              success, how it ended, per-part status, per-step summary
    report.html               the self-contained report (`skillpoint.report.html`)

Each iteration is written when it ends, so a run that fails half-way keeps what it did. No API key
or other secret is ever written: model calls are recorded as the client reports them (`ModelCall`).

A run owns exactly the names above (`RUN_FILES`): a `TraceWriter` removes them when it starts, so
nothing of an earlier run in the same directory (its ``steps/`` above all, which the report reads
back) can leak into the new report; any other file in the directory is left alone.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from skillpoint.agent import IterationTrace
from skillpoint.robot import Robot
from skillpoint.scenepack import write_decision_record
from skillpoint.types import IMAGE_NAMES, EpisodeResult, StepRecord
from skillpoint.vlm.secrets import scrub_env


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def step_summary(record: StepRecord) -> dict[str, Any]:
    """JSON-ready summary of one step record."""
    d = record.decision
    return {
        "iteration": record.iteration,
        "skill": d.skill if d else None,
        "object_id": d.object_id if d else None,
        "target_id": d.target_id if d else None,
        "object_label": record.object_label,
        "target_label": record.target_label,
        "rationale": d.rationale if d else None,
        "target_world": None if record.target_world is None else np.round(record.target_world, 5).tolist(),
        "outcome": record.outcome,
        "error": record.error,
        "timings_s": {k: round(v, 4) for k, v in record.timings_s.items()},
        "tokens": dict(record.tokens),
        "judges": {k: dict(v) for k, v in record.judges.items()},
        "identity": [dict(c) for c in record.identity],
    }


RUN_FILES: tuple[str, ...] = ("run.json", "steps", "episode.mp4", "episode.json", "report.html")
"""What a run directory's trace consists of: the names a run owns, and clears when it starts."""


def held_run(out: str | Path) -> str | None:
    """What earlier run ``out`` holds, in words (``task gear-2, seed 0``), or None if it holds none.

    A directory holds a run when any of `RUN_FILES` is in it (a run that stopped early included).
    """
    out = Path(out)
    if not any((out / name).exists() for name in RUN_FILES):
        return None
    try:
        meta = json.loads((out / "run.json").read_text(encoding="utf-8"))
        return f"task {meta['task']}, seed {meta['seed']}"
    except (OSError, ValueError, KeyError, TypeError):
        return "an unreadable or incomplete run.json"


def clear_run(out: str | Path) -> None:
    """Remove what a run owns in ``out`` (`RUN_FILES`); every other file stays."""
    for name in RUN_FILES:
        path = Path(out) / name
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        elif path.exists() or path.is_symlink():
            path.unlink()


class TraceWriter:
    """A `skillpoint.agent.Recorder` that writes the run directory described in the module docstring.

    Args:
        out: the run directory (created; what an earlier run left in it, `RUN_FILES`, is removed
            first, and nothing else).
        meta: what was run (written to ``run.json``).
        video_size: (width, height) of the episode video, or None for no video.
    """

    def __init__(
        self, out: str | Path, meta: dict[str, Any], video_size: tuple[int, int] | None = (320, 320)
    ) -> None:
        self.out = Path(out)
        clear_run(self.out)
        (self.out / "steps").mkdir(parents=True, exist_ok=True)
        (self.out / "run.json").write_text(
            scrub_env(json.dumps(meta, indent=2, default=_json_default)) + "\n"
        )
        self.video_size = video_size
        self._video: Any = None
        self._frames = 0
        self._closed = False
        self.meta = meta

    # ------------------------------------------------------------------ Recorder
    def on_iteration(self, trace: IterationTrace) -> None:
        """Write one iteration's directory."""
        step_dir = self.out / "steps" / f"{trace.iteration:03d}"
        step_dir.mkdir(parents=True, exist_ok=True)
        if trace.images is not None:
            for name in IMAGE_NAMES:
                Image.fromarray(trace.images.images[name]).save(step_dir / f"raw_{name}.png")
        summary = step_summary(trace.record) if trace.record is not None else {"iteration": trace.iteration}
        summary["attempts"] = list(trace.attempts)
        summary["missing"] = [list(m) for m in trace.pointing.missing] if trace.pointing else []
        if trace.event:
            summary["disturbance"] = trace.event
        if trace.seen:
            summary["seen_after"] = trace.seen  # what the decision judge saw after the skill
        if trace.looks:  # captures the judge added because a reading could not tell
            summary["judge_looked_again"] = trace.looks
        if trace.approach:  # how this attempt differed from the failed ones before it
            summary["approach"] = trace.approach
        if trace.closer is not None:  # the wrist camera's closer look
            look = trace.closer
            summary["closer_look"] = {
                "note": look.note,
                "before": np.round(look.before, 5).tolist(),
                "point": None if look.point is None else np.round(look.point, 5).tolist(),
                "shift_mm": round(look.shift_mm, 2),
            }
        if trace.camera is not None:  # the camera's registration against the cell (first capture)
            summary["camera_registration"] = {"summary": trace.camera.describe(), **trace.camera.to_dict()}
        if trace.pointing is not None and trace.pointing.perturbed:  # what the pointing-error model did
            summary["pointing_error"] = [dataclasses.asdict(p) for p in trace.pointing.perturbed]
        if trace.scene is not None:
            write_decision_record(step_dir, trace.scene, trace.prompt, trace.decision, summary, trace.calls())
        else:
            (step_dir / "decision.json").write_text(
                scrub_env(json.dumps(summary, indent=2, default=_json_default)) + "\n"
            )
        traj = np.asarray(trace.trajectory).reshape(-1, 4)
        (step_dir / "trajectory.json").write_text(json.dumps(np.round(traj, 5).tolist()) + "\n")

    def on_frame(self, robot: Robot) -> None:
        """Append the scene camera's view to the episode video."""
        if self.video_size is None or self._closed:
            return
        if self._video is None:
            import imageio.v2 as imageio

            self._video = imageio.get_writer(
                self.out / "episode.mp4",
                fps=int(robot.control_hz),
                codec="libx264",
                quality=7,
                macro_block_size=16,
            )
        frame = robot.snapshot(self.video_size)
        self._video.append_data(frame)
        self._frames += 1

    def on_end(self, result: EpisodeResult) -> None:
        """Write ``episode.json``, close the video and build the HTML report."""
        body = {
            "success": result.success,
            "scored_by": result.scored_by,
            "judged": dict(result.judged),
            "ended_by": result.ended_by,
            "part_status": dict(result.part_status),
            "iterations": len(result.steps),
            "video_frames": self._frames,
            "steps": [step_summary(s) for s in result.steps],
        }
        (self.out / "episode.json").write_text(
            scrub_env(json.dumps(body, indent=2, default=_json_default)) + "\n"
        )
        self.close()

    def close(self) -> Path:
        """Finish the video and (re)build ``report.html`` from whatever the trace holds; idempotent."""
        from skillpoint.report.html import render_report

        if self._video is not None:
            self._video.close()
            self._video = None
        self._closed = True
        return render_report(self.out)


def result_dict(result: EpisodeResult) -> dict[str, Any]:
    """JSON-ready form of an episode result (for benches)."""
    return {
        "success": result.success,
        "ended_by": result.ended_by,
        "part_status": dict(result.part_status),
        "steps": [step_summary(s) for s in result.steps],
    }


__all__ = ["RUN_FILES", "TraceWriter", "clear_run", "held_run", "result_dict", "step_summary"]
