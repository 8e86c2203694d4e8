"""One decision on a scene pack: Stage 1, marking and Stage 2, scored against the pack's ``accept``.

This is what ``skillpoint decide`` runs once and ``skillpoint bench select`` runs per trial:

- `StageOptions`: the command-line choices (pointer, reasoner, model, servers, votes, cache).
- `Stages`: builds a pack's pointer and reasoner from them (the ``oracle`` pointer and reasoner take
  the pack's ground truth); model clients and a loaded Molmo are shared across packs and trials.
- `decide_pack`: points, marks, decides and scores; a reasoner that gives no valid decision is a
  wrong answer with its error and raw attempts recorded, not an exception.
- `write_pack_decision`: the record on disk, in the `skillpoint.scenepack.write_decision_record` layout.

Repeated trials of one request are distinct entries of the response cache (``sample``): trial ``t``
of a pack is cache sample ``t`` (times ``votes`` for the reasoner), so a cached bench replays each
trial's own answer instead of serving trial 0's answer ten times.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

from skillpoint.errors import ConfigError, DecisionError
from skillpoint.perception import PARSERS, POINTERS, OpenAIPointerConfig, PointFormat, build_pointer, mark
from skillpoint.perception.pointing import Pointer
from skillpoint.reasoning import REASONERS, OpenAIReasonerConfig, Reasoner, build_reasoner, render_prompt
from skillpoint.scenepack import ScenePackSpec, score_decision, write_decision_record
from skillpoint.types import Decision, MarkedScene, ModelCall, PointingResult, SceneImages
from skillpoint.vlm import CACHE_MODES, CacheMode, VLMClient, VLMConfig, VLMReply
from skillpoint.vlm.profiles import REASONING_EFFORTS, ReasoningEffort

TOKEN_KEYS = ("prompt_tokens", "completion_tokens", "total_tokens")
"""Token counts summed over a decision's model calls."""


