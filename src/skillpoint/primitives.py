"""The primitive skill vocabulary shared by the reasoners (prompt, schema, validation) and the executors.

This module is the single source of truth for which primitives exist, which marker IDs each one
takes, and how the loop carries each out: which marker it moves to, how that marker is located, its
z-offset and step budget, which part it acts on (`Primitive`). The Stage-2 prompt and JSON schema are
generated from `PRIMITIVES`, so a primitive added here appears in the prompt by itself; the loop
(`skillpoint.agent`) reads the entry and never branches on a skill's name; `skillpoint.skills` maps
each name to something that executes it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

MarkerKind = Literal["object", "location"]
"""What a marker points at: a part that can be grasped, or a place parts go to."""

ArgUse = Literal["required", "optional", "unused"]
PlaceClass = Literal["any", "spot", "fixture"]
"""Which location markers a target may be: any, a free table spot only, or a fixture (a shaft) only."""
LoopAction = Literal["skill", "done", "init"]
"""What the loop does with a decision: move near a marker and run the skill, finish, or go home."""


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
        loop: what the loop does with it (`LoopAction`).
        moves_to: the marker the robot moves to before the skill runs: ``object`` (``object_id``)
            or ``target`` (``target_id``); None for ``done`` and ``init``.
        locate: how that marker becomes a 3-D point: ``object``, the object under it (a part's hub
            top, a shaft's tip: `skillpoint.perception.locate.segment_locate`), or ``surface``, the
            surface point it marks (a free table spot: ``depth_locate``).
        part: the part the skill acts on, whose failed attempts the loop counts and varies
            (`skillpoint.retry`): ``marked`` (the object ``object_id`` names) or ``held``.
        judged_target: the judges are told the target's label (place: which spot the part went to).
        closer_look: the loop may re-locate its part from the wrist camera's close-up first
            (`skillpoint.perception.closer`).
        z_offset_m: the tool centre point is moved this far above the located point before the skill
            starts (pick: above the gear's hub top; insert: above the shaft tip, which leaves the held
            gear's bore ~3.5 cm above it; place: above the surface point).
        steps: control steps the skill runs for after the Move (demonstrations are padded to it by
            holding still). The expert needs about half of it (pick ~17, insert ~18 steps at 10 Hz);
            the rest is slack for a learned policy that is slower to converge.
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
    loop: LoopAction = "skill"
    moves_to: Literal["object", "target"] | None = None
    locate: Literal["object", "surface"] | None = None
    part: Literal["marked", "held"] | None = None
    judged_target: bool = False
    closer_look: bool = False
    z_offset_m: float | None = None
    steps: int | None = None

    def __post_init__(self) -> None:
        given = [self.moves_to, self.locate, self.part, self.z_offset_m, self.steps]
        if (None in given) if self.loop == "skill" else any(v is not None for v in given):
            raise ValueError(
                f"{self.name}: a skill names moves_to, locate, part, z_offset_m and steps; "
                "done and init name none of them"
            )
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
        moves_to="object",
        locate="object",
        part="marked",
        closer_look=True,
        z_offset_m=0.05,
        steps=32,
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
        moves_to="target",
        locate="surface",
        part="held",
        judged_target=True,
        z_offset_m=0.06,
        steps=32,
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
        moves_to="target",
        locate="object",
        part="held",
        z_offset_m=0.05,
        steps=40,
    ),
    "done": Primitive(
        name="done",
        signature="done()",
        description="Declare the assembly finished: every part is where the goal image shows it.",
        object_id="unused",
        target_id="unused",
        loop="done",
    ),
    "init": Primitive(
        name="init",
        signature="init()",
        description="Move the robot back to its start pose (use it to recover from a bad state).",
        object_id="unused",
        target_id="unused",
        loop="init",
    ),
}
