"""What crosses the wire, and one request at a time with a timeout: the codec and the `Channel`.

The codec is msgpack with two extension types:

- a numpy array: an ``(H, W, 3)`` uint8 image as PNG (Pillow, compression level 1 with zlib's
  run-length strategy: lossless, ~7 ms for 512 px), any other array of 4 KiB or more through zlib
  level 1 (a float32 depth map: lossless, ~30x smaller), smaller ones raw; the dtype (with its byte
  order) and the shape travel with it, so what arrives is bit for bit what was sent;
- a dataclass of the project (`CameraModel`, `Cell`, `SceneImages`, `SkillOutcome`, ...): its name
  and its init fields, so a field added to one of them crosses without a change here.

Sequences arrive as tuples (``use_list=False``). Every request is a map ``{op, protocol, server,
args}`` and every reply ``{ok, server, episode, took_s, result}`` or ``{ok: false, error, type,
message}``.

`Channel` is one ZeroMQ REQ socket to one server socket (LeRobot's LeKiwi client pattern, with the
"Lazy Pirate" recovery of the ZeroMQ guide): every request waits at most ``timeout_s``; a socket
monitor sees the connection drop, so a killed server fails the request at once instead of at the
timeout; after a failed request the socket is replaced (a REQ socket that lost its reply cannot send
again) and the channel stays down, naming the fault, until a new handshake.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import time
import zlib
from collections.abc import Mapping
from typing import Any

import numpy as np

from skillpoint import errors
from skillpoint.errors import RobotError, import_optional
from skillpoint.remote.link import PROTOCOL_VERSION, parse_address

EXT_ARRAY = 1
EXT_DATACLASS = 2
ZLIB_MIN_BYTES = 4096
"""Arrays at least this big go through zlib (smaller ones cost more to compress than to send)."""
PNG_LEVEL = 1
"""Pillow's PNG compression level: 1 is ~4x faster than the default 6 for 20% more bytes."""
PNG_STRATEGY = zlib.Z_RLE
"""zlib's strategy inside the PNG: run-length matches only. On rendered 512-px frames 30% faster to
encode than the default strategy and 20% smaller (19.5 vs 24.4 KB); still lossless PNG."""


def _msgpack() -> Any:
    return import_optional("msgpack", "robot")


def _zmq() -> Any:
    return import_optional("zmq", "robot")


def _dataclasses() -> dict[str, type]:
    """The dataclasses that may cross, by name (imported here: the registry is the codec's)."""
    from skillpoint.cell import Cell, PartGeometry, Shaft
    from skillpoint.geometry import CameraModel
    from skillpoint.sensor import DepthNoise
    from skillpoint.skills.base import SkillOutcome
    from skillpoint.types import CameraView, SceneImages

    return {
        cls.__name__: cls
        for cls in (Cell, PartGeometry, Shaft, CameraModel, DepthNoise, CameraView, SceneImages, SkillOutcome)
    }


_REGISTRY: dict[str, type] = {}


def _registry() -> dict[str, type]:
    if not _REGISTRY:
        _REGISTRY.update(_dataclasses())
    return _REGISTRY


def encode_array(array: np.ndarray) -> tuple[str, str, tuple[int, ...], bytes]:
    """(codec, dtype, shape, bytes) of an array: ``png`` for RGB images, ``zlib`` or ``raw`` otherwise."""
    a = np.ascontiguousarray(array)
    if a.dtype == object:
        raise TypeError("an object array cannot cross the wire")
    if a.dtype == np.uint8 and a.ndim == 3 and a.shape[2] == 3 and a.size:
        from PIL import Image

        buf = io.BytesIO()
        Image.fromarray(a).save(buf, format="PNG", compress_level=PNG_LEVEL, compress_type=PNG_STRATEGY)
        return "png", a.dtype.str, a.shape, buf.getvalue()
    if a.nbytes >= ZLIB_MIN_BYTES:
        return "zlib", a.dtype.str, a.shape, zlib.compress(a.tobytes(), 1)
    return "raw", a.dtype.str, a.shape, a.tobytes()


def decode_array(codec: str, dtype: str, shape: tuple[int, ...], data: bytes) -> np.ndarray:
    """Inverse of `encode_array` (a writable array)."""
    if codec == "png":
        from PIL import Image

        out = np.array(Image.open(io.BytesIO(data)).convert("RGB"))
    elif codec == "zlib":
        out = np.frombuffer(zlib.decompress(data), dtype=np.dtype(dtype)).copy()
    elif codec == "raw":
        out = np.frombuffer(data, dtype=np.dtype(dtype)).copy()
    else:
        raise ValueError(f"unknown array codec {codec!r}")
    return out.reshape(shape)


