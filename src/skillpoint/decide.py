"""One decision on a scene pack: Stage 1, marking and Stage 2, scored against the pack's ``accept``.

This is what ``skillpoint decide`` runs once and ``skillpoint bench select`` runs per trial:

- `PackStages`: builds a pack's stages from one `skillpoint.stages.StageOptions` (the ``oracle``
  pointer and reasoner read the pack's ground truth); model clients and a loaded Molmo are shared
  across packs and trials.
- `decide_pack`: points, checks the points' identity (with the pack's cell and depth), marks, decides
  and scores, through the loop's own steps (`skillpoint.decision_point`); a reasoner that gives no
  valid decision is a wrong answer with its error and raw attempts recorded, not an exception.
- `write_pack_decision`: the record on disk, in the `skillpoint.scenepack.write_decision_record` layout.

Repeated trials of one request are distinct entries of the response cache (``sample``): trial ``t``
of a pack is cache sample ``t`` (times ``votes`` for the reasoner), so a cached bench replays each
trial's own answer instead of serving trial 0's answer ten times.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from skillpoint.cell import Cell
from skillpoint.decision_point import IdentityChecker, decide, perceive, timing_into
from skillpoint.errors import DecisionError
from skillpoint.perception.identity import IdentityCheck
from skillpoint.perception.pointing import Pointer
from skillpoint.reasoning import Reasoner, render_prompt
from skillpoint.scenepack import PackTruth, ScenePackSpec, score_decision, write_decision_record
from skillpoint.stages import ModelPool, StageOptions, build_stages
from skillpoint.stages import Stages as BuiltStages
from skillpoint.types import Decision, MarkedScene, ModelCall, PointingResult, SceneImages

TOKEN_KEYS = ("prompt_tokens", "completion_tokens", "total_tokens")
"""Token counts summed over a decision's model calls."""


class PackStages:
    """Builds each pack's stages from one `StageOptions` (the oracles read the pack's ground truth).

    Model clients (one per model and server) and a Molmo pointer (its weights load once) are shared
    across packs and trials through one `ModelPool`. Thread-safe.

    Args:
        options: the stage choices.
    """

    def __init__(self, options: StageOptions) -> None:
        self.options = options
        self.pool = ModelPool()

    def build(
        self, spec: ScenePackSpec, sample: int = 0, seed: int = 0, directory: str | Path | None = None
    ) -> BuiltStages:
        """The stages of one decision on ``spec``.

        Args:
            spec: the pack (its ``points`` for the ``oracle`` pointer, its ``accept`` for the ``oracle``
                reasoner).
            sample: the trial index (each trial is its own response-cache entry).
            seed: the seed of the pointing-error model's draws.
            directory: the pack's directory (its masks, for the ``mask`` point noise).

        Raises:
            ConfigError: an oracle the pack has no ground truth for, or a point noise it cannot model.
        """
        # a decision on a pack moves nothing: no 3-D truth is needed to locate
        options = replace(self.options, locate="depth") if self.options.locate == "true" else self.options
        truth = PackTruth(spec, directory)
        return build_stages(options, truth, sample=sample, pool=self.pool, seed=seed)


