"""`RobotServer`: one `Robot` served on a ZeroMQ REP socket, its safety layer, and the privileged channel.

The robot channel answers the `skillpoint.robot.Robot` protocol's calls (`ROBOT_OPS`, derived from
the protocol itself, so the server cannot serve more than the protocol names) and the server's own
ops (`SERVER_OPS`): the handshake, hold, release, emergency stop, resume, status. Every motion goes
through `skillpoint.remote.safety` first. One thread serves both sockets in turn, so the robot is
never driven by two requests at once, and an emergency stop is served between two control steps.

The privileged channel (a second REP socket) answers a `PrivilegedSim`: the simulator's
`skillpoint.sim.oracle.SimTruth` and what only a simulator can do (reset an episode, disturb it, run
the scripted expert's decisions). A real cell serves without one.

The handshake names the server instance (a fresh id per start) and the protocol version. Every later
request carries the id it was given: a request meant for an earlier instance (the server restarted
under the client) is refused, since the robot is not in the state that client was using. A client of
another protocol version is refused at its first request, with both versions in the message.

Each handshake on the robot channel also starts a **session** (a fresh id the client sends with every
request); only the latest session may move the robot. **A hold is final for the session it holds**:
after a hold the client asked for (Ctrl-C, SIGTERM, ``release``), an emergency stop or the watchdog,
the server refuses every motion of that session until the session resumes explicitly
(``resume_session``; after an emergency stop only ``skillpoint robot resume``), or a new session
handshakes. So a step that was already on its way when a client sent its hold (Ctrl-C lands while a
``step`` is in flight, and the hold goes out on a fresh socket) is refused and logged when it
arrives after the hold, instead of moving the arm. A client holds nothing else: it keeps reading.
"""

from __future__ import annotations

import datetime
import logging
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from skillpoint import __version__
from skillpoint.errors import ConfigError, SkillpointError
from skillpoint.remote.link import PROTOCOL_VERSION, WATCHDOG, next_port, parse_address
from skillpoint.remote.safety import SafetyConfig, UnsafeActionError, limit_action
from skillpoint.remote.wire import _zmq, pack, unpack
from skillpoint.robot import Robot
from skillpoint.sensor import CameraSetup

log = logging.getLogger(__name__)

ROBOT_OPS: tuple[str, ...] = tuple(
    sorted(
        n
        for n, v in vars(Robot).items()
        if not n.startswith("_") and callable(v) and n not in ("connect", "close")
    )
)
"""The robot channel's calls: the `Robot` protocol's methods (``connect``/``close`` are the
server's own: the handshake and ``release``). Its attributes cross in the handshake."""
SERVER_OPS: tuple[str, ...] = ("hello", "hold", "release", "resume_session", "estop", "resume", "status")
"""The server's own ops on the robot channel."""

SESSION_FREE = frozenset({"hello", "hold", "estop", "resume", "status"})
"""Ops any client may send without a session (a stop button, a status query, a last hold)."""


@dataclass(frozen=True)
class ServeConfig:
    """Where and how a robot is served.

    Attributes:
        address: the robot channel, ``tcp://HOST:PORT`` (``tcp://0.0.0.0:PORT`` for every interface).
        privileged_address: the privileged channel; None: the robot channel's next port.
        privileged: serve the privileged channel (a simulator only; a real cell has no truth to serve).
        safety: the safety layer's limits.
    """

    address: str = "tcp://127.0.0.1:5555"
    privileged_address: str | None = None
    privileged: bool = True
    safety: SafetyConfig = field(default_factory=SafetyConfig)

    def __post_init__(self) -> None:
        parse_address(self.address)
        if self.privileged_address is not None:
            parse_address(self.privileged_address)
            if self.privileged_address == self.address:
                raise ConfigError("the privileged channel needs its own address (another port)")

    @property
    def privileged_at(self) -> str | None:
        """The privileged channel's address, or None when it is not served."""
        if not self.privileged:
            return None
        return self.privileged_address or next_port(self.address)


