"""The primitive skill vocabulary shared by the reasoners (prompt, schema, validation) and the executors.

This module is the single source of truth for which primitives exist and which marker IDs each one
takes. The Stage-2 prompt and JSON schema are generated from `PRIMITIVES`, so a primitive added here
appears in the prompt by itself; `skillpoint.skills` maps each name to something that executes it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

MarkerKind = Literal["object", "location"]
"""What a marker points at: a part that can be grasped, or a place parts go to."""

ArgUse = Literal["required", "optional", "unused"]
PlaceClass = Literal["any", "spot", "fixture"]
"""Which location markers a target may be: any, a free table spot only, or a fixture (a shaft) only."""


@dataclass(frozen=True)
class Primitive:
    """One primitive skill and the marker IDs it takes.

    Attributes:
        name: the skill name the reasoner answers with.
        signature: how the prompt writes it, e.g. ``pick(object_id)``.
        description: one sentence for the prompt.
        object_id: whether ``object_id`` must be given, may be given, or must be null.
        target_id: likewise for ``target_id``.
        object_kind: the kind of marker ``object_id`` must name (when given).
        target_kind: the kind of marker ``target_id`` must name (when given).
        needs_empty_gripper: the skill only makes sense with nothing held (pick).
        needs_held_object: the skill only makes sense while holding something (place, insert).
        target_place: which location markers ``target_id`` may name when the task has table spots:
            ``spot`` (place: a free table spot), ``fixture`` (insert: a shaft), or ``any``.
    """

    name: str
    signature: str
    description: str
    object_id: ArgUse
    target_id: ArgUse
    object_kind: MarkerKind | None = None
    target_kind: MarkerKind | None = None
    needs_empty_gripper: bool = False
    needs_held_object: bool = False
    target_place: PlaceClass = "any"

    def __post_init__(self) -> None:
        for arg, kind in (("object_id", self.object_kind), ("target_id", self.target_kind)):
            use = getattr(self, arg)
            if use not in ("required", "optional", "unused"):
                raise ValueError(f"{self.name}.{arg} must be required|optional|unused, got {use!r}")
            if use != "unused" and kind is None:
                raise ValueError(f"{self.name}.{arg} is {use} but has no marker kind")


PRIMITIVES: dict[str, Primitive] = {
    "pick": Primitive(
        name="pick",
        signature="pick(object_id)",
        description="Grasp the part marked object_id and lift it. The gripper must be empty.",
        object_id="required",
        target_id="unused",
        object_kind="object",
        needs_empty_gripper=True,
    ),
    "place": Primitive(
        name="place",
        signature="place(target_id)",
        description=(
            "Put the part currently held down at the location marked target_id and release it (no "
            "insertion); where the task has free table spots, target_id must be one of them."
        ),
        object_id="optional",
        target_id="required",
        object_kind="object",
        target_kind="location",
        needs_held_object=True,
        target_place="spot",
    ),
    "insert": Primitive(
        name="insert",
        signature="insert(target_id)",
        description=(
            "Insert the part currently held onto the shaft or hole marked target_id until it is seated, "
            "then release it (not onto a table spot)."
        ),
        object_id="optional",
        target_id="required",
        object_kind="object",
        target_kind="location",
        needs_held_object=True,
        target_place="fixture",
    ),
    "done": Primitive(
        name="done",
        signature="done()",
        description="Declare the assembly finished: every part is where the goal image shows it.",
        object_id="unused",
        target_id="unused",
    ),
    "init": Primitive(
        name="init",
        signature="init()",
        description="Move the robot back to its start pose (use it to recover from a bad state).",
        object_id="unused",
        target_id="unused",
    ),
}
