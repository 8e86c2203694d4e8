"""`RemoteRobot`: the `skillpoint.robot.Robot` protocol over the network (a `skillpoint robot serve` client).

Every call is one request on the robot channel (`skillpoint.remote.wire.Channel`); nothing of the
simulator is imported here. `connect` is the handshake: it checks the protocol version (a mismatch is
refused with both versions named), learns the robot's rates and limits and the served cell, and
starts a session with that server instance. A fault (no answer within the timeout, the connection
dropped, the server restarted) raises `RobotError` naming the robot's address and the fault; the
robot then stays unusable until the next `connect`, so a run cannot go on against a robot in an
unknown state. The goal and object images are fetched once per served episode; every other call
reads the robot afresh.
"""

from __future__ import annotations

import logging
import math
import platform
from collections.abc import Collection
from dataclasses import dataclass
from typing import Any

import numpy as np

from skillpoint import __version__
from skillpoint.cell import Cell
from skillpoint.errors import RobotError
from skillpoint.remote.link import PROTOCOL_VERSION, WATCHDOG, RobotLink, parse_address
from skillpoint.remote.wire import Channel, HeldError
from skillpoint.robot import StepResult
from skillpoint.types import CameraView, SceneImages

log = logging.getLogger(__name__)

CONTROL_TIMEOUT_S = 2.0
"""How long a hold, a stop or a status request waits (they must not hang a Ctrl-C or a stop button)."""


