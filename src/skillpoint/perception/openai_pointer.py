"""The ``openai`` pointer: any OpenAI-compatible VLM asked for points (OpenAI, vLLM, Ollama).

How it asks depends on the model's native pointing format:
    ``json-1000`` / ``json-pixel`` (GPT and other general VLMs): one request per image for all names,
        with a strict JSON schema ``{"points": [{"label", "x", "y"}]}`` (null x/y: not visible).
    ``qwen2.5`` / ``qwen3``: one request per image for all names, in Qwen's grounding phrasing, answered
        as ``[{"point_2d": [x, y], "label": ...}]``.
    ``molmo`` / ``molmo2`` (Molmo served by vLLM): one request per image and name, "Point to the {name}.".

A reply that holds no point (the model refused, was cut off before the first point, or said it sees
nothing) leaves its names missing, and its `ModelCall` keeps the refusal and finish reason; a JSON list
cut off at the token limit keeps the points before the cut. Transport failures raise
`BackendUnavailableError` (a server that is down is an error, not a missing part).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from skillpoint.errors import ConfigError, PointParseError
from skillpoint.perception.parsers import (
    PARSERS,
    QWEN25_MAX_PIXELS,
    QWEN25_MIN_PIXELS,
    ParsedPoint,
    PointFormat,
    parse_qwen25,
)
from skillpoint.perception.pointing import ImagePoints, normalise_label, point_images
from skillpoint.types import ImageName, ModelCall, PointingResult, SceneImages
from skillpoint.vlm import JsonSchema, Turn, VLMClient, VLMConfig, encode_png

_DESCRIBE = {
    "object": "an image of the parts alone on a neutral background",
    "current": "the robot work cell as it is now",
    "goal": "the robot work cell as it should look when the assembly is finished",
}


@dataclass(frozen=True)
class OpenAIPointerConfig:
    """How to ask an OpenAI-compatible VLM for points.

    Attributes:
        vlm: the server and model.
        format: the pointing format the model speaks (see the module docstring).
        molmo_prompt: the per-name prompt for the Molmo formats.
        qwen_min_pixels: Qwen2.5-VL's ``min_pixels`` on the server (to map its pixels back).
        qwen_max_pixels: Qwen2.5-VL's ``max_pixels`` on the server.
        max_workers: images pointed at concurrently.
    """

    vlm: VLMConfig = field(default_factory=lambda: VLMConfig(model="gpt-4.1"))
    format: PointFormat = "json-1000"
    molmo_prompt: str = "Point to the {name}."
    qwen_min_pixels: int = QWEN25_MIN_PIXELS
    qwen_max_pixels: int = QWEN25_MAX_PIXELS
    max_workers: int = 3

    def __post_init__(self) -> None:
        if self.format not in PARSERS:
            raise ConfigError(f"format must be one of {list(PARSERS)}, got {self.format!r}")
        if "{name}" not in self.molmo_prompt:
            raise ConfigError("molmo_prompt must contain {name}")
        if self.max_workers < 1:
            raise ConfigError(f"max_workers must be >= 1, got {self.max_workers}")


def points_schema(names: Sequence[str]) -> JsonSchema:
    """The strict schema of a JSON-format pointing answer for these names."""
    point = {
        "type": "object",
        "properties": {
            "label": {"type": "string", "enum": list(names)},
            "x": {"type": ["number", "null"]},
            "y": {"type": ["number", "null"]},
        },
        "required": ["label", "x", "y"],
        "additionalProperties": False,
    }
    return JsonSchema(
        "points",
        {
            "type": "object",
            "properties": {"points": {"type": "array", "items": point}},
            "required": ["points"],
            "additionalProperties": False,
        },
    )


def json_prompt(image: ImageName, names: Sequence[str], width: int, height: int, scale: str) -> str:
    """The question for the JSON formats."""
    coords = (
        f"x and y are pixel coordinates of this {width}x{height} image (x from the left edge, y from the top)"
        if scale == "pixel"
        else "x and y are on a 0-1000 scale of the image width and height (0,0 is the top-left corner, "
        "1000,1000 the bottom-right)"
    )
    return (
        f"This image shows {_DESCRIBE[image]}. Find each of these and give one point at its centre: "
        f"{json.dumps(list(names))}. {coords}. Give x and y as null for anything you cannot see. "
        'Answer in JSON: {"points": [{"label": ..., "x": ..., "y": ...}]}.'
    )


def qwen_prompt(names: Sequence[str]) -> str:
    """The question for the Qwen formats (their grounding phrasing)."""
    return (
        f"Locate each of these in the image: {json.dumps(list(names))}. Output their center point "
        'coordinates in JSON format: [{"point_2d": [x, y], "label": "<name>"}]. '
        "Leave out anything that is not visible."
    )


def assign_labels(
    points: Sequence[ParsedPoint], names: Sequence[str]
) -> dict[str, list[tuple[float, float]]]:
    """Match the labels a model wrote to the names asked (case and spacing ignored).

    Points with no label go to the only name when one was asked; other unmatched labels are dropped.
    """
    by_norm = {normalise_label(n): n for n in names}
    found: dict[str, list[tuple[float, float]]] = {}
    for p in points:
        name = by_norm.get(normalise_label(p.label)) if p.label else (names[0] if len(names) == 1 else None)
        if name is not None:
            found.setdefault(name, []).append((p.u, p.v))
    return found


class OpenAIPointer:
    """Points from an OpenAI-compatible VLM.

    Args:
        config: server, model and format.
        client: an existing client to share (its config wins over ``config.vlm``).
        sample: the response-cache sample index of its requests (a bench's trial index).
    """

    name = "openai"

    def __init__(
        self, config: OpenAIPointerConfig | None = None, client: VLMClient | None = None, sample: int = 0
    ) -> None:
        self.config = config or OpenAIPointerConfig()
        self.client = client or VLMClient(self.config.vlm, backend="openai")
        self.sample = sample

    def point(self, images: SceneImages, objects: Sequence[str], locations: Sequence[str]) -> PointingResult:
        """Ask the model, one image per thread (see `skillpoint.perception.Pointer`)."""
        return point_images(images, objects, locations, self._point_image, self.config.max_workers)

    def _parse(self, text: str, width: int, height: int) -> list[ParsedPoint]:
        if self.config.format == "qwen2.5":
            return parse_qwen25(text, width, height, self.config.qwen_min_pixels, self.config.qwen_max_pixels)
        return PARSERS[self.config.format](text, width, height)

    def _point_image(self, image: ImageName, pixels: np.ndarray, names: tuple[str, ...]) -> ImagePoints:
        height, width = pixels.shape[:2]
        picture = encode_png(image, pixels)
        fmt = self.config.format
        calls: list[ModelCall] = []
        found: dict[str, list[tuple[float, float]]] = {}

        def ask(prompt: str, schema: JsonSchema | None, asked: Sequence[str]) -> None:
            reply = self.client.complete([Turn.user(picture, prompt)], schema=schema, sample=self.sample)
            calls.append(reply.call)
            try:
                parsed = self._parse(reply.text, width, height)
            except PointParseError:
                return  # the model found none of them: recorded as missing
            for name, uvs in assign_labels(parsed, asked).items():
                found.setdefault(name, []).extend(uvs)

        if fmt in ("molmo", "molmo2"):
            for name in names:
                ask(self.config.molmo_prompt.format(name=name), None, [name])
        elif fmt in ("qwen2.5", "qwen3"):
            ask(qwen_prompt(names), None, names)
        else:
            scale = "pixel" if fmt == "json-pixel" else "1000"
            ask(json_prompt(image, names, width, height, scale), points_schema(names), names)
        return ImagePoints(found=found, calls=tuple(calls))
