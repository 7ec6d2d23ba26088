"""A robot over the network: :func:`serve` puts any :class:`~tavi.envs.robot.Robot` behind a ZeroMQ socket and
:class:`RemoteRobot` is the client that implements the protocol from the other side.

Transport: ZeroMQ REQ (client) / REP (server) over TCP; one request, one reply, each a single message encoded with
MessagePack. The schema, for a real rig that writes its own server, is in docs/robot.md ("Message schema"):

* request ``{"v": 1, "op": NAME, "args": {...}}``; reply ``{"v": 1, "ok": true, "result": ...}`` or
  ``{"v": 1, "ok": false, "kind": "value" | "robot" | "protocol", "error": MESSAGE}``;
* an array is the map ``{"nd": true, "dtype": "<f4", "shape": [15, 4, 4, 3], "data": <C-order bytes>}``.

A client request that gets no reply within ``timeout`` seconds raises :class:`~tavi.envs.robot.RobotTimeout`.
"""

from __future__ import annotations

import logging
import threading

import msgpack
import numpy as np
import zmq

from ..tasks import Physics, Placement
from .robot import Observation, RobotError, RobotInfo, RobotTimeout

logger = logging.getLogger(__name__)

PROTOCOL_VERSION = 1
OPS = ("info", "observe", "command", "home", "reset_scene", "success", "broken", "video_frame")
#: The fields of the optional ``physics`` argument of ``reset_scene`` (a simulation's hidden physics).
PHYSICS_FIELDS = ("mass", "friction", "grip", "break_force")


# ------------------------------------------------------------------------------------------------------ encoding
def _default(obj):
    if isinstance(obj, np.ndarray):
        a = np.ascontiguousarray(obj)
        return {"nd": True, "dtype": a.dtype.str, "shape": list(a.shape), "data": a.tobytes()}
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot encode {type(obj).__name__}")


def _hook(d: dict):
    if d.get("nd") is True:
        try:
            return np.frombuffer(d["data"], dtype=np.dtype(d["dtype"])).reshape(d["shape"]).copy()
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(f"bad array in message: {e}") from None
    return d


def pack(obj) -> bytes:
    """Encode a message (maps, lists, numbers, strings, numpy arrays)."""
    return msgpack.packb(obj, default=_default, use_bin_type=True)


def unpack(data: bytes):
    """Decode a message; arrays come back as numpy arrays."""
    return msgpack.unpackb(data, object_hook=_hook, raw=False)


def _observation_to_msg(o: Observation) -> dict:
    return {k: getattr(o, k) for k in (*Observation.STREAMS, *(f"{s}_time" for s in Observation.STREAMS))}


def _observation_from_msg(m: dict) -> Observation:
    try:
        return Observation(**{k: m[k] for k in Observation.STREAMS},
                           **{f"{s}_time": float(m[f"{s}_time"]) for s in Observation.STREAMS})
    except (KeyError, TypeError, ValueError) as e:
        raise RobotError(f"observe reply: {e}") from None


# -------------------------------------------------------------------------------------------------------- server
class RobotServer:
    """Serves ``robot`` on a REP socket bound to ``tcp://HOST:PORT`` until :meth:`stop` (or the stop event)."""

    def __init__(self, robot, port: int, host: str = "127.0.0.1"):
        self.robot = robot
        self.address = f"tcp://{host}:{port}"
        self._ctx = zmq.Context()
        self._sock = self._ctx.socket(zmq.REP)
        self._sock.setsockopt(zmq.LINGER, 0)
        try:
            self._sock.bind(self.address)
        except zmq.ZMQError as e:
            self._sock.close()
            self._ctx.term()
            raise RobotError(f"cannot serve on {self.address}: {e}") from None
        self._stop = threading.Event()

    def handle(self, request) -> dict:
        """The reply to one decoded request."""
        if not isinstance(request, dict) or request.get("v") != PROTOCOL_VERSION or request.get("op") not in OPS:
            return {"v": PROTOCOL_VERSION, "ok": False, "kind": "protocol",
                    "error": f"expected {{'v': {PROTOCOL_VERSION}, 'op': one of {', '.join(OPS)}, 'args': {{...}}}}"}
        op, args = request["op"], request.get("args") or {}
        r = self.robot
        try:
            if op == "info":
                result = r.info.to_dict()
            elif op == "observe":
                result = _observation_to_msg(r.observe())
            elif op == "command":
                result = r.command(np.asarray(args["action"], dtype=np.float64))
            elif op == "home":
                result = r.home()
            elif op == "reset_scene":
                p, f = args.get("placement"), args.get("physics")
                placement = None if p is None else Placement.from_array(p)
                if f is None:
                    actual, requested = r.reset_scene(args.get("seed"), placement)
                else:
                    if not isinstance(f, dict) or set(f) - set(PHYSICS_FIELDS):
                        raise ValueError(f"physics must be a map of {', '.join(PHYSICS_FIELDS)}, got {f!r}")
                    actual, requested = r.reset_scene(args.get("seed"), placement, physics=Physics(**f))
                result = {"placement": actual.as_array().tolist(), "requested_placement": requested.as_array().tolist()}
            elif op == "success":
                result = bool(r.success())
            elif op == "broken":  # optional: a robot that cannot tell answers False
                broken = getattr(r, "broken", None)
                result = False if broken is None else bool(broken())
            else:  # video_frame: optional
                frame = getattr(r, "video_frame", None)
                result = None if frame is None else frame()
        except (ValueError, KeyError) as e:
            return {"v": PROTOCOL_VERSION, "ok": False, "kind": "value", "error": f"{op}: {e}"}
        except Exception as e:  # noqa: BLE001 - every failure of the robot goes back to the client as a reply
            logger.exception("robot server: %s failed", op)
            return {"v": PROTOCOL_VERSION, "ok": False, "kind": "robot", "error": f"{op}: {type(e).__name__}: {e}"}
        return {"v": PROTOCOL_VERSION, "ok": True, "result": result}

    def serve(self, stop: threading.Event | None = None, poll_ms: int = 100) -> int:
        """Answer requests until stopped; returns the number of requests answered."""
        stop = stop or self._stop
        n = 0
        logger.info("robot server: serving %s on %s", self.robot.info.name, self.address)
        try:
            while not stop.is_set():
                if not self._sock.poll(poll_ms):
                    continue
                raw = self._sock.recv()
                try:
                    request = unpack(raw)
                except Exception as e:  # noqa: BLE001 - a malformed message gets an error reply, not a crash
                    reply = {"v": PROTOCOL_VERSION, "ok": False, "kind": "protocol", "error": f"undecodable: {e}"}
                else:
                    reply = self.handle(request)
                self._sock.send(pack(reply))
                n += 1
        finally:
            self._sock.close()
            self._ctx.term()
        return n

    def stop(self) -> None:
        self._stop.set()


