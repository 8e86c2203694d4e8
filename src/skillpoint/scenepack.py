"""Scene packs: one decision point on disk (three images + ``scene.json``), the input of experiment 1.

The simulator exports packs at its pick and insert decision points; a user photographs a real cell and
writes the same file by hand. Real and simulated scenes are scored alike (`score_decision`).

Layout of a pack directory::

    scene.json      the spec below
    object.png      the parts alone on a neutral background
    current.png     the cell now
    goal.png        the cell as it should end up (same camera as current.png)
    depth.npy       optional: (H, W) float32 metric planar depth of current.png
    goal_depth.npy  optional: the same of goal.png
    cell.toml       optional: the cell file (`skillpoint.cell`); with the depth it lets a decision
                    run the loop's identity check on the points (`skillpoint.decision_point`)
    masks.npz       optional: one uint8 label image per image (0: none, k: the k-th name of
                    objects + locations), the parts' visible masks (for the ``mask`` point noise)
    decision/       written by ``skillpoint decide`` (marked images, prompt, replies, decision.json)

``scene.json`` (version 1)::

    {
      "version": 1,
      "environment": "sim",                  # free text: "sim", "real-1", ...
      "instruction": "Assemble the gears onto the shafts as shown in the goal image.",
      "images": {"object": "object.png", "current": "current.png", "goal": "goal.png"},
      "objects": ["small gear", "medium gear", "large gear"],    # asked on all three images
      "locations": ["left shaft", "middle shaft", "right shaft"], # asked on current and goal
      "spots": [],                           # the locations that are free table spots (place targets)
      "under": [],                           # [lower, upper] part pairs: lower goes on that shaft first
      "holding": null,                       # the part in the gripper (an insert question)
      "question": "pick",                    # the decision point: a primitive name
      "accept": {"skill": ["pick"], "object": ["large gear"], "target": null},
      "points": {"current": {"large gear": [312.0, 240.0]}, "goal": {}, "object": {}},
      "camera": null,                        # optional CameraModel.to_dict() of the current image
      "depth": null,                         # optional file name of the depth image ("depth.npy")
      "goal_depth": null,                    # optional file name of the goal's depth ("goal_depth.npy")
      "cell": null,                          # optional file name of the cell file ("cell.toml")
      "masks": null,                         # optional file name of the part masks ("masks.npz")
      "metadata": {}                         # free-form (seed, episode, step, ...)
    }

``objects`` are listed in assembly order: the ``rule`` baseline picks the first part not yet at its
goal (a part blocking another part's goal first). ``accept`` lists the labels that count as a right
answer (for a pick question, every part that may sensibly be picked next); ``null`` means that part of
the answer is not scored. ``points`` is optional ground truth in original-image pixels (the
``oracle`` pointer uses it). Unknown keys are an error, so a typo is caught rather than ignored.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path, PurePosixPath
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from skillpoint.cell import Cell, load_cell, save_cell
from skillpoint.errors import ConfigError, ScenePackError
from skillpoint.geometry import CameraModel
from skillpoint.primitives import PRIMITIVES
from skillpoint.reasoning.oracle import LabelAnswer
from skillpoint.types import (
    IMAGE_NAMES,
    Decision,
    DecisionContext,
    HistoryEntry,
    ImageName,
    MarkedScene,
    ModelCall,
    SceneImages,
)
from skillpoint.vlm.secrets import scrub_env

SCENE_FILE = "scene.json"
DEPTH_FILE = "depth.npy"
GOAL_DEPTH_FILE = "goal_depth.npy"
CELL_FILE = "cell.toml"
MASKS_FILE = "masks.npz"
DEFAULT_INSTRUCTION = "Assemble the parts as shown in the goal image."


def _inside_pack(name: str) -> str:
    """A file name relative to the pack directory (no absolute paths, no ``..``)."""
    p = PurePosixPath(name)
    if not name or p.is_absolute() or ".." in p.parts:
        raise ValueError(f"file {name!r} must be a path inside the pack directory")
    return name


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class ImageFiles(_Strict):
    """File names of the three images, relative to the pack directory."""

    object: str = "object.png"
    current: str = "current.png"
    goal: str = "goal.png"

    @field_validator("object", "current", "goal")
    @classmethod
    def _relative(cls, name: str) -> str:
        return _inside_pack(name)


class Accept(_Strict):
    """The answers that count as right; None: not scored."""

    skill: list[str] | None = None
    object: list[str] | None = None
    target: list[str] | None = None

    @field_validator("skill")
    @classmethod
    def _known_skills(cls, skills: list[str] | None) -> list[str] | None:
        unknown = [s for s in skills or () if s not in PRIMITIVES]
        if unknown:
            raise ValueError(f"unknown skills {unknown}; valid: {list(PRIMITIVES)}")
        return skills


class ScenePackSpec(_Strict):
    """The contents of ``scene.json`` (see the module docstring)."""

    version: Literal[1] = 1
    environment: str = Field(min_length=1)
    instruction: str = DEFAULT_INSTRUCTION
    images: ImageFiles = ImageFiles()
    objects: list[str] = Field(min_length=1)
    locations: list[str] = Field(default_factory=list)
    spots: list[str] = Field(default_factory=list)
    under: list[tuple[str, str]] = Field(default_factory=list)
    holding: str | None = None
    question: str
    accept: Accept = Accept()
    points: dict[ImageName, dict[str, tuple[float, float]]] = Field(default_factory=dict)
    camera: dict[str, Any] | None = None
    depth: str | None = None
    goal_depth: str | None = None
    cell: str | None = None
    masks: str | None = None
    metadata: dict[str, Any] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _consistent(self) -> ScenePackSpec:
        names = [*self.objects, *self.locations]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise ValueError(f"names must be unique across objects and locations; repeated: {dupes}")
        if any(not n.strip() for n in names):
            raise ValueError("object and location names must not be empty")
        if self.question not in PRIMITIVES:
            raise ValueError(f"question {self.question!r} is not a primitive; valid: {list(PRIMITIVES)}")
        if any(s not in self.locations for s in self.spots):
            raise ValueError(f"spots {self.spots} must be among the locations {self.locations}")
        if any(p not in self.objects for pair in self.under for p in pair):
            raise ValueError(f"under {self.under} must name objects, from {self.objects}")
        if self.holding is not None and self.holding not in self.objects:
            raise ValueError(f"holding {self.holding!r} is not one of the objects {self.objects}")
        for field, allowed in (("object", self.objects), ("target", self.locations)):
            bad = [x for x in getattr(self.accept, field) or () if x not in allowed]
            if bad:
                raise ValueError(f"accept.{field} names {bad}, which are not in {allowed}")
        for image, labels in self.points.items():
            bad = [x for x in labels if x not in names]
            if bad:
                raise ValueError(f"points.{image} names {bad}, which are neither objects nor locations")
        if self.camera is not None:
            try:
                CameraModel.from_dict(self.camera)
            except (KeyError, TypeError, ValueError) as exc:
                raise ValueError(f"camera is not a CameraModel.to_dict(): {exc}") from None
        for name in (self.depth, self.goal_depth, self.cell, self.masks):
            if name is not None:
                _inside_pack(name)
        return self

    def context(self, history: Sequence[HistoryEntry] = ()) -> DecisionContext:
        """The Stage-2 context of this decision point."""
        return DecisionContext(
            instruction=self.instruction,
            objects=tuple(self.objects),
            locations=tuple(self.locations),
            holding=self.holding,
            history=tuple(history),
            spots=tuple(self.spots),
            under=tuple((lo, up) for lo, up in self.under),
        )

    def camera_model(self) -> CameraModel | None:
        """The current image's camera, when the pack has one."""
        return None if self.camera is None else CameraModel.from_dict(self.camera)


