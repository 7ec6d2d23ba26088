"""The robot interface: the Robot protocol, SimRobot and RobotEnv (parity with TaviEnv, human reset/success), the
safety layer (each limit with its log line), the huge-quaternion fix, and the ZeroMQ robot over loopback."""

from __future__ import annotations

import io
import logging
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from tavi.envs import TaviEnv
from tavi.envs.remote import RemoteRobot, RobotServer, pack, unpack
from tavi.envs.robot import (Observation, Operator, Robot, RobotEnv, RobotError, RobotInfo, RobotTimeout, SimRobot,
                             make_robot)
from tavi.envs.safety import SafeRobot, SafetyLimits, SafetyStop, UnsafeAction
from tavi.evaluation import ExpertPolicy
from tavi.io import InputError
from tavi.robot.allegro import JOINT_HIGH, JOINT_LOW

SAFETY_LOGGER = "tavi.envs.safety"


class FakeRobot:
    """A robot that records what it is sent and reports what it is told to (for exact checks of the safety layer)."""

    def __init__(self, can_reset_scene: bool = True):
        home = np.concatenate([(JOINT_LOW + JOINT_HIGH) / 2, [0.05, 0.0, 0.2], [1.0, 0.0, 0.0, 0.0]])
        self._info = RobotInfo(name="fake", image_size=(16, 16), control_hz=10.0,
                               action_low=tuple([-1e9] * 23), action_high=tuple([1e9] * 23),
                               home_action=tuple(home), can_reset_scene=can_reset_scene, can_detect_success=True)
        self.state = home.copy()
        self.sent: list[np.ndarray] = []
        self.homed = 0
        self.tactile = np.zeros((15, 4, 4, 3), np.float32)

    @property
    def info(self):
        return self._info

    def observe(self):
        return Observation(np.zeros((16, 16, 3), np.uint8), self.tactile.copy(), self.state[:16].astype(np.float32),
                           self.state[16:].astype(np.float32))

    def command(self, action):
        self.sent.append(np.array(action))
        self.state = np.array(action)

    def home(self):
        self.homed += 1
        self.state = np.asarray(self._info.home_action, dtype=float)

    def reset_scene(self, seed, placement):
        from tavi.tasks import Placement

        self.home()
        p = placement or Placement(0.0, 0.0)
        return p, p

    def success(self):
        return False

    def close(self):
        pass


@pytest.fixture
def fake():
    robot = FakeRobot()
    safe = SafeRobot(robot)
    safe.start_episode()
    safe.sync_target(safe.observe())
    return robot, safe


def _home(robot) -> np.ndarray:
    return np.asarray(robot.info.home_action, dtype=float)


def _messages(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.name == SAFETY_LOGGER]


# ---------------------------------------------------------------------------------------------------- the protocol
def test_implementations_satisfy_the_protocol(fake):
    robot, safe = fake
    sim = SimRobot("peg_insertion", render_image=False)
    try:
        for r in (robot, safe, sim):
            assert isinstance(r, Robot)
        obs = sim.observe()
        obs.check(sim.info.image_size)
        assert obs.tactile.shape == (15, 4, 4, 3) and obs.hand_joints.shape == (16,) and obs.arm_pose.shape == (7,)
        assert obs.image_time == obs.tactile_time == 0.0
        sim.command(_home(sim))
        assert sim.observe().hand_joints_time == pytest.approx(0.1)
    finally:
        sim.close()


def test_observation_check_names_the_bad_stream():
    o = Observation(np.zeros((8, 8, 3), np.uint8), np.zeros((15, 4, 4, 3), np.float32), np.zeros(15, np.float32),
                    np.zeros(7, np.float32))
    with pytest.raises(RobotError, match=r"hand_joints: expected float32 \(16,\), got float32 \(15,\)"):
        o.check((8, 8))


