"""One OpenAI-compatible VLM client: chat with images, JSON-schema output, retries, a response cache.

Nothing here imports ``openai`` at import time; `VLMClient` imports it on its first request.
"""

from skillpoint.vlm.cache import CACHE_MODES, CacheMode, ResponseCache
from skillpoint.vlm.client import VLMClient, VLMConfig, VLMReply
from skillpoint.vlm.jsontext import extract_json_object, find_json_objects, find_json_values
from skillpoint.vlm.messages import EncodedImage, JsonSchema, Turn, encode_png, render_text
from skillpoint.vlm.profiles import ModelProfile, is_reasoning_model, profile_for
from skillpoint.vlm.secrets import scrub

__all__ = [
    "CACHE_MODES",
    "CacheMode",
    "EncodedImage",
    "JsonSchema",
    "ModelProfile",
    "ResponseCache",
    "Turn",
    "VLMClient",
    "VLMConfig",
    "VLMReply",
    "encode_png",
    "extract_json_object",
    "find_json_objects",
    "find_json_values",
    "is_reasoning_model",
    "profile_for",
    "render_text",
    "scrub",
]
