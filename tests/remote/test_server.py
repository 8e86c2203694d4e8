"""The robot server and its client on real sockets: the protocol only, the handshake, the safety layer.

The served robot is the ray-cast toy cell of `tests/mocks/cell_robot.py` (not the simulator, no
MuJoCo), in a thread: what is tested is the server, the wire and the client.
"""

import logging
import math
import re
import threading
import time

import numpy as np
import pytest

from mocks.cell_robot import DescendSkill, Gear, ProtocolOnly, ToyCell, ToyRobot
from remote.serving import free_ports, thread_server
from skillpoint.agent import AssemblyAgent
from skillpoint.cli import main
from skillpoint.errors import RobotError
from skillpoint.perception.oracle import OraclePointer
from skillpoint.reasoning.rule import RuleReasoner
from skillpoint.remote.client import RemoteRobot, control
from skillpoint.remote.safety import SafetyConfig, UnsafeActionError, limit_action
from skillpoint.remote.server import ROBOT_OPS
from skillpoint.remote.wire import Channel
from skillpoint.robot import Robot
from skillpoint.sim import oracle as sim_oracle

WORKSPACE = ((-0.27, -0.22, 0.004), (0.27, 0.22, 0.28))


def toy(gears=None, goal=None) -> ToyCell:
    gears = gears or {"medium gear": (-0.12, -0.10)}
    goal = goal or {"medium gear": "middle shaft"}
    return ToyCell({k: Gear(k, xy) for k, xy in gears.items()}, goal)


class HoldingToy(ToyRobot):
    """A toy robot whose driver has a hold() (a velocity-controlled arm's stop), counted."""

    def __init__(self, world):
        super().__init__(world)
        self.holds = 0

    def hold(self):
        self.holds += 1


# --- the safety layer, pure ----------------------------------------------------------------------


def test_an_action_within_every_limit_reaches_the_robot_untouched():
    action = np.array([0.5, -1.0, 0.25, 0.3, 1.0], np.float32)
    out, notes = limit_action(action, np.array([0.0, 0.0, 0.1, 0.0]), 0.02, 0.2, SafetyConfig(), WORKSPACE)
    assert out is action and notes == []


def test_the_per_step_limit_scales_the_translation_and_keeps_its_direction():
    out, notes = limit_action(
        np.array([1.0, 1.0, 0.0, 0.0, -1.0]),
        np.array([0, 0, 0.1, 0]),
        0.02,
        0.2,
        SafetyConfig(max_step_m=0.01),
        WORKSPACE,
    )
    assert notes == ["step translation 28.3 mm limited to 10.0 mm (max_step_m)"]
    delta = out[:3] * 0.02
    assert np.linalg.norm(delta) == pytest.approx(0.01) and delta[0] == pytest.approx(delta[1])
    assert (out[2], out[4]) == (0.0, -1.0)


def test_the_yaw_limit_clamps_with_its_sign():
    out, notes = limit_action(
        np.array([0, 0, 0, -1.0, 0]),
        np.array([0, 0, 0.1, 0]),
        0.02,
        0.2,
        SafetyConfig(max_step_yaw_rad=0.05),
        WORKSPACE,
    )
    assert notes == ["step yaw -0.200 rad limited to 0.050 rad (max_step_yaw_rad)"]
    assert out[3] * 0.2 == pytest.approx(-0.05)


def test_a_target_outside_the_workspace_is_clamped_to_its_face():
    tcp = np.array([0.26, 0.0, 0.010, 0.0])
    out, notes = limit_action(np.array([1.0, 0, -1.0, 0, 0]), tcp, 0.02, 0.2, SafetyConfig(), WORKSPACE)
    assert notes == [
        "target (0.280, 0.000, -0.010) m is outside the workspace x [-0.27, 0.27], y [-0.22, 0.22], "
        "z [0.004, 0.28]: clamped to (0.270, 0.000, 0.004)"
    ]
    assert tcp[:3] + out[:3] * 0.02 == pytest.approx([0.27, 0.0, 0.004])


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_a_non_finite_action_is_refused(bad):
    with pytest.raises(UnsafeActionError, match="NaN or Inf; refused, nothing moved"):
        limit_action(np.array([0, bad, 0, 0, 0]), np.zeros(4), 0.02, 0.2, SafetyConfig(), WORKSPACE)


# --- the protocol and the handshake ----------------------------------------------------------------