class PrivilegedSim:
    """The privileged channel's ops on a simulated cell (what only a simulator knows or can do).

    Args:
        env: the served `skillpoint.sim.env.GearAssemblyEnv` (the robot channel serves the same one).
    """

    def __init__(self, env: Any) -> None:
        from skillpoint.sim.oracle import SimTruth

        self.env = env
        self.truth = SimTruth(env)
        self._script: Iterator[np.ndarray] | None = None
        self._disturb: Any = None

    def ops(self) -> dict[str, Callable[..., Any]]:
        """Op name -> handler (keyword arguments from the request)."""
        return {
            "ground_truth_points": self.truth.ground_truth_points,
            "part_masks": lambda image, labels=(): self.truth.part_masks(image, tuple(labels)),
            "next_step_answer": self.truth.next_step_answer,
            "true_point": self.truth.true_point,
            "task_status": self.truth.task_status,
            "skill_outcome": self.skill_outcome,
            "scripted_begin": self.scripted_begin,
            "scripted_next": self.scripted_next,
            "reset": self.reset,
            "disturb_begin": self.disturb_begin,
            "disturb": self.disturb,
            "policy_cameras": self.policy_cameras,
        }

    def policy_cameras(self, render: bool) -> bool:
        """Render the policy cameras into every observation, or not (no skill of the client reads them).

        The client of scripted skills turns them off: its steps then cost what an in-process scripted
        episode costs. Returns the setting now.
        """
        self.env.render_policy_cameras = bool(render)
        return self.env.render_policy_cameras

    def skill_outcome(
        self, skill: str, intended: str | None, held_before: str | None, target: str | None = None
    ) -> Any:
        """The simulator's judgement of a skill (`skillpoint.skills.outcome.skill_outcome`)."""
        from skillpoint.skills.outcome import skill_outcome

        return skill_outcome(self.truth, skill, intended, held_before, target)

    def scripted_begin(self, skill: str) -> int:
        """Start the scripted expert's ``skill`` from the state now; returns its step count.

        The same generator `skillpoint.skills.scripted.ScriptedSkill` drives in process: the expert
        reads the true poses once here and as it goes; its actions go back to the client, which sends
        them through the robot channel (and its safety layer) one by one.
        """
        from skillpoint.skills.scripted import expert_actions, padded
        from skillpoint.skills.spec import get_skill_spec

        steps = get_skill_spec(skill).steps
        self._script = padded(expert_actions(self.env, skill), steps, self.env)
        return steps

    def scripted_next(self) -> np.ndarray | None:
        """The expert's next action, or None when the skill's steps are done."""
        if self._script is None:
            return None
        action = next(self._script, None)
        if action is None:
            self._script = None
        return action

    def reset(self, seed: int) -> dict[str, Any]:
        """A new episode of the served task from ``seed``."""
        self.env.reset(seed=int(seed))
        self._script = self._disturb = None
        return {"seed": int(seed)}

    def disturb_begin(self, seed: int, events: int) -> None:
        """Seeded disturbances for this episode (`skillpoint.sim.disturb.DisturbSchedule`)."""
        from skillpoint.sim.disturb import DisturbSchedule

        self._disturb = DisturbSchedule(int(seed), max_events=int(events)) if events else None

    def disturb(self, iteration: int) -> str | None:
        """Disturb before ``iteration`` if an event is due; its note, or None."""
        if self._disturb is None:
            return None
        return self._disturb.maybe(self.env, int(iteration))


def _now() -> str:
    return datetime.datetime.now().astimezone().isoformat(timespec="seconds")