@dataclass(frozen=True)
class StageOptions:
    """The Stage-1 and Stage-2 choices of a decision, as ``skillpoint decide`` takes them.

    Attributes:
        pointer: a key of `skillpoint.perception.POINTERS`.
        reasoner: a key of `skillpoint.reasoning.REASONERS`.
        model: the reasoning model (``openai`` reasoner), and the pointing model of the ``openai``
            pointer unless ``pointer_model`` is given.
        base_url: the reasoning model's OpenAI-compatible server (None: OpenAI or ``$OPENAI_BASE_URL``).
        api_key_env: the environment variable holding the API key (never written anywhere).
        pointer_model: the pointing model: HF id or directory (``molmo``), served model (``openai``).
        pointer_base_url: the pointing model's server (None: ``base_url``).
        point_format: the ``openai`` pointer's output format (a key of `skillpoint.perception.PARSERS`).
        votes: self-consistency samples of the ``openai`` reasoner.
        max_reasks: re-asks after an invalid answer (``openai`` reasoner).
        reasoning_effort: for reasoning models (gpt-5-mini, o-series); None: the model's default.
        timeout_s: per-request timeout, seconds.
        cache_dir: the response cache directory; None: no cache.
        cache_mode: ``off | read | write | readwrite`` (see `skillpoint.vlm.cache`).
    """

    pointer: str = "oracle"
    reasoner: str = "rule"
    model: str = "gpt-5-mini"
    base_url: str | None = None
    api_key_env: str = "OPENAI_API_KEY"
    pointer_model: str | None = None
    pointer_base_url: str | None = None
    point_format: PointFormat = "json-1000"
    votes: int = 1
    max_reasks: int = 2
    reasoning_effort: ReasoningEffort | None = None
    timeout_s: float = 120.0
    cache_dir: Path | None = None
    cache_mode: CacheMode = "readwrite"

    def __post_init__(self) -> None:
        if self.pointer not in POINTERS:
            raise ConfigError(f"unknown pointer {self.pointer!r}; valid: {', '.join(POINTERS)}")
        if self.reasoner not in REASONERS:
            raise ConfigError(f"unknown reasoner {self.reasoner!r}; valid: {', '.join(REASONERS)}")
        if self.point_format not in PARSERS:
            raise ConfigError(f"unknown point format {self.point_format!r}; valid: {', '.join(PARSERS)}")
        if self.votes < 1:
            raise ConfigError(f"votes must be >= 1, got {self.votes}")
        if self.max_reasks < 0:
            raise ConfigError(f"max_reasks must be >= 0, got {self.max_reasks}")
        if self.reasoning_effort is not None and self.reasoning_effort not in REASONING_EFFORTS:
            raise ConfigError(
                f"reasoning_effort must be one of {REASONING_EFFORTS}, got {self.reasoning_effort!r}"
            )
        if self.cache_mode not in CACHE_MODES:
            raise ConfigError(f"cache_mode must be one of {CACHE_MODES}, got {self.cache_mode!r}")
        if self.cache_dir is not None:
            object.__setattr__(self, "cache_dir", Path(self.cache_dir))
        # Build the model configs now, so a bad combination (e.g. an effort for a chat model) is
        # refused before any pack is read.
        self.pointer_vlm()
        self.reasoner_vlm()

    @property
    def uses_model(self) -> bool:
        """Whether Stage 2 asks a model (``rule`` and ``oracle`` are baselines without one)."""
        return self.reasoner == "openai"

    def _vlm(self, model: str, base_url: str | None) -> VLMConfig:
        effort = self.reasoning_effort if self.uses_model and model == self.model else None
        return VLMConfig(
            model=model,
            base_url=base_url,
            api_key_env=self.api_key_env,
            timeout_s=self.timeout_s,
            reasoning_effort=effort,
            cache_dir=self.cache_dir,
            cache_mode=self.cache_mode,
        )

    def pointer_vlm(self) -> VLMConfig | None:
        """The pointing model's config (``openai`` pointer only)."""
        if self.pointer != "openai":
            return None
        return self._vlm(self.pointer_model or self.model, self.pointer_base_url or self.base_url)

    def reasoner_vlm(self) -> VLMConfig | None:
        """The reasoning model's config (``openai`` reasoner only)."""
        return self._vlm(self.model, self.base_url) if self.uses_model else None

    def settings(self) -> dict[str, Any]:
        """What decides the answers (JSON-ready): names, models, servers, sampling; no key, no cache."""
        pointer_model, pointer_url = None, None
        if self.pointer == "openai":
            pointer_url = self.pointer_base_url or self.base_url
            pointer_model = self.pointer_model or self.model
        elif self.pointer == "molmo":
            pointer_model = self.pointer_model
        return {
            "pointer": self.pointer,
            "pointer_model": pointer_model,
            "pointer_base_url": pointer_url,
            "point_format": self.point_format if self.pointer == "openai" else None,
            "reasoner": self.reasoner,
            "model": self.model if self.uses_model else None,
            "base_url": self.base_url if self.uses_model else None,
            "votes": self.votes if self.uses_model else None,
            "max_reasks": self.max_reasks if self.uses_model else None,
            "reasoning_effort": self.reasoning_effort if self.uses_model else None,
        }


class _SampleClient:
    """A shared `VLMClient` seen with its cache ``sample`` index shifted (one cache entry per trial)."""

    def __init__(self, client: VLMClient, offset: int) -> None:
        self._client = client
        self._offset = offset

    def complete(self, turns: Sequence[Any], *, sample: int = 0, **kwargs: Any) -> VLMReply:
        """`VLMClient.complete` with ``sample`` shifted by this view's offset."""
        return self._client.complete(turns, sample=self._offset + sample, **kwargs)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._client, name)


