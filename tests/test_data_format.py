"""The tavi-demo format and multi-rate recording in simulation."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from tavi.data import RecordingRates, load_demo, record_demo, save_demo
from tavi.data.demo import FORMAT_VERSION, Demo, DemoFormatError, Stream, open_demo
from tavi.envs import TaviEnv
from tavi.tasks import make_task
from tavi.evaluation.evaluate import run_episode
from tavi.evaluation.policies import ExpertPolicy

RATES = {"image": 30.0, "tactile": 100.0, "hand_joints": 300.0, "arm_pose": 100.0, "hand_commanded": 10.0,
         "arm_commanded": 10.0}


@pytest.fixture(scope="module")
def sponge():
    """The nominal expert demo of sponge flipping, recorded multi-rate, and a plain run of the same episode."""
    env = TaviEnv("sponge_flipping")
    demo, _ = record_demo(env, seed=0)
    plain = run_episode(env, ExpertPolicy(env.task), placement=env.config.nominal, seed=0, record=True)
    env.close()
    return demo, plain


def test_streams_have_their_own_rates(sponge):
    demo, _ = sponge
    length = make_task("sponge_flipping").config.episode_length / 10
    for name, rate in RATES.items():
        s = demo.streams[name]
        assert s.nominal_rate_hz == rate
        expected = int(round(length * rate)) + (0 if name.endswith("commanded") else 1)
        assert len(s) == expected, name
        # every tick k / rate is served by the physics substep nearest to it (2 ms grid -> within 1 ms)
        ticks = np.arange(len(s)) / rate
        assert np.max(np.abs(s.timestamps - ticks)) <= 0.001 + 1e-9, name
        assert np.all(np.diff(s.timestamps) > 0)
        on_grid = s.timestamps / 0.002
        np.testing.assert_allclose(on_grid, np.round(on_grid), atol=1e-6)
    assert demo.streams["tactile"].units == "N"
    assert demo.streams["image"].data.shape[1:] == (84, 84, 3)
    assert set(np.round(np.diff(demo.streams["image"].timestamps), 6)) == {0.032, 0.034}


def test_recording_does_not_change_the_physics_and_matches_env_observations(sponge):
    demo, plain = sponge
    np.testing.assert_array_equal(demo.actions, np.asarray(plain.actions, dtype=np.float32))
    assert demo.metadata["success"] == plain.success
    # at every 0.1 s each stream has a sample, and it is the env's observation at that step
    for name, key in (("hand_joints", "hand_joints"), ("tactile", "tactile"), ("arm_pose", "arm_pose"),
                      ("image", "image")):
        s = demo.streams[name]
        rows = np.searchsorted(s.timestamps, np.arange(len(plain.observations)) * 0.1 + 1e-6) - 1
        np.testing.assert_allclose(s.timestamps[rows], np.arange(len(plain.observations)) * 0.1, atol=1e-9)
        np.testing.assert_array_equal(s.data[rows], np.stack([o[key] for o in plain.observations]), err_msg=name)
    # commands are stamped when sent, one per control step
    np.testing.assert_allclose(demo.action_timestamps, np.arange(make_task("sponge_flipping").config.episode_length) * 0.1, atol=1e-9)
    np.testing.assert_array_equal(demo.streams["hand_commanded"].data, demo.actions[:, :16])
    np.testing.assert_array_equal(demo.streams["arm_commanded"].data, demo.actions[:, 16:])


def test_save_load_round_trip(sponge, tmp_path):
    demo, _ = sponge
    path = save_demo(demo, tmp_path / "demo.h5")
    back = load_demo(path)
    assert back.task == "sponge_flipping" and back.source == "sim" and back.robot == demo.robot
    assert back.camera == demo.camera and back.camera["width"] == 84
    assert back.metadata["rates_hz"]["hand_joints_hz"] == 300.0
    for name, s in demo.streams.items():
        b = back.streams[name]
        np.testing.assert_array_equal(b.data, s.data)
        np.testing.assert_array_equal(b.timestamps, s.timestamps)
        assert (b.units, b.nominal_rate_hz) == (s.units, s.nominal_rate_hz)
    np.testing.assert_array_equal(back.actions, demo.actions)
    with h5py.File(path) as f:
        assert f.attrs["format_version"] == FORMAT_VERSION == 2
        assert f["streams/tactile"].attrs["units"] == "N"
        assert json.loads(f.attrs["camera"])["name"] == "front"
    with open_demo(path) as f:  # lazy reading of chosen rows, any order, repeats allowed
        rows = np.array([5, 2, 2, 100])
        np.testing.assert_array_equal(f.read("image", rows), demo.streams["image"].data[rows])
    assert [p.name for p in tmp_path.iterdir()] == ["demo.h5"]  # no temporary left behind


def test_rates_are_configurable_and_checked():
    env = TaviEnv("peg_insertion", image_size=32)
    demo, _ = record_demo(env, rates=RecordingRates(camera_hz=15.0, tactile_hz=50.0, hand_joints_hz=500.0,
                                                    arm_hz=20.0))
    n = env.config.episode_length
    assert len(demo.streams["image"]) == int(n / 10 * 15) + 1
    assert len(demo.streams["tactile"]) == int(n / 10 * 50) + 1
    assert len(demo.streams["hand_joints"]) == n * 50 + 1  # 500 Hz = every substep
    assert len(demo.streams["arm_pose"]) == int(n / 10 * 20) + 1
    with pytest.raises(ValueError, match="hand_joints_hz"):
        record_demo(env, rates=RecordingRates(hand_joints_hz=1000.0))
    env.close()


def _v1_file(path, n=11):
    """A version-1 file as the foundation issue wrote it (10 Hz streams, commanded streams hold the target in
    execution, actions at send times)."""
    ts = np.arange(n) / 10.0
    with h5py.File(path, "w") as f:
        f.attrs.update(format="tavi-demo", format_version=1, robot="r", task="t", source="sim", control_hz=10.0,
                       metadata="{}")
        arrays = {"image": np.zeros((n, 8, 8, 3), np.uint8), "tactile": np.zeros((n, 15, 4, 4, 3), np.float32),
                  "hand_joints": np.tile(np.linspace(0, 1, n)[:, None], 16).astype(np.float32),
                  "arm_pose": np.tile([0, 0, 0.2, 1, 0, 0, 0], (n, 1)).astype(np.float32)}
        for name, data in arrays.items():
            g = f.create_group(f"streams/{name}")
            g.create_dataset("data", data=data)
            g.create_dataset("timestamps", data=ts)
            g.attrs["units"] = "N" if name == "tactile" else ""
        actions = np.arange((n - 1) * 23, dtype=np.float32).reshape(n - 1, 23)
        f.create_dataset("actions/data", data=actions)
        f.create_dataset("actions/timestamps", data=ts[:-1])
    return actions


def test_version_1_files_are_still_read(tmp_path):
    from tavi.data.preprocess import PreprocessConfig, align_file

    actions = _v1_file(tmp_path / "v1.h5")
    demo = load_demo(tmp_path / "v1.h5")
    assert demo.camera == {} and demo.streams["hand_joints"].nominal_rate_hz == 0.0
    aligned = align_file(tmp_path / "v1.h5", PreprocessConfig(drop_still=False))
    np.testing.assert_array_equal(aligned.action[:10], actions)  # v1: the actions group is the command stream
    np.testing.assert_array_equal(aligned.action[10], actions[-1])


def test_invalid_demo_is_not_saved(tmp_path):
    s = Stream(np.zeros((3, 16), np.float32), np.array([0.0, 0.1, 0.1]))
    demo = Demo(task="t", streams={"hand_joints": s}, actions=np.zeros((2, 23), np.float32),
                action_timestamps=np.array([0.0, 0.1]))
    with pytest.raises(DemoFormatError) as e:
        save_demo(demo, tmp_path / "bad.h5")
    assert "missing stream 'image'" in str(e.value) and "streams/hand_joints/timestamps" in str(e.value)
    assert len(e.value.problems) == 4  # image, tactile, arm_pose missing; duplicated timestamp
    assert list(tmp_path.iterdir()) == []
