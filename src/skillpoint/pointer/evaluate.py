"""Scoring Stage-1 pointers on held-out simulated scenes: PointBench's metric and how points go wrong.

Every pointer row is measured the same way, on the same scenes (seeds from
`skillpoint.pointer.scenes.HELD_OUT_FIRST_SEED`, which training never renders): each scene's image
sets (object, goal and one current image each) go through the row's `Pointer` with the scene's
names, and every asked name that has a ground-truth pixel is scored:

- **inside mask** (PointBench's metric): the point lies inside the name's visible mask. A missing
  point counts as outside. Names whose visible mask is under `MIN_VISIBLE_PX` (a shaft hidden by
  the gear seated on it, a part behind the gripper) are not scored here: nothing can be inside;
- **distance**: median and p90 of the distance to the true pixel, px of a 512-px-wide image (the
  unit of the pointing-error model's ``gauss 8 px``), over the points given;
- **wrong part**: the point is outside its own mask and inside another name's (of the names scored
  for inside mask: a hidden shaft's point on the gear seated on it is where it should be);
- **missing**: no point for a name that has a ground-truth pixel;
- **spurious**: a point for an asked name that has none (a part hidden under another).

The object and goal images of a scene are the same in all its image sets, so they are scored once
per scene; current images once per set. The rows beside the learned pointer are the ``oracle``
(the true pixels) under the pointing-error model (`skillpoint.perception.noise`), the conditions the
Experiment-2 tables use (``gauss 8 px``, ``mask + miss 10 %``), so the model can be checked against
a real pointer's errors.
"""

from __future__ import annotations

import math
import os
import time
from collections import defaultdict
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from skillpoint.perception.noise import NoisyPointer, PointNoise, thing_kind
from skillpoint.perception.oracle import OraclePointer
from skillpoint.perception.pointing import Pointer
from skillpoint.pointer.config import PointerEvalConfig
from skillpoint.pointer.scenes import LabelledImage, LabelledScene, render_scenes
from skillpoint.types import IMAGE_NAMES

REFERENCE_WIDTH_PX = 512
MIN_VISIBLE_PX = 20
"""A mask smaller than this (pixels of a 512-px image, scaled by area) is not scored for inside-mask."""
NOISE_ROWS = ("8", "mask+miss=0.1")
"""The pointing-error conditions measured beside the learned pointer."""

PointerFactory = Callable[[LabelledScene, int], Pointer]
"""(scene, index of its image set) -> the pointer of one row for that image set."""


@dataclass
class Tally:
    """Counts of one row on one group of images (an image kind, a variant, a kind of thing)."""

    scored: int = 0
    visible: int = 0
    inside: int = 0
    wrong: int = 0
    missing: int = 0
    absent: int = 0
    spurious: int = 0
    distances: list[float] = field(default_factory=list)

    def add(self, other: Tally) -> None:
        """Add another tally's counts to this one."""
        for name in ("scored", "visible", "inside", "wrong", "missing", "absent", "spurious"):
            setattr(self, name, getattr(self, name) + getattr(other, name))
        self.distances.extend(other.distances)

    def summary(self) -> dict[str, Any]:
        """Rates (fractions) and distances (px of a 512-px image), JSON-ready."""
        d = np.asarray(self.distances)
        return {
            "names": self.scored,
            "visible": self.visible,
            "inside_mask": self.inside / self.visible if self.visible else None,
            "median_px": float(np.median(d)) if d.size else None,
            "p90_px": float(np.percentile(d, 90)) if d.size else None,
            "wrong_part": self.wrong / self.visible if self.visible else None,
            "missing": self.missing / self.scored if self.scored else None,
            "spurious": self.spurious / self.absent if self.absent else None,
        }


def score_image(item: LabelledImage, points: Mapping[str, tuple[float, float]]) -> dict[str, Tally]:
    """Score one image's points against its labels: a `Tally` per kind of thing (``gear``, ``shaft``...)."""
    h, w = item.image.shape[:2]
    scale = REFERENCE_WIDTH_PX / w
    min_px = MIN_VISIBLE_PX / scale**2
    out: dict[str, Tally] = defaultdict(Tally)
    for name in item.names:
        tally = out[thing_kind(name)]
        uv = points.get(name)
        if name not in item.points:
            tally.absent += 1
            tally.spurious += uv is not None
            continue
        tally.scored += 1
        mask = item.masks.get(name)
        visible = mask is not None and int(mask.sum()) >= min_px
        tally.visible += visible
        if uv is None:
            tally.missing += 1
            continue
        true_u, true_v = item.points[name]
        tally.distances.append(math.hypot(uv[0] - true_u, uv[1] - true_v) * scale)
        col, row = round(uv[0]), round(uv[1])
        on_image = 0 <= row < h and 0 <= col < w
        own = on_image and mask is not None and bool(mask[row, col])
        tally.inside += visible and own
        if visible and not own and on_image:
            tally.wrong += any(bool(m[row, col]) for n, m in item.masks.items() if n != name)
    return out


