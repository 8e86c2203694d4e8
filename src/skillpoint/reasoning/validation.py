"""Checking a Stage-2 answer against the primitive registry and the marker table. Pure functions.

A decision is valid when its skill is a registered primitive, every ID it needs is given, every ID it
gives is a marker on the CURRENT image of the kind the primitive wants (the robot acts in the current
scene), IDs a primitive does not take are null, and the gripper state allows the skill (pick needs an
empty gripper; place and insert need a held part). Error messages are written to be sent back to the
model verbatim.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from skillpoint.errors import ModelOutputError
from skillpoint.primitives import PRIMITIVES
from skillpoint.reasoning.prompt import with_article
from skillpoint.types import Decision, MarkedScene, ModelCall
from skillpoint.vlm.jsontext import find_json_objects, no_object_message


def _current_table(scene: MarkedScene) -> str:
    markers = scene.in_image("current")
    if not markers:
        return "there are no markers on the current image"
    return "current-image markers: " + ", ".join(f"{m.id} ({m.label}, {m.kind})" for m in markers)


def check_decision(
    skill: str,
    object_id: int | None,
    target_id: int | None,
    scene: MarkedScene,
    holding: str | None,
    spots: tuple[str, ...] = (),
) -> list[str]:
    """Everything wrong with a decision (empty when it is valid).

    Args:
        skill: the primitive's name.
        object_id: the object marker id, or None.
        target_id: the target marker id, or None.
        scene: the marker table the ids refer to.
        holding: the label of the part in the gripper, or None.
        spots: the location labels that are free table spots; when there are some, ``place`` must
            target one of them and ``insert`` must not.
    """
    primitive = PRIMITIVES.get(skill)
    if primitive is None:
        return [f"skill {skill!r} is not a primitive; valid: {', '.join(PRIMITIVES)}"]
    errors = []
    current = {m.id: m for m in scene.in_image("current")}
    for arg, value, use, kind in (
        ("object_id", object_id, primitive.object_id, primitive.object_kind),
        ("target_id", target_id, primitive.target_id, primitive.target_kind),
    ):
        if value is None:
            if use == "required":
                errors.append(
                    f"{primitive.signature} needs {arg} ({with_article(kind)} marker on the current image)"
                )
            continue
        if use == "unused":
            errors.append(f"{primitive.signature} takes no {arg}; give null")
            continue
        marker = current.get(value)
        if marker is None:
            where = "another image" if any(m.id == value for m in scene.markers) else "no image"
            errors.append(
                f"{arg} {value} is not a marker on the current image (it is on {where}); "
                + _current_table(scene)
            )
        elif marker.kind != kind:
            errors.append(
                f"{arg} {value} marks {marker.label!r}, {with_article(marker.kind)}; "
                f"{skill} needs {with_article(kind)} marker for {arg}"
            )
        elif arg == "target_id" and spots and primitive.target_place != "any":
            is_spot = marker.label in spots
            if primitive.target_place == "spot" and not is_spot:
                errors.append(
                    f"target_id {value} marks {marker.label!r}, a fixture; {skill} puts a part down on a "
                    f"free table spot ({', '.join(spots)}): give a spot marker, or insert it there"
                )
            elif primitive.target_place == "fixture" and is_spot:
                errors.append(
                    f"target_id {value} marks {marker.label!r}, a table spot; {skill} needs a fixture "
                    "(a shaft): give its marker, or place the part on the spot"
                )
    if primitive.needs_empty_gripper and holding is not None:
        errors.append(
            f"the gripper holds the {holding}; {skill} needs an empty gripper (insert or place it first)"
        )
    if primitive.needs_held_object and holding is None:
        errors.append(f"the gripper is empty; {skill} needs a held part (pick one first)")
    return errors


def _as_id(value: Any, arg: str) -> int | None:
    """A marker id from JSON: an integer, an integral float or a digit string; None for null."""
    if value is None:
        return None
    if isinstance(value, bool):
        raise ModelOutputError(f"{arg} must be an integer marker number or null, got {value!r}")
    if isinstance(value, int):
        return value
    if isinstance(value, float) and value.is_integer():
        return int(value)
    if isinstance(value, str) and value.strip().lstrip("#").isdigit() and len(value) < 12:
        return int(value.strip().lstrip("#"))
    raise ModelOutputError(f"{arg} must be an integer marker number or null, got {value!r}")


def decision_from_payload(
    payload: Mapping[str, Any],
    scene: MarkedScene,
    holding: str | None,
    raw: str = "",
    calls: tuple[ModelCall, ...] = (),
    spots: tuple[str, ...] = (),
) -> Decision:
    """A validated `Decision` from a decoded JSON answer.

    Raises:
        ModelOutputError: the answer is invalid; the message lists every problem.
    """
    skill = payload.get("skill")
    if not isinstance(skill, str):
        raise ModelOutputError(f'the answer needs "skill" (one of {", ".join(PRIMITIVES)}), got {skill!r}')
    skill = skill.strip().lower()
    object_id = _as_id(payload.get("object_id"), "object_id")
    target_id = _as_id(payload.get("target_id"), "target_id")
    errors = check_decision(skill, object_id, target_id, scene, holding, spots)
    if errors:
        raise ModelOutputError("; ".join(errors))
    reasoning = payload.get("reasoning")
    return Decision(
        skill=skill,
        object_id=object_id,
        target_id=target_id,
        rationale=reasoning if isinstance(reasoning, str) else "",
        raw=raw,
        calls=calls,
    )


def parse_decision(
    text: str,
    scene: MarkedScene,
    holding: str | None,
    calls: tuple[ModelCall, ...] = (),
    spots: tuple[str, ...] = (),
) -> Decision:
    """A validated `Decision` from a model's reply text (JSON, possibly fenced or inside prose).

    Every top-level JSON object in the reply is a candidate (a model may write an example, or a
    placeholder, before its answer): the ones that validate win, and of those the last, since an
    answer comes after its examples.

    Raises:
        ModelOutputError: empty, no JSON object, or no valid decision; the message says exactly why
            (for several objects, what is wrong with the last one).
    """
    objects = find_json_objects(text)
    if not objects:
        raise ModelOutputError(no_object_message(text))
    errors: list[str] = []
    for payload in reversed(objects):
        try:
            return decision_from_payload(payload, scene, holding, raw=text, calls=calls, spots=spots)
        except ModelOutputError as exc:
            errors.append(str(exc))
    if len(objects) == 1:
        raise ModelOutputError(errors[0])
    raise ModelOutputError(
        f"none of the {len(objects)} JSON objects in the reply is a valid decision; the last one: {errors[0]}"
    )
