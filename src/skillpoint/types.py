"""Frozen dataclasses that cross stage boundaries (world -> Stage 1 -> marking -> Stage 2 -> skills).

Arrays are numpy; images are ``uint8`` RGB of shape (H, W, 3). Dataclasses holding arrays use
``eq=False`` (identity comparison), since element-wise ``==`` on arrays is not a truth value.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from skillpoint.geometry import CameraModel
from skillpoint.primitives import MarkerKind

ImageName = Literal["object", "current", "goal"]
IMAGE_NAMES: tuple[ImageName, ...] = ("object", "current", "goal")
"""The three Stage-1 images, in the order the paper lists them (I_object, I_current, I_goal)."""

Outcome = Literal["success", "failed", "refused", "invalid", "skipped"]
"""What happened to one loop iteration: the skill worked; it ran and failed its check; the target was
refused (e.g. outside the workspace); the decision was invalid; nothing to execute (done)."""


@dataclass(frozen=True, eq=False)
class Observation:
    """One robot observation.

    Attributes:
        images: camera name -> (H, W, 3) uint8 RGB.
        depth: camera name -> (H, W) float32 metric planar depth (only cameras that render depth).
        cameras: camera name -> its intrinsics and extrinsics.
        ee_pose: (4,) end-effector (tool centre point) x, y, z in metres and yaw in radians.
        gripper: finger opening in metres (distance between the finger pads).
        wrench: (6,) wrist force (N) and torque (N m) in the sensor frame.
    """

    images: Mapping[str, np.ndarray]
    depth: Mapping[str, np.ndarray]
    cameras: Mapping[str, CameraModel]
    ee_pose: np.ndarray
    gripper: float
    wrench: np.ndarray


@dataclass(frozen=True, eq=False)
class CameraView:
    """One camera's image with its depth and camera model.

    Attributes:
        image: (H, W, 3) uint8 RGB.
        depth: (H, W) float32 metric planar depth, or None.
        camera: the camera's intrinsics and extrinsics when the image was taken.
    """

    image: np.ndarray
    depth: np.ndarray | None
    camera: CameraModel


@dataclass(frozen=True, eq=False)
class SceneImages:
    """The three Stage-1 images of one decision point, plus what is needed to locate a marker in 3-D.

    Attributes:
        images: ``"object" | "current" | "goal"`` -> (H, W, 3) uint8 RGB.
        depth: (H, W) metric depth of the current image, or None (real photos without depth).
        camera: the camera of the current image, or None.
        goal_depth: (H, W) metric depth of the goal image, taken by the same camera (an RGB-D capture
            of the assembled cell), or None; the observed judge reads the goal from it.
        depth_frames: how many frames ``depth`` is fused from (`skillpoint.perception.fusion`): its
            noise is the camera's, divided by about their square root.
        goal_depth_frames: how many frames ``goal_depth`` is fused from.
    """

    images: Mapping[ImageName, np.ndarray]
    depth: np.ndarray | None = None
    camera: CameraModel | None = None
    goal_depth: np.ndarray | None = None
    depth_frames: int = 1
    goal_depth_frames: int = 1

    def __post_init__(self) -> None:
        missing = [n for n in IMAGE_NAMES if n not in self.images]
        if missing:
            raise ValueError(f"SceneImages needs all of {IMAGE_NAMES}; missing {missing}")
        for name, img in self.images.items():
            if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
                raise ValueError(f"image {name!r} must be uint8 (H, W, 3), got {img.dtype} {img.shape}")


@dataclass(frozen=True)
class Point:
    """A 2-D point a pointer found for one name on one image.

    Attributes:
        image: which of the three images.
        label: the name that was asked for (e.g. ``"large gear"``).
        u: column in original-image pixels.
        v: row in original-image pixels.
    """

    image: ImageName
    label: str
    u: float
    v: float


@dataclass(frozen=True)
class ModelCall:
    """Record of one call to a model (or a cache hit), for traces and cost accounting.

    Attributes:
        backend: e.g. ``"openai"``, ``"molmo"``.
        model: the model id.
        prompt: the prompt text sent (images are referred to by name, not embedded).
        response: the raw text the model returned ("" when it failed).
        latency_s: wall time of the call, seconds (0 for cache hits).
        usage: token counts as reported by the server (``prompt_tokens``, ``completion_tokens``, ...).
        cached: served from the response cache without a request.
        error: what went wrong, when the call failed.
        finish_reason: why the server stopped (``stop``, ``length``, ``content_filter``, ...), if known.
        refusal: the model's refusal text (OpenAI's ``message.refusal``), if it refused.
    """

    backend: str
    model: str
    prompt: str
    response: str
    latency_s: float = 0.0
    usage: Mapping[str, int] = field(default_factory=dict)
    cached: bool = False
    error: str | None = None
    finish_reason: str | None = None
    refusal: str | None = None


@dataclass(frozen=True)
class Perturbation:
    """What the error model did to one asked name (written to the trace).

    Attributes:
        image: the image.
        label: the name asked for.
        what: ``moved``, ``missed``, ``confused`` (landed on ``source``), ``off image`` or ``no mask``.
        source: the part the point was drawn around (``label``, or another one when confused).
        true_uv: the wrapped pointer's point for ``label``.
        uv: the point returned, or None when dropped.
    """

    image: str
    label: str
    what: str
    source: str
    true_uv: tuple[float, float]
    uv: tuple[float, float] | None


@dataclass(frozen=True)
class PointingResult:
    """What Stage 1 returned for the three images.

    Attributes:
        points: every point found, in the order asked (image order, then name order).
        missing: (image, label) pairs the pointer could not find; recorded, not an error.
        calls: the model calls made.
        perturbed: what a pointing-error model did to each name (`skillpoint.perception.noise`).
    """

    points: tuple[Point, ...]
    missing: tuple[tuple[ImageName, str], ...] = ()
    calls: tuple[ModelCall, ...] = ()
    perturbed: tuple[Perturbation, ...] = ()


@dataclass(frozen=True)
class Marker:
    """A numbered marker drawn on one image. IDs are unique across the three images.

    Attributes:
        id: the number drawn.
        image: the image it is drawn on.
        label: the name of the thing it marks.
        u: column in pixels.
        v: row in pixels.
        kind: ``"object"`` (a part) or ``"location"`` (where parts go).
    """

    id: int
    image: ImageName
    label: str
    u: float
    v: float
    kind: MarkerKind


@dataclass(frozen=True, eq=False)
class MarkedScene:
    """The annotated images and the marker table (id -> image, label, pixel, kind).

    Attributes:
        images: the three images with markers drawn.
        markers: every marker, ordered by id.
        source: the unmarked images they were drawn on.
    """

    images: Mapping[ImageName, np.ndarray]
    markers: tuple[Marker, ...]
    source: SceneImages | None = None

    def marker(self, marker_id: int) -> Marker:
        """The marker with this id; `KeyError` naming the valid ids otherwise."""
        for m in self.markers:
            if m.id == marker_id:
                return m
        raise KeyError(f"no marker {marker_id}; markers are {[m.id for m in self.markers]}")

    def in_image(self, image: ImageName) -> tuple[Marker, ...]:
        """The markers drawn on one image."""
        return tuple(m for m in self.markers if m.image == image)

    def table(self) -> list[dict[str, Any]]:
        """The marker table as JSON-ready rows."""
        return [
            {"id": m.id, "image": m.image, "label": m.label, "u": m.u, "v": m.v, "kind": m.kind}
            for m in self.markers
        ]


@dataclass(frozen=True)
class HistoryEntry:
    """One earlier decision and its outcome, as shown to the reasoner.

    Labels (not marker ids) are recorded, because ids are re-assigned every iteration.

    Attributes:
        iteration: the iteration it happened in.
        skill: the decided skill.
        object_label: the label of the object marker it named.
        target_label: the label of the target marker it named.
        outcome: what happened.
        note: what the outcome check said.
        location: where the part it moved ended up, as the outcome check saw it (the shaft a gear
            went onto, even when the marker it was sent to was mislabelled), or None.
    """

    iteration: int
    skill: str
    object_label: str | None
    target_label: str | None
    outcome: Outcome
    note: str = ""
    location: str | None = None


@dataclass(frozen=True)
class DecisionContext:
    """Everything a reasoner needs besides the marked images.

    Attributes:
        instruction: the task in words.
        objects: names of the parts (what the pointer was asked for).
        locations: names of the places parts go.
        holding: the label of the part in the gripper, or None.
        history: earlier decisions and their outcomes, oldest first.
        spots: the locations that are free table spots (where ``place`` puts a part down, out of the
            way); the other locations are fixtures (shafts).
        under: (lower part, the part on top of it) pairs: the lower part goes onto the upper part's
            goal shaft first (a spacer ring under its gear, which the goal image hides); the
            instruction says the same in words.
    """

    instruction: str
    objects: tuple[str, ...]
    locations: tuple[str, ...]
    holding: str | None = None
    history: tuple[HistoryEntry, ...] = ()
    spots: tuple[str, ...] = ()
    under: tuple[tuple[str, str], ...] = ()


@dataclass(frozen=True)
class Decision:
    """A Stage-2 answer: the next primitive and the marker IDs it acts on.

    Attributes:
        skill: a name in `skillpoint.primitives.PRIMITIVES`.
        object_id: marker id of the part to act on, or None.
        target_id: marker id of the target location, or None.
        rationale: the model's (or rule's) explanation.
        raw: the raw model text the decision was parsed from ("" for non-model reasoners).
        calls: the model calls it took, retries included.
    """

    skill: str
    object_id: int | None
    target_id: int | None
    rationale: str = ""
    raw: str = ""
    calls: tuple[ModelCall, ...] = ()


@dataclass(frozen=True, eq=False)
class StepRecord:
    """One loop iteration, as written to the trace.

    Attributes:
        iteration: 0-based index.
        decision: what Stage 2 chose (None when it failed).
        object_label: label of the marker named by ``object_id``.
        target_label: label of the marker named by ``target_id``.
        target_world: (3,) the 3-D point moved to before the skill, or None.
        outcome: what happened.
        error: the message when the outcome is not a success.
        timings_s: stage name -> seconds.
        tokens: token counts summed over the step's model calls.
        judges: judge name -> its outcome of the skill (``success``, ``note``, ``holding``,
            ``location``): the decision judge's and every witness's (the simulator's, in simulation).
        identity: what the identity check changed in Stage 1's points (moved or dropped, and why).
    """

    iteration: int
    decision: Decision | None
    object_label: str | None
    target_label: str | None
    target_world: np.ndarray | None
    outcome: Outcome
    error: str | None = None
    timings_s: Mapping[str, float] = field(default_factory=dict)
    tokens: Mapping[str, int] = field(default_factory=dict)
    judges: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    identity: tuple[Mapping[str, Any], ...] = ()


@dataclass(frozen=True, eq=False)
class EpisodeResult:
    """The result of one run of the loop.

    Attributes:
        success: the task predicate held at the end.
        steps: every iteration's record.
        ended_by: ``"done"`` (the reasoner said so), ``"budget"`` (iteration budget spent), ``"stuck"``
            (the same invalid decision again after going back to ``init``) or ``"error"`` (a model
            server, the simulator or a skill failed; the last step says why).
        part_status: part label -> whether it ended where the goal wants it (the scorer's reading).
        judged: judge name -> whether it finds the task assembled at the end (the decision judge and
            every witness), so a run in simulation says what the robot saw beside the truth.
        scored_by: the judge ``success`` and ``part_status`` come from (``sim`` in simulation runs and
            benches, ``observed`` on a real cell).
    """

    success: bool
    steps: tuple[StepRecord, ...]
    ended_by: Literal["done", "budget", "stuck", "error"]
    part_status: Mapping[str, bool] = field(default_factory=dict)
    judged: Mapping[str, bool] = field(default_factory=dict)
    scored_by: str = ""
