"""Robot servers for tests, on real sockets and free ports of 127.0.0.1.

`start_sim_server` runs ``python -m skillpoint robot serve --sim ...`` in a subprocess (so it can be
killed, stopped or restarted like a real server) and waits until it answers; `thread_server` serves
any `Robot` (the toy cell of `tests/mocks/cell_robot.py`, which is not the simulator) in a thread.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from skillpoint.errors import RobotError
from skillpoint.remote.client import control
from skillpoint.remote.safety import SafetyConfig
from skillpoint.remote.server import RobotServer, ServeConfig

START_TIMEOUT_S = 90.0


def free_ports(n: int = 2) -> list[int]:
    """``n`` distinct ports nobody listens on now."""
    socks = []
    try:
        for _ in range(n):
            s = socket.socket()
            s.bind(("127.0.0.1", 0))
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


@dataclass
class SimServer:
    """A `skillpoint robot serve --sim` subprocess."""

    address: str
    privileged: str | None
    proc: subprocess.Popen
    args: list[str]
    log: Path
    restarts: list[SimServer] = field(default_factory=list)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def status(self, timeout_s: float = 30.0) -> dict:
        """The server's status; the wait is long because a loaded machine may schedule it late."""
        return control(self.address, "status", timeout_s=timeout_s)

    def signal(self, sig: int) -> None:
        """Send ``sig`` to the server (by its pid); SIGKILL and SIGTERM wait until it is gone."""
        os.kill(self.proc.pid, sig)
        if sig in (signal.SIGKILL, signal.SIGTERM):
            self.proc.wait(timeout=30)

    def stop(self) -> None:
        """Terminate it (and a stopped one) if it still runs."""
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.proc.pid, signal.SIGCONT)
                os.kill(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.kill(self.proc.pid, signal.SIGKILL)
                self.proc.wait(timeout=30)
        for again in self.restarts:
            again.stop()

    def restart(self) -> SimServer:
        """Kill this server and start the same one on the same addresses (a new server instance)."""
        if self.proc.poll() is None:
            self.signal(signal.SIGKILL)
        again = _launch(self.args, self.address, self.privileged, self.log.with_suffix(".again.log"))
        self.restarts.append(again)
        return again

    def log_text(self) -> str:
        return self.log.read_text() if self.log.is_file() else ""


def _launch(args: list[str], address: str, privileged: str | None, log: Path) -> SimServer:
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    with open(log, "w") as out:
        proc = subprocess.Popen(args, stdout=out, stderr=subprocess.STDOUT, env=env)
    server = SimServer(address, privileged, proc, args, log)
    deadline = time.monotonic() + START_TIMEOUT_S
    while True:
        if proc.poll() is not None:
            raise RuntimeError(f"the robot server exited ({proc.returncode}):\n{server.log_text()}")
        try:
            server.status(timeout_s=0.5)
            return server
        except RobotError:
            if time.monotonic() > deadline:
                server.stop()
                raise RuntimeError(f"the robot server did not answer:\n{server.log_text()}") from None


def start_sim_server(
    task: str = "gear-1",
    seed: int = 3,
    scene_size: int = 128,
    policy_size: int = 96,
    privileged: bool = True,
    extra: tuple[str, ...] = (),
) -> SimServer:
    """Serve the simulated ``task`` at ``seed`` in a subprocess, on two free ports; wait until it answers."""
    robot_port, privileged_port = free_ports(2)
    address = f"tcp://127.0.0.1:{robot_port}"
    paddress = f"tcp://127.0.0.1:{privileged_port}"
    args = [
        sys.executable,
        "-m",
        "skillpoint",
        "robot",
        "serve",
        "--sim",
        "--task",
        task,
        "--seed",
        str(seed),
    ]
    args += ["--scene-size", str(scene_size), "--policy-size", str(policy_size), "--address", address]
    args += ["--privileged-address", paddress, *(() if privileged else ("--no-privileged",)), *extra]
    log = Path(tempfile.mkstemp(prefix="robot-serve-", suffix=".log")[1])
    return _launch(args, address, paddress if privileged else None, log)


@contextlib.contextmanager
def sim_server(**kwargs) -> Iterator[SimServer]:
    """`start_sim_server` as a context: the server (and any restart of it) is stopped afterwards."""
    server = start_sim_server(**kwargs)
    try:
        yield server
    finally:
        server.stop()


@contextlib.contextmanager
def thread_server(
    robot,
    safety: SafetyConfig | None = None,
    privileged=None,
    served: dict | None = None,
    ports: list[int] | None = None,
) -> Iterator[RobotServer]:
    """Serve ``robot`` (any `Robot`) in a thread on ``ports`` (default: free ones); stopped afterwards."""
    robot_port, privileged_port = ports or free_ports(2)
    config = ServeConfig(
        address=f"tcp://127.0.0.1:{robot_port}",
        privileged_address=f"tcp://127.0.0.1:{privileged_port}",
        privileged=privileged is not None,
        safety=safety or SafetyConfig(),
    )
    server = RobotServer(robot, config, privileged, served)
    stop, ready = threading.Event(), threading.Event()
    thread = threading.Thread(target=server.serve, args=(stop, ready.set), daemon=True)
    thread.start()
    assert ready.wait(10), "the robot server did not start"
    try:
        yield server
    finally:
        stop.set()
        thread.join(10)
