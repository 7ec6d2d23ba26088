"""Training and evaluation through the Robot interface (issue 16 §2-3): the env factory, bit-identity with the
plain simulated env, every training episode saved as a tavi-demo file, human reset/success from the trainer, and a
robot server that dies mid-run: the client stops cleanly and ``--resume`` after the restart keeps every episode."""

from __future__ import annotations

import io
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from tavi.envs import RobotEnv, TaviEnv, make_env
from tavi.envs.robot import Operator, RobotTimeout
from tavi.io import InputError
from tavi.learner import trainer as trainer_mod
from tavi.learner.config import TrainConfig
from tavi.learner.trainer import RobotStopped, episode_path, read_checkpoint, train_tavi

SRC = Path(__file__).resolve().parents[1] / "src"


def _cfg(enc, **kw) -> TrainConfig:
    kw.setdefault("video_every", 0)
    return TrainConfig(task="peg_insertion", image_encoder=enc, **kw)


def _plain_env(task, image_size=84, **_):
    """The env the trainer built before the Robot interface (TaviEnv directly)."""
    return TaviEnv(task, image_size=image_size, render_mode="rgb_array")


def _same_state(a, b, where=""):
    if isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for k in a:
            _same_state(a[k], b[k], f"{where}/{k}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _same_state(x, y, f"{where}[{i}]")
    elif isinstance(a, torch.Tensor):
        assert torch.equal(a, b), where
    elif isinstance(a, np.ndarray):
        np.testing.assert_array_equal(a, b, err_msg=where)
    else:
        assert a == b, where


# --------------------------------------------------------------------------------------------------- the factory
def test_make_env_builds_the_in_process_robot_and_refuses_bad_robots():
    env = make_env("peg_insertion", variation="physics", render_image=False)
    try:
        assert isinstance(env, RobotEnv) and env.task.variation == "physics"
        obs, info = env.reset(seed=0)
        assert obs["image"].shape == (84, 84, 3) and info["broken"] is False
    finally:
        env.close()
    with pytest.raises(InputError, match="expected tcp://HOST:PORT"):
        make_env("peg_insertion", robot="udp://x:1")
    with pytest.raises(ValueError, match="robot must be tcp://HOST:PORT"):
        TrainConfig(task="peg_insertion", robot="localhost:5555")


@pytest.mark.parametrize("learner", ["held_offset", "drqv2"])
def test_training_through_the_robot_interface_is_bit_identical_to_the_plain_env(image_encoder, tmp_path,
                                                                               monkeypatch, learner):
    robot = train_tavi(_cfg(image_encoder, learner=learner, save_episodes=False), tmp_path / "robot",
                       progress=False, max_episodes=2)
    monkeypatch.setattr(trainer_mod, "make_env", _plain_env)
    plain = train_tavi(_cfg(image_encoder, learner=learner, save_episodes=False), tmp_path / "plain",
                       progress=False, max_episodes=2)
    assert isinstance(robot.env, RobotEnv) and isinstance(plain.env, TaviEnv)
    np.testing.assert_array_equal(robot.demo_actions, plain.demo_actions)
    assert robot.history == plain.history
    a, b = (torch.load(tmp_path / d / "policy.pt", weights_only=True) for d in ("robot", "plain"))
    for p in (a, b):  # the camera calibration names the observation image's size (84) instead of the video's
        cam = p["agent"].get("state", {}).get("context", {}).get("camera")
        if cam is not None:
            assert cam.pop("width") == cam.pop("height")
    _same_state(a, b)


# ----------------------------------------------------------------------------------------- episodes as demo files
def test_every_training_episode_is_saved_as_a_demo_file(image_encoder, tmp_path):
    from tavi.data import load_demo

    tr = train_tavi(_cfg(image_encoder), tmp_path / "run", progress=False, max_episodes=2)
    files = sorted((tmp_path / "run" / "episodes").iterdir())
    assert [f.name for f in files] == ["000000.h5", "000001.h5"]
    for ep, f in zip(tr.history, files):
        demo = load_demo(f)
        assert demo.task == "peg_insertion" and demo.robot == "sim:peg_insertion" and demo.source == "sim"
        n = ep["step"] - (tr.history[ep["episode"] - 1]["step"] if ep["episode"] else 0)
        assert len(demo) == n == 95
        assert len(demo.streams["image"]) == n + 1 and demo.streams["image"].data.shape[1:] == (84, 84, 3)
        m = demo.metadata
        assert m["episode"] == ep["episode"] and m["success"] == ep["success"]
        assert m["reward"] == pytest.approx(ep["reward"]) and m["placement"] is not None
        assert set(m["safety"]["counts"]) >= {"joint_limit", "wrist_rate"}
    # the run's episodes are data like any demonstration: validated, inspected, exported to LeRobot
    from tavi.cli import main

    assert main(["data", "validate", str(tmp_path / "run" / "episodes")]) == 0
    assert main(["data", "inspect", str(tmp_path / "run" / "episodes"), "--no-figure", "--no-progress", "--json"]) == 0
    assert main(["data", "export", str(tmp_path / "run" / "episodes"), "--format", "lerobot", "--out",
                 str(tmp_path / "lerobot"), "--no-progress", "--json"]) == 0
    assert (tmp_path / "lerobot" / "meta" / "info.json").is_file()
    # the file is the episode: its commands, sent again at its condition and seed, give its observations again
    from tavi.tasks import Condition, Physics, Placement

    demo = load_demo(files[1])
    m = demo.metadata
    ph = {k: np.inf if v is None else v for k, v in m["physics"].items()}
    env = make_env("peg_insertion")
    try:
        obs, _ = env.reset(seed=m["seed"], options={"condition": Condition(Placement(*m["requested_placement"]),
                                                                            Physics(**ph))})
        np.testing.assert_array_equal(obs["image"], demo.streams["image"].data[0])
        for a in demo.actions:
            obs, *_ = env.step(a)
        # (the file holds the commands as float32: equal up to that rounding)
        np.testing.assert_allclose(obs["hand_joints"], demo.streams["hand_joints"].data[-1], atol=1e-3)
        np.testing.assert_allclose(obs["arm_pose"], demo.streams["arm_pose"].data[-1], atol=1e-3)
    finally:
        env.close()


# ------------------------------------------------------------------------------------------ human reset / success
def test_human_reset_and_success_reach_the_trainer(image_encoder, tmp_path, monkeypatch):
    # one training episode (the demonstration is recorded by the scripted expert in simulation, no operator): Enter
    # for the reset, then a bad and a good success label
    monkeypatch.setattr(sys, "stdin", io.StringIO("\nmaybe\nn\n"))
    prompts = io.StringIO()
    monkeypatch.setattr(sys, "stderr", prompts)
    tr = train_tavi(_cfg(image_encoder, reset="human", success="human"), tmp_path / "run", progress=False,
                    max_episodes=1)
    text = prompts.getvalue()
    assert text.count("reset the peg_insertion scene: object at x=") == 1
    assert "please answer y or n" in text and text.count("success? [y/n]") == 2
    assert tr.history[0]["success"] is False and tr.history[0]["physics"] is None  # a real scene's is unknown
    saved = json.loads((tmp_path / "run" / "config.json").read_text())
    assert saved["reset"] == saved["success"] == "human"


# ------------------------------------------------------------------------------------ a robot server that dies
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _tavi(*args: str) -> list[str]:
    return [sys.executable, "-c", "import sys; from tavi.cli import main; sys.exit(main(sys.argv[1:]))", *args]


def _env() -> dict:
    return {**os.environ, "PYTHONPATH": f"{SRC}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}


def _start_server(port: int, cwd: Path) -> subprocess.Popen:
    """``tavi robot serve --sim`` in a subprocess; returns once it answers."""
    from tavi.envs.remote import RemoteRobot

    proc = subprocess.Popen(_tavi("robot", "serve", "--sim", "--task", "peg_insertion", "--port", str(port)),
                            env=_env(), cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 90
    while True:
        try:
            RemoteRobot(f"tcp://127.0.0.1:{port}", timeout=1.0).close()
            return proc
        except RobotTimeout:
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.monotonic() < deadline, "the robot server did not start within 90 s"


@pytest.mark.slow
def test_killed_server_stops_training_cleanly_and_resume_keeps_every_episode(image_encoder, tmp_path):
    port = _free_port()
    run = tmp_path / "run"
    steps = 4 * 95
    server = _start_server(port, tmp_path)
    try:
        train = subprocess.Popen(_tavi("train", "--out", str(run), "--task", "peg_insertion", "--image-encoder",
                                       image_encoder, "--robot", f"tcp://127.0.0.1:{port}", "--robot-timeout", "2",
                                       "--steps", str(steps), "--video-every", "0", "--no-progress"),
                                 env=_env(), cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        deadline = time.monotonic() + 300
        while not episode_path(run, 1).exists():  # kill the server in episode 2 (or just after episode 1)
            assert train.poll() is None, train.stderr.read().decode()
            assert time.monotonic() < deadline, "two training episodes took more than 300 s"
            time.sleep(0.05)
        server.kill()
        server.wait(10)
        out, err = train.communicate(timeout=120)
        lines = err.decode().strip().splitlines()
        assert train.returncode == 1, err.decode()
        assert len(lines) == 1 and lines[0].startswith("error: RobotStopped: robot at tcp://127.0.0.1:"), lines
        assert "no reply to" in lines[0] and "--resume" in lines[0]
        before = read_checkpoint(run / "checkpoint.pt")
        kept = before["episode"]
        assert 2 <= kept < 4 and [h["episode"] for h in before["history"]] == list(range(kept))
        assert all(episode_path(run, i).exists() for i in range(kept))

        server = _start_server(port, tmp_path)  # the server is back: the run continues where it stopped
        done = subprocess.run(_tavi("train", "--out", str(run), "--resume", "--no-progress"), env=_env(),
                              cwd=tmp_path, capture_output=True, timeout=600)
        assert done.returncode == 0, done.stderr.decode()
        assert json.loads(done.stdout)["episodes"] == 4
    finally:
        for p in (server,):
            if p.poll() is None:
                p.kill()
                p.wait(10)
    after = read_checkpoint(run / "checkpoint.pt")
    assert after["history"][:kept] == before["history"]  # every completed episode kept, unchanged
    assert [h["episode"] for h in after["history"]] == [0, 1, 2, 3]
    assert sorted(f.name for f in (run / "episodes").iterdir()) == [f"{i:06d}.h5" for i in range(4)]
    # and the interrupted run over the network is the uninterrupted in-process run, episode for episode
    ref = train_tavi(_cfg(image_encoder, steps=steps, save_episodes=False), tmp_path / "ref", progress=False)
    assert after["history"] == ref.history


# ------------------------------------------------------------------------------------------------- evaluation
def test_evaluation_through_the_robot_interface_and_a_served_robot_equals_the_plain_env(capsys):
    import threading

    from tavi.cli import main
    from tavi.envs.remote import RobotServer
    from tavi.envs.robot import SimRobot
    from tavi.evaluation import evaluate
    from tavi.tasks.touch import PrivilegedExpertPolicy

    results = []
    for env in (TaviEnv("peg_insertion", render_image=False), make_env("peg_insertion", render_image=False)):
        res, _ = evaluate(env, PrivilegedExpertPolicy(env), placements="random", episodes=3, seed=5)
        env.close()
        results.append(res.to_dict())
    assert results[0] == results[1] and results[0]["successes"] > 0

    robot, port, stop = SimRobot("peg_insertion", image_size=32), _free_port(), threading.Event()
    server = RobotServer(robot, port)

    def serve():
        server.serve(stop)
        robot.close()

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        args = ["eval", "--task", "peg_insertion", "--policy", "expert", "--placements", "random", "--episodes", "3",
                "--seed", "5", "--json", "--no-progress"]
        assert main(args + ["--robot", f"tcp://127.0.0.1:{port}"]) == 0
        served = json.loads(capsys.readouterr().out)
        assert served == results[0]
        # a served robot of another image size is refused for a policy that needs images
        with pytest.raises(InputError, match="serves 32x32 images, the run needs 84x84"):
            make_env("peg_insertion", robot=f"tcp://127.0.0.1:{port}")
        with pytest.raises(InputError, match="serves sim:peg_insertion, not the task sponge_flipping"):
            make_env("sponge_flipping", robot=f"tcp://127.0.0.1:{port}", render_image=False)
    finally:
        stop.set()
        thread.join(10)


def test_resume_may_change_the_run_only_settings_and_nothing_else(image_encoder, tmp_path, capsys):
    from tavi.cli import main

    run = tmp_path / "run"
    train_tavi(_cfg(image_encoder, steps=3 * 95), run, progress=False, max_episodes=1)
    with pytest.raises(ValueError, match="not settings that --resume may change"):
        train_tavi(None, run, resume=True, run_options={"seed": 3})
    assert main(["train", "--out", str(run), "--resume", "--seed", "3", "--no-progress"]) == 2
    assert "--resume continues the run with its own settings; got seed" in capsys.readouterr().err
    assert main(["train", "--out", str(run), "--resume", "--robot", "tcp://127.0.0.1:1", "--robot-timeout", "0.5",
                 "--no-progress"]) == 2
    assert "--robot tcp://127.0.0.1:1: no robot answers there" in capsys.readouterr().err
    assert main(["train", "--out", str(run), "--resume", "--no-save-episodes", "--steps", "190", "--no-progress"]) == 0
    capsys.readouterr()
    saved = json.loads((run / "config.json").read_text())
    assert saved["save_episodes"] is False and saved["steps"] == 190
    assert read_checkpoint(run / "checkpoint.pt")["episode"] == 2
    assert sorted(f.name for f in (run / "episodes").iterdir()) == ["000000.h5"]  # the second one was not saved


@pytest.mark.parametrize("fail_at", [0, 1])
def test_a_robot_failure_names_what_is_kept(image_encoder, tmp_path, monkeypatch, fail_at):
    real = trainer_mod.TaviTrainer.run_episode
    calls = []

    def failing(self, *a, **kw):
        calls.append(1)
        if len(calls) > fail_at:
            raise RobotTimeout("robot at tcp://127.0.0.1:9: no reply to 'command' within 2 s")
        return real(self, *a, **kw)

    monkeypatch.setattr(trainer_mod.TaviTrainer, "run_episode", failing)
    with pytest.raises(RobotStopped) as e:
        train_tavi(_cfg(image_encoder), tmp_path / "run", progress=False, max_episodes=3)
    msg = str(e.value)
    assert msg.startswith("robot at tcp://127.0.0.1:9: no reply to 'command' within 2 s; training stopped in episode")
    if fail_at:
        assert "checkpointed after 1 complete episodes (95 env steps): continue with tavi train --out" in msg
        assert read_checkpoint(tmp_path / "run" / "checkpoint.pt")["episode"] == 1
    else:
        assert "no episode of the run" in msg and "start it again with --overwrite" in msg
        assert not (tmp_path / "run" / "checkpoint.pt").exists()
