"""Where a served robot is, and how long to wait for it: `RobotLink` (the ``--robot`` options)."""

from __future__ import annotations

import re
from dataclasses import dataclass

from skillpoint.errors import ConfigError

PROTOCOL_VERSION = 2
"""The wire protocol's version; the handshake refuses a client and a server that differ.

2: ``step`` carries the policy cameras its observation must hold (`Robot.select_cameras`)."""

WATCHDOG = "watchdog"
"""Who held a session whose hold its client resumes by itself (`RobotServer`'s ``resume_session``): the
server's watchdog, which holds whenever a client thinks longer than its limit between two motions."""

_ADDRESS = re.compile(r"^tcp://(?P<host>[^\s:/]+|\[[0-9a-fA-F:]+\]):(?P<port>\d{1,5})$")


def parse_address(address: str) -> tuple[str, int]:
    """``tcp://HOST:PORT`` -> (host, port).

    Raises:
        ConfigError: anything else (the message shows the form).
    """
    match = _ADDRESS.match(address.strip())
    port = int(match.group("port")) if match else 0
    if match is None or not 0 < port < 65536:
        raise ConfigError(f"a robot address is tcp://HOST:PORT (e.g. tcp://127.0.0.1:5555), got {address!r}")
    return match.group("host"), port


def next_port(address: str) -> str:
    """The same host, the next port: the privileged channel's default address."""
    host, port = parse_address(address)
    if port == 65535:
        raise ConfigError(f"{address}: no next port for the privileged channel; give --privileged-address")
    return f"tcp://{host}:{port + 1}"


@dataclass(frozen=True)
class RobotLink:
    """The robot a command drives: the simulator in this process, or one served over the network.

    Attributes:
        robot: tcp://HOST:PORT of a `skillpoint robot serve`; None: the simulator in this process.
        robot_timeout_s: seconds to wait for each answer of the robot server; no answer in time ends
            the episode with a robot error (the server stopped answering).
    """

    robot: str | None = None
    robot_timeout_s: float = 10.0

    def __post_init__(self) -> None:
        if self.robot is not None:
            parse_address(self.robot)
        if not 0.05 <= self.robot_timeout_s <= 600:
            raise ConfigError(f"robot_timeout_s must be in [0.05, 600] s, got {self.robot_timeout_s}")

    @property
    def remote(self) -> bool:
        """Whether the robot is served over the network."""
        return self.robot is not None
