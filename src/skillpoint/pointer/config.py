"""What ``skillpoint pointer train`` and ``pointer eval`` do: their configs, light to import.

Neither torch nor MuJoCo is imported here, so the command line declares its options from these
dataclasses (`skillpoint.cli.options`) and starts fast; `skillpoint.pointer.train` and
`skillpoint.pointer.evaluate` do the work.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from skillpoint.errors import ConfigError
from skillpoint.perception.learned_pointer import LearnedPointerConfig
from skillpoint.perception.noise import PointNoise
from skillpoint.seeds import DEV_SEED
from skillpoint.sim.tasks import TASKS

DEFAULT_TASKS = ("gear-3", "gear-3-misplaced", "gear-3-stacked")
"""The variants the default pointer is trained and scored on (their names: three gears, the spacer
ring, three shafts, table spots A-C; ``gear-3-shuffled`` and ``gear-3-distractor`` use a subset)."""
MIN_EXPERT_STEP = 8
"""The earliest control step a current image is taken at after reset (the gripper has left home)."""
HELD_OUT_FIRST_SEED = DEV_SEED
"""Evaluation scenes start at the first development seed (`skillpoint.seeds`), far from the training
seeds (0, 1, ...)."""


@dataclass(frozen=True)
class SceneSet:
    """Which labelled scenes to render (`skillpoint.pointer.scenes`).

    Attributes:
        tasks: task variants (`skillpoint.sim.tasks.TASKS`); each gives ``scenes`` scenes.
        scenes: scenes (episode seeds) per task.
        first_seed: the first seed; scene ``i`` of every task is seed ``first_seed + i``.
        image_size: side of the rendered images, px (the benches render 256, ``run`` 512).
        currents: current images per scene: the reset state and ``currents - 1`` states along the
            expert's run.
        expert_steps: the latest control step a current image is taken at. The expert's whole run
            takes about 210 steps (gear-3-misplaced), 235 (gear-3) and 340 (gear-3-stacked, seed 0;
            the first pick and carry about 60-90, the first insert ends at about 120); a draw past
            the end of a run takes its final state.
    """

    tasks: tuple[str, ...] = DEFAULT_TASKS
    scenes: int = 40
    first_seed: int = 0
    image_size: int = 256
    currents: int = 4
    expert_steps: int = 340

    def __post_init__(self) -> None:
        object.__setattr__(self, "tasks", tuple(self.tasks))
        unknown = [t for t in self.tasks if t not in TASKS]
        if not self.tasks or unknown:
            raise ConfigError(f"unknown or no tasks {unknown or list(self.tasks)}; valid: {', '.join(TASKS)}")
        if self.scenes < 1:
            raise ConfigError(f"scenes must be >= 1, got {self.scenes}")
        if self.first_seed < 0:
            raise ConfigError(f"first_seed must be >= 0, got {self.first_seed}")
        if self.image_size < 64:
            raise ConfigError(f"image_size must be >= 64 px, got {self.image_size}")
        if self.currents < 1:
            raise ConfigError(f"currents must be >= 1, got {self.currents}")
        if self.currents > 1 and self.expert_steps - MIN_EXPERT_STEP + 1 < self.currents - 1:
            raise ConfigError(
                f"expert_steps {self.expert_steps} leaves too few steps for {self.currents} current images"
            )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (`skillpoint.pointer.scenes.render_scenes_job` takes it)."""
        return {**asdict(self), "tasks": list(self.tasks)}