class Stages:
    """Builds the pointer and reasoner of each pack from one `StageOptions`.

    The ``oracle`` pointer reads the pack's ``points`` and the ``oracle`` reasoner its ``accept``, so
    they are built per pack; model clients (one per model and server) and a Molmo pointer (its weights
    load once) are shared across packs and trials. Thread-safe.

    Args:
        options: the stage choices.
    """

    def __init__(self, options: StageOptions) -> None:
        self.options = options
        self._clients: dict[VLMConfig, VLMClient] = {}
        self._molmo: Pointer | None = None
        self._lock = threading.Lock()

    def _client(self, config: VLMConfig, sample: int) -> VLMClient:
        with self._lock:
            client = self._clients.get(config)
            if client is None:
                client = self._clients[config] = VLMClient(config, backend="openai")
        return client if sample == 0 else cast(VLMClient, _SampleClient(client, sample))

    def pointer(self, spec: ScenePackSpec, sample: int = 0) -> Pointer:
        """The pack's pointer.

        Args:
            spec: the pack (its ``points`` for the ``oracle`` pointer).
            sample: the trial index (the response-cache sample of the ``openai`` pointer's requests).

        Raises:
            ConfigError: the ``oracle`` pointer on a pack without ``points``.
        """
        o = self.options
        if o.pointer == "openai":
            vlm = o.pointer_vlm()
            assert vlm is not None
            return POINTERS["openai"](
                OpenAIPointerConfig(vlm=vlm, format=o.point_format), client=self._client(vlm, sample)
            )
        if o.pointer == "molmo":
            with self._lock:
                if self._molmo is None:
                    self._molmo = build_pointer("molmo", molmo_model=o.pointer_model)
                return self._molmo
        return build_pointer(o.pointer, points=spec.points)

    def reasoner(self, spec: ScenePackSpec, sample: int = 0) -> Reasoner:
        """The pack's reasoner.

        Args:
            spec: the pack (its ``accept`` for the ``oracle`` reasoner).
            sample: the trial index; the ``openai`` reasoner's votes of trial ``t`` are cache samples
                ``t * votes ... t * votes + votes - 1``.

        Raises:
            ConfigError: the ``oracle`` reasoner on a pack without ``accept.skill``.
        """
        o = self.options
        if o.reasoner == "openai":
            vlm = o.reasoner_vlm()
            assert vlm is not None
            config = OpenAIReasonerConfig(vlm=vlm, votes=o.votes, max_reasks=o.max_reasks)
            return REASONERS["openai"](config, client=self._client(vlm, sample * o.votes))
        return build_reasoner(o.reasoner, accept=spec.accept.model_dump())


@dataclass(frozen=True, eq=False)
class PackDecision:
    """What one decision on a scene pack took and gave.

    Attributes:
        spec: the pack.
        scene: the marked scene.
        points: what Stage 1 returned.
        decision: the decision, or None when the reasoner gave none.
        error: the reasoner's `DecisionError` message, or None.
        attempts: the raw model texts of a failed decision, oldest first.
        prompt: the Stage-2 prompt (the one sent, for a model reasoner; else the one a model would get).
        prompt_sent: whether a model was asked.
        correct: whether the pack's ``accept`` takes the decision (a failed decision is wrong).
        timings_s: ``pointing`` and ``reasoning`` wall time, seconds.
        tokens: token counts summed over every model call of both stages.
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

    @property
    def calls(self) -> dict[str, tuple[ModelCall, ...]]:
        """Stage name -> the model calls it made."""
        return {
            "pointing": self.points.calls,
            "reasoning": self.decision.calls if self.decision is not None else (),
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
            "timings_s": dict(self.timings_s),
            "tokens": dict(self.tokens),
        }


def decide_pack(
    spec: ScenePackSpec, images: SceneImages, pointer: Pointer, reasoner: Reasoner
) -> PackDecision:
    """Run Stage 1, marking and Stage 2 on a pack and score the decision.

    Args:
        spec: the pack's ``scene.json``.
        images: its images.
        pointer: Stage 1.
        reasoner: Stage 2.

    Returns:
        The decision and everything it took. A `DecisionError` of the reasoner is caught and recorded
        (``decision`` None, ``correct`` False).

    Raises:
        BackendUnavailableError: a model server could not be reached or kept failing.
    """
    context = spec.context()
    t0 = time.monotonic()
    points = pointer.point(images, spec.objects, spec.locations)
    t1 = time.monotonic()
    marked = mark(images, points, spec.objects, spec.locations)
    decision, error, attempts = None, None, ()
    try:
        decision = reasoner.decide(marked, context)
    except DecisionError as exc:
        error, attempts = str(exc), tuple(exc.attempts)
    t2 = time.monotonic()
    calls = decision.calls if decision is not None else ()
    prompt = calls[0].prompt if calls else render_prompt(marked, context)
    return PackDecision(
        spec=spec,
        scene=marked,
        points=points,
        decision=decision,
        error=error,
        attempts=attempts,
        prompt=prompt,
        prompt_sent=bool(calls),
        correct=score_decision(decision, marked, spec) if decision is not None else False,
        timings_s={"pointing": round(t1 - t0, 4), "reasoning": round(t2 - t1, 4)},
        tokens={k: sum(int(c.usage.get(k, 0)) for c in (*points.calls, *calls)) for k in TOKEN_KEYS},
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