def test_the_robot_channel_serves_the_protocol_and_refuses_everything_else():
    methods = {n for n, v in vars(Robot).items() if not n.startswith("_") and callable(v)}
    assert set(ROBOT_OPS) == methods - {"connect", "close"}
    with thread_server(ToyRobot(toy())) as server:
        robot = RemoteRobot(server.config.address)
        robot.connect()
        channel = robot._channel
        for name in ("gear_states", "set_gear_pose", "table_spots", "ground_truth_points", "world"):
            with pytest.raises(
                RobotError, match=f"'{name}' is not part of the Robot protocol this server serves"
            ):
                channel.request(name)
        assert tuple(robot.cell().parts) == ("medium gear",)  # the channel is still usable
        robot.close()


def test_a_client_of_another_protocol_version_is_refused_naming_both(monkeypatch):
    from skillpoint.remote.link import PROTOCOL_VERSION

    with thread_server(ToyRobot(toy())) as server:
        monkeypatch.setattr("skillpoint.remote.wire.PROTOCOL_VERSION", PROTOCOL_VERSION + 1)
        with pytest.raises(RobotError) as err:
            RemoteRobot(server.config.address).connect()
    message = str(err.value)
    speaks = f"this server speaks robot protocol {PROTOCOL_VERSION} "
    assert message.startswith(f"robot {server.config.address} refused 'hello': {speaks}")
    assert f"the client sent protocol {PROTOCOL_VERSION + 1}: install the same skillpoint release" in message


def test_nothing_listening_is_a_timeout_naming_the_robot():
    address = f"tcp://127.0.0.1:{free_ports(1)[0]}"
    robot = RemoteRobot(address)
    robot.timeout_s = robot._channel.timeout_s = 0.3
    t = time.monotonic()
    with pytest.raises(
        RobotError,
        match=rf"^robot {address}: no answer to 'hello' within 0\.3 s: the server stopped answering",
    ):
        robot.connect()
    assert time.monotonic() - t < 2


def test_a_server_that_closes_mid_request_fails_it_at_once_not_at_the_timeout():
    import zmq

    address = f"tcp://127.0.0.1:{free_ports(1)[0]}"
    ctx = zmq.Context.instance()
    rep = ctx.socket(zmq.REP)
    rep.bind(address)

    def swallow_and_die():
        rep.recv()
        rep.close(linger=0)  # like a killed server: the request is never answered

    threading.Thread(target=swallow_and_die, daemon=True).start()
    channel = Channel(address, 30.0, f"robot {address}")
    channel.server_id = "a session"
    t = time.monotonic()
    with pytest.raises(
        RobotError, match=rf"^robot {address}: the server closed the connection during 'step'"
    ):
        channel.request("step", {"action": np.zeros(5)})
    assert time.monotonic() - t < 5  # not the 30 s timeout
    with pytest.raises(RobotError, match="closed the connection during 'step'"):  # down until a handshake
        channel.request("tcp_pose")
    channel.close()


def test_a_restarted_server_refuses_the_old_session_until_a_new_handshake():
    ports = free_ports(2)
    world = toy()
    with thread_server(ToyRobot(world), ports=ports) as first:
        robot = RemoteRobot(first.config.address)
        robot.connect()
        robot.tcp_pose()
        old = robot.server_id
    with thread_server(ToyRobot(world), ports=ports) as second:
        # Until ZeroMQ has reconnected (milliseconds here, longer on a loaded machine) a request fails as
        # "closed the connection"; that is the killed-server case, tested above: wait it out here.
        deadline = time.monotonic() + 20
        while True:
            try:
                robot.tcp_pose()
            except RobotError as exc:
                if "closed the connection" in str(exc) and time.monotonic() < deadline:
                    robot._channel.down = None  # not reconnected yet: ask again
                    time.sleep(0.05)
                    continue
                refused = str(exc)
                break
            pytest.fail("the old session's request was served by the new server")
        assert re.search(
            rf"the server restarted under this session: it knew server {old}, this is server "
            rf"{second.server_id}",
            refused,
        ), refused
        with pytest.raises(RobotError, match="restarted under this session"):  # down until a handshake
            robot.tcp_pose()
        robot.connect()
        assert robot.server_id == second.server_id != old
        assert robot.tcp_pose().tolist() == world.tcp.tolist()
        robot.close()