class PackTruth:
    """A scene pack's ground truth for the oracles: its points, masks and first accepted answer.

    Args:
        spec: the pack.
        directory: the pack's directory (where its ``masks`` file is), if it has one.
    """

    def __init__(self, spec: ScenePackSpec, directory: str | Path | None = None) -> None:
        self.spec = spec
        self.directory = None if directory is None else Path(directory)
        self._masks: dict[str, np.ndarray] | None = None

    def part_masks(self, image: str, labels: Sequence[str] = ()) -> dict[str, np.ndarray]:
        """Label -> (H, W) bool visible mask on ``image``.

        Raises:
            ConfigError: the pack has no masks file.
            ScenePackError: its masks file is unreadable.
        """
        if self.spec.masks is None or self.directory is None:
            raise ConfigError(
                "this scene pack has no masks (masks.npz); the 'mask' point noise needs them "
                "(skillpoint scenes export writes them); use a Gaussian std, e.g. --point-noise 8"
            )
        if self._masks is None:
            path = self.directory / self.spec.masks
            try:
                with np.load(path, allow_pickle=False) as data:
                    self._masks = {k: data[k] for k in data.files}
            except (OSError, ValueError) as exc:
                raise ScenePackError(f"{path}: masks are missing or unreadable ({exc})") from None
        canvas = self._masks.get(image)
        if canvas is None:
            return {}
        names = [*self.spec.objects, *self.spec.locations]
        return {n: canvas == i + 1 for i, n in enumerate(names) if not labels or n in labels}

    def ground_truth_points(self) -> dict[ImageName, dict[str, tuple[float, float]]]:
        """The pack's ``points`` (may be empty)."""
        return self.spec.points

    def answer(self, context: DecisionContext) -> LabelAnswer:
        """The pack's first accepted skill, object and target.

        Raises:
            ConfigError: the pack accepts no skill.
        """
        accept = self.spec.accept
        if not accept.skill:
            raise ConfigError("the oracle reasoner needs accept.skill; this scene has none")
        obj, tgt = accept.object, accept.target
        return LabelAnswer(accept.skill[0], obj[0] if obj else None, tgt[0] if tgt else None)

    def true_point(self, label: str) -> np.ndarray:
        """Not available: a pack has no 3-D ground truth.

        Raises:
            ConfigError: always.
        """
        raise ConfigError("a scene pack has no true 3-D positions; use --locate depth")


