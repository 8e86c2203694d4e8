"""The Stage-2 prompt and answer schema, rendered from versioned template files. Pure functions.

The template (``templates/stage2_<version>.txt``) has the paper's five parts: task context and
objective; the current visual state, referring to the numbered markers; the available primitives with
their ID parameters (generated from `skillpoint.primitives.PRIMITIVES`, so a new primitive appears by
itself); the decision logic; the output format. The history of earlier decisions and their outcomes
goes into part 2. A change to a template's wording is a new version: old results stay comparable.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from string import Template

from skillpoint.primitives import PRIMITIVES, Primitive
from skillpoint.types import IMAGE_NAMES, DecisionContext, HistoryEntry, MarkedScene, Marker
from skillpoint.vlm.messages import JsonSchema

PROMPT_VERSIONS = ("v1", "v2")
"""v1: the seed's prompt; v2 (the default): table spots for place, order dependencies, disturbances."""
_IMAGE_TITLE = {"object": "Image 1 (object)", "current": "Image 2 (current)", "goal": "Image 3 (goal)"}


@dataclass(frozen=True)
class PromptConfig:
    """What the Stage-2 prompt shows.

    Attributes:
        version: the template version.
        show_labels: write each marker's name in the marker list (the pointer knows what it pointed
            at); False leaves the model to recognise the parts from the images alone.
        show_pixels: add each marker's pixel coordinates.
    """

    version: str = "v2"
    show_labels: bool = True
    show_pixels: bool = False

    def __post_init__(self) -> None:
        if self.version not in PROMPT_VERSIONS:
            raise ValueError(f"prompt version must be one of {PROMPT_VERSIONS}, got {self.version!r}")


def load_template(kind: str, version: str) -> Template:
    """A template file of the package (``stage2`` or ``reask``)."""
    path = resources.files("skillpoint.reasoning") / "templates" / f"{kind}_{version}.txt"
    return Template(path.read_text(encoding="utf-8"))


def with_article(word: str | None) -> str:
    """The word with its indefinite article ("an object", "a location")."""
    w = word or ""
    return f"an {w}" if w[:1] in "aeiou" else f"a {w}"


def _arg_text(p: Primitive) -> str:
    parts = []
    for arg, use, kind in (
        ("object_id", p.object_id, p.object_kind),
        ("target_id", p.target_id, p.target_kind),
    ):
        if use == "required":
            parts.append(f"{arg}: required, {with_article(kind)} marker")
        elif use == "optional":
            parts.append(f"{arg}: optional, {with_article(kind)} marker or null")
        else:
            parts.append(f"{arg}: null")
    return "; ".join(parts)


def describe_primitives(primitives: Mapping[str, Primitive] = PRIMITIVES) -> str:
    """One line per primitive: signature, description and what its IDs must be."""
    return "\n".join(f"- {p.signature}: {p.description} ({_arg_text(p)})" for p in primitives.values())


def _marker_text(m: Marker, config: PromptConfig, spots: tuple[str, ...] = ()) -> str:
    kind = "location, table spot" if m.label in spots else m.kind
    text = f"[{m.id}] {m.label} ({kind})" if config.show_labels else f"[{m.id}] ({kind})"
    return text + (f" at pixel ({m.u:.0f}, {m.v:.0f})" if config.show_pixels else "")


def describe_markers(scene: MarkedScene, context: DecisionContext, config: PromptConfig) -> str:
    """The marker list per image, and what the pointer could not find on the current image."""
    lines = []
    for image in IMAGE_NAMES:
        markers = scene.in_image(image)
        listed = (
            ", ".join(_marker_text(m, config, context.spots) for m in markers) if markers else "no markers"
        )
        lines.append(f"- {_IMAGE_TITLE[image]}: {listed}.")
    seen = {m.label for m in scene.in_image("current")}
    unseen = [n for n in (*context.objects, *context.locations) if n not in seen]
    if unseen and config.show_labels:
        lines.append(f"Not marked on the current image (the pointer did not find them): {', '.join(unseen)}.")
    return "\n".join(lines)


def describe_history(history: tuple[HistoryEntry, ...]) -> str:
    """Earlier steps, oldest first (labels, since marker numbers change every step)."""
    if not history:
        return "History: this is the first step.\n"
    lines = ["History of earlier steps (oldest first):"]
    for h in history:
        args = ", ".join(a for a in (h.object_label, h.target_label) if a)
        note = f" ({h.note})" if h.note else ""
        lines.append(f"- step {h.iteration}: {h.skill}({args}) -> {h.outcome}{note}")
    return "\n".join(lines) + "\n"


def render_prompt(scene: MarkedScene, context: DecisionContext, config: PromptConfig | None = None) -> str:
    """The Stage-2 prompt text for one decision."""
    config = config or PromptConfig()
    return load_template("stage2", config.version).substitute(
        spots=", ".join(context.spots) or "none",
        instruction=context.instruction,
        objects=", ".join(context.objects),
        locations=", ".join(context.locations) or "none",
        markers=describe_markers(scene, context, config),
        holding=f"holds the {context.holding}." if context.holding else "empty.",
        history=describe_history(context.history),
        primitives=describe_primitives(),
        skill_names=" | ".join(json.dumps(n) for n in PRIMITIVES),
    )


def render_reask(error: str, config: PromptConfig | None = None) -> str:
    """The follow-up that quotes a validation error and asks again."""
    config = config or PromptConfig()
    return load_template("reask", config.version).substitute(error=error)


def decision_schema() -> JsonSchema:
    """The strict JSON schema of a Stage-2 answer (skill enum from the primitive registry).

    ``reasoning`` comes first: structured output follows the schema's order, so the model explains
    before it commits to a skill and IDs.
    """
    return JsonSchema(
        "skill_decision",
        {
            "type": "object",
            "properties": {
                "reasoning": {"type": "string"},
                "skill": {"type": "string", "enum": list(PRIMITIVES)},
                "object_id": {"type": ["integer", "null"]},
                "target_id": {"type": ["integer", "null"]},
            },
            "required": ["reasoning", "skill", "object_id", "target_id"],
            "additionalProperties": False,
        },
    )