def _default(obj: Any) -> Any:
    msgpack = _msgpack()
    if isinstance(obj, np.ndarray):
        return msgpack.ExtType(EXT_ARRAY, msgpack.packb(encode_array(obj), use_bin_type=True))
    if isinstance(obj, np.generic):
        return obj.item()
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        name = type(obj).__name__
        if _registry().get(name) is not type(obj):
            raise TypeError(f"{name} is not a dataclass the robot protocol carries")
        fields = {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj) if f.init}
        return msgpack.ExtType(EXT_DATACLASS, pack([name, fields]))
    if isinstance(obj, Mapping):
        return dict(obj)
    if isinstance(obj, (set, frozenset)):
        return sorted(obj)
    raise TypeError(f"{type(obj).__name__} cannot cross the wire")


def _ext_hook(code: int, data: bytes) -> Any:
    if code == EXT_ARRAY:
        return decode_array(*unpack(data))
    if code == EXT_DATACLASS:
        name, fields = unpack(data)
        cls = _registry().get(name)
        if cls is None:
            raise ValueError(f"unknown dataclass {name!r} on the wire")
        return cls(**fields)
    return _msgpack().ExtType(code, data)


def pack(obj: Any) -> bytes:
    """One message as bytes (see the module docstring)."""
    return _msgpack().packb(obj, default=_default, use_bin_type=True)


def unpack(data: bytes) -> Any:
    """Inverse of `pack`; sequences come back as tuples."""
    return _msgpack().unpackb(data, ext_hook=_ext_hook, raw=False, use_list=False, strict_map_key=False)


# --- one request at a time ---------------------------------------------------------------------

_ERROR_TYPES = {
    cls.__name__: cls
    for cls in (
        errors.SimulationError,
        errors.WorkspaceError,
        errors.ConfigError,
        errors.PolicyError,
        errors.CheckpointError,
    )
}
"""Project errors a served robot raises that cross as themselves (the run treats them as in process)."""


class HeldError(RobotError):
    """The server refused a motion of a held session; ``by`` says who held it (``watchdog``, ``client``)."""

    def __init__(self, message: str, by: str) -> None:
        super().__init__(message)
        self.by = by


