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