class RobotServer:
    """Serves ``robot`` (see the module docstring).

    Args:
        robot: the robot (connected by `serve`, closed by `close`).
        config: addresses, the privileged channel, the safety limits.
        privileged: the privileged channel's ops (None: not served, whatever ``config`` says).
        served: what is served, for the handshake and ``status`` (``kind``, ``task``, ``seed``, sizes).
    """

    def __init__(
        self,
        robot: Robot,
        config: ServeConfig | None = None,
        privileged: PrivilegedSim | None = None,
        served: Mapping[str, Any] | None = None,
    ) -> None:
        self.robot = robot
        self.config = config or ServeConfig()
        self.privileged = privileged if self.config.privileged else None
        self.served = dict(served or {})
        self.server_id = uuid.uuid4().hex[:12]
        self.started = _now()
        self.episode = 0
        self.estop: dict[str, str] | None = None
        self.held = False
        self.counts = {
            "steps": 0,
            "limited": 0,
            "holds": 0,
            "watchdog_holds": 0,
            "refused_motions": 0,
            "privileged_requests": 0,
        }
        self._last_motion: float | None = None
        self._hold_reasons: list[str] = []  # the latest holds, newest last (for status)
        self.session: str | None = None
        """The latest robot-channel handshake's session: the only one whose motion is served."""
        self.session_hold: dict[str, str] | None = None
        """Why the session may not move (``{"by", "reason", "at"}``; None: it may): the module docstring."""
        self._moving = False
        self._workspace: tuple[tuple[float, ...], tuple[float, ...]] | None = None
        self._caller: str | None = None  # the session of the request being served
        self._sockets: dict[str, Any] = {}
        self._ops = {name: getattr(self, f"_op_{name}", None) for name in ROBOT_OPS}

    # ------------------------------------------------------------------ life cycle
    def bind(self) -> None:
        """Bind the robot socket (and the privileged one); connect the robot.

        Raises:
            ConfigError: an address cannot be bound (in use, or not this machine's).
        """
        zmq = _zmq()
        ctx = zmq.Context.instance()
        wanted = {"robot": self.config.address}
        if self.privileged is not None and self.config.privileged_at is not None:
            wanted["privileged"] = self.config.privileged_at
        for channel, address in wanted.items():
            sock = ctx.socket(zmq.REP)
            sock.setsockopt(zmq.LINGER, 0)
            try:
                _bind(sock, address)
            except zmq.ZMQError as exc:
                sock.close(linger=0)
                self._close_sockets()
                raise ConfigError(
                    f"cannot serve the {channel} channel on {address}: {exc} (is another server running "
                    "there? choose another --address or --privileged-address)"
                ) from None
            self._sockets[channel] = sock
        self.robot.connect()

    def serve(self, stop: threading.Event | None = None, on_ready: Callable[[], None] | None = None) -> None:
        """Bind, then answer requests until ``stop`` is set (or Ctrl-C); the robot holds at the end."""
        zmq = _zmq()
        if not self._sockets:
            self.bind()
        poller = zmq.Poller()
        for sock in self._sockets.values():
            poller.register(sock, zmq.POLLIN)
        log.info(
            "serving %s on %s (privileged channel: %s), server %s",
            self.served.get("name", type(self.robot).__name__),
            self.config.address,
            self.config.privileged_at if self.privileged is not None else "not served",
            self.server_id,
        )
        if on_ready is not None:
            on_ready()
        try:
            while stop is None or not stop.is_set():
                ready = dict(poller.poll(timeout=50))
                self._watchdog()
                for channel, sock in self._sockets.items():
                    if sock in ready:
                        sock.send(self.reply(channel, sock.recv()))
        finally:
            self.close()

    def close(self) -> None:
        """Hold the robot, close it and the sockets; idempotent."""
        if not self._sockets:
            return
        self._hold("the server is shutting down")
        self._close_sockets()
        self.robot.close()

    def _close_sockets(self) -> None:
        for sock in self._sockets.values():
            sock.close(linger=0)
        self._sockets.clear()

    # ------------------------------------------------------------------ one request
    def reply(self, channel: str, raw: bytes) -> bytes:
        """The answer to one request on ``channel`` (``robot`` or ``privileged``), as bytes."""
        try:
            message = unpack(raw)
            op, args = str(message["op"]), dict(message.get("args") or {})
        except Exception as exc:  # a foreign client
            return self._error("protocol", f"not a skillpoint robot request ({type(exc).__name__}: {exc})")
        if message.get("protocol") != PROTOCOL_VERSION:
            return self._error(
                "version",
                f"this server speaks robot protocol {PROTOCOL_VERSION} (skillpoint {__version__}); the "
                f"client sent protocol {message.get('protocol')}: install the same skillpoint release on "
                "the robot's computer and the client's",
            )
        if op not in SESSION_FREE and message.get("server") != self.server_id:
            return self._error(
                "restarted",
                f"the server restarted under this session: it knew server {message.get('server')}, this is "
                f"server {self.server_id} (started {self.started}); the robot is not in the state that "
                "session was using, reconnect to start a new episode",
            )
        started = time.perf_counter()
        try:
            if channel == "privileged":
                result = self._privileged(op, args)
            else:
                result = self._robot(op, args, message.get("session"))
        except _HeldError as exc:
            log.warning("refused %s of session %s: %s", op, message.get("session"), exc)
            return self._error("held", str(exc), by=exc.by)
        except _RefusedError as exc:
            log.warning("refused %s: %s", op, exc)
            return self._error("refused", str(exc))
        except KeyError as exc:
            return self._error("keyerror", str(exc.args[0]) if exc.args else op)
        except SkillpointError as exc:
            log.warning("%s failed: %s: %s", op, type(exc).__name__, exc)
            return self._error("robot", str(exc), type(exc).__name__)
        except Exception as exc:  # the server keeps serving; the client is told
            log.exception("%s failed", op)
            return self._error("internal", str(exc), type(exc).__name__)
        took = time.perf_counter() - started  # the robot's own time, without the wire (for benchmarks)
        return pack(
            {"ok": True, "server": self.server_id, "episode": self.episode, "took_s": took, "result": result}
        )

    def _error(self, kind: str, message: str, type_name: str | None = None, **extra: Any) -> bytes:
        return pack(
            {
                "ok": False,
                "server": self.server_id,
                "error": kind,
                "type": type_name,
                "message": message,
                **extra,
            }
        )

    def _robot(self, op: str, args: dict[str, Any], session: str | None = None) -> Any:
        self._caller = session
        if op in SERVER_OPS:
            return getattr(self, f"_server_{op}")(**args)
        if op not in self._ops:
            raise _RefusedError(
                f"'{op}' is not part of the Robot protocol this server serves (calls: {', '.join(ROBOT_OPS)})"
            )
        handler = self._ops[op]
        if handler is not None:
            return handler(**args)
        return getattr(self.robot, op)(**args)

    def _privileged(self, op: str, args: dict[str, Any]) -> Any:
        if self.privileged is None:  # pragma: no cover - the socket is not bound then
            raise _RefusedError("this server serves no privileged channel")
        self.counts["privileged_requests"] += 1
        if op == "hello":
            return self._server_hello(session=False)
        ops = self.privileged.ops()
        if op not in ops:
            raise _RefusedError(f"'{op}' is not a privileged op (ops: {', '.join(ops)})")
        if op == "reset":
            if self.estop is not None:
                raise _RefusedError(self._estop_message("a reset moves the robot"))
            result = ops[op](**args)
            self.episode += 1
            self.served["seed"] = result["seed"]
            self._workspace = None
            self.held, self._last_motion = False, None
            log.info("episode %d: reset to seed %s", self.episode, result["seed"])
            return result
        return ops[op](**args)

    # ------------------------------------------------------------------ the Robot protocol's calls
    def _op_step(self, action: np.ndarray, cameras: list[str] | None = None) -> dict[str, Any]:
        if self.estop is not None:
            raise _RefusedError(self._estop_message("motion is refused"))
        self._check_session()
        robot = self.robot
        if self._workspace is None:
            cell = robot.cell()
            self._workspace = (tuple(cell.workspace_low), tuple(cell.workspace_high))
        try:
            command, notes = limit_action(
                action,
                robot.tcp_pose(),
                robot.max_delta_m,
                robot.max_delta_yaw_rad,
                self.config.safety,
                self._workspace,  # type: ignore[arg-type]
            )
        except UnsafeActionError as exc:
            raise _RefusedError(str(exc)) from None
        self.counts["steps"] += 1
        index = self.counts["steps"]
        for note in notes:
            log.warning("step %d: %s", index, note)
        self.counts["limited"] += bool(notes)
        # The robot's reward, termination and info are not sent: a simulator's are its truth (success,
        # part poses); the robot channel carries only what a real robot reports.
        robot.select_cameras(None if cameras is None else tuple(cameras))  # the client's selection
        obs, _, _, _, _ = robot.step(command)
        self._last_motion = time.monotonic()
        self._moving = bool(np.any(np.asarray(command, float)[:4] != 0.0))
        if self.held:
            log.info("step %d: moving again after a hold", index)
        self.held = False
        return {"obs": obs, "safety": notes, "step": index}

    def _op_scene_images(self, have: int | None = None) -> dict[str, Any]:
        images = self.robot.scene_images()
        out: dict[str, Any] = {
            "current": images.images["current"],
            "depth": images.depth,
            "camera": images.camera,
        }
        if have != self.episode:  # the goal and object images change only with the episode
            out |= {
                "goal": images.images["goal"],
                "object": images.images["object"],
                "goal_depth": images.goal_depth,
                "goal_depth_frames": images.goal_depth_frames,
            }
        return out

    def _op_camera_view(self, camera: str, size: tuple[int, int]) -> Any:
        return self.robot.camera_view(camera, (int(size[0]), int(size[1])))

    def _op_snapshot(self, size: tuple[int, int]) -> np.ndarray:
        return self.robot.snapshot((int(size[0]), int(size[1])))

    # ------------------------------------------------------------------ the server's ops
    def _server_hello(self, client: str | None = None, session: bool = True) -> dict[str, Any]:
        robot = self.robot
        privileged = self.config.privileged_at if self.privileged is not None else None
        if client:
            log.info("client %s connected", client)
        if session:  # a robot-channel handshake: a new session, free to move (until a hold)
            self.session, self.session_hold = uuid.uuid4().hex[:12], None
            log.info("session %s started", self.session)
        return {
            "protocol": PROTOCOL_VERSION,
            "skillpoint": __version__,
            "server": self.server_id,
            "started": self.started,
            "robot": {
                "control_hz": float(robot.control_hz),
                "max_delta_m": float(robot.max_delta_m),
                "max_delta_yaw_rad": float(robot.max_delta_yaw_rad),
            },
            "served": dict(self.served),
            "episode": self.episode,
            "privileged_port": parse_address(privileged)[1] if privileged else None,
            "safety": asdict(self.config.safety),
            "estop": self.estop,
            **({"session": self.session} if session else {}),
        }

    def _server_hold(self, reason: str = "the client asked") -> bool:
        why = f"hold requested: {reason}"
        self._hold(why)
        if self._caller is None or self._caller == self.session:  # an operator's, or the session's own
            self._hold_session("client", why)
        return True

    def _server_release(self) -> bool:
        why = "the client released the robot"
        self._hold(why)
        if self._caller == self.session:
            self._hold_session("client", why)
        return True

    def _server_resume_session(self) -> bool:
        """The session's explicit resume after a hold of its own (not an emergency stop's)."""
        if self._caller is None or self._caller != self.session:
            raise _RefusedError(
                f"session {self._caller} is not this server's current session ({self.session}): only "
                "the latest handshake's session can resume"
            )
        hold = self.session_hold
        if hold is not None and hold["by"] == "estop":
            raise _RefusedError(
                f"this session was held by an emergency stop at {hold['at']}: only 'skillpoint robot resume "
                f"{self.config.address}' releases it"
            )
        if hold is not None:
            log.info("session %s resumes after its hold (%s)", self.session, hold["reason"])
        self.session_hold = None
        return hold is not None

    def _server_estop(self, by: str = "a client") -> dict[str, str]:
        if self.estop is None:
            self.estop = {"at": _now(), "by": by}
        log.warning("EMERGENCY STOP by %s: motion refused until resumed", by)
        self._hold("emergency stop")
        self._hold_session("estop", f"emergency stop by {by}")
        return self.estop

    def _server_resume(self, by: str = "a client") -> bool:
        was = self.estop is not None
        self.estop = None
        if self.session_hold is not None and self.session_hold["by"] == "estop":
            self.session_hold = None  # the operator's resume releases the stop's hold of the session
        log.warning("emergency stop released by %s", by) if was else log.info("resume: no stop engaged")
        return was

    def _server_status(self) -> dict[str, Any]:
        last = None if self._last_motion is None else round(time.monotonic() - self._last_motion, 3)
        return {
            "server": self.server_id,
            "started": self.started,
            "served": dict(self.served),
            "episode": self.episode,
            "estop": self.estop,
            "held": self.held,
            "hold_reasons": list(self._hold_reasons),
            "session": self.session,
            "session_hold": self.session_hold,
            "since_last_motion_s": last,
            "privileged": self.config.privileged_at if self.privileged is not None else None,
            "policy_cameras": self.privileged.env.render_policy_cameras
            if self.privileged is not None
            else None,
            **self.counts,
            "safety": asdict(self.config.safety),
        }

    # ------------------------------------------------------------------ holding
    def _estop_message(self, what: str) -> str:
        assert self.estop is not None
        return (
            f"emergency stop engaged at {self.estop['at']} by {self.estop['by']}: {what} until "
            f"'skillpoint robot resume {self.config.address}'"
        )

    def _hold(self, reason: str) -> None:
        """Stop commanding motion; a driver with a ``hold()`` is told to stop where it is."""
        hold = getattr(self.robot, "hold", None)
        if callable(hold):
            hold()
        self.counts["holds"] += 1
        self._hold_reasons = [*self._hold_reasons[-9:], reason]
        if not self.held:
            log.info("holding: %s", reason)
        self.held = True

    def _hold_session(self, by: str, reason: str) -> None:
        """Make the current session's hold final: its motion is refused until it resumes (module doc)."""
        if self.session is not None and self.session_hold is None:
            self.session_hold = {"by": by, "reason": reason, "at": _now()}

    def _check_session(self) -> None:
        """Refuse a motion of a session that is not the latest, or is held (module docstring)."""
        caller = self._caller
        if caller is None or caller != self.session:
            self.counts["refused_motions"] += 1
            raise _RefusedError(
                f"session {caller} may not move the robot: this server's current session is {self.session} "
                "(a newer client connected); reconnect to start a new session"
            )
        hold = self.session_hold
        if hold is not None:
            self.counts["refused_motions"] += 1
            raise _HeldError(
                hold["by"],
                f"this session is held since {hold['at']} ({hold['reason']}): its motion is refused until it "
                "resumes or a new session connects; nothing moved",
            )

    def _watchdog(self) -> None:
        """No motion command for ``watchdog_s`` while not held: hold (LeKiwi's watchdog)."""
        if self.held or self._last_motion is None:
            return
        idle = time.monotonic() - self._last_motion
        if idle < self.config.safety.watchdog_s:
            return
        self.counts["watchdog_holds"] += 1
        why = f"watchdog: no motion command for {idle:.2f} s (limit {self.config.safety.watchdog_s:g} s)"
        if self._moving:  # commands stopped while the robot was moving: worth a warning
            log.warning("%s while moving", why)
        self._hold(why)
        self._hold_session(WATCHDOG, why)