@dataclass(frozen=True)
class Served:
    """What the handshake says about the server and the robot it serves.

    Attributes:
        server: the server instance's id (a fresh one per start).
        started: when it started (ISO 8601).
        kind: ``sim`` for the simulated cell, else the driver's name.
        task: the served task (a simulated cell), or None.
        seed: the seed of its current episode (a simulated cell), or None.
        scene_size: the scene camera's size in pixels, or None.
        policy_size: the policy cameras' size in pixels, or None.
        privileged: the privileged channel's address, or None when it is not served.
        skillpoint: the server's skillpoint version.
    """

    server: str
    started: str
    kind: str
    task: str | None
    seed: int | None
    scene_size: int | None
    policy_size: int | None
    privileged: str | None
    skillpoint: str

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (for ``run.json``)."""
        return dict(vars(self))


class RemoteRobot:
    """A `skillpoint.robot.Robot` served by `skillpoint.remote.server.RobotServer` (module docstring).

    Args:
        link: the address and the per-request timeout (or an address, with the default timeout).
    """

    def __init__(self, link: RobotLink | str) -> None:
        link = RobotLink(link) if isinstance(link, str) else link
        if link.robot is None:
            raise RobotError("RemoteRobot needs an address (tcp://HOST:PORT)")
        self.address = link.robot
        self.timeout_s = link.robot_timeout_s
        self._channel = Channel(self.address, self.timeout_s, f"robot {self.address}")
        self.served: Served | None = None
        self.control_hz = math.nan
        self.max_delta_m = math.nan
        self.max_delta_yaw_rad = math.nan
        self.safety_events: list[dict[str, Any]] = []
        """What the server's safety layer did to this client's steps: ``{"step", "notes"}`` each."""
        self._still: dict[str, Any] = {}  # the goal and object images of the served episode
        self._still_episode: int | None = None
        self._cameras: tuple[str, ...] | None = None  # sent with every step (`select_cameras`)

    # ------------------------------------------------------------------ connection
    def connect(self) -> None:
        """The handshake (idempotent: a new session with whatever server answers at the address).

        Raises:
            RobotError: no server answers, it speaks another protocol version, or it is not a
                skillpoint robot server.
        """
        before = self._channel.server_id
        hello = self._channel.request(
            "hello", {"client": f"skillpoint {__version__} on {platform.node()}"}, handshake=True
        )
        if hello.get("protocol") != PROTOCOL_VERSION:
            raise RobotError(
                f"robot {self.address} speaks robot protocol {hello.get('protocol')} (skillpoint "
                f"{hello.get('skillpoint')}), this client {PROTOCOL_VERSION} (skillpoint {__version__}): "
                "install the same skillpoint release on both computers"
            )
        self._channel.server_id = hello["server"]
        self._channel.session = hello.get("session")
        self._channel.episode = hello.get("episode")
        self._channel.down = None
        self._still, self._still_episode = {}, None  # another server's episode 0 is not this one's
        if before is not None and before != hello["server"]:
            log.warning("robot %s: a new server answers (%s, was %s)", self.address, hello["server"], before)
        rates = hello["robot"]
        self.control_hz = float(rates["control_hz"])
        self.max_delta_m = float(rates["max_delta_m"])
        self.max_delta_yaw_rad = float(rates["max_delta_yaw_rad"])
        served = hello.get("served") or {}
        port = hello.get("privileged_port")
        self.served = Served(
            server=hello["server"],
            started=str(hello.get("started")),
            kind=str(served.get("kind", "robot")),
            task=served.get("task"),
            seed=served.get("seed"),
            scene_size=served.get("scene_size"),
            policy_size=served.get("policy_size"),
            privileged=f"tcp://{parse_address(self.address)[0]}:{port}" if port else None,
            skillpoint=str(hello.get("skillpoint")),
        )
        if hello.get("estop"):
            log.warning("robot %s: its emergency stop is engaged (%s)", self.address, hello["estop"])

    def close(self) -> None:
        """Release the robot (the server holds it) and close the connection; idempotent."""
        if self._channel.down is None and self._channel.server_id is not None:
            try:
                self._channel.request("release", timeout_s=CONTROL_TIMEOUT_S)
            except RobotError as exc:
                log.warning("%s", exc)
        self._channel.close()

    def hold(self, reason: str = "the client asked") -> bool:
        """Ask the server to hold the robot now (Ctrl-C's last word); True if it acknowledged.

        Sent on a fresh socket whatever state the channel is in, waiting at most `CONTROL_TIMEOUT_S`.
        """
        try:
            reply = self._channel.request(
                "hold", {"reason": reason}, timeout_s=CONTROL_TIMEOUT_S, handshake=True
            )
            return bool(reply)
        except RobotError as exc:
            log.warning("%s", exc)
            return False

    @property
    def server_id(self) -> str | None:
        """The server instance this robot's session is with."""
        return self._channel.server_id

    def _call(self, op: str, **args: Any) -> Any:
        if self._channel.server_id is None:
            self.connect()
        return self._channel.request(op, args)

    def take_safety_events(self) -> list[dict[str, Any]]:
        """The safety events since the last call (and forget them)."""
        events, self.safety_events = self.safety_events, []
        return events

    # ------------------------------------------------------------------ the Robot protocol
    def step(self, action: np.ndarray) -> StepResult:
        """One action through the server's safety layer; ``info["safety"]`` says what it limited.

        The reward is 0 and the episode never terminates: a served robot reports no task truth.
        """
        try:
            reply = self._call("step", **self._step_args(action))
        except HeldError as exc:
            if exc.by != WATCHDOG:  # a hold someone asked for is final for this session
                raise
            # the watchdog held the robot while this client was thinking: this client goes on, explicitly
            log.info("robot %s: resuming this session after the watchdog's hold", self.address)
            self._call("resume_session")
            reply = self._call("step", **self._step_args(action))
        notes = list(reply["safety"])
        if notes:
            self.safety_events.append({"step": int(reply["step"]), "notes": notes})
        return dict(reply["obs"]), 0.0, False, False, {"safety": notes, "step": int(reply["step"])}

    def _step_args(self, action: np.ndarray) -> dict[str, Any]:
        args: dict[str, Any] = {"action": np.asarray(action)}
        if self._cameras is not None:
            args["cameras"] = list(self._cameras)
        return args

    def select_cameras(self, cameras: Collection[str] | None) -> tuple[str, ...] | None:
        """The cameras the next steps' observations carry; sent with each step (no request of its own)."""
        previous = self._cameras
        self._cameras = None if cameras is None else tuple(cameras)
        return previous

    def policy_observation(self) -> dict[str, np.ndarray]:
        """The policy's observation now, every camera."""
        return dict(self._call("policy_observation"))

    def tcp_pose(self) -> np.ndarray:
        """(4,) measured tool-centre-point x, y, z (m) and yaw (rad)."""
        return np.asarray(self._call("tcp_pose"), np.float64)

    def gripper_opening(self) -> float:
        """Distance between the finger pads, metres."""
        return float(self._call("gripper_opening"))

    def wrench(self) -> np.ndarray:
        """(6,) wrist force (N) and torque (N m)."""
        return np.asarray(self._call("wrench"))

    def scene_images(self) -> SceneImages:
        """The three Stage-1 images (goal and object fetched once per served episode)."""
        have = self._still_episode if self._still else None
        reply = self._call("scene_images", have=have)
        if "goal" in reply:
            self._still = {k: reply[k] for k in ("goal", "object", "goal_depth")}
            self._still["goal_depth_frames"] = int(reply.get("goal_depth_frames", 1))
            self._still_episode = self._channel.episode
        return SceneImages(
            images={
                "object": self._still["object"],
                "current": reply["current"],
                "goal": self._still["goal"],
            },
            depth=reply["depth"],
            camera=reply["camera"],
            goal_depth=self._still["goal_depth"],
            goal_depth_frames=self._still["goal_depth_frames"],
        )

    def camera_view(self, camera: str, size: tuple[int, int]) -> CameraView:
        """One camera's RGB image, metric depth and model at ``size``."""
        return self._call("camera_view", camera=camera, size=tuple(size))

    def snapshot(self, size: tuple[int, int]) -> np.ndarray:
        """An RGB frame of the scene camera at ``size``."""
        return self._call("snapshot", size=tuple(size))

    def instruction(self) -> str:
        """The task in words."""
        return str(self._call("instruction"))

    def cell(self) -> Cell:
        """The served cell's geometry."""
        return self._call("cell")


def control(address: str, op: str, timeout_s: float = CONTROL_TIMEOUT_S, **args: Any) -> Any:
    """One session-free request to a robot server: ``estop``, ``resume``, ``status`` or ``hold``.

    Raises:
        RobotError: no answer within ``timeout_s``, or the server refused it.
    """
    channel = Channel(address, timeout_s, f"robot {address}")
    try:
        return channel.request(op, args, handshake=True)
    finally:
        channel.close()


def emergency_stop(address: str, by: str = "skillpoint robot stop") -> dict[str, str]:
    """Engage a server's emergency stop: it refuses every motion until `resume`."""
    return control(address, "estop", by=f"{by} on {platform.node()}")


def resume(address: str, by: str = "skillpoint robot resume") -> bool:
    """Release a server's emergency stop; True if one was engaged."""
    return bool(control(address, "resume", by=f"{by} on {platform.node()}"))