def _errors(exc: ValidationError) -> str:
    return "; ".join(f"{'.'.join(str(p) for p in e['loc']) or 'scene'}: {e['msg']}" for e in exc.errors())


def _read_image(path: Path) -> np.ndarray:
    from PIL import Image, UnidentifiedImageError

    if not path.is_file():
        raise ScenePackError(f"{path}: image file is missing")
    try:
        with Image.open(path) as img:
            return np.asarray(img.convert("RGB"), dtype=np.uint8).copy()
    except (OSError, UnidentifiedImageError) as exc:
        raise ScenePackError(f"{path}: not a readable image ({exc})") from None


def read_spec(directory: str | Path) -> ScenePackSpec:
    """The validated ``scene.json`` of a pack.

    Raises:
        ScenePackError: the file is missing, is not JSON, or has an invalid field (all are named).
    """
    path = Path(directory) / SCENE_FILE
    if not path.is_file():
        raise ScenePackError(
            f"{path} is missing; a scene pack is a directory with {SCENE_FILE} and three images"
        )
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ScenePackError(f"{path}: not valid JSON ({exc})") from None
    try:
        return ScenePackSpec.model_validate(data)
    except ValidationError as exc:
        raise ScenePackError(f"{path}: {_errors(exc)}") from None


def load_scene_pack(directory: str | Path) -> tuple[ScenePackSpec, SceneImages]:
    """Read a scene pack.

    Args:
        directory: the pack directory.

    Returns:
        The spec, and the images with the depth and camera of the current image when present.

    Raises:
        ScenePackError: a file is missing or unreadable, a field is invalid, or the current and goal
            images (one camera) or the depth and camera disagree in size.
    """
    root = Path(directory)
    spec = read_spec(root)
    arrays = {name: _read_image(root / getattr(spec.images, name)) for name in IMAGE_NAMES}
    size = arrays["current"].shape[:2]
    if arrays["goal"].shape[:2] != size:
        raise ScenePackError(
            f"{root}: goal image is {arrays['goal'].shape[1]}x{arrays['goal'].shape[0]} but current is "
            f"{size[1]}x{size[0]}; both must come from the same camera"
        )
    depth, goal_depth = (_read_depth(root, name, size) for name in (spec.depth, spec.goal_depth))
    camera = spec.camera_model()
    if camera is not None and (camera.height, camera.width) != size:
        raise ScenePackError(
            f"{root}: camera is {camera.width}x{camera.height}, current image {size[1]}x{size[0]}"
        )
    return spec, SceneImages(images=arrays, depth=depth, camera=camera, goal_depth=goal_depth)