@dataclass(frozen=True, eq=False)
class PackDecision:
    """What one decision on a scene pack took and gave.

    Attributes:
        spec: the pack.
        scene: the marked scene.
        points: Stage 1's points after the identity check (what was marked).
        decision: the decision, or None when the reasoner gave none.
        error: the reasoner's `DecisionError` message, or None.
        attempts: the raw model texts of a failed decision, oldest first.
        failed_calls: the model calls of a failed decision (counted in tokens and latency alike).
        prompt: the Stage-2 prompt (the one sent, for a model reasoner; else the one a model would get).
        prompt_sent: whether a model was asked.
        correct: whether the pack's ``accept`` takes the decision (a failed decision is wrong).
        timings_s: ``pointing``, ``identity`` (when checked), ``marking`` and ``reasoning`` wall
            time, seconds.
        tokens: token counts summed over every model call of both stages.
        identity: what the identity check moved or dropped (`skillpoint.perception.identity`).
    """

    spec: ScenePackSpec
    scene: MarkedScene
    points: PointingResult
    decision: Decision | None
    error: str | None
    attempts: tuple[str, ...]
    prompt: str
    prompt_sent: bool
    correct: bool
    timings_s: Mapping[str, float] = field(default_factory=dict)
    tokens: Mapping[str, int] = field(default_factory=dict)
    failed_calls: tuple[ModelCall, ...] = ()
    identity: tuple[IdentityCheck, ...] = ()

    @property
    def calls(self) -> dict[str, tuple[ModelCall, ...]]:
        """Stage name -> the model calls it made."""
        return {
            "pointing": self.points.calls,
            "reasoning": self.decision.calls if self.decision is not None else self.failed_calls,
        }

    @property
    def latency_s(self) -> float:
        """Pointing plus reasoning wall time, seconds."""
        return float(sum(self.timings_s.values()))

    def labels(self) -> dict[str, str | None]:
        """The labels of the markers the decision names (``object``, ``target``)."""
        d = self.decision
        by_id = {m.id: m.label for m in self.scene.markers}
        return {
            "object": by_id.get(d.object_id) if d is not None and d.object_id is not None else None,
            "target": by_id.get(d.target_id) if d is not None and d.target_id is not None else None,
        }

    def summary(self) -> dict[str, Any]:
        """The scoring part of ``decision.json`` (JSON-ready)."""
        return {
            "question": self.spec.question,
            "prompt_sent": self.prompt_sent,
            "error": self.error,
            "attempts": list(self.attempts),
            "accept": self.spec.accept.model_dump(),
            "correct": self.correct,
            "missing": [list(m) for m in self.points.missing],
            "identity": [c.to_dict() for c in self.identity],
            "timings_s": dict(self.timings_s),
            "tokens": dict(self.tokens),
        }


def decide_pack(
    spec: ScenePackSpec,
    images: SceneImages,
    pointer: Pointer,
    reasoner: Reasoner,
    cell: Cell | None = None,
) -> PackDecision:
    """Run the loop's Stage 1, identity check, marking and Stage 2 on a pack; score the decision.

    The steps are the loop's own (`skillpoint.decision_point`), so a pack's decision is the one the
    loop would make on the same images.

    Args:
        spec: the pack's ``scene.json``.
        images: its images (with the depth of the current and the goal image, when it has them).
        pointer: Stage 1.
        reasoner: Stage 2.
        cell: the pack's cell (`skillpoint.scenepack.load_pack_cell`); with it and the depth the
            points are checked as the loop checks them. None: unchecked (a photo without depth).

    Returns:
        The decision and everything it took. A `DecisionError` of the reasoner is caught and recorded
        (``decision`` None, ``correct`` False).

    Raises:
        BackendUnavailableError: a model server could not be reached or kept failing.
    """
    context = spec.context()
    timings: dict[str, float] = {}
    timed = timing_into(timings)
    seen = perceive(images, context, pointer, None if cell is None else IdentityChecker(cell), timed)
    marked = seen.scene
    decision, error, attempts, failed_calls = None, None, (), ()
    try:
        decision = decide(marked, context, reasoner, timed)
    except DecisionError as exc:
        error, attempts, failed_calls = str(exc), tuple(exc.attempts), tuple(exc.calls)
    calls = decision.calls if decision is not None else failed_calls
    prompt = calls[0].prompt if calls else render_prompt(marked, context)
    return PackDecision(
        spec=spec,
        scene=marked,
        points=seen.points,
        identity=seen.identity,
        decision=decision,
        error=error,
        attempts=attempts,
        failed_calls=failed_calls,
        prompt=prompt,
        prompt_sent=bool(calls),
        correct=score_decision(decision, marked, spec) if decision is not None else False,
        timings_s={stage: round(t, 4) for stage, t in timings.items()},
        tokens={k: sum(int(c.usage.get(k, 0)) for c in (*seen.pointed.calls, *calls)) for k in TOKEN_KEYS},
    )


def write_pack_decision(directory: str | Path, result: PackDecision, **extra: Any) -> Path:
    """Write a decision's record: marked images, marker table, prompt, replies, ``decision.json``.

    Args:
        directory: the output directory (created).
        result: the decision.
        **extra: more fields for ``decision.json`` (scene, stage names, trial, ...), written first.

    Returns:
        The path of ``decision.json``.
    """
    return write_decision_record(
        directory,
        result.scene,
        result.prompt,
        result.decision,
        {**extra, **result.summary()},
        result.calls,
    )