@dataclass
class RowResult:
    """One pointer row: tallies by image kind, by (image kind, variant) and by (image kind, thing kind)."""

    label: str
    latency_s: list[float] = field(default_factory=list)
    first_set: list[bool] = field(default_factory=list)
    by_image: dict[str, Tally] = field(default_factory=lambda: defaultdict(Tally))
    by_variant: dict[tuple[str, str], Tally] = field(default_factory=lambda: defaultdict(Tally))
    by_thing: dict[tuple[str, str], Tally] = field(default_factory=lambda: defaultdict(Tally))

    def add(self, item: LabelledImage, tallies: Mapping[str, Tally]) -> None:
        """Add one scored image."""
        for thing, tally in tallies.items():
            self.by_image[item.kind].add(tally)
            self.by_variant[(item.kind, item.task)].add(tally)
            self.by_thing[(item.kind, thing)].add(tally)

    def to_json(self) -> dict[str, Any]:
        """Every summary, JSON-ready."""
        latency = np.asarray(self.latency_s) * 1000
        first = np.asarray(self.first_set, dtype=bool)

        def median(x: np.ndarray) -> float | None:
            return float(np.median(x)) if x.size else None

        return {
            "label": self.label,
            "image_sets": len(self.latency_s),
            "latency_ms": {
                "median": median(latency),
                "p90": float(np.percentile(latency, 90)) if latency.size else None,
                "first_set_median": median(latency[first]),
                "later_sets_median": median(latency[~first]),
            },
            "images": {k: self.by_image[k].summary() for k in IMAGE_NAMES if k in self.by_image},
            "variants": {f"{k}/{t}": v.summary() for (k, t), v in sorted(self.by_variant.items())},
            "things": {f"{k}/{t}": v.summary() for (k, t), v in sorted(self.by_thing.items())},
        }


def evaluate(scenes: Iterable[LabelledScene], rows: Mapping[str, PointerFactory]) -> list[RowResult]:
    """Point at every image set of ``scenes`` with each row's pointer and score it.

    Scenes are consumed one at a time (all rows see a scene, then it is dropped), so a long
    evaluation holds one scene's images. Each row's `RowResult.latency_s` holds the wall time of
    every `Pointer.point` call (one image set each); `RowResult.first_set` says which were a
    scene's first set (the later ones repeat its object and goal images, as loop iterations do,
    and a learned pointer's cache answers those two).
    """
    results = {label: RowResult(label) for label in rows}
    for scene in scenes:
        for i, (images, current) in enumerate(zip(scene.image_sets(), scene.currents, strict=True)):
            items = [current] if i else [scene.object, scene.goal, current]
            for label, make_pointer in rows.items():
                pointer = make_pointer(scene, i)
                start = time.perf_counter()
                found = pointer.point(images, scene.objects, scene.locations)
                results[label].latency_s.append(time.perf_counter() - start)
                results[label].first_set.append(i == 0)
                by_image: dict[str, dict[str, tuple[float, float]]] = defaultdict(dict)
                for p in found.points:
                    by_image[p.image][p.label] = (p.u, p.v)
                for item in items:
                    results[label].add(item, score_image(item, by_image[item.kind]))
    return list(results.values())


def oracle_factory(spec: str, seed: int = 0) -> PointerFactory:
    """The ``oracle`` pointer under one pointing-error condition, for `evaluate_row`.

    The true pixels are the scene's labels; the ``mask`` mode draws inside its masks. Draws are
    seeded by (``seed``, scene seed, image set), so a row repeats exactly.
    """
    noise = PointNoise.parse(spec)

    def make(scene: LabelledScene, index: int) -> Pointer:
        current = scene.currents[index]
        labelled = {"object": scene.object, "goal": scene.goal, "current": current}
        table = {kind: dict(item.points) for kind, item in labelled.items()}

        def masks(image: str, labels: Sequence[str]) -> Mapping[str, np.ndarray]:
            return labelled[image].masks

        oracle = OraclePointer(table)
        if not noise.active:
            return oracle
        draw_seed = (seed * 1_000_003 + scene.seed * 101 + index) % (2**32)
        return NoisyPointer(oracle, noise, seed=draw_seed, masks=masks if noise.mode == "mask" else None)

    return make


