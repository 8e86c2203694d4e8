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

Prints median and p95 (ms) of each, in process and through the wire (interleaved, one call of each
in turn, so both see the same load), the wire's time over in process (targets: <= 5 ms for the step
at the median, <= 30 ms for the scene images), and the wire's own cost: each round trip minus the
server's time on the robot (PNG/zlib/msgpack both ways, the socket, the queue). The two processes
share the machine's cores: on a loaded machine the difference over in process is noisy; the wire's
own cost is the steadier number.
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
from skillpoint.remote.wire import pack, unpack
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv

TARGETS_MS = {"step + policy observation": 5.0, "scene images": 30.0}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _percentiles(samples: list[float]) -> tuple[float, float]:
    a = np.asarray(samples) * 1000
    return float(np.median(a)), float(np.percentile(a, 95))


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


def _codec_cpu(env: GearAssemblyEnv, repeats: int) -> dict[str, tuple[float, float, float]]:
    """CPU ms (medians) to encode a reply (server) and decode it (client), and its KiB (load-free)."""
    images = env.scene_images()
    replies = {
        "step + policy observation": {"obs": env.policy_observation(), "safety": [], "step": 1},
        "scene images": {"current": images.images["current"], "depth": images.depth, "camera": images.camera},
        "tcp pose": env.tcp_pose(),
    }
    out = {}
    for call, reply in replies.items():
        enc, dec = [], []
        for _ in range(max(20, repeats // 4)):
            t = time.thread_time()
            data = pack({"ok": True, "result": reply})
            enc.append(time.thread_time() - t)
            t = time.thread_time()
            unpack(data)
            dec.append(time.thread_time() - t)
        out[call] = (float(np.median(enc)) * 1000, float(np.median(dec)) * 1000, len(data) / 1024)
    return out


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
        here_act, wire_act = _actions(), _actions()
        for r, act in ((env, here_act), (robot, wire_act)):
            r.scene_images()  # the goal and object images, once per episode
            for _ in range(5):  # warm up
                r.step(act())
        calls = {
            "step + policy observation": (lambda r, act: r.step(act()), None, args.repeats),
            "scene images": (
                lambda r, act: r.scene_images(),
                lambda r, act: r.step(act()),
                max(20, args.repeats // 5),
            ),
            "tcp pose": (lambda r, act: r.tcp_pose(), None, args.repeats),
        }
        results: dict[str, dict[str, list[float]]] = {}
        for call, (fn, before, n) in calls.items():
            got = results[call] = {"in process": [], "wire": [], "server": []}
            for _ in range(n):  # interleaved, so both see the same load on the machine
                for where, r, act in (("in process", env, here_act), ("wire", robot, wire_act)):
                    if before is not None:
                        before(r, act)
                    t = time.perf_counter()
                    fn(r, act)
                    got[where].append(time.perf_counter() - t)
                got["server"].append(float(robot._channel.took_s or 0.0))
        codec = _codec_cpu(env, args.repeats)
        robot.close()
        env.close()
    finally:
        os.kill(server.pid, signal.SIGTERM)
        server.wait(timeout=30)

    table = Table(
        title=f"robot wire, 127.0.0.1, gear-3: scene {scene} px RGB + depth, policy 3 x {policy} px; ms "
        f"({args.repeats} steps, interleaved; {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f})"
    )
    heads = (
        "call",
        "in process median",
        "in process p95",
        "wire median",
        "wire p95",
        "over in process median",
        "over in process p95",
        "wire's own median",
        "wire's own p95",
        "codec CPU enc + dec",
        "KiB",
        "target (median over)",
    )
    for head in heads:
        table.add_column(head, justify="left" if head == "call" else "right")
    for call, by in results.items():
        here, wire = _percentiles(by["in process"]), _percentiles(by["wire"])
        own = _percentiles([w - s for w, s in zip(by["wire"], by["server"], strict=True)])
        target = TARGETS_MS.get(call)
        over = wire[0] - here[0]
        table.add_row(
            call,
            *(f"{v:.2f}" for v in (*here, *wire)),
            f"{over:+.2f}",
            f"{wire[1] - here[1]:+.2f}",
            *(f"{v:.2f}" for v in own),
            f"{codec[call][0]:.2f} + {codec[call][1]:.2f}",
            f"{codec[call][2]:.1f}",
            "-" if target is None else f"<= {target:g} ({'met' if over <= target else 'missed'})",
        )
    Console(width=200).print(table)
    print(
        "over in process: the wire's time minus the same call in this process; wire's own: the round trip "
        "minus the server's time on the robot (codec + transport + queueing); codec CPU: the CPU time "
        "(not wall) to encode a reply on the server and decode it on the client, which no load inflates"
    )


if __name__ == "__main__":
    main()
