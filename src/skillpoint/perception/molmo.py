"""The ``molmo`` pointer: a local Molmo model through Hugging Face transformers (extra ``hf``).

Molmo is trained on single images, so it is asked one image and one name at a time ("Point to the
{name}."). Two families load differently:

- Molmo v1 (``allenai/Molmo-7B-D-0924``, the paper's pointer): the model repository's own code
  (``trust_remote_code=True``), ``processor.process(...)`` and ``model.generate_from_batch(...)``;
  answers ``<point x=.. y=..>`` in percent.
- Molmo2 (``allenai/Molmo2-8B``): native in transformers >= 5 (``AutoModelForImageTextToText``), the
  processor's chat template and ``model.generate``; answers ``<points coords=..>`` on 0-1000.

Weights are the user's: ``model_id`` is a Hub id or a local directory. One model instance serves
all three images, so generation is serialised with a lock (the three image threads still overlap
their pre- and post-processing).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from skillpoint.errors import ConfigError, PointParseError, import_optional
from skillpoint.perception.parsers import parse_molmo, parse_molmo2
from skillpoint.perception.pointing import ImagePoints, point_images
from skillpoint.types import ImageName, ModelCall, PointingResult, SceneImages

MolmoVariant = Literal["auto", "molmo", "molmo2"]
DType = Literal["auto", "float32", "bfloat16", "float16"]


@dataclass(frozen=True)
class MolmoConfig:
    """Which Molmo to run and how.

    Attributes:
        model_id: Hub id or local directory.
        variant: ``molmo`` (v1, remote code), ``molmo2`` (native), or ``auto`` (from the config's
            ``model_type``).
        device: ``auto`` (CUDA when available), ``cpu``, ``cuda``, ``cuda:1``, ...
        dtype: weights dtype; ``auto`` is bfloat16 on CUDA and float32 on the CPU.
        max_new_tokens: generation budget per question.
        prompt: the question, with ``{name}`` for the thing to point at.
        trust_remote_code: allow the v1 repository's code to run (v1 cannot load without it).
        local_files_only: never reach the Hub (weights must be in the local cache or directory).
    """

    model_id: str = "allenai/Molmo-7B-D-0924"
    variant: MolmoVariant = "auto"
    device: str = "auto"
    dtype: DType = "auto"
    max_new_tokens: int = 200
    prompt: str = "Point to the {name}."
    trust_remote_code: bool = True
    local_files_only: bool = False

    def __post_init__(self) -> None:
        if self.variant not in ("auto", "molmo", "molmo2"):
            raise ConfigError(f"variant must be auto|molmo|molmo2, got {self.variant!r}")
        if self.dtype not in ("auto", "float32", "bfloat16", "float16"):
            raise ConfigError(f"dtype must be auto|float32|bfloat16|float16, got {self.dtype!r}")
        if self.max_new_tokens <= 0:
            raise ConfigError(f"max_new_tokens must be positive, got {self.max_new_tokens}")
        if "{name}" not in self.prompt:
            raise ConfigError("prompt must contain {name}")


def detect_variant(model_id: str, local_files_only: bool = False) -> Literal["molmo", "molmo2"]:
    """Molmo v1 or Molmo2, from the checkpoint's ``model_type`` (no model code runs).

    Raises:
        ConfigError: the checkpoint cannot be read or is not a Molmo.
    """
    transformers = import_optional("transformers", "hf")
    try:
        config, _ = transformers.PretrainedConfig.get_config_dict(model_id, local_files_only=local_files_only)
    except (OSError, ValueError) as exc:
        raise ConfigError(
            f"cannot read the config of {model_id!r} ({exc}); give a local Molmo directory or a Hub id"
        ) from None
    model_type = str(config.get("model_type", ""))
    if model_type.startswith("molmo2"):
        return "molmo2"
    if model_type.startswith("molmo"):
        return "molmo"
    raise ConfigError(f"{model_id!r} is a {model_type or 'unknown'} model, not a Molmo; set --pointer-model")


class MolmoPointer:
    """Points from a local Molmo.

    Args:
        config: the model and generation settings.
        model: an already loaded model to use instead of loading ``config.model_id``.
        processor: its processor (give both or neither).
    """

    name = "molmo"

    def __init__(
        self, config: MolmoConfig | None = None, *, model: Any = None, processor: Any = None
    ) -> None:
        if (model is None) != (processor is None):
            raise ConfigError("give both a model and its processor, or neither")
        self.config = config or MolmoConfig()
        self._model = model
        self._processor = processor
        self._variant: Literal["molmo", "molmo2"] | None = (
            None if self.config.variant == "auto" else self.config.variant
        )
        self._load_lock = threading.Lock()
        self._generate_lock = threading.Lock()

    @property
    def variant(self) -> Literal["molmo", "molmo2"]:
        """The Molmo family in use (read from the checkpoint on first use when ``auto``)."""
        if self._variant is None:
            self._variant = detect_variant(self.config.model_id, self.config.local_files_only)
        return self._variant

    def load(self) -> tuple[Any, Any]:
        """Load (once) and return ``(model, processor)``."""
        with self._load_lock:
            if self._model is None:
                self._model, self._processor = self._load()
            return self._model, self._processor

    def _load(self) -> tuple[Any, Any]:
        transformers = import_optional("transformers", "hf")
        import torch

        cfg = self.config
        device = ("cuda" if torch.cuda.is_available() else "cpu") if cfg.device == "auto" else cfg.device
        if cfg.dtype == "auto":
            dtype = torch.bfloat16 if device.startswith("cuda") else torch.float32
        else:
            dtype = getattr(torch, cfg.dtype)
        common = {"local_files_only": cfg.local_files_only}
        if self.variant == "molmo" and not cfg.trust_remote_code:
            raise ConfigError("Molmo v1 runs its repository's code: set trust_remote_code=True to load it")
        remote = {"trust_remote_code": True} if self.variant == "molmo" else {}
        try:
            processor = transformers.AutoProcessor.from_pretrained(cfg.model_id, **common, **remote)
            model_cls = (
                transformers.AutoModelForCausalLM
                if self.variant == "molmo"
                else transformers.AutoModelForImageTextToText
            )
            model = model_cls.from_pretrained(cfg.model_id, dtype=dtype, **common, **remote)
        except OSError as exc:
            raise ConfigError(
                f"cannot load {cfg.model_id!r} ({exc}); download it first (huggingface-cli download "
                f"{cfg.model_id}) or pass a local directory"
            ) from None
        return model.to(device).eval(), processor

    def point(self, images: SceneImages, objects: Sequence[str], locations: Sequence[str]) -> PointingResult:
        """Ask Molmo for each name on each image (see `skillpoint.perception.Pointer`)."""
        self.load()
        return point_images(images, objects, locations, self._point_image)

    def ask(self, pixels: np.ndarray, prompt: str) -> tuple[str, dict[str, int]]:
        """One question about one image: the decoded answer and its token counts."""
        import torch
        from PIL import Image

        model, processor = self.load()
        picture = Image.fromarray(pixels)
        if self.variant == "molmo":
            inputs = processor.process(images=[picture], text=prompt)
            inputs = {k: v.to(model.device).unsqueeze(0) for k, v in inputs.items()}
        else:
            messages = [
                {
                    "role": "user",
                    "content": [{"type": "image", "image": picture}, {"type": "text", "text": prompt}],
                }
            ]
            inputs = processor.apply_chat_template(
                messages, tokenize=True, add_generation_prompt=True, return_tensors="pt", return_dict=True
            )
            inputs = {k: v.to(model.device) if hasattr(v, "to") else v for k, v in inputs.items()}
        n_in = int(inputs["input_ids"].shape[1])
        with self._generate_lock, torch.inference_mode():
            if self.variant == "molmo":
                transformers = import_optional("transformers", "hf")
                gen = transformers.GenerationConfig(
                    max_new_tokens=self.config.max_new_tokens, stop_strings="<|endoftext|>"
                )
                out = model.generate_from_batch(inputs, gen, tokenizer=processor.tokenizer)
            else:
                out = model.generate(**inputs, max_new_tokens=self.config.max_new_tokens, do_sample=False)
        new_tokens = out[0, n_in:]
        text = processor.tokenizer.decode(new_tokens, skip_special_tokens=True)
        usage = {"prompt_tokens": n_in, "completion_tokens": int(new_tokens.shape[0])}
        usage["total_tokens"] = usage["prompt_tokens"] + usage["completion_tokens"]
        return text, usage

    def _point_image(self, image: ImageName, pixels: np.ndarray, names: tuple[str, ...]) -> ImagePoints:
        height, width = pixels.shape[:2]
        found: dict[str, list[tuple[float, float]]] = {}
        calls: list[ModelCall] = []
        for name in names:
            prompt = self.config.prompt.format(name=name)
            start = time.monotonic()
            text, usage = self.ask(pixels, prompt)
            # generation stops at the end-of-text token, or when the budget is spent (as a server says)
            spent = usage["completion_tokens"] >= self.config.max_new_tokens
            calls.append(
                ModelCall(
                    backend="molmo",
                    model=self.config.model_id,
                    prompt=f"<image:{image}>\n{prompt}",
                    response=text,
                    latency_s=time.monotonic() - start,
                    usage=usage,
                    finish_reason="length" if spent else "stop",
                )
            )
            try:
                parsed = (
                    parse_molmo(text, width, height)
                    if self.variant == "molmo"
                    else parse_molmo2(text, [(width, height)])
                )
            except PointParseError:
                continue  # Molmo says so in words when it cannot find the thing
            found[name] = [(p.u, p.v) for p in parsed]
        return ImagePoints(found=found, calls=tuple(calls))