def _bind(sock: Any, address: str, wait_s: float = 2.0) -> None:
    """Bind, waiting up to ``wait_s`` for an address a server just closed (its listener closes late)."""
    zmq = _zmq()
    deadline = time.monotonic() + wait_s
    while True:
        try:
            sock.bind(address)
            return
        except zmq.ZMQError as exc:
            if exc.errno != zmq.EADDRINUSE or time.monotonic() > deadline:
                raise
            time.sleep(0.05)


class _HeldError(Exception):
    """A motion of a held session (the reply says who held it: ``by``)."""

    def __init__(self, by: str, message: str) -> None:
        super().__init__(message)
        self.by = by


class _RefusedError(Exception):
    """A request the server refuses (an emergency stop, an unsafe action, a name it does not serve)."""


def serve_sim(
    task: str,
    seed: int,
    config: ServeConfig,
    scene_size: int = 512,
    policy_size: int = 96,
    camera: CameraSetup | None = None,
) -> RobotServer:
    """A server of the simulated cell: a reset `GearAssemblyEnv`, its privileged channel (unless off).

    ``camera``: the scene camera's noise profile and calibration error (default: the exact camera).
    """
    from skillpoint.sim.constants import SCENE_CAMERA
    from skillpoint.sim.env import EnvConfig, GearAssemblyEnv

    camera = camera or CameraSetup()
    env = GearAssemblyEnv(
        EnvConfig(
            task=task,
            scene_size=(scene_size, scene_size),
            policy_size=(policy_size, policy_size),
            camera=camera,
        )
    )
    env.reset(seed=seed)
    # Warm up the renderers (GL contexts are made on first use: ~1 s on a CPU), so a client's first
    # look at the cell is not its slowest; nothing cached, nothing moved.
    env.camera_view(SCENE_CAMERA, (scene_size, scene_size))
    env.policy_observation()
    served = {
        "kind": "sim",
        "name": f"sim:{task}",
        "task": task,
        "seed": seed,
        "scene_size": scene_size,
        "policy_size": policy_size,
        "camera": camera.to_dict(),
    }
    privileged = PrivilegedSim(env) if config.privileged else None
    return RobotServer(env, config, privileged, served)