# --- the safety layer, over the socket ----------------------------------------------------------------


def test_the_server_limits_a_step_logs_it_and_the_step_says_so(caplog):
    world = toy()
    with (
        caplog.at_level(logging.WARNING, logger="skillpoint.remote.server"),
        thread_server(ToyRobot(world), safety=SafetyConfig(max_step_m=0.01)) as server,
    ):
        robot = RemoteRobot(server.config.address)
        robot.connect()
        before = robot.tcp_pose()
        _, reward, terminated, _, info = robot.step(np.array([1.0, 1.0, 0.0, 0.0, -1.0], np.float32))
        moved = robot.tcp_pose() - before
        status = control(server.config.address, "status")
        robot.close()
    note = "step translation 28.3 mm limited to 10.0 mm (max_step_m)"
    assert info["safety"] == [note] and (reward, terminated) == (0.0, False)
    assert np.linalg.norm(moved[:3]) == pytest.approx(0.01) and moved[0] == pytest.approx(moved[1])
    assert robot.take_safety_events() == [{"step": 1, "notes": [note]}]
    assert f"step 1: {note}" in caplog.messages
    assert (status["steps"], status["limited"]) == (1, 1)


def test_a_step_out_of_the_workspace_stops_at_its_face():
    world = toy()
    with thread_server(ToyRobot(world)) as server:
        robot = RemoteRobot(server.config.address)
        robot.connect()
        infos = [robot.step(np.array([1.0, 0, 0, 0, -1.0]))[4] for _ in range(5)]  # x from 0.20 by 2 cm
        robot.close()
    assert [bool(i["safety"]) for i in infos] == [False, False, False, True, True]
    assert "is outside the workspace x [-0.27, 0.27]" in infos[3]["safety"][0]
    assert world.tcp[0] == pytest.approx(0.27)


def test_the_emergency_stop_refuses_motion_until_resumed(capsys):
    world = toy()
    with thread_server(ToyRobot(world)) as server:
        address = server.config.address
        robot = RemoteRobot(address)
        robot.connect()
        with pytest.raises(SystemExit) as stop:
            main(["robot", "stop", address])
        assert stop.value.code == 0
        out = capsys.readouterr().out
        assert re.fullmatch(
            rf"emergency stop engaged on {re.escape(address)} \(since \S+\): motion is refused until "
            rf"'skillpoint robot resume {re.escape(address)}'\n",
            out,
        ), out
        here = world.tcp.copy()
        with pytest.raises(RobotError) as refused:
            robot.step(np.array([1.0, 0, 0, 0, 0]))
        assert re.match(
            rf"robot {re.escape(address)} refused 'step': emergency stop engaged at \S+ by skillpoint robot "
            rf"stop on .+: motion is refused until 'skillpoint robot resume {re.escape(address)}'$",
            str(refused.value),
        ), refused.value
        assert world.tcp.tolist() == here.tolist()  # nothing moved
        assert robot.tcp_pose().tolist() == here.tolist()  # reading the robot is still allowed
        with pytest.raises(RobotError, match="emergency stop engaged"):  # still refused
            robot.step(np.zeros(5))
        with pytest.raises(SystemExit):
            main(["robot", "resume", address])
        assert capsys.readouterr().out == f"emergency stop released on {address}\n"
        robot.step(np.array([1.0, 0, 0, 0, 0]))
        assert world.tcp[0] == pytest.approx(here[0] + 0.02)
        robot.close()


def test_the_watchdog_holds_the_robot_once_its_limit_passes_without_a_command():
    """Not before the limit, and soon after it; read off the server's own clock (``since_last_motion_s``,
    the hold's reason), so a loaded machine that delays the test's requests cannot fail it."""
    toy_robot = HoldingToy(toy())
    with thread_server(toy_robot, safety=SafetyConfig(watchdog_s=1.0)) as server:
        robot = RemoteRobot(server.config.address)
        robot.connect()
        robot.step(np.array([0.5, 0, 0, 0, 0]))
        early = control(server.config.address, "status")
        deadline = time.monotonic() + 20
        while not (late := control(server.config.address, "status"))["held"]:
            assert time.monotonic() < deadline, late
            time.sleep(0.05)
        robot.step(np.zeros(5))  # refused (held by the watchdog), then resumed by the client and served
        moving = control(server.config.address, "status")
        robot.close()
    # before the limit, not held (however late the status came: its own reading says how long it had been)
    assert early["since_last_motion_s"] >= 1.0 or (early["held"], early["watchdog_holds"]) == (False, 0)
    assert (late["watchdog_holds"], toy_robot.holds >= 1) == (1, True)
    reason = late["hold_reasons"][-1]
    assert re.fullmatch(r"watchdog: no motion command for \d\.\d\d s \(limit 1 s\)", reason), reason
    assert 1.0 <= float(reason.split()[5]) < 2.0  # never before the limit; the serve loop looks every 50 ms
    assert late["session_hold"]["by"] == "watchdog" and late["session_hold"]["reason"] == reason
    assert (moving["session_hold"], moving["refused_motions"], moving["steps"]) == (None, 1, 2)
    assert moving["held"] is False


