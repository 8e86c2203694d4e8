"""Speed of the learned pointer on this machine: one image set (object, current, goal) pointed at.

    python benchmarks/pointer_speed.py --pointer artifacts/pointer
    python benchmarks/pointer_speed.py --pointer artifacts/pointer --sizes 256,512 --threads 1,2

Times `LearnedPointer.point` exactly as the loop calls it (resize to the pointer's input size, the
frozen trunk and the head on each image not cached, peak -> pixel for every name of gear-3-stacked)
after two warm-up calls, on rendered-size random images (speed does not depend on the pixels), and
the checkpoint's load. Two cases: ``cold``, three images never seen; ``loop``, the object and goal
images seen before (their heatmaps cached, as at every iteration after the first) and a new current
image. Prints medians as a Markdown table with the load average, since
the CPU may be shared.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numpy as np
import torch

from skillpoint.perception.learned_pointer import load_learned_pointer
from skillpoint.policy.pretrained import build_pretrained_trunk
from skillpoint.types import IMAGE_NAMES, SceneImages

OBJECTS = ("small gear", "medium gear", "large gear", "spacer ring")
LOCATIONS = ("left shaft", "middle shaft", "right shaft", "table spot A", "table spot B")


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--pointer", required=True, help="the checkpoint directory")
    parser.add_argument("--sizes", default="256,512", help="scene image sides to time, px")
    parser.add_argument("--threads", default="1,2", help="torch CPU thread counts to time")
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args()

    start = time.perf_counter()
    pointer = load_learned_pointer(args.pointer, build_pretrained_trunk)
    load_s = time.perf_counter() - start
    rng = np.random.default_rng(0)
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores ({platform.processor() or '?'})")
    print(f"checkpoint load (trunk built from its package + head): {load_s:.2f} s")
    print(f"input size {pointer.config.input_size} px, {len(pointer.config.names)} names\n")
    print("| scene image | threads | image set | per image set, median | p90 |")
    print("|---|---|---|---|---|")
    for size in (int(s) for s in args.sizes.split(",")):
        fixed = {n: rng.integers(0, 256, (size, size, 3), dtype=np.uint8) for n in ("object", "goal")}
        for threads in (int(t) for t in args.threads.split(",")):
            torch.set_num_threads(threads)
            for case in ("cold", "loop"):
                times = []
                for i in range(args.repeats + 2):  # two warm-up calls
                    # cold: three images never seen; loop: the task's object and goal images again
                    # (their heatmaps cached), a new current image, as at every loop iteration
                    new = {n: rng.integers(0, 256, (size, size, 3), dtype=np.uint8) for n in IMAGE_NAMES}
                    images = SceneImages(
                        images=new if case == "cold" else {**fixed, "current": new["current"]}
                    )
                    t = time.perf_counter()
                    pointer.point(images, OBJECTS, LOCATIONS)
                    if i >= 2:
                        times.append(time.perf_counter() - t)
                p90 = sorted(times)[int(0.9 * (len(times) - 1))]
                print(
                    f"| {size} px | {threads} | {case} | {1000 * statistics.median(times):.0f} ms "
                    f"| {1000 * p90:.0f} ms |"
                )
    print(f"\nload average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
