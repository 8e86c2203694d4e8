"""A pointing-error model that wraps any pointer: how a real pointing VLM misses.

On PointBench the best open pointer puts about 70 % of its points inside the target's mask, and
inside the mask a point can land anywhere on the part. `PointNoise` models that, on top of whatever
the wrapped pointer returned (usually the ``oracle``'s ground truth):

- ``gaussian``: each point moves by N(0, std) pixels in u and in v (std given for a 512-px image and
  scaled with the image width, so a close-up view gets the same error in pixels of its size);
- ``mask``: each point is redrawn uniformly inside the visible mask of the part it names (what
  "inside the mask" accuracy means), from the simulator's segmentation;
- ``miss_rate``: a name is not found at all (the point is dropped and recorded as missing);
- ``confusion_rate``: the point lands on another thing of the same kind, with that thing's position
  error: another gear for a gear, another shaft for a shaft, another table spot for a table spot. A
  thing's kind is its name's noun (`thing_kind`), so kinds never mix: a shaft is never confused with
  a table spot, nor a gear with the spacer ring, which is its own kind; a thing with no other of its
  kind in the image (the spacer ring) is never confused.

It is a baseline condition, not a model: its `PointNoise.label` goes into every table, trace and
``run.json``. Draws come from a generator seeded by the episode seed and the call index, so an
episode repeats exactly.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from skillpoint.errors import ConfigError
from skillpoint.perception.pointing import Pointer, inside
from skillpoint.types import ImageName, Perturbation, Point, PointingResult, SceneImages

NoiseMode = Literal["off", "gaussian", "mask"]
NOISE_MODES: tuple[NoiseMode, ...] = ("off", "gaussian", "mask")
REFERENCE_WIDTH_PX = 512
"""``std_px`` is given for an image this wide (the default scene camera: about 1 mm per pixel)."""

MaskFn = Callable[[ImageName | str, Sequence[str]], Mapping[str, np.ndarray]]
"""(image name, labels) -> label -> (H, W) bool visible mask (the simulator's segmentation)."""


def thing_kind(label: str) -> str:
    """The kind of thing a pointer name stands for: its noun, the last word of the name.

    A last word that only tells one of several apart (a letter or a number: ``table spot A``,
    ``bolt 2``) is dropped first. So ``small gear`` -> ``gear``, ``left shaft`` -> ``shaft``,
    ``table spot A`` -> ``spot``, and ``spacer ring`` -> ``ring``, a kind of its own.
    """
    words = label.lower().split()
    if len(words) > 1 and (len(words[-1]) == 1 or words[-1].isdigit()):
        words = words[:-1]
    return words[-1] if words else ""


@dataclass(frozen=True)
class PointNoise:
    """The pointing-error condition of a run.

    Attributes:
        mode: off | gaussian | mask.
        std_px: Gaussian std per axis, pixels of a 512-px-wide image (gaussian mode).
        miss_rate: probability that a name is not found.
        confusion_rate: probability that a point lands on another thing of the same kind
            (`thing_kind`: a gear for a gear, a shaft for a shaft, a table spot for a table spot).
    """

    mode: NoiseMode = "off"
    std_px: float = 0.0
    miss_rate: float = 0.0
    confusion_rate: float = 0.0

    def __post_init__(self) -> None:
        if self.mode not in NOISE_MODES:
            raise ConfigError(f"point noise mode must be one of {', '.join(NOISE_MODES)}, got {self.mode!r}")
        if not (0.0 <= self.std_px <= 200.0 and math.isfinite(self.std_px)):
            raise ConfigError(f"point noise std must be in [0, 200] px, got {self.std_px}")
        for name in ("miss_rate", "confusion_rate"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ConfigError(f"{name} must be in [0, 1], got {value}")
        if self.mode == "gaussian" and self.std_px == 0.0:
            object.__setattr__(self, "mode", "off")

    @property
    def active(self) -> bool:
        """Whether it changes anything."""
        return self.mode != "off" or self.miss_rate > 0 or self.confusion_rate > 0

    @classmethod
    def parse(cls, spec: str) -> PointNoise:
        """Read a condition, e.g. ``perfect``, ``8``, ``mask+miss=0.1``, ``8+confusion=0.05``.

        ``perfect``, a Gaussian std in px (``8``) or ``mask``, each optionally followed by
        ``+miss=R`` and ``+confusion=R``.

        Raises:
            ConfigError: anything else (the message shows the syntax).
        """
        parts = [p.strip() for p in spec.strip().lower().split("+") if p.strip()]
        syntax = "perfect | <std px> | mask, then optionally +miss=R +confusion=R (e.g. mask+miss=0.1)"
        if not parts:
            raise ConfigError(f"empty point noise; write {syntax}")
        head, rest = parts[0], parts[1:]
        kwargs: dict[str, Any] = {}
        if head in ("perfect", "off", "none", "0"):
            kwargs["mode"] = "off"
        elif head == "mask":
            kwargs["mode"] = "mask"
        else:
            try:
                kwargs.update(mode="gaussian", std_px=float(head.removesuffix("px")))
            except ValueError:
                raise ConfigError(f"unknown point noise {spec!r}; write {syntax}") from None
        for item in rest:
            match = re.fullmatch(r"(miss|confusion)=([0-9.]+)", item)
            if match is None:
                raise ConfigError(f"unknown point noise part {item!r} in {spec!r}; write {syntax}")
            kwargs[f"{match.group(1)}_rate"] = float(match.group(2))
        return cls(**kwargs)

    def label(self, true_points: bool = True) -> str:
        """How tables and traces name the condition, e.g. ``gauss 8 px``, ``mask + miss 10%``.

        Args:
            true_points: whether the pointer underneath gives the true pixels (the ``oracle``). With
                no Gaussian or mask error, the oracle's points are ``perfect points`` (``true points``
                under miss or confusion); any other pointer's are its own, with ``no added error``
                (``own points`` under miss or confusion): a learned or VLM pointer is not perfect.
                Under ``mask`` any other pointer's points are redrawn in the simulator's masks, which
                the label says (``mask (simulator masks)``).
        """
        off = "perfect points" if true_points else "no added error"
        # mask redraws the pixel inside the simulator's true mask: over a pointer of its own that reads
        # the simulator, and the label says so (the oracle's points are the simulator's anyway)
        mask = "mask" if true_points else "mask (simulator masks)"
        head = {"off": off, "gaussian": f"gauss {self.std_px:g} px", "mask": mask}[self.mode]
        extra = [f"miss {self.miss_rate:.0%}"] if self.miss_rate else []
        extra += [f"confusion {self.confusion_rate:.0%}"] if self.confusion_rate else []
        if extra and self.mode == "off":
            head = "true points" if true_points else "own points"
        return " + ".join([head, *extra])

    def spec(self) -> str:
        """The `parse` form of this condition."""
        head = {"off": "perfect", "gaussian": f"{self.std_px:g}", "mask": "mask"}[self.mode]
        extra = [f"miss={self.miss_rate:g}"] if self.miss_rate else []
        extra += [f"confusion={self.confusion_rate:g}"] if self.confusion_rate else []
        return "+".join([head, *extra])


@dataclass
class NoisyPointer:
    """Any `Pointer` with the pointing-error model applied to what it returns.

    Args:
        inner: the wrapped pointer (e.g. the ``oracle``).
        noise: the error model.
        seed: the episode seed; call ``k`` of `point` draws from ``default_rng([seed, k])``.
        masks: the visible masks, required by the ``mask`` mode.
    """

    inner: Pointer
    noise: PointNoise
    seed: int = 0
    masks: MaskFn | None = None
    calls: int = field(default=0, init=False)
    name: str = field(default="noisy", init=False)

    def __post_init__(self) -> None:
        if self.noise.mode == "mask" and self.masks is None:
            raise ConfigError(
                "the 'mask' point noise draws inside the parts' visible masks, which only the simulator "
                "or a scene pack with masks.npz has; use a Gaussian std instead, e.g. --point-noise 8"
            )

    def point(self, images: SceneImages, objects: Sequence[str], locations: Sequence[str]) -> PointingResult:
        """The wrapped pointer's points with the error model applied (see the module docstring)."""
        result = self.inner.point(images, objects, locations)
        rng = np.random.default_rng([self.seed, self.calls])
        self.calls += 1
        kept: list[Point] = []
        missing = list(result.missing)
        perturbed: list[Perturbation] = []
        by_image: dict[str, dict[str, Point]] = {}
        for p in result.points:
            by_image.setdefault(p.image, {})[p.label] = p
        objs, locs = set(objects), set(locations)
        mask_cache: dict[str, Mapping[str, np.ndarray]] = {}
        for p in result.points:
            height, width = images.images[p.image].shape[:2]
            true_uv = (p.u, p.v)
            if rng.random() < self.noise.miss_rate:
                missing.append((p.image, p.label))
                perturbed.append(Perturbation(p.image, p.label, "missed", p.label, true_uv, None))
                continue
            source = by_image[p.image][p.label]
            what = "moved"
            if rng.random() < self.noise.confusion_rate:
                names = objs if p.label in objs else locs  # a part for a part, a place for a place
                kind = thing_kind(p.label)  # and of its own kind among them
                others = sorted(
                    lbl
                    for lbl in by_image[p.image]
                    if lbl in names and lbl != p.label and thing_kind(lbl) == kind
                )
                if others:
                    source = by_image[p.image][others[int(rng.integers(len(others)))]]
                    what = "confused"
            uv = self._draw(rng, images, p.image, source, width, mask_cache, objects, locations)
            if uv is None:
                missing.append((p.image, p.label))
                perturbed.append(Perturbation(p.image, p.label, "no mask", source.label, true_uv, None))
                continue
            if not inside(uv[0], uv[1], width, height):
                missing.append((p.image, p.label))
                perturbed.append(Perturbation(p.image, p.label, "off image", source.label, true_uv, None))
                continue
            kept.append(Point(p.image, p.label, uv[0], uv[1]))
            perturbed.append(Perturbation(p.image, p.label, what, source.label, true_uv, uv))
        return PointingResult(
            points=tuple(kept),
            missing=tuple(missing),
            calls=result.calls,
            perturbed=tuple(perturbed),
        )

    def _draw(
        self,
        rng: np.random.Generator,
        images: SceneImages,
        image: ImageName,
        source: Point,
        width: int,
        mask_cache: dict[str, Mapping[str, np.ndarray]],
        objects: Sequence[str],
        locations: Sequence[str],
    ) -> tuple[float, float] | None:
        noise = self.noise
        if noise.mode == "gaussian":
            std = noise.std_px * width / REFERENCE_WIDTH_PX
            du, dv = rng.normal(0.0, std, 2)
            return (source.u + float(du), source.v + float(dv))
        if noise.mode == "mask":
            assert self.masks is not None
            if image not in mask_cache:
                mask_cache[image] = self.masks(image, (*objects, *locations))
            mask = mask_cache[image].get(source.label)
            if mask is None or not mask.any():
                return None
            rows, cols = np.nonzero(mask)
            k = int(rng.integers(len(rows)))
            # uniform inside the pixel as well, so the point is not always a pixel centre
            return (float(cols[k] + rng.uniform(-0.5, 0.5)), float(rows[k] + rng.uniform(-0.5, 0.5)))
        return (source.u, source.v)