# --- a hold is final for the session it holds ------------------------------------------------------


def _serve_one(server):
    """Answer the one request waiting on the robot socket (the test drives the server by hand)."""
    sock = server._sockets["robot"]
    assert sock.poll(5000), "no request reached the server"
    sock.send(server.reply("robot", sock.recv()))


def _request(sock, op, **fields):
    from skillpoint.remote.link import PROTOCOL_VERSION
    from skillpoint.remote.wire import pack

    sock.send(pack({"op": op, "protocol": PROTOCOL_VERSION, **fields}))


def _answer(sock):
    from skillpoint.remote.wire import unpack

    assert sock.poll(5000), "no answer"
    return unpack(sock.recv())


def test_a_step_in_flight_when_the_hold_came_is_refused_and_nothing_moves(caplog):
    """Ctrl-C's race: the step is sent, the hold goes out on a second socket and is served first, then the
    stale step arrives. The step's socket reaches the server only after the hold (its endpoint is bound
    late), so the order is the race's, every time."""
    import zmq

    from skillpoint.remote.server import RobotServer, ServeConfig

    world = toy()
    first, late = (f"tcp://127.0.0.1:{p}" for p in free_ports(2))
    server = RobotServer(ToyRobot(world), ServeConfig(address=first, privileged=False))
    server.bind()
    ctx = zmq.Context.instance()
    client, stale, holder = (ctx.socket(zmq.REQ) for _ in range(3))
    try:
        client.connect(first)
        _request(client, "hello")
        _serve_one(server)
        hello = _answer(client)["result"]
        session = {"server": hello["server"], "session": hello["session"]}
        _request(client, "step", args={"action": np.array([1.0, 0, 0, 0, 0])}, **session)
        _serve_one(server)
        assert _answer(client)["ok"] and world.tcp[0] == pytest.approx(0.22)  # 0.20 + 2 cm: it moves
        here = world.tcp.copy()
        stale.connect(late)  # nothing listens there yet: the step waits in the client's queue
        _request(stale, "step", args={"action": np.array([1.0, 0, 0, 0, 0])}, **session)
        holder.connect(first)
        _request(holder, "hold", args={"reason": "interrupted (Ctrl-C) in the client"}, **session)
        _serve_one(server)
        assert _answer(holder)["result"] is True
        server._sockets["robot"].bind(late)  # now the stale step arrives
        with caplog.at_level(logging.WARNING, logger="skillpoint.remote.server"):
            _serve_one(server)
        refused = _answer(stale)
    finally:
        for sock in (client, stale, holder):
            sock.close(linger=0)
        server.close()
    assert (refused["ok"], refused["error"], refused["by"]) == (False, "held", "client")
    assert re.fullmatch(
        r"this session is held since \S+ \(hold requested: interrupted \(Ctrl-C\) in the client\): its "
        r"motion is refused until it resumes or a new session connects; nothing moved",
        refused["message"],
    ), refused["message"]
    assert world.tcp.tolist() == here.tolist()  # nothing moved after the hold
    assert (server.counts["steps"], server.counts["refused_motions"]) == (1, 1)
    assert any(
        m.startswith(f"refused step of session {hello['session']}: this session is held")
        for m in caplog.messages
    )