def _read_depth(root: Path, name: str | None, size: tuple[int, ...]) -> np.ndarray | None:
    if name is None:
        return None
    path = root / name
    try:
        depth = np.load(path, allow_pickle=False).astype(np.float32)
    except (OSError, ValueError) as exc:
        raise ScenePackError(f"{path}: depth is missing or unreadable ({exc})") from None
    if depth.shape != size:
        raise ScenePackError(f"{path}: depth is {depth.shape}, the images are {size}")
    return depth


def load_pack_cell(directory: str | Path, spec: ScenePackSpec) -> Cell | None:
    """The pack's cell file (``spec.cell``), or None when it has none.

    Raises:
        ScenePackError: the file is missing or not a valid cell file.
    """
    if spec.cell is None:
        return None
    try:
        return load_cell(Path(directory) / spec.cell)
    except ConfigError as exc:
        raise ScenePackError(str(exc)) from None


def write_scene_pack(
    directory: str | Path,
    spec: ScenePackSpec,
    images: SceneImages,
    depth: np.ndarray | None = None,
    camera: CameraModel | None = None,
    masks: Mapping[str, Mapping[str, np.ndarray]] | None = None,
    cell: Cell | None = None,
) -> Path:
    """Write a scene pack (the simulator's ``scenes export`` calls this).

    Args:
        directory: the pack directory (created).
        spec: the scene description; its ``depth``, ``camera`` and ``masks`` are filled in from the
            arguments.
        images: the three images (their ``depth`` and ``camera`` are used when the arguments are None).
        depth: (H, W) metric depth of the current image, saved as ``depth.npy``.
        camera: the current image's camera.
        masks: image name -> label -> (H, W) bool visible mask, saved as ``masks.npz``.
        cell: the cell, saved as ``cell.toml`` (the goal's depth, when ``images`` has it, is saved as
            ``goal_depth.npy``): with them a decision checks the points as the loop does.

    Returns:
        The path of the written ``scene.json``.
    """
    from PIL import Image

    root = Path(directory)
    root.mkdir(parents=True, exist_ok=True)
    depth = images.depth if depth is None else depth
    camera = images.camera if camera is None else camera
    update: dict[str, Any] = {}
    if depth is not None:
        np.save(root / DEPTH_FILE, np.asarray(depth, dtype=np.float32), allow_pickle=False)
        update["depth"] = DEPTH_FILE
    if camera is not None:
        update["camera"] = camera.to_dict()
    if images.goal_depth is not None:
        np.save(root / GOAL_DEPTH_FILE, np.asarray(images.goal_depth, dtype=np.float32), allow_pickle=False)
        update["goal_depth"] = GOAL_DEPTH_FILE
    if cell is not None:
        save_cell(cell, root / CELL_FILE)
        update["cell"] = CELL_FILE
    if masks is not None:
        names = [*spec.objects, *spec.locations]
        label_images = {}
        for image, by_label in masks.items():
            canvas = np.zeros(images.images[image].shape[:2], np.uint8)  # type: ignore[index]
            for label, mask in by_label.items():
                canvas[np.asarray(mask, bool)] = names.index(label) + 1
            label_images[image] = canvas
        np.savez_compressed(root / MASKS_FILE, **label_images)
        update["masks"] = MASKS_FILE
    spec = ScenePackSpec.model_validate({**spec.model_dump(mode="json"), **update})
    for name in IMAGE_NAMES:
        path = root / getattr(spec.images, name)
        path.parent.mkdir(parents=True, exist_ok=True)
        Image.fromarray(np.ascontiguousarray(images.images[name])).save(path)
    out = root / SCENE_FILE
    out.write_text(json.dumps(spec.model_dump(mode="json"), indent=2) + "\n", encoding="utf-8")
    return out


