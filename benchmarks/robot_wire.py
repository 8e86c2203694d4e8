"""What the wire costs: a step and a look at the cell through `skillpoint robot serve`, against in process.

    python benchmarks/robot_wire.py --repeats 200

Serves the simulated cell (gear-3, 512-px scene camera, three 96-px policy cameras) with
``skillpoint robot serve --sim`` in a subprocess on 127.0.0.1 and times, with the same env built
here for the in-process numbers:

- ``step + policy observation``: one control step and the observation it returns (3 x 96 px RGB,
  pose, opening, wrench): `RemoteRobot.step` against `GearAssemblyEnv.step`;
- ``scene images``: after a step, the Stage-1 images with the current 512-px RGB and its float32
  depth (the goal and object images cross once per episode): `RemoteRobot.scene_images` against
  `GearAssemblyEnv.scene_images`;
- ``tcp pose``: the smallest call, the bare round trip.

Prints median and p95 (ms) of each, in process and through the wire, and the wire's overhead
(targets: <= 5 ms over in process for the step at the median, <= 30 ms for the scene images).
The two processes share the machine's cores: on a loaded machine the overhead includes waiting.
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable

import numpy as np
from rich.console import Console
from rich.table import Table

from skillpoint.errors import RobotError
from skillpoint.remote.client import RemoteRobot, control
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv

TARGETS_MS = {"step + policy observation": 5.0, "scene images": 30.0}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _percentiles(samples: list[float]) -> tuple[float, float]:
    a = np.asarray(samples) * 1000
    return float(np.median(a)), float(np.percentile(a, 95))


def _timed(fn: Callable[[], object], before: Callable[[], object] | None, repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        if before is not None:
            before()
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return out


def _actions() -> Callable[[], np.ndarray]:
    """Small back-and-forth moves (the gripper stays in its workspace whatever the count)."""
    k = [0]

    def next_action() -> np.ndarray:
        k[0] += 1
        a = np.zeros(5, np.float32)
        a[0] = 0.25 if k[0] % 2 else -0.25
        a[4] = -1.0
        return a

    return next_action


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=200)
    parser.add_argument("--scene-size", type=int, default=512)
    parser.add_argument("--policy-size", type=int, default=96)
    args = parser.parse_args()
    scene, policy = args.scene_size, args.policy_size

    port, privileged = _free_port(), _free_port()
    address = f"tcp://127.0.0.1:{port}"
    serve = [sys.executable, "-m", "skillpoint", "robot", "serve", "--sim", "--task", "gear-3"]
    serve += ["--scene-size", str(scene), "--policy-size", str(policy), "--address", address]
    serve += ["--privileged-address", f"tcp://127.0.0.1:{privileged}"]
    server = subprocess.Popen(
        serve, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=dict(os.environ)
    )
    try:
        deadline = time.monotonic() + 120
        while True:
            try:
                control(address, "status", timeout_s=0.5)
                break
            except RobotError:
                if server.poll() is not None or time.monotonic() > deadline:
                    raise SystemExit(f"the robot server did not start ({server.returncode})") from None

        env = GearAssemblyEnv(
            EnvConfig(task="gear-3", scene_size=(scene, scene), policy_size=(policy, policy))
        )
        env.reset(seed=0)
        robot = RemoteRobot(address)
        robot.connect()
        results: dict[str, dict[str, list[float]]] = {}
        for where, r in (("in process", env), ("wire", robot)):
            act = _actions()
            r.scene_images()  # the goal and object images, once per episode
            for _ in range(5):  # warm up
                r.step(act())
            results.setdefault("step + policy observation", {})[where] = _timed(
                lambda r=r, act=act: r.step(act()), None, args.repeats
            )
            results.setdefault("scene images", {})[where] = _timed(
                r.scene_images, lambda r=r, act=act: r.step(act()), max(20, args.repeats // 5)
            )
            results.setdefault("tcp pose", {})[where] = _timed(r.tcp_pose, None, args.repeats)
        robot.close()
        env.close()
    finally:
        os.kill(server.pid, signal.SIGTERM)
        server.wait(timeout=30)

    table = Table(
        title=f"robot wire, 127.0.0.1, gear-3, scene {scene} px, policy 3 x {policy} px "
        f"({args.repeats} steps; {os.cpu_count()} CPUs)"
    )
    for head in (
        "call",
        "in process median",
        "in process p95",
        "wire median",
        "wire p95",
        "overhead median",
        "overhead p95",
        "target (median)",
    ):
        table.add_column(head, justify="right" if head != "call" else "left")
    for call, by in results.items():
        here, wire = _percentiles(by["in process"]), _percentiles(by["wire"])
        target = TARGETS_MS.get(call)
        table.add_row(
            call,
            f"{here[0]:.2f}",
            f"{here[1]:.2f}",
            f"{wire[0]:.2f}",
            f"{wire[1]:.2f}",
            f"{wire[0] - here[0]:+.2f}",
            f"{wire[1] - here[1]:+.2f}",
            "-"
            if target is None
            else f"<= {target:g} ({'met' if wire[0] - here[0] <= target else 'missed'})",
        )
    Console().print(table)
    print("times in ms")


if __name__ == "__main__":
    main()