class Channel:
    """One REQ socket to one server socket: requests with a timeout, faults named (module docstring).

    Args:
        address: ``tcp://HOST:PORT`` of the server socket.
        timeout_s: how long a request waits for its answer.
        label: how messages name it (``robot tcp://...``, or with ``privileged channel``).
    """

    def __init__(self, address: str, timeout_s: float, label: str) -> None:
        parse_address(address)
        self.address, self.timeout_s, self.label = address, timeout_s, label
        self.server_id: str | None = None
        """The server instance this channel's session belongs to (from the handshake)."""
        self.session: str | None = None
        """This client's session with that server (from the handshake; sent with every request)."""
        self.episode: int | None = None
        """The server's episode counter in its latest reply (it counts resets)."""
        self.down: str | None = None
        """Why the channel is unusable until the next handshake (None: usable)."""
        self.took_s: float | None = None
        """The server's own time on the latest request, without the wire (``benchmarks/robot_wire.py``)."""
        self._sock: Any = None
        self._monitor: Any = None
        self._lost_at: float | None = None  # when the connection dropped (None: up, or never up)

    # ------------------------------------------------------------------ the socket
    def _open(self) -> tuple[Any, Any]:
        if self._sock is None:
            zmq = _zmq()
            sock = zmq.Context.instance().socket(zmq.REQ)
            sock.setsockopt(zmq.LINGER, 0)
            events = zmq.EVENT_DISCONNECTED | getattr(zmq, "EVENT_HANDSHAKE_SUCCEEDED", zmq.EVENT_CONNECTED)
            self._monitor = sock.get_monitor_socket(events)
            sock.connect(self.address)
            self._sock, self._lost_at = sock, None
        return self._sock, self._monitor

    def _watch(self) -> None:
        """Read the monitor's events: the connection dropped, or it (re)connected."""
        zmq = _zmq()
        from zmq.utils.monitor import recv_monitor_message

        while self._monitor is not None and self._monitor.poll(0):
            event = recv_monitor_message(self._monitor)["event"]
            if event == zmq.EVENT_DISCONNECTED:
                self._lost_at = time.monotonic()
            else:
                self._lost_at = None

    def reset(self) -> None:
        """Drop the socket (a fresh one is made by the next request)."""
        if self._sock is not None:
            with contextlib.suppress(Exception):  # closing anyway
                self._sock.disable_monitor()
            self._monitor.close(linger=0)
            self._sock.close(linger=0)
        self._sock = self._monitor = None
        self._lost_at = None

    def close(self) -> None:
        """Close the socket; idempotent."""
        self.reset()

    def _fail(self, why: str) -> None:
        self.down = why
        self.reset()
        raise RobotError(f"{self.label}: {why}")

    # ------------------------------------------------------------------ requests
    def request(
        self,
        op: str,
        args: Mapping[str, Any] | None = None,
        *,
        timeout_s: float | None = None,
        handshake: bool = False,
    ) -> Any:
        """Send ``op`` and wait for its answer; returns the reply's ``result``.

        Args:
            op: the operation (a `Robot` method name, or a server op).
            args: its keyword arguments.
            timeout_s: this request's wait (None: the channel's).
            handshake: a handshake, or a request that needs no session (``hold``, ``estop``): it is
                sent whether or not the channel is down, and waits for a server that restarted.

        Raises:
            RobotError: no answer within the timeout, the connection dropped, the server restarted
                under this session, refused the request, or failed on it.
            SimulationError, WorkspaceError, ...: the served robot raised one of these project errors.
            KeyError: a privileged look-up of a name the scene has not.
        """
        if self.down is not None and not handshake:
            raise RobotError(f"{self.label}: {self.down}")
        zmq = _zmq()
        sock, monitor = self._open()
        self._watch()
        if self._lost_at is not None and not handshake:
            self._fail(f"the server closed the connection before '{op}' (was it killed, or did it crash?)")
        wait = self.timeout_s if timeout_s is None else timeout_s
        message = {
            "op": op,
            "protocol": PROTOCOL_VERSION,
            "server": self.server_id,
            "session": self.session,
            "args": dict(args or {}),
        }
        try:
            sock.send(pack(message))
            poller = zmq.Poller()
            poller.register(sock, zmq.POLLIN)
            poller.register(monitor, zmq.POLLIN)
            deadline = time.monotonic() + wait
            while True:
                left = deadline - time.monotonic()
                if left <= 0:
                    if self._lost_at is not None:
                        self._fail(
                            f"the server closed the connection (was it killed, or did it crash?) and "
                            f"nothing answered '{op}' within {wait:g} s"
                        )
                    self._fail(
                        f"no answer to '{op}' within {wait:g} s: the server stopped answering (hung, "
                        "overloaded, or the network is down); raise --robot-timeout if it is only slow"
                    )
                ready = dict(poller.poll(timeout=max(1, int(min(left, 0.1) * 1000))))
                if monitor in ready:
                    self._watch()
                    if self._lost_at is not None and not handshake:
                        self._fail(
                            f"the server closed the connection during '{op}' (was it killed, or did it "
                            "crash?)"
                        )
                    if self._lost_at is not None:  # a session-free request is idempotent: send it again
                        lost = self._lost_at  # (on a fresh socket) to whatever answers at the address
                        self.reset()
                        sock, monitor = self._open()
                        self._lost_at = lost
                        sock.send(pack(message))
                        poller = zmq.Poller()
                        poller.register(sock, zmq.POLLIN)
                        poller.register(monitor, zmq.POLLIN)
                        continue
                if sock in ready:
                    raw = sock.recv()
                    break
        except RobotError:
            raise
        except BaseException:  # Ctrl-C mid-request: this REQ socket lost its reply; the next gets a fresh one
            self.reset()
            raise
        try:
            reply = unpack(raw)
        except Exception as exc:  # a foreign server or a corrupt frame
            self._fail(f"the answer to '{op}' is not a skillpoint robot reply ({type(exc).__name__}: {exc})")
        return self._result(op, reply, handshake)

    def _result(self, op: str, reply: Any, handshake: bool) -> Any:
        if not isinstance(reply, dict) or "ok" not in reply:
            self._fail(f"the answer to '{op}' is not a skillpoint robot reply")
        server = reply.get("server")
        if reply["ok"]:
            if not handshake and self.server_id is not None and server != self.server_id:
                self._fail(
                    f"the server restarted under this session (server {self.server_id} is gone, "
                    f"{server} answered); reconnect to start a new episode"
                )
            self.episode = reply.get("episode", self.episode)
            self.took_s = reply.get("took_s")
            return reply.get("result")
        kind, message = reply.get("error"), str(reply.get("message", ""))
        if kind == "restarted":
            self._fail(message)
        if kind == "held":
            raise HeldError(f"{self.label} refused '{op}': {message}", by=str(reply.get("by")))
        if kind in ("version", "refused"):
            raise RobotError(f"{self.label} refused '{op}': {message}")
        if kind == "keyerror":
            raise KeyError(message)
        if kind == "robot":
            cls = _ERROR_TYPES.get(str(reply.get("type")))
            if cls is not None:
                raise cls(f"{message} (robot {self.address})")
            raise RobotError(f"{self.label}: {reply.get('type')}: {message}")
        raise RobotError(
            f"{self.label}: the server failed on '{op}' ({reply.get('type')}: {message}); see its log"
        )
