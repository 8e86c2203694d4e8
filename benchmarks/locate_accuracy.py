"""How far from the part is the point Move goes to, per camera, pointing-error condition and locate?

    python benchmarks/locate_accuracy.py --seeds 50
    python benchmarks/locate_accuracy.py --seeds 20 --camera ideal --camera d435 --camera d435:2,0.3
    python benchmarks/locate_accuracy.py --seeds 20 --split test ...   # the sealed seeds, final tables

On gear-3 scenes the pointer and skills never trained on (development seeds from 100000 by default,
`skillpoint.seeds`; the 512-px scene camera), Stage 1 is the ``oracle``
pointer with the pointing-error model; every current-image marker of a part or a shaft is located
three ways and compared with the true 3-D point (a gear's hub top, a shaft's tip):

- ``depth``: the marker pixel back-projected through the depth image (the seed's locate);
- ``segment, one marker``: the object nearest the marker in the depth image's height map, each
  marker on its own;
- ``segment, joint``: the default: all markers of a kind matched to the objects jointly.

A camera is ``PROFILE`` or ``PROFILE:MM,DEG`` (a calibration error, `skillpoint.sensor`). The images
are what the loop captures: with camera noise, the depth fused from the loop's frames
(`skillpoint.agent.NOISY_DEPTH_FRAMES`; ``--frames``), the camera registered against the cell's table
and fixtures (`skillpoint.perception.calibration`), as `AssemblyAgent` does.

Prints, per camera and condition, the median and 90th-percentile horizontal error, the median height
error (absolute, and signed: the bias), and the share of markers located more than 4 mm off
horizontally (an insert from >= 4 mm off leaves the gear on the shaft tip).
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np
from rich.console import Console
from rich.table import Table

from skillpoint.agent import NOISY_DEPTH_FRAMES
from skillpoint.perception import mark
from skillpoint.perception.calibration import register_camera
from skillpoint.perception.fusion import capture
from skillpoint.perception.locate import depth_locate, segment_locate
from skillpoint.perception.noise import NoisyPointer, PointNoise
from skillpoint.perception.oracle import OraclePointer
from skillpoint.seeds import DEV_SEED, check_range, start_of
from skillpoint.sensor import CameraSetup
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv
from skillpoint.sim.oracle import SimTruth
from skillpoint.types import MarkedScene

CONDITIONS = ("perfect", "4", "8", "16", "mask", "mask+miss=0.1")
LOCATES = ("depth", "segment, one marker", "segment, joint")


def parse_camera(text: str) -> CameraSetup:
    """``d435`` or ``d435:2,0.3``."""
    name, _, calib = text.partition(":")
    return CameraSetup.parse(name, calib or None)


def measure(
    seeds: int,
    conditions: tuple[str, ...],
    camera: CameraSetup,
    frames: int | None = None,
    first_seed: int = DEV_SEED,
) -> dict[tuple[str, str, str], list[tuple[float, float]]]:
    """(condition, gear|shaft, locate) -> (horizontal, vertical) errors in mm, one per marker."""
    env = GearAssemblyEnv(EnvConfig(task="gear-3", render_policy_cameras=False, camera=camera))
    truth = SimTruth(env)
    n_frames = frames or (1 if camera.noise.exact else NOISY_DEPTH_FRAMES)
    errors: dict[tuple[str, str, str], list[tuple[float, float]]] = {}
    try:
        for seed in range(first_seed, first_seed + seeds):
            env.reset(seed=seed)
            cell = env.cell()
            images = capture(env, n_frames)
            fix = register_camera(images.depth, images.camera, cell, images.depth_frames)
            images = dataclasses.replace(images, camera=fix.apply(images.camera))
            objects, places = env.object_labels(), env.location_labels()
            for condition in conditions:
                noise = PointNoise.parse(condition)
                oracle = OraclePointer(truth.ground_truth_points)
                pointer = NoisyPointer(oracle, noise, seed, truth.part_masks)
                scene = mark(images, pointer.point(images, objects, places), objects, places)
                joint, single = segment_locate(cell=cell), segment_locate(cell=cell)
                depth = depth_locate()
                for marker in scene.in_image("current"):
                    kind = "gear" if marker.kind == "object" else "shaft"
                    alone = MarkedScene(scene.images, (marker,), source=images)
                    true = truth.true_point(marker.label)
                    for name, locate, where in (
                        ("depth", depth, scene),
                        ("segment, one marker", single, alone),
                        ("segment, joint", joint, scene),
                    ):
                        point = locate(marker, where)
                        xy = float(np.linalg.norm(point[:2] - true[:2])) * 1000
                        errors.setdefault((condition, kind, name), []).append(
                            (xy, (point[2] - true[2]) * 1000)
                        )
    finally:
        env.close()
    return errors


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=50)
    parser.add_argument("--conditions", nargs="*", default=None)
    parser.add_argument("--camera", action="append", default=None, help="PROFILE or PROFILE:MM,DEG")
    parser.add_argument("--frames", type=int, default=None, help="depth frames fused (default: the loop's)")
    parser.add_argument("--split", choices=("dev", "test"), default="dev", help="skillpoint.seeds split")
    parser.add_argument("--first-seed", type=int, default=None, help="seed of the first scene (in --split)")
    args = parser.parse_args()
    args.first_seed = start_of(args.split) if args.first_seed is None else args.first_seed
    check_range(args.first_seed, args.seeds, args.split)
    cameras = args.camera or ["ideal"]
    conditions = tuple(args.conditions or (CONDITIONS if cameras == ["ideal"] else ("perfect", "8")))
    for text in cameras:
        camera = parse_camera(text)
        errors = measure(args.seeds, conditions, camera, args.frames, args.first_seed)
        for kind in ("gear", "shaft"):
            title = (
                f"camera {camera.label()}, {kind} markers, {args.split} seeds {args.first_seed}-"
                f"{args.first_seed + args.seeds - 1}: error of the located point"
            )
            table = Table(title=title)
            table.add_column("pointing error")
            for name in LOCATES:
                table.add_column(f"{name}: xy median / p90 mm, |z| median (bias) mm, xy > 4 mm")
            for condition in conditions:
                cells = []
                for name in LOCATES:
                    e = np.array(errors[(condition, kind, name)])
                    xy, z = e[:, 0], e[:, 1]
                    cells.append(
                        f"{np.median(xy):.1f} / {np.percentile(xy, 90):.1f}, "
                        f"{np.median(np.abs(z)):.1f} ({np.median(z):+.1f}), "
                        f"{(xy > 4).mean():.1%} of {len(xy)}"
                    )
                table.add_row(PointNoise.parse(condition).label(), *cells)
            Console().print(table)


if __name__ == "__main__":
    main()
