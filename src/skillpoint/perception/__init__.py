"""Stage 1: pointers that find the named parts and places on the three images, and visual marking.

Pointers by name (`POINTERS`); `make_pointer` builds one and names the valid choices otherwise:

- ``oracle``: `OraclePointer(points)`, ground-truth pixels (simulator, or a scene pack's ``points``).
- ``molmo``: `MolmoPointer(MolmoConfig(model_id=...))`, local Molmo through transformers (extra ``hf``).
- ``openai``: `OpenAIPointer(OpenAIPointerConfig(vlm=VLMConfig(...), format=...))`, any
  OpenAI-compatible VLM (extra ``vlm``).

Nothing heavy is imported here: transformers and openai load inside the backend that uses them.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

from skillpoint.errors import ConfigError
from skillpoint.perception.markers import MarkerStyle, assign_markers, draw_markers, mark
from skillpoint.perception.molmo import MolmoConfig, MolmoPointer
from skillpoint.perception.openai_pointer import OpenAIPointer, OpenAIPointerConfig
from skillpoint.perception.oracle import OraclePointer
from skillpoint.perception.parsers import PARSERS, ParsedPoint, PointFormat
from skillpoint.perception.pointing import ImagePoints, Pointer, names_for_image, point_images
from skillpoint.vlm.client import VLMConfig

POINTERS: dict[str, type] = {
    "oracle": OraclePointer,
    "molmo": MolmoPointer,
    "openai": OpenAIPointer,
}


def make_pointer(name: str, **kwargs: Any) -> Pointer:
    """Build a registered pointer; its keyword arguments are the class's (see the module docstring).

    Raises:
        ConfigError: an unknown name (the message lists the valid ones).
    """
    try:
        cls = POINTERS[name]
    except KeyError:
        raise ConfigError(f"unknown pointer {name!r}; valid: {', '.join(POINTERS)}") from None
    return cls(**kwargs)


def build_pointer(
    name: str,
    *,
    points: Mapping[str, Mapping[str, Sequence[float]]] | Callable[[], Any] | None = None,
    vlm: VLMConfig | None = None,
    point_format: PointFormat = "json-1000",
    molmo_model: str | None = None,
) -> Pointer:
    """Build a pointer from command-line style options (what `skillpoint decide` and the loop use).

    Args:
        name: a key of `POINTERS`.
        points: ground truth for ``oracle`` (a point table, or a callable returning one per call).
        vlm: server and model for ``openai``.
        point_format: the pointing format of the ``openai`` pointer's model.
        molmo_model: Hub id or directory for ``molmo`` (None: the default Molmo-7B-D).

    Raises:
        ConfigError: an unknown name, or an option the pointer needs is missing.
    """
    if name == "oracle":
        if not points:
            raise ConfigError("the oracle pointer needs ground-truth points (this scene has none)")
        return make_pointer(name, points=points)
    if name == "molmo":
        return make_pointer(name, config=MolmoConfig(model_id=molmo_model) if molmo_model else MolmoConfig())
    if name == "openai":
        config = (
            OpenAIPointerConfig(vlm=vlm, format=point_format)
            if vlm
            else OpenAIPointerConfig(format=point_format)
        )
        return make_pointer(name, config=config)
    return make_pointer(name)


__all__ = [
    "PARSERS",
    "POINTERS",
    "ImagePoints",
    "MarkerStyle",
    "MolmoConfig",
    "MolmoPointer",
    "OpenAIPointer",
    "OpenAIPointerConfig",
    "OraclePointer",
    "ParsedPoint",
    "PointFormat",
    "Pointer",
    "assign_markers",
    "build_pointer",
    "draw_markers",
    "make_pointer",
    "mark",
    "names_for_image",
    "point_images",
]
