"""A robot behind a server: `skillpoint robot serve` holds a `Robot`, `RemoteRobot` is its client.

In a real cell the robot's computer is seldom the model's. The server (`skillpoint.remote.server`)
holds a `skillpoint.robot.Robot` (the simulator, or a real cell's driver) and serves exactly that
protocol; `skillpoint.remote.client.RemoteRobot` implements the same protocol over the network, so the
loop, the pointers, the reasoners and the learned skills run unchanged on the model's computer
(``skillpoint run --robot tcp://HOST:PORT``, ``skillpoint bench execute --robot ...``).

Why pyzmq + msgpack (LeRobot's LeKiwi host/client pattern), not grpcio (LeRobot's async inference):

- the `Robot` protocol is a dozen synchronous calls, one at a time: ZeroMQ REQ/REP is exactly that,
  with no schema compiler, no generated code and no HTTP/2 stack; a new call is a new op name;
- a request is one msgpack map of numpy arrays as raw bytes or PNG: no per-field protobuf copies;
  the policy observation's round trip on localhost is about a millisecond (`benchmarks/robot_wire.py`);
- the timeouts, the "server gone" detection (a socket monitor) and the reconnection after a server
  restart are a few lines around one socket (the "Lazy Pirate" pattern), where gRPC hides them in
  channel states and deadlines;
- both wheels are small and pure binary, for the robot's computer too.

Two channels, two sockets:

- the **robot channel** (``--address``) serves the `Robot` protocol and nothing else (a request for any
  other name is refused), plus the server's own ops: the handshake, hold, emergency stop, resume and
  status. Its ``step`` returns no simulator truth (reward 0, never terminated, ``info`` holds only
  what the safety layer did);
- the **privileged channel** (``--privileged-address``, the next port by default) serves the
  simulator's `skillpoint.sim.oracle.SimTruth` to the `PrivilegedTruth` client: the oracle pointer and
  reasoner, the `SimJudge` witness and scorer, episode resets, disturbances and the scripted expert's
  actions (which then go through the robot channel and its safety layer like any other command). A
  real cell has none (``serve --no-privileged``); the decision path with model stages, learned skills
  and the observed judge never needs it.

Images cross as PNG (lossless, Pillow, compression level 1, zlib's run-length strategy): the learned
policy and a VLM must see exactly the pixels they would see in process (a JPEG's few grey levels
change a diffusion policy's actions and a pointer's points, and the "same seed, same episode" test
fails), and a 512-px frame costs ~7 ms to encode and ~4 ms to decode (20 KB). Depth crosses as float32
bytes through zlib level 1 (lossless, ~30x smaller), small arrays raw.

Safety is enforced on the server (`skillpoint.remote.safety`), so no client can bypass it: a
per-step limit on translation and yaw, the workspace box, a watchdog, and an emergency stop
(``skillpoint robot stop ADDRESS`` / ``skillpoint robot resume ADDRESS``).

Importing this package imports neither pyzmq nor the simulator: the client modules load pyzmq when a
robot is connected (or say which extra to install), and only the server imports MuJoCo.
"""

from skillpoint.remote.link import PROTOCOL_VERSION, RobotLink

__all__ = ["PROTOCOL_VERSION", "RobotLink"]