def test_robot_env_equals_tavi_env_for_the_same_seed():
    task = "peg_insertion"
    env, renv = TaviEnv(task), RobotEnv(SimRobot(task), task)
    policy = ExpertPolicy(env.task)
    try:
        p = env.config.eval_placements[2]
        o1, i1 = env.reset(seed=3, options={"placement": p})
        o2, i2 = renv.reset(seed=3, options={"placement": p})
        assert i1["placement"] == i2["placement"]
        policy.reset(i1["placement"])
        for k in range(env.config.episode_length):
            a = policy.act(o1, k)
            o1, _, _, t1, i1 = env.step(a)
            o2, _, _, t2, i2 = renv.step(a)
            for key in o1:
                np.testing.assert_array_equal(o1[key], o2[key], err_msg=f"{key} at step {k}")
            assert t1 == t2 and i1["success"] == i2["success"]
        assert i2["success"] and t2
        assert set(i2["safety"]["counts"]) >= {"joint_limit", "force_stop", "refused"}
        assert renv.render().shape == (256, 256, 3)
    finally:
        env.close()
        renv.close()


def test_gymnasium_env_checker_passes_on_robot_env():
    import warnings

    from gymnasium.utils.env_checker import check_env

    benign = ("symmetric and normalized space", "minimum value is -infinity", "maximum value is infinity")
    env = RobotEnv(SimRobot("sponge_flipping"), "sponge_flipping")
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env, skip_render_check=True)
    finally:
        env.close()
    unexpected = [str(w.message) for w in caught if not any(b in str(w.message) for b in benign)]
    assert not unexpected, unexpected


def test_human_reset_and_success_prompt_the_operator():
    out = io.StringIO()
    operator = Operator(input=io.StringIO("\nmaybe\ny\n\nn\n"), output=out)
    renv = RobotEnv(SimRobot("peg_insertion", render_image=False), "peg_insertion", reset="human", success="human",
                    operator=operator)
    renv.config = type(renv.config)(**{**renv.config.__dict__, "episode_length": 2})
    try:
        for expected in (True, False):
            obs, info = renv.reset(seed=0)
            assert info["success"] is False
            for _ in range(2):
                obs, _, _, truncated, info = renv.step(renv.target)
            assert truncated and info["success"] is expected
        text = out.getvalue()
        assert text.count("reset the peg_insertion scene: object at x=") == 2
        assert text.count("success? [y/n]") == 3 and "please answer y or n" in text
        with pytest.raises(RobotError, match="operator input ended"):
            renv.reset(seed=1)
    finally:
        renv.close()


def test_robot_env_refuses_modes_the_robot_cannot_do():
    with pytest.raises(InputError, match="cannot reset the scene by itself: use reset='human'"):
        RobotEnv(FakeRobot(can_reset_scene=False), "peg_insertion")
    with pytest.raises(InputError, match="reset must be 'auto' or 'human'"):
        RobotEnv(FakeRobot(), "peg_insertion", reset="sometimes")
    with pytest.raises(InputError, match="--robot: expected 'sim' or tcp://HOST:PORT"):
        make_robot("udp://x", "peg_insertion")


# ----------------------------------------------------------------------------------------------- the safety layer
def test_joint_limit_is_clipped_and_logged(fake, caplog):
    robot, safe = fake
    robot.state[3] = JOINT_HIGH[3] - 0.1
    safe.sync_target(safe.observe())
    a = robot.state.copy()
    a[3] = JOINT_HIGH[3] + 0.3  # past the limit, within the rate limit of the start
    with caplog.at_level(logging.INFO, logger=SAFETY_LOGGER):
        safe.command(a)
    assert robot.sent[-1][3] == pytest.approx(JOINT_HIGH[3])
    assert safe.record.counts["joint_limit"] == 1
    assert "joint_limit: hand joints [3] clipped to their limits" in _messages(caplog)[0]


