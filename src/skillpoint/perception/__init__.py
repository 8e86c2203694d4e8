"""Stage 1: pointers that find the named parts and places on the three images, and visual marking.

The pointers (built by name through `skillpoint.stages.POINTERS`):

- ``oracle``: `OraclePointer(points)`, ground-truth pixels (simulator, or a scene pack's ``points``).
- ``molmo``: `MolmoPointer(MolmoConfig(model_id=...))`, local Molmo through transformers (extra ``hf``).
- ``openai``: `OpenAIPointer(OpenAIPointerConfig(vlm=VLMConfig(...), format=...))`, any
  OpenAI-compatible VLM (extra ``vlm``).

Nothing heavy is imported here: transformers and openai load inside the backend that uses them.
"""

from __future__ import annotations

from skillpoint.perception.markers import MarkerStyle, assign_markers, draw_markers, mark
from skillpoint.perception.molmo import MolmoConfig, MolmoPointer
from skillpoint.perception.openai_pointer import OpenAIPointer, OpenAIPointerConfig
from skillpoint.perception.oracle import OraclePointer
from skillpoint.perception.parsers import PARSERS, ParsedPoint, PointFormat
from skillpoint.perception.pointing import ImagePoints, Pointer, names_for_image, point_images

__all__ = [
    "PARSERS",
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
    "draw_markers",
    "mark",
    "names_for_image",
    "point_images",
]
