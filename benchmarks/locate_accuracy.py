"""How far from the part is the point Move goes to, for each pointing-error condition and locate?

    python benchmarks/locate_accuracy.py --seeds 50

On held-out gear-3 scenes (seeds from 100000, the 512-px scene camera), Stage 1 is the ``oracle``
pointer with the pointing-error model; every current-image marker of a part or a shaft is located
three ways and compared with the true 3-D point (a gear's hub top, a shaft's tip):

- ``depth``: the marker pixel back-projected through the depth image (the seed's locate);
- ``segment, one marker``: the object nearest the marker in the depth image's height map, each
  marker on its own;
- ``segment, joint``: the default: all markers of a kind matched to the objects jointly.

Prints, per condition, the median and 90th-percentile horizontal error and the share of markers
located more than 4 mm off (an insert from >= 4 mm off leaves the gear on the shaft tip).
"""

from __future__ import annotations

import argparse

import numpy as np
from rich.console import Console
from rich.table import Table

from skillpoint.perception import mark
from skillpoint.perception.locate import depth_locate, segment_locate
from skillpoint.perception.noise import NoisyPointer, PointNoise
from skillpoint.perception.oracle import OraclePointer
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv
from skillpoint.sim.oracle import SimTruth
from skillpoint.skills.evaluate import HELD_OUT_SEED
from skillpoint.types import MarkedScene

CONDITIONS = ("perfect", "4", "8", "16", "mask", "mask+miss=0.1")


def measure(seeds: int, conditions: tuple[str, ...]) -> dict[tuple[str, str, str], list[float]]:
    env = GearAssemblyEnv(EnvConfig(task="gear-3", render_policy_cameras=False))
    truth = SimTruth(env)
    errors: dict[tuple[str, str, str], list[float]] = {}
    try:
        for seed in range(HELD_OUT_SEED, HELD_OUT_SEED + seeds):
            env.reset(seed=seed)
            images = env.scene_images()
            objects, places = env.object_labels(), env.location_labels()
            for condition in conditions:
                noise = PointNoise.parse(condition)
                oracle = OraclePointer(truth.ground_truth_points)
                pointer = NoisyPointer(oracle, noise, seed, truth.part_masks)
                scene = mark(images, pointer.point(images, objects, places), objects, places)
                joint, single, depth = segment_locate(), segment_locate(), depth_locate()
                for marker in scene.in_image("current"):
                    kind = "gear" if marker.kind == "object" else "shaft"
                    alone = MarkedScene(scene.images, (marker,), source=images)
                    true = truth.true_point(marker.label)
                    for name, point in (
                        ("depth", depth(marker, scene)),
                        ("segment, one marker", single(marker, alone)),
                        ("segment, joint", joint(marker, scene)),
                    ):
                        err = float(np.linalg.norm(point[:2] - true[:2])) * 1000
                        errors.setdefault((condition, kind, name), []).append(err)
    finally:
        env.close()
    return errors


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=50)
    parser.add_argument("--conditions", nargs="*", default=list(CONDITIONS))
    args = parser.parse_args()
    errors = measure(args.seeds, tuple(args.conditions))
    for kind in ("gear", "shaft"):
        table = Table(title=f"{kind} markers, {args.seeds} scenes: horizontal error of the located point")
        table.add_column("pointing error")
        for name in ("depth", "segment, one marker", "segment, joint"):
            table.add_column(f"{name}: median / p90 mm, > 4 mm")
        for condition in args.conditions:
            cells = []
            for name in ("depth", "segment, one marker", "segment, joint"):
                e = np.array(errors[(condition, kind, name)])
                median, p90 = np.median(e), np.percentile(e, 90)
                cells.append(f"{median:.1f} / {p90:.1f}, {(e > 4).mean():.1%} of {len(e)}")
            table.add_row(PointNoise.parse(condition).label(), *cells)
        Console().print(table)


if __name__ == "__main__":
    main()