def test_workspace_is_clipped_and_logged(fake, caplog):
    robot, safe = fake
    robot.state[18] = 0.05
    safe.sync_target(safe.observe())
    a = robot.state.copy()
    a[18] = -0.05  # below the table
    with caplog.at_level(logging.INFO, logger=SAFETY_LOGGER):
        safe.command(a)
    assert robot.sent[-1][18] == pytest.approx(safe.limits.workspace[2][0])
    assert safe.record.counts["workspace"] == 1 and "workspace: palm position" in _messages(caplog)[0]


def test_rate_limits_joints_wrist_position_and_turn(fake, caplog):
    robot, safe = fake
    lim = safe.limits
    a = _home(robot)
    a[0] += 0.45  # joint 0: inside its limits, more than max_joint_step away
    a[0] = min(a[0], JOINT_HIGH[0])
    a[5] = JOINT_LOW[5]
    a[16] += 0.3
    half = np.radians(60) / 2  # a 60 degree turn about z
    a[19:] = (np.cos(half), 0.0, 0.0, np.sin(half))
    with caplog.at_level(logging.WARNING, logger=SAFETY_LOGGER):
        safe.command(a)
    sent, home = robot.sent[-1], _home(robot)
    assert abs(sent[5] - home[5]) == pytest.approx(lim.max_joint_step)
    assert np.linalg.norm(sent[16:19] - home[16:19]) == pytest.approx(lim.max_wrist_step)
    turn = 2 * np.arccos(min(1.0, abs(sent[19:] @ home[19:])))
    assert turn == pytest.approx(lim.max_wrist_turn) and np.linalg.norm(sent[19:]) == pytest.approx(1.0)
    assert sent[19] > 0 and sent[22] > 0  # towards the commanded rotation
    msgs = _messages(caplog)
    assert any("joint_rate: hand joints [5] moved more than 0.5 rad" in m for m in msgs)
    assert any("wrist_rate: palm moved 0.300 m in one step, limited to 0.1 m" in m for m in msgs)
    assert any("wrist_turn: palm turned 1.047 rad in one step, limited to 0.5 rad" in m for m in msgs)
    # The next step starts from the limited target: the rest of the way is allowed at the same rate.
    safe.command(a)
    assert np.linalg.norm(robot.sent[-1][16:19] - home[16:19]) == pytest.approx(2 * lim.max_wrist_step)


@pytest.mark.parametrize(
    "make_bad, match",
    [
        (lambda a: np.where(np.arange(23) == 4, np.nan, a), r"NaN or infinite values at dims \[4\]"),
        (lambda a: np.where(np.arange(23) == 17, -np.inf, a), r"NaN or infinite values at dims \[17\]"),
        (lambda a: np.concatenate([a[:19], a[19:] * 1e200]), r"above 1000 in magnitude at dims \[19\]"),
        (lambda a: np.where(np.arange(23) == 2, 5e4, a), r"above 1000 in magnitude at dims \[2\]"),
        (lambda a: a[:20], r"expected shape \(23,\), got \(20,\)"),
        (lambda a: np.concatenate([a[:19], np.zeros(4)]), r"zero norm"),
    ],
    ids=["nan", "inf", "huge_quaternion", "huge_joint", "short", "zero_quaternion"],
)
def test_nan_inf_and_huge_commands_are_refused_and_logged(fake, caplog, make_bad, match):
    robot, safe = fake
    with caplog.at_level(logging.WARNING, logger=SAFETY_LOGGER):
        with pytest.raises(UnsafeAction, match=match):
            safe.command(make_bad(_home(robot)))
    assert robot.sent == []  # nothing reached the robot
    assert safe.record.counts["refused"] == 1
    assert "refused" in _messages(caplog)[0] and safe.record.events[0]["kind"] == "refused"


def test_force_ceiling_stops_the_episode_and_homes_the_hand(fake, caplog):
    robot, safe = fake
    robot.tactile[7, 1, 2] = (3.0, 4.0, 40.0)
    with caplog.at_level(logging.WARNING, logger=SAFETY_LOGGER):
        safe.observe()
    assert safe.stopped == "force_stop" and robot.homed == 1
    assert "force_stop: tactile force 40.3 N on pad" in _messages(caplog)[0]
    with pytest.raises(SafetyStop, match="stopped by the safety layer"):
        safe.command(_home(robot))
    safe.start_episode()
    robot.tactile[:] = 0
    safe.command(_home(robot))  # a new episode clears the stop


