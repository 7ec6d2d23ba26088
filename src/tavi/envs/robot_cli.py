"""The ``tavi robot`` command group: ``tavi robot serve --sim --task T --port P`` serves the simulated robot over
ZeroMQ (:mod:`tavi.envs.remote`), for ``--robot tcp://HOST:P`` clients. A real rig runs its own server with the same
messages (docs/robot.md).

Registered by :func:`add_robot_commands` from :mod:`tavi.cli`.
"""

from __future__ import annotations

import argparse
import logging
import threading

from ..io import InputError

logger = logging.getLogger(__name__)


def serve_sim(task: str, port: int, host: str = "127.0.0.1", image_size: int = 84,
              stop: threading.Event | None = None, variation: str = "full") -> int:
    """Serve the simulated ``task`` robot (:class:`~tavi.envs.robot.SimRobot`) on ``tcp://HOST:PORT`` until ``stop``
    is set or Ctrl-C; returns the number of requests answered. ``variation`` only decides the conditions drawn
    for a ``reset_scene`` that names none (the trainer and the evaluation always send theirs)."""
    from ..tasks import TASK_NAMES
    from .remote import RobotServer
    from .robot import SimRobot

    if task not in TASK_NAMES:
        raise InputError(f"--task: unknown task {task!r}; known tasks: {', '.join(TASK_NAMES)}")
    if not 1 <= port <= 65535:
        raise InputError(f"--port: expected 1-65535, got {port}")
    if variation not in ("full", "physics"):
        raise InputError(f"--variation: expected full or physics, got {variation!r}")
    robot = SimRobot(task, image_size=image_size, variation=variation)
    server = RobotServer(robot, port, host)  # binds now: a port in use fails before anything else
    try:
        return server.serve(stop)
    except KeyboardInterrupt:
        logger.info("robot server on %s: stopped", server.address)
        return 0
    finally:
        robot.close()


def cmd_robot_serve(args) -> int:
    if not args.sim:
        raise InputError("tavi robot serve serves the simulation only (--sim); a real rig runs its own server "
                         "with the messages of docs/robot.md")
    n = serve_sim(args.task, args.port, args.host, args.image_size, variation=args.variation)
    logger.info("robot server: %d requests answered", n)
    return 0


def add_robot_commands(subparsers: argparse._SubParsersAction) -> None:
    """Add ``robot serve`` to the ``tavi`` command line."""
    from ..tasks import DEFAULT_TASK, TASK_NAMES

    robot = subparsers.add_parser("robot", help="the robot interface: serve a robot over the network")
    sub = robot.add_subparsers(dest="robot_command", required=True)
    s = sub.add_parser("serve", help="serve the simulated robot over ZeroMQ for --robot tcp://HOST:PORT clients")
    s.add_argument("--sim", action="store_true", help="serve the simulation (the only robot served here)")
    s.add_argument("--task", default=DEFAULT_TASK, choices=TASK_NAMES)
    s.add_argument("--port", type=int, required=True)
    s.add_argument("--host", default="127.0.0.1", help="interface to bind (default: loopback only)")
    s.add_argument("--image-size", type=int, default=84)
    s.add_argument("--variation", choices=("full", "physics"), default="full",
                   help="the regime of the conditions drawn for resets that name none (default: %(default)s)")
    s.set_defaults(func=cmd_robot_serve)