def find_scene_packs(root: str | Path) -> list[Path]:
    """Every pack directory under ``root`` (itself included), sorted."""
    base = Path(root)
    return sorted(
        p.parent for p in base.rglob(SCENE_FILE) if "decision" not in p.parent.parts[len(base.parts) :]
    )


def score_decision(decision: Decision, scene: MarkedScene, spec: ScenePackSpec) -> bool:
    """Whether a decision is right for a scene pack.

    Right when its skill is accepted and the labels of the markers it names are accepted. A part of
    ``accept`` that is null is not scored. When ``accept.object`` / ``accept.target`` lists labels, a
    decision that names no marker there is wrong, unless its primitive takes that ID optionally
    (``insert`` without ``object_id`` still names the target that matters). An ID that is not a
    current-image marker is wrong.
    """
    acc = spec.accept
    if acc.skill is not None and decision.skill not in acc.skill:
        return False
    primitive = PRIMITIVES.get(decision.skill)
    if primitive is None:
        return False
    current = {m.id: m for m in scene.in_image("current")}
    for accepted, marker_id, use in (
        (acc.object, decision.object_id, primitive.object_id),
        (acc.target, decision.target_id, primitive.target_id),
    ):
        if accepted is None:
            continue
        if marker_id is None:
            if use == "optional":
                continue
            return False
        marker = current.get(marker_id)
        if marker is None or marker.label not in accepted:
            return False
    return True


def _call_row(stage: str, call: ModelCall) -> dict[str, Any]:
    return {
        "stage": stage,
        "backend": call.backend,
        "model": call.model,
        "prompt": call.prompt,
        "response": call.response,
        "latency_s": round(call.latency_s, 4),
        "usage": dict(call.usage),
        "cached": call.cached,
        "error": call.error,
        "finish_reason": call.finish_reason,
        "refusal": call.refusal,
    }


def write_decision_record(
    directory: str | Path,
    scene: MarkedScene,
    prompt: str,
    decision: Decision | None,
    summary: Mapping[str, Any],
    calls: Mapping[str, Sequence[ModelCall]],
) -> Path:
    """Write what one decision took and gave: marked images, marker table, prompt, replies, decision.

    Args:
        directory: the output directory (created).
        scene: the marked scene.
        prompt: the Stage-2 prompt (the one sent, for a model reasoner).
        decision: the decision, or None when it failed.
        summary: the rest of ``decision.json`` (names, error, score, timings, ...).
        calls: stage name -> the model calls it made (written to ``responses.json``).

    Returns:
        The path of ``decision.json``.
    """
    from PIL import Image

    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    for name in IMAGE_NAMES:
        Image.fromarray(scene.images[name]).save(out / f"marked_{name}.png")
    (out / "markers.json").write_text(json.dumps(scene.table(), indent=2) + "\n", encoding="utf-8")
    (out / "prompt.txt").write_text(scrub_env(prompt), encoding="utf-8")
    rows = [_call_row(stage, c) for stage, cs in calls.items() for c in cs]
    (out / "responses.json").write_text(scrub_env(json.dumps(rows, indent=2)) + "\n", encoding="utf-8")
    body: dict[str, Any] = {"decision": None}
    if decision is not None:
        labels = {m.id: m.label for m in scene.markers}
        body["decision"] = {
            "skill": decision.skill,
            "object_id": decision.object_id,
            "target_id": decision.target_id,
            "object_label": labels.get(decision.object_id) if decision.object_id is not None else None,
            "target_label": labels.get(decision.target_id) if decision.target_id is not None else None,
            "rationale": decision.rationale,
            "raw": decision.raw,
        }
    body.update(summary)
    path = out / "decision.json"
    path.write_text(scrub_env(json.dumps(body, indent=2, default=str)) + "\n", encoding="utf-8")
    return path