def noise_label(spec: str) -> str:
    """The row label of an oracle row, e.g. ``oracle + gauss 8 px``."""
    return f"oracle + {PointNoise.parse(spec).label()}"


def format_rows(rows: Sequence[RowResult], variants: bool = True) -> list[str]:
    """The printed table: per row, one line per image kind, then (indented) one per variant."""

    def pct(x: float | None) -> str:
        return "  n/a " if x is None else f"{100 * x:5.1f} %"

    def px(x: float | None) -> str:
        return " n/a" if x is None else f"{x:4.1f}"

    def line(name: str, s: Mapping[str, Any]) -> str:
        return (
            f"{name}: inside mask {pct(s['inside_mask'])} (of {s['visible']}), "
            f"median {px(s['median_px'])} px, p90 {px(s['p90_px'])} px, "
            f"wrong part {pct(s['wrong_part'])}, missing {pct(s['missing'])}, spurious {pct(s['spurious'])}"
        )

    out = []
    for row in rows:
        out.append(f"{row.label}:")
        for kind in IMAGE_NAMES:
            if kind in row.by_image:
                out.append("  " + line(kind, row.by_image[kind].summary()))
                if variants:
                    for (k, task), tally in sorted(row.by_variant.items()):
                        if k == kind:
                            out.append("      " + line(task, tally.summary()))
    return out


@dataclass(frozen=True)
class EvalReport:
    """What `evaluate_pointers` measured.

    Attributes:
        config: what was scored.
        rows: one result per pointer row (learned pointers first, then the oracle rows).
        wall_s: seconds the evaluation took (rendering included).
        load_average: the 1-minute load average before and after (timings on a shared CPU).
    """

    config: PointerEvalConfig
    rows: list[RowResult]
    wall_s: float
    load_average: tuple[float, float]

    def lines(self, variants: bool = True) -> list[str]:
        """The printed table (`format_rows`), with each row's pointing time per image set."""
        out = format_rows(self.rows, variants)
        for row in self.rows:
            summary = row.to_json()["latency_ms"]
            if summary["median"] is not None:
                line = (
                    f"{row.label}: {summary['median']:.0f} ms per image set (median; p90 "
                    f"{summary['p90']:.0f} ms) over {len(row.latency_s)} sets"
                )
                if summary["later_sets_median"] is not None:
                    line += (
                        f"; a scene's first set {summary['first_set_median']:.0f} ms, later sets "
                        f"(its object and goal images again) {summary['later_sets_median']:.0f} ms"
                    )
                out.append(line)
        out.append(
            f"load average {self.load_average[0]:.2f} before, {self.load_average[1]:.2f} after; "
            f"{self.wall_s:.0f} s in all"
        )
        return out

    def to_json(self) -> dict[str, Any]:
        """``eval.json``."""
        return {
            "config": self.config.to_dict(),
            "rows": [r.to_json() for r in self.rows],
            "wall_s": round(self.wall_s, 1),
            "load_average": list(self.load_average),
        }


def evaluate_pointers(
    config: PointerEvalConfig, pointers: Mapping[str, Pointer], progress: Callable[[str], None] | None = None
) -> EvalReport:
    """Score ``pointers`` (label -> pointer, e.g. learned pointers) and the oracle rows on held-out scenes.

    Args:
        config: the scenes and the oracle rows' pointing-error conditions.
        pointers: the rows to score besides the oracle rows, by label.
        progress: called with a line after every scene.
    """
    if config.num_threads:
        import torch

        torch.set_num_threads(config.num_threads)
    rows: dict[str, PointerFactory] = {label: _fixed(p) for label, p in pointers.items()}
    rows |= {noise_label(spec): oracle_factory(spec) for spec in config.oracle_noise}
    before = os.getloadavg()[0]
    start = time.perf_counter()

    def scenes() -> Iterable[LabelledScene]:
        for i, scene in enumerate(render_scenes(config.scene_set(), workers=config.workers), 1):
            yield scene
            if progress is not None:
                progress(f"scene {i}: {scene.task} seed {scene.seed}")

    results = evaluate(scenes(), rows)
    return EvalReport(config, results, time.perf_counter() - start, (before, os.getloadavg()[0]))


def _fixed(pointer: Pointer) -> PointerFactory:
    def make(scene: LabelledScene, index: int) -> Pointer:
        return pointer

    return make