def test_non_finite_observation_stops_the_episode(fake, caplog):
    robot, safe = fake
    robot.tactile[2, 0, 0, 1] = np.nan
    with caplog.at_level(logging.WARNING, logger=SAFETY_LOGGER):
        safe.observe()
    assert safe.stopped == "bad_observation_stop" and robot.homed == 1
    assert "bad_observation_stop: non-finite tactile reading" in _messages(caplog)[0]


def test_force_ceiling_in_simulation_ends_the_episode(caplog):
    """The expert's grasp presses harder than a 2 N ceiling: the episode ends early with the hand sent home."""
    task = "peg_insertion"
    renv = RobotEnv(SimRobot(task, render_image=False), task, limits=SafetyLimits(force_ceiling=2.0))
    policy = ExpertPolicy(renv.task)
    try:
        obs, info = renv.reset(seed=0, options={"placement": renv.config.nominal})
        policy.reset(info["placement"])
        with caplog.at_level(logging.WARNING, logger=SAFETY_LOGGER):
            for k in range(renv.config.episode_length):
                obs, _, _, truncated, info = renv.step(policy.act(obs, k))
                if truncated:
                    break
        assert info["safety_stop"] == "force_stop" and k < renv.config.episode_length - 1
        assert info["safety"]["counts"]["force_stop"] == 1
        home = np.asarray(renv.robot.info.home_action)
        np.testing.assert_allclose(renv.robot.robot.env.target[:16], home[:16], atol=1e-6)
        assert any("force_stop: tactile force" in m for m in _messages(caplog))
    finally:
        renv.close()


def test_huge_quaternion_no_longer_resets_the_simulation():
    """A finite but huge quaternion used to overflow to a NaN wrist target, and MuJoCo reset the simulation."""
    env = TaviEnv("peg_insertion", render_image=False)
    try:
        env.reset(seed=0)
        a = np.concatenate([env.config.home_joints, env.config.home_arm])
        unit = a[19:] / np.linalg.norm(a[19:])
        a[19:] = unit * 1e200
        env.step(a)
        assert env.data.time == pytest.approx(0.1)  # not reset to 0
        np.testing.assert_allclose(env.target[19:], unit, atol=1e-9)
        assert not any(env.data.warning[i].number for i in range(len(env.data.warning)))
    finally:
        env.close()


# ----------------------------------------------------------------------------------------------- over the network
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def served():
    """A SimRobot served in a thread on a loopback port."""
    robot = SimRobot("peg_insertion")
    port = _free_port()
    server = RobotServer(robot, port)
    stop = threading.Event()

    def run():
        server.serve(stop)
        robot.close()  # in the thread that rendered: an EGL context is current in one thread only

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    yield f"tcp://127.0.0.1:{port}"
    stop.set()
    thread.join(5)


def test_remote_round_trip_equals_in_process(served):
    remote = RemoteRobot(served, timeout=10)
    local = RobotEnv(SimRobot("peg_insertion"), "peg_insertion")
    over = RobotEnv(remote, "peg_insertion")
    policy = ExpertPolicy(local.task)
    try:
        assert isinstance(remote, Robot) and remote.info == local.robot.info
        o1, i1 = local.reset(seed=4)
        o2, i2 = over.reset(seed=4)
        assert i1["placement"] == i2["placement"]
        policy.reset(i1["placement"])
        for k in range(30):
            a = policy.act(o1, k)
            o1, *_, i1 = local.step(a)
            o2, *_, i2 = over.step(a)
            for key in o1:
                np.testing.assert_array_equal(o1[key], o2[key], err_msg=f"{key} at step {k}")
            assert i1["success"] == i2["success"]
        assert remote.observe().arm_pose_time == pytest.approx(3.0)
        assert over.render().shape == (256, 256, 3)
        with pytest.raises(ValueError, match="command"):
            remote.command(np.zeros(22))  # the server's own check comes back as a ValueError
    finally:
        local.close()
        remote.close()