def test_a_held_session_stays_held_until_a_new_session_connects():
    world = toy()
    with thread_server(ToyRobot(world)) as server:
        robot = RemoteRobot(server.config.address)
        robot.connect()
        robot.step(np.array([1.0, 0, 0, 0, 0]))
        assert robot.hold("terminated (SIGTERM) in the client") is True
        here = world.tcp.copy()
        for _ in range(2):  # every later motion, not only the next one
            with pytest.raises(
                RobotError,
                match=r"refused 'step': this session is held since \S+ \(hold requested: "
                r"terminated \(SIGTERM\) in the client\)",
            ):
                robot.step(np.array([1.0, 0, 0, 0, 0]))
        assert world.tcp.tolist() == here.tolist()
        assert robot.tcp_pose().tolist() == here.tolist()  # reading is still allowed
        robot.connect()  # a new session
        robot.step(np.array([1.0, 0, 0, 0, 0]))
        status = control(server.config.address, "status")
        robot.close()
    assert world.tcp[0] == pytest.approx(here[0] + 0.02)
    assert (status["steps"], status["refused_motions"], status["session_hold"]) == (2, 2, None)


def test_an_older_session_may_not_move_the_robot_of_a_newer_one():
    world = toy()
    with thread_server(ToyRobot(world)) as server:
        old, new = RemoteRobot(server.config.address), RemoteRobot(server.config.address)
        old.connect()
        new.connect()
        with pytest.raises(
            RobotError,
            match=r"refused 'step': session \w+ may not move the robot: this server's "
            r"current session is \w+ \(a newer client connected\)",
        ):
            old.step(np.array([1.0, 0, 0, 0, 0]))
        new.step(np.zeros(5))
        old.close()
        new.step(np.zeros(5))  # the old session's release holds the robot, not the new session
        new.close()
    assert world.steps == 2


def test_the_estops_hold_of_a_session_is_released_only_by_robot_resume():
    world = toy()
    with thread_server(ToyRobot(world)) as server:
        robot = RemoteRobot(server.config.address)
        robot.connect()
        control(server.config.address, "estop", by="a test")
        with pytest.raises(RobotError, match="only 'skillpoint robot resume tcp://"):
            robot._call("resume_session")
        control(server.config.address, "resume", by="a test")
        robot.step(np.zeros(5))  # the operator's resume released the session too
        robot.close()
    assert world.steps == 1


# --- the loop through the wire, on a robot that is not the simulator ------------------------------------


@pytest.fixture
def no_simulator(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("SimTruth was built: the loop read the simulator")

    monkeypatch.setattr(sim_oracle.SimTruth, "__init__", refuse)


def test_the_loop_assembles_a_served_robot_through_the_protocol_only(no_simulator):
    world = toy()
    with thread_server(ToyRobot(world)) as server:
        remote = RemoteRobot(server.config.address)
        remote.connect()
        robot = ProtocolOnly(remote)
        skills = {"pick": DescendSkill("pick"), "insert": DescendSkill("insert")}
        result = AssemblyAgent(robot, OraclePointer(world.ground_truth_points), RuleReasoner(), skills).run()
        steps = control(server.config.address, "status")["steps"]
        remote.close()
    done = [(s.decision.skill, s.outcome, s.error) for s in result.steps]
    assert done == [("pick", "success", None), ("insert", "success", None), ("done", "skipped", None)]
    assert result.success and result.scored_by == "observed" and world.seated() == {"medium gear": True}
    assert steps == world.steps > 20  # every motion went through the server
    assert robot.refused == []
    assert math.isclose(remote.max_delta_m, 0.02) and remote.control_hz == 10.0


class CameraRecordingRobot(ToyRobot):
    """A toy robot that records the camera selection each step was served with."""

    def __init__(self, world):
        super().__init__(world)
        self.selected, self.stepped_with, self.selections = None, [], 0

    def select_cameras(self, cameras):
        self.selections += 1
        previous, self.selected = self.selected, cameras
        return previous

    def step(self, action):
        self.stepped_with.append(self.selected)
        return super().step(action)


def test_a_clients_camera_selection_travels_with_each_step_and_needs_no_request_of_its_own():
    served = CameraRecordingRobot(toy())
    with thread_server(served) as server:
        robot = RemoteRobot(server.config.address)
        robot.connect()
        still = np.zeros(5, np.float32)
        robot.step(still)
        assert robot.select_cameras(["wrist"]) is None
        robot.step(still)
        assert robot.select_cameras(()) == ("wrist",)
        robot.step(still)
        assert robot.select_cameras(None) == ()
        robot.step(still)
        robot.close()
    assert served.stepped_with == [None, ("wrist",), (), None]
    assert served.selections == 4  # once per step, by the server: no request of the client's own