@dataclass(frozen=True)
class PointerTrainConfig:
    """What `skillpoint.pointer.train.train_pointer` does; the ``skillpoint pointer train`` options.

    Attributes:
        tasks: task variants to render scenes of; the vocabulary is their names.
        scenes: scenes (episode seeds 0, 1, ...) per task.
        image_size: side of the rendered images, px (256: the benches' scene size).
        currents: current images per scene (the reset state, then states along the expert's run).
        encoder: the frozen trunk: efficientnet-lite0 | dinov2-s14 (`skillpoint.policy.pretrained`).
        input_size: side the images are resized to before the trunk, px.
        fine_block: the trunk block also read for stride-8 positions (None: stride 16 alone).
        hidden: channels of the head.
        steps: optimiser steps.
        batch_size: images per step.
        lr: peak learning rate (AdamW, cosine decay to 5 % of it).
        weight_decay: AdamW weight decay.
        sigma_cells: std of the Gaussian target, in heatmap cells.
        margin_px: how far inside its visible mask a target is moved, px of a 512-px image.
        presence_weight: weight of the presence loss beside the location loss.
        threshold: confidence below which the trained pointer reports a name missing.
        val_fraction: fraction of each task's scenes kept out of training for the logged metrics.
        seed: seeds the head's initial weights and the batches.
        log_every: steps between ``metrics.jsonl`` lines.
        num_threads: torch CPU threads (0: torch's default, one per core; 1 is faster on a CPU
            other jobs keep busy).
        workers: processes rendering the scenes at once (the same scenes for any count).
    """

    tasks: tuple[str, ...] = DEFAULT_TASKS
    scenes: int = 40
    image_size: int = 256
    currents: int = 4
    encoder: str = "efficientnet-lite0"
    input_size: int = 256
    fine_block: int | None = 4
    hidden: int = 32
    steps: int = 1500
    batch_size: int = 32
    lr: float = 3e-3
    weight_decay: float = 1e-4
    sigma_cells: float = 0.8
    margin_px: float = 4.0
    presence_weight: float = 1.0
    threshold: float = 0.5
    val_fraction: float = 0.1
    seed: int = 0
    log_every: int = 100
    num_threads: int = 0
    workers: int = 1

    def __post_init__(self) -> None:
        object.__setattr__(self, "tasks", tuple(self.tasks))
        for name in ("steps", "batch_size", "log_every", "workers"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("lr", "sigma_cells"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.margin_px < 0 or self.weight_decay < 0 or self.presence_weight < 0:
            raise ConfigError("margin_px, weight_decay and presence_weight must be >= 0")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ConfigError(f"val_fraction must be in [0, 1), got {self.val_fraction}")
        if self.num_threads < 0:
            raise ConfigError(f"num_threads must be >= 0 (0: torch's default), got {self.num_threads}")
        self.scene_set()
        self.pointer_config(("x",))

    def scene_set(self) -> SceneSet:
        """The training scenes (seeds from 0)."""
        return SceneSet(
            tasks=self.tasks, scenes=self.scenes, image_size=self.image_size, currents=self.currents
        )

    def pointer_config(self, names: tuple[str, ...]) -> LearnedPointerConfig:
        """The trained pointer's config for a vocabulary."""
        return LearnedPointerConfig(
            names=names,
            encoder=self.encoder,
            input_size=self.input_size,
            fine_block=self.fine_block,
            hidden=self.hidden,
            threshold=self.threshold,
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {**asdict(self), "tasks": list(self.tasks)}


@dataclass(frozen=True)
class PointerEvalConfig:
    """What `skillpoint.pointer.evaluate.evaluate_pointers` scores; the ``skillpoint pointer eval`` options.

    Attributes:
        tasks: task variants to render held-out scenes of.
        scenes: scenes per task.
        first_seed: the first held-out seed (training renders seeds from 0).
        image_size: side of the rendered images, px (256: the benches'; 512: ``run``'s).
        currents: current images per scene.
        oracle_noise: pointing-error conditions of the oracle rows measured beside (``8``: gauss 8 px;
            ``mask+miss=0.1``); empty: none.
        threshold: the learned pointers' missing threshold (None: each checkpoint's).
        num_threads: torch CPU threads (0: torch's default).
        workers: processes rendering the scenes at once (the same scenes for any count).
    """

    tasks: tuple[str, ...] = DEFAULT_TASKS
    scenes: int = 20
    first_seed: int = HELD_OUT_FIRST_SEED
    image_size: int = 256
    currents: int = 4
    oracle_noise: tuple[str, ...] = ("8", "mask+miss=0.1")
    threshold: float | None = None
    num_threads: int = 0
    workers: int = 1

    def __post_init__(self) -> None:
        object.__setattr__(self, "tasks", tuple(self.tasks))
        object.__setattr__(self, "oracle_noise", tuple(PointNoise.parse(n).spec() for n in self.oracle_noise))
        if self.threshold is not None and not 0.0 < self.threshold < 1.0:
            raise ConfigError(f"threshold must be in (0, 1), got {self.threshold}")
        if self.num_threads < 0:
            raise ConfigError(f"num_threads must be >= 0 (0: torch's default), got {self.num_threads}")
        if self.workers < 1:
            raise ConfigError(f"workers must be >= 1, got {self.workers}")
        self.scene_set()

    def scene_set(self) -> SceneSet:
        """The held-out scenes."""
        return SceneSet(
            tasks=self.tasks,
            scenes=self.scenes,
            first_seed=self.first_seed,
            image_size=self.image_size,
            currents=self.currents,
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {**asdict(self), "tasks": list(self.tasks), "oracle_noise": list(self.oracle_noise)}