def serve(robot, port: int, host: str = "127.0.0.1", stop: threading.Event | None = None) -> int:
    """Serve ``robot`` on ``tcp://HOST:PORT`` until ``stop`` is set (or forever); returns the requests answered."""
    return RobotServer(robot, port, host).serve(stop)


# -------------------------------------------------------------------------------------------------------- client
class RemoteRobot:
    """A :class:`~tavi.envs.robot.Robot` served at ``address`` (``tcp://HOST:PORT``).

    Args:
        address: the server's address.
        timeout: seconds to wait for each reply; past it :class:`~tavi.envs.robot.RobotTimeout` is raised (the
            next request opens a fresh socket, so a restarted server is picked up).
    """

    def __init__(self, address: str, timeout: float = 10.0):
        if not address.startswith("tcp://"):
            raise ValueError(f"robot address must be tcp://HOST:PORT, got {address!r}")
        if not timeout > 0:
            raise ValueError(f"timeout must be positive, got {timeout}")
        self.address = address
        self.timeout = float(timeout)
        self._ctx = zmq.Context()
        self._sock: zmq.Socket | None = None
        try:
            self._info = RobotInfo.from_dict(self._call("info"))
        except BaseException:
            self.close()
            raise

    def _socket(self) -> zmq.Socket:
        if self._sock is None:
            s = self._ctx.socket(zmq.REQ)
            s.setsockopt(zmq.LINGER, 0)
            s.connect(self.address)
            self._sock = s
        return self._sock

    def _drop_socket(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def _call(self, op: str, **args):
        sock = self._socket()
        try:
            sock.send(pack({"v": PROTOCOL_VERSION, "op": op, "args": args}))
            if not sock.poll(int(self.timeout * 1000)):
                self._drop_socket()  # a REQ socket without its reply cannot send again
                raise RobotTimeout(f"robot at {self.address}: no reply to {op!r} within {self.timeout:g} s")
            reply = unpack(sock.recv())
        except zmq.ZMQError as e:
            self._drop_socket()
            raise RobotError(f"robot at {self.address}: {op}: {e}") from None
        if not isinstance(reply, dict) or "ok" not in reply:
            raise RobotError(f"robot at {self.address}: {op}: malformed reply")
        if not reply["ok"]:
            msg = f"robot at {self.address}: {reply.get('error')}"
            raise ValueError(msg) if reply.get("kind") == "value" else RobotError(msg)
        return reply.get("result")

    @property
    def info(self) -> RobotInfo:
        return self._info

    def observe(self) -> Observation:
        return _observation_from_msg(self._call("observe"))

    def command(self, action) -> None:
        self._call("command", action=np.asarray(action, dtype=np.float64))

    def home(self) -> None:
        self._call("home")

    def reset_scene(self, seed: int | None, placement: Placement | None,
                    physics: Physics | None = None) -> tuple[Placement, Placement]:
        args = {"seed": None if seed is None else int(seed),
                "placement": None if placement is None else placement.as_array().tolist()}
        if physics is not None:
            args["physics"] = {k: float(getattr(physics, k)) for k in PHYSICS_FIELDS}
        r = self._call("reset_scene", **args)
        return Placement.from_array(r["placement"]), Placement.from_array(r["requested_placement"])

    def success(self) -> bool:
        return bool(self._call("success"))

    def broken(self) -> bool:
        return bool(self._call("broken"))

    def video_frame(self) -> np.ndarray | None:
        return self._call("video_frame")

    def close(self) -> None:
        self._drop_socket()
        self._ctx.term()