def test_server_answers_bad_messages_with_protocol_errors(served):
    import zmq

    ctx = zmq.Context()
    s = ctx.socket(zmq.REQ)
    s.setsockopt(zmq.LINGER, 0)
    s.connect(served)
    try:
        for msg, expect in ((b"\xc1garbage", "undecodable"), (pack({"v": 9, "op": "observe"}), "expected")):
            s.send(msg)
            assert s.poll(5000)
            reply = unpack(s.recv())
            assert reply["ok"] is False and reply["kind"] == "protocol" and expect in reply["error"]
    finally:
        s.close()
        ctx.term()


def test_no_server_gives_robot_timeout_within_the_timeout():
    t0 = time.monotonic()
    with pytest.raises(RobotTimeout, match=r"no reply to 'info' within 0.5 s"):
        RemoteRobot(f"tcp://127.0.0.1:{_free_port()}", timeout=0.5)
    assert time.monotonic() - t0 < 2.0


def test_killed_server_gives_robot_timeout_within_the_timeout(tmp_path):
    port = _free_port()
    src = Path(__file__).resolve().parents[1] / "src"
    code = ("import sys; from tavi.envs.robot_cli import serve_sim; "
            f"serve_sim('peg_insertion', {port}, image_size=32)")
    env = {**os.environ, "PYTHONPATH": f"{src}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    proc = subprocess.Popen([sys.executable, "-c", code], env=env, cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while True:  # the server process imports MuJoCo and builds the scene first
            try:
                remote = RemoteRobot(f"tcp://127.0.0.1:{port}", timeout=1.0)
                break
            except RobotTimeout:
                assert proc.poll() is None, proc.stderr.read().decode()
                assert time.monotonic() < deadline, "the server did not start within 60 s"
        remote.timeout = 2.0
        remote.command(np.asarray(remote.info.home_action))
        assert remote.observe().hand_joints_time == pytest.approx(0.1)
        proc.kill()
        proc.wait(10)
        t0 = time.monotonic()
        with pytest.raises(RobotTimeout, match="no reply to 'observe' within 2 s"):
            remote.observe()
        assert time.monotonic() - t0 < 3.0
        # A server started again on the same port is picked up by the same client.
        proc = subprocess.Popen([sys.executable, "-c", code], env=env, cwd=tmp_path,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        deadline = time.monotonic() + 60
        while True:
            try:
                obs = remote.observe()
                break
            except RobotTimeout:
                assert proc.poll() is None, proc.stderr.read().decode()
                assert time.monotonic() < deadline, "the restarted server did not answer within 60 s"
        assert obs.hand_joints_time == 0.0  # a fresh simulation
        remote.close()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)


def test_robot_serve_command_line():
    import argparse

    from tavi.envs.robot_cli import add_robot_commands, cmd_robot_serve, serve_sim

    p = argparse.ArgumentParser()
    add_robot_commands(p.add_subparsers(dest="command"))
    args = p.parse_args(["robot", "serve", "--task", "peg_insertion", "--port", "5599"])
    with pytest.raises(InputError, match="serves the simulation only"):
        cmd_robot_serve(args)
    with pytest.raises(InputError, match="--port: expected 1-65535, got 0"):
        serve_sim("peg_insertion", 0)
    with pytest.raises(InputError, match="unknown task 'pegs'"):
        serve_sim("pegs", 5599)
    # A port already served is refused before serving.
    port = _free_port()
    stop = threading.Event()
    stop.set()
    first = RobotServer(FakeRobot(), port)
    try:
        with pytest.raises(RobotError, match=f"cannot serve on tcp://127.0.0.1:{port}"):
            RobotServer(FakeRobot(), port)
    finally:
        first.serve(stop)
