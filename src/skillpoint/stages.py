"""One way to build the loop's stages: Stage 1 (pointer), Stage 2 (reasoner) and locate.

`StageOptions` holds every choice a command takes (names, models, servers, sampling, cache); the CLI
declares its options from these fields. `build_stages(options, truth)` turns them into a `Stages`
through two registries that map a name to a builder function of one `StageContext` (the options,
the ground truth, the model pool, the sample index):

- `POINTERS`: ``oracle`` (ground-truth pixels from ``truth``), ``molmo`` (local Molmo), ``openai`` (any
  OpenAI-compatible VLM asked for points), ``learned`` (a heatmap head trained on the cell's labels,
  closed-vocabulary; spelled ``learned:DIR``, DIR its checkpoint, as a reasoner is ``openai:MODEL``);
- `REASONERS`: ``rule`` (geometric baseline), ``oracle`` (the ground-truth answer from ``truth``),
  ``openai`` (any OpenAI-compatible VLM).

``truth`` is what the oracles read: the simulator (`skillpoint.sim.oracle.SimTruth`) or a scene pack's
``points`` and ``accept`` (`skillpoint.scenepack.PackTruth`). Model clients and a loaded Molmo are
shared through a `ModelPool`, so a bench that builds stages per pack and trial connects and loads once.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Protocol

import numpy as np

from skillpoint.agent import AgentConfig, AssemblyAgent, Judge, Recorder
from skillpoint.cell import Cell
from skillpoint.errors import ConfigError
from skillpoint.perception.learned_pointer import LABEL as LEARNED_LABEL
from skillpoint.perception.learned_pointer import LearnedPointer, load_learned_pointer
from skillpoint.perception.locate import LocateFn, depth_locate, segment_locate
from skillpoint.perception.molmo import MolmoConfig, MolmoPointer
from skillpoint.perception.noise import NoisyPointer, PointNoise
from skillpoint.perception.openai_pointer import OpenAIPointer, OpenAIPointerConfig
from skillpoint.perception.oracle import OraclePointer, PointTable
from skillpoint.perception.parsers import PARSERS, PointFormat
from skillpoint.perception.pointing import Pointer
from skillpoint.reasoning import Reasoner
from skillpoint.reasoning.openai_reasoner import OpenAIReasoner, OpenAIReasonerConfig
from skillpoint.reasoning.oracle import LabelAnswer, OracleReasoner
from skillpoint.reasoning.rule import RuleReasoner
from skillpoint.robot import Robot
from skillpoint.skills.observed import ObservedJudge
from skillpoint.types import DecisionContext, MarkedScene, Marker
from skillpoint.vlm import CACHE_MODES, CacheMode, VLMClient, VLMConfig
from skillpoint.vlm.profiles import REASONING_EFFORTS, ReasoningEffort

LocateMode = Literal["segment", "depth", "true"]
"""How a marker becomes a 3-D point: ``segment`` (the centre and top of the object the marker lands
on, found in the depth image; the default, robust to where on the part a pointer points), ``depth``
(the marker pixel back-projected through the depth image), ``true`` (the simulator's true position
of what the marker labels; oracle pointer only, a baseline no real pointer has)."""
LOCATE_MODES: tuple[LocateMode, ...] = ("segment", "depth", "true")
LOCATE_LABELS = {"segment": "segment locate", "depth": "depth locate", "true": "true position"}
"""How tables and traces name each locate mode."""
JudgeName = Literal["observed", "sim"]
"""Who decides what a skill did: ``observed`` (the robot's observations, the default) or ``sim`` (the
simulator's truth: a labelled baseline no real cell has)."""
JUDGES: tuple[JudgeName, ...] = ("observed", "sim")
JUDGE_LABELS = {"observed": "observed judge", "sim": "sim judge"}


class GroundTruth(Protocol):
    """What the ``oracle`` pointer and reasoner (and the ``true`` locate) read."""

    def ground_truth_points(self) -> PointTable:
        """``{image: {label: (u, v)}}`` for the current state."""
        ...

    def part_masks(self, image: str, labels: Sequence[str] = ()) -> Mapping[str, np.ndarray]:
        """Label -> (H, W) bool visible mask in a Stage-1 image (for the ``mask`` point noise)."""
        ...

    def answer(self, context: DecisionContext) -> LabelAnswer:
        """The right next decision, in labels."""
        ...

    def true_point(self, label: str) -> np.ndarray:
        """(3,) where the thing called ``label`` really is."""
        ...


@dataclass(frozen=True)
class StageOptions:
    """The Stage-1 and Stage-2 choices and the model settings of a command.

    Attributes:
        pointer: Stage 1: oracle | molmo | openai | learned:DIR (a trained pointer's checkpoint; NAME:MODEL
            sets pointer_model).
        reasoner: Stage 2: openai | rule | oracle.
        model: reasoning model (openai reasoner), and the openai pointer's unless pointer_model is set.
        base_url: OpenAI-compatible server, e.g. http://localhost:8000/v1 (vLLM); None: OpenAI.
        api_key_env: environment variable holding the API key (never written anywhere).
        pointer_model: pointing model: HF id or directory (molmo), served model (openai), checkpoint
            directory (learned).
        pointer_base_url: server of the pointing model (None: base_url).
        point_format: openai pointer format: json-1000 | json-pixel | qwen2.5 | qwen3 | molmo | molmo2.
        votes: self-consistency samples of the openai reasoner (majority vote).
        max_reasks: re-asks after an invalid answer (openai reasoner).
        reasoning_effort: minimal | low | medium | high (reasoning models only); None: the model's.
        timeout_s: per-request timeout, seconds.
        max_retries: retries of a request after a timeout, a dropped connection, 429 or 5xx.
        backoff_s: wait before the first retry, seconds (it doubles each retry, up to 30 s).
        max_output_tokens: the models' output budget; None: the model profile's (raise it when an
            answer is cut off at the token limit).
        cache_dir: response cache directory; None: no cache.
        cache_mode: off | read | write | readwrite.
        point_noise: the pointing-error model on top of the pointer: perfect | <std px> (Gaussian, on a
            512-px image) | mask (uniform inside the part's visible mask), then optionally +miss=R
            +confusion=R, e.g. mask+miss=0.1 (`skillpoint.perception.noise`).
        locate: how a marker becomes a 3-D point: segment | depth | true (true: oracle pointer only).
        judge: who decides what a skill did and whether the task is done: observed (the robot's
            gripper opening and depth images against the cell's part table) | sim (the simulator's
            truth, a baseline).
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
    max_retries: int = 2
    backoff_s: float = 1.0
    max_output_tokens: int | None = None
    cache_dir: Path | None = None
    cache_mode: CacheMode = "readwrite"
    point_noise: str = "perfect"
    locate: LocateMode = "segment"
    judge: JudgeName = "observed"

    def __post_init__(self) -> None:
        name, model = split_pointer(self.pointer)
        if model:  # NAME:MODEL, e.g. learned:DIR
            object.__setattr__(self, "pointer", name)
            object.__setattr__(self, "pointer_model", model)
        if self.pointer == "learned" and not self.pointer_model:
            raise ConfigError("the learned pointer needs its checkpoint: --pointer learned:DIR")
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
        if self.max_output_tokens is not None and self.max_output_tokens < 1:
            raise ConfigError(f"max_output_tokens must be >= 1, got {self.max_output_tokens}")
        if self.reasoning_effort is not None and self.reasoning_effort not in REASONING_EFFORTS:
            raise ConfigError(
                f"reasoning_effort must be one of {REASONING_EFFORTS}, got {self.reasoning_effort!r}"
            )
        if self.cache_mode not in CACHE_MODES:
            raise ConfigError(f"cache_mode must be one of {CACHE_MODES}, got {self.cache_mode!r}")
        if self.locate not in LOCATE_MODES:
            raise ConfigError(f"locate must be one of {', '.join(LOCATE_MODES)}, got {self.locate!r}")
        if self.judge not in JUDGES:
            raise ConfigError(f"judge must be one of {', '.join(JUDGES)}, got {self.judge!r}")
        if self.locate == "true" and self.pointer != "oracle":
            raise ConfigError(
                "locate 'true' reads the simulator's true positions: oracle pointer only "
                f"(got {self.pointer!r}); use --locate depth"
            )
        if self.cache_dir is not None:
            object.__setattr__(self, "cache_dir", Path(self.cache_dir))
        object.__setattr__(self, "point_noise", self.noise.spec())  # validated, in its canonical form
        # Build the model configs now, so a bad combination (e.g. an effort for a chat model) is
        # refused before anything runs.
        self.pointer_vlm()
        self.reasoner_vlm()

    @property
    def uses_model(self) -> bool:
        """Whether Stage 2 asks a model (``rule`` and ``oracle`` are baselines without one)."""
        return self.reasoner == "openai"

    @property
    def noise(self) -> PointNoise:
        """The pointing-error model (`point_noise` parsed)."""
        return PointNoise.parse(self.point_noise)

    @property
    def reads_truth(self) -> tuple[str, ...]:
        """What in these stages reads the simulator's truth on the way to a decision, in words."""
        reads = []
        if self.pointer == "oracle":
            reads.append("the oracle pointer (true points)")
        if self.noise.mode == "mask":
            reads.append("mask noise (points redrawn in the simulator's masks)")
        if self.locate == "true":
            reads.append("the true locate (the simulator's positions)")
        if self.judge == "sim":
            reads.append("the sim judge (the simulator's outcome)")
        if self.reasoner == "oracle":
            reads.append("the oracle reasoner (the simulator's state)")
        return tuple(reads)

    @property
    def baseline(self) -> bool:
        """Whether a baseline produced the decisions: a model-free stage, or one that reads the truth.

        A stage without a model is an oracle or the rule reasoner; one that reads the simulator's
        truth is in `reads_truth` (mask noise, the true locate, the sim judge).
        """
        return self.reasoner == "rule" or bool(self.reads_truth)

    def noise_label(self) -> str:
        """The pointing-error condition as tables name it, for this Stage 1 (`PointNoise.label`)."""
        return self.noise.label(true_points=self.pointer == "oracle")

    def label(self) -> str:
        """The stages as tables name them, e.g. ``oracle pointer (gauss 8 px, segment locate) + rule ...``."""
        pointer = self.pointer if self.pointer != "openai" else f"openai:{self.pointer_model or self.model}"
        stage1 = LEARNED_LABEL if self.pointer == "learned" else f"{pointer} pointer"
        reasoner = self.reasoner if not self.uses_model else f"openai:{self.model}"
        return (
            f"{stage1} ({self.noise_label()}, {LOCATE_LABELS[self.locate]}) + {reasoner} reasoner, "
            f"{JUDGE_LABELS[self.judge]}"
        )

    def _vlm(self, model: str, base_url: str | None) -> VLMConfig:
        effort = self.reasoning_effort if self.uses_model and model == self.model else None
        return VLMConfig(
            model=model,
            base_url=base_url,
            api_key_env=self.api_key_env,
            timeout_s=self.timeout_s,
            max_retries=self.max_retries,
            backoff_s=self.backoff_s,
            max_output_tokens=self.max_output_tokens,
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
        elif self.pointer in ("molmo", "learned"):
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
            "max_output_tokens": self.max_output_tokens,
            "point_noise": self.point_noise,
            "point_noise_label": self.noise_label(),
            "locate": self.locate,
            "judge": self.judge,
        }


@dataclass(frozen=True)
class Stages:
    """The built stages of one episode or one pack decision.

    Attributes:
        pointer: Stage 1.
        reasoner: Stage 2.
        locate: marker -> 3-D point.
    """

    pointer: Pointer
    reasoner: Reasoner
    locate: LocateFn


@dataclass
class ModelPool:
    """Model clients (one per model and server) and local pointing models, shared and thread-safe."""

    _clients: dict[VLMConfig, VLMClient] = field(default_factory=dict)
    _molmo: dict[str | None, Pointer] = field(default_factory=dict)
    _learned: dict[Path, LearnedPointer] = field(default_factory=dict)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def client(self, config: VLMConfig) -> VLMClient:
        """The shared client of ``config``."""
        with self._lock:
            client = self._clients.get(config)
            if client is None:
                client = self._clients[config] = VLMClient(config, backend="openai")
        return client

    def molmo(self, model_id: str | None) -> Pointer:
        """The Molmo pointer of ``model_id`` (weights load once, on its first use)."""
        with self._lock:
            if model_id not in self._molmo:
                config = MolmoConfig(model_id=model_id) if model_id else MolmoConfig()
                self._molmo[model_id] = MolmoPointer(config)
            return self._molmo[model_id]

    def learned(self, directory: str) -> LearnedPointer:
        """The learned pointer of a checkpoint directory (its trunk and head load once)."""
        from skillpoint.policy.pretrained import build_pretrained_trunk  # torch: only when asked for

        key = Path(directory).resolve()
        with self._lock:
            if key not in self._learned:
                self._learned[key] = load_learned_pointer(directory, build_pretrained_trunk)
            return self._learned[key]


@dataclass(frozen=True)
class StageContext:
    """What a stage builder may read; each builder takes the fields it needs.

    Attributes:
        options: the command's stage choices and model settings.
        truth: what the oracles read (the simulator, a scene pack); None where there is none.
        pool: the shared model clients and local models.
        sample: the trial index (repeated trials of one request are distinct response-cache entries).
    """

    options: StageOptions
    truth: GroundTruth | None
    pool: ModelPool
    sample: int = 0


PointerBuilder = Callable[[StageContext], Pointer]
ReasonerBuilder = Callable[[StageContext], Reasoner]


def _need_truth(truth: GroundTruth | None, what: str) -> GroundTruth:
    if truth is None:
        raise ConfigError(f"the oracle {what} needs ground truth (the simulator, or a scene pack's)")
    return truth


def _oracle_pointer(context: StageContext) -> Pointer:
    source = _need_truth(context.truth, "pointer")
    if not source.ground_truth_points():
        raise ConfigError("the oracle pointer needs ground-truth points (this scene has none)")
    return OraclePointer(source.ground_truth_points)


def _molmo_pointer(context: StageContext) -> Pointer:
    return context.pool.molmo(context.options.pointer_model)


def _openai_pointer(context: StageContext) -> Pointer:
    options = context.options
    vlm = options.pointer_vlm()
    assert vlm is not None
    config = OpenAIPointerConfig(vlm=vlm, format=options.point_format)
    return OpenAIPointer(config, client=context.pool.client(vlm), sample=context.sample)


def _learned_pointer(context: StageContext) -> Pointer:
    assert context.options.pointer_model is not None
    return context.pool.learned(context.options.pointer_model)


def _rule_reasoner(context: StageContext) -> Reasoner:
    return RuleReasoner()


def _oracle_reasoner(context: StageContext) -> Reasoner:
    source = _need_truth(context.truth, "reasoner")
    source.answer(DecisionContext("", (), ()))  # a pack without an accepted skill is refused now
    return OracleReasoner(source.answer)


def _openai_reasoner(context: StageContext) -> Reasoner:
    options = context.options
    vlm = options.reasoner_vlm()
    assert vlm is not None
    config = OpenAIReasonerConfig(vlm=vlm, votes=options.votes, max_reasks=options.max_reasks)
    # trial t's votes are cache samples t * votes ... t * votes + votes - 1
    return OpenAIReasoner(config, client=context.pool.client(vlm), sample=context.sample * options.votes)


POINTERS: dict[str, PointerBuilder] = {
    "oracle": _oracle_pointer,
    "molmo": _molmo_pointer,
    "openai": _openai_pointer,
    "learned": _learned_pointer,
}
"""Stage-1 builders by name: a `StageContext` -> a `Pointer`."""


def split_pointer(spec: str) -> tuple[str, str | None]:
    """``NAME[:MODEL]`` -> (name, model or None), e.g. ``learned:artifacts/pointer``."""
    name, sep, model = spec.strip().partition(":")
    return name, (model if sep and model else None)


REASONERS: dict[str, ReasonerBuilder] = {
    "openai": _openai_reasoner,
    "rule": _rule_reasoner,
    "oracle": _oracle_reasoner,
}
"""Stage-2 builders by name: a `StageContext` -> a `Reasoner`."""


def _true_locate(truth: GroundTruth) -> LocateFn:
    def locate(marker: Marker, scene: MarkedScene) -> np.ndarray:
        return truth.true_point(marker.label)

    return locate


def build_stages(
    options: StageOptions | None = None,
    truth: GroundTruth | None = None,
    *,
    sample: int = 0,
    pool: ModelPool | None = None,
    depth_window_px: int = 6,
    seed: int = 0,
    cell: Cell | None = None,
) -> Stages:
    """Build Stage 1, Stage 2 and locate.

    Args:
        options: the choices (default: ``oracle`` pointer, ``rule`` reasoner).
        truth: what the oracles read (required by ``oracle`` names and the ``true`` locate).
        sample: the trial index: repeated trials of one request are distinct response-cache entries.
        pool: shared model clients and local models (None: a fresh pool).
        depth_window_px: half-size of the window the ``depth`` locate reads the surface depth in.
        seed: the episode seed of the pointing-error model's draws.
        cell: the robot's cell (the segment locate matches location markers to its fixtures only).

    Raises:
        ConfigError: an oracle without ground truth.
    """
    options = options or StageOptions()
    pool = pool or ModelPool()
    context = StageContext(options, truth, pool, sample)
    pointer = POINTERS[options.pointer](context)
    noise = options.noise
    if noise.active:
        masks = None
        if noise.mode == "mask":
            masks = _need_truth(truth, "point noise 'mask'").part_masks
            masks("current")  # refuse now a truth without masks (a scene pack without masks.npz)
        pointer = NoisyPointer(pointer, noise, seed=seed, masks=masks)
    reasoner = REASONERS[options.reasoner](context)
    if options.locate == "true":
        locate = _true_locate(_need_truth(truth, "locate ('true')"))
    elif options.locate == "depth":
        locate = depth_locate(depth_window_px)
    else:
        locate = segment_locate(window_px=depth_window_px, cell=cell)
    return Stages(pointer, reasoner, locate)


def build_agent(
    robot: Robot,
    options: StageOptions,
    skills: dict[str, Any],
    config: AgentConfig,
    *,
    truth: GroundTruth | None = None,
    sim_judge: Judge | None = None,
    recorder: Recorder | None = None,
    events: Callable[[int], str | None] | None = None,
    seed: int = 0,
) -> AssemblyAgent:
    """The loop on ``robot`` with the stages ``options`` names (in process or on a served robot).

    The decision judge is the `ObservedJudge` of the robot's cell, or, as a labelled baseline
    (``options.judge == "sim"``), ``sim_judge``. ``sim_judge`` (the simulator's, where there is one)
    also witnesses every skill and scores the episode; without it the observed judge scores.

    Raises:
        ConfigError: the sim judge is asked for where there is no simulator.
    """
    cell = robot.cell()
    stages = build_stages(options, truth, depth_window_px=config.depth_window_px, seed=seed, cell=cell)
    if sim_judge is None and options.judge == "sim":
        raise ConfigError("the sim judge reads the simulator's truth: it needs a privileged channel")
    return AssemblyAgent(
        robot,
        stages.pointer,
        stages.reasoner,
        skills,
        config,
        locate=stages.locate,
        recorder=recorder,
        judge=sim_judge if options.judge == "sim" else ObservedJudge(cell),
        witnesses=(sim_judge,) if sim_judge is not None else (),
        scorer=sim_judge,
        events=events,
    )


__all__ = [
    "JUDGES",
    "LEARNED_LABEL",
    "LOCATE_MODES",
    "POINTERS",
    "REASONERS",
    "GroundTruth",
    "LocateMode",
    "ModelPool",
    "StageContext",
    "StageOptions",
    "Stages",
    "build_agent",
    "build_stages",
    "split_pointer",
]
