"""Importing Holo-Dex / T-Dex recordings; the tests write small recordings in that layout themselves."""

from __future__ import annotations

import json
import pickle

import h5py
import imageio.v2 as imageio
import numpy as np
import pytest

from tavi.cli import main
from tavi.data import load_demo
from tavi.data.demo import DemoFormatError
from tavi.data.holodex import import_holodex
from tavi.data.preprocess import load_aligned

T0 = 1.7e9  # Unix seconds, as the real recorder stamps them
RATES = {"hand": 100.0, "cmd": 50.0, "arm": 100.0, "touch": 100.0, "cam": 15.0}


def _ts(rate: float, duration: float) -> np.ndarray:
    return T0 + np.arange(int(duration * rate) + 1) / rate


def _h5(path, **datasets) -> None:
    with h5py.File(path, "w") as f:
        for k, v in datasets.items():
            f.create_dataset(k, data=v)


def tactile_values(n: int) -> np.ndarray:
    """(n, 15, 16, 3): value = 1000 * sensor + 10 * taxel + axis, plus the sample index."""
    s, t, a = np.meshgrid(np.arange(15), np.arange(16), np.arange(3), indexing="ij")
    return (1000.0 * s + 10.0 * t + a)[None] + np.arange(n)[:, None, None, None]


def write_holodex(folder, duration: float = 1.0, cameras=(0,), size=(24, 32)) -> dict:
    """One demonstration in the Holo-Dex layout; returns what was written."""
    folder.mkdir(parents=True, exist_ok=True)
    t = {k: _ts(r, duration) for k, r in RATES.items()}
    n = {k: len(v) for k, v in t.items()}
    q = np.linspace(0, 1.0, n["hand"])[:, None]
    hand = (0.3 + 0.5 * q * np.ones(16)).astype(np.float64)
    _h5(folder / "allegro_joint_states.h5", positions=hand, efforts=np.full((n["hand"], 16), 0.1),
        timestamps=t["hand"])
    _h5(folder / "allegro_commanded_joint_states.h5",
        positions=0.3 + 0.5 * np.linspace(0, 1.0, n["cmd"])[:, None] * np.ones(16), timestamps=t["cmd"])
    yaw = np.linspace(0, 0.5, n["arm"])
    xyzw = np.stack([np.zeros_like(yaw), np.zeros_like(yaw), np.sin(yaw / 2), np.cos(yaw / 2)], axis=1)
    pos = np.stack([np.linspace(0.4, 0.45, n["arm"]), np.zeros(n["arm"]), np.full(n["arm"], 0.3)], axis=1)
    _h5(folder / "kinova_cartesian_states.h5", positions=pos, orientations=xyzw, timestamps=t["arm"])
    _h5(folder / "touch_sensor_values.h5", sensor_values=tactile_values(n["touch"]), timestamps=t["touch"])
    h, w = size
    for cam in cameras:
        writer = imageio.get_writer(folder / f"cam_{cam}_rgb_video.avi", format="FFMPEG", fps=RATES["cam"],
                                    codec="rawvideo", output_params=["-pix_fmt", "bgr24"], macro_block_size=1,
                                    ffmpeg_log_level="error")
        for k in range(n["cam"]):
            frame = np.zeros((h, w, 3), np.uint8)
            frame[..., 0] = (10 * k + cam) % 256  # red encodes the frame index
            frame[..., 2] = 200
            writer.append_data(frame)
        writer.close()
        ms = t["cam"] * 1000.0  # camera 1 stores a numpy array (pickle protocol 2), the others a list
        with open(folder / f"cam_{cam}_rgb_video.metadata", "wb") as fh:
            pickle.dump({"timestamps": ms if cam == 1 else list(ms), "num_image_frames": n["cam"]}, fh, protocol=2)
    return {"t": t, "hand": hand, "pos": pos, "xyzw": xyzw}


def test_import_maps_layout_units_and_axes(tmp_path):
    src = tmp_path / "sponge" / "demonstration_1"
    written = write_holodex(src, cameras=(0, 1))
    res = import_holodex(tmp_path / "sponge", tmp_path / "out", camera=1)
    assert res["task"] == "sponge" and list(res["demos"]) == ["demonstration_1"]
    demo = load_demo(tmp_path / "out" / "demonstration_1.h5")
    assert demo.source == "real" and demo.task == "sponge" and demo.camera["id"] == 1
    assert (demo.camera["width"], demo.camera["height"]) == (32, 24)
    tac = demo.streams["tactile"]
    assert tac.units == "counts" and tac.data.shape == (101, 15, 4, 4, 3)
    raw = tactile_values(101)
    for s, i, j, a in ((0, 0, 0, 0), (3, 1, 2, 2), (14, 3, 3, 1)):  # taxel 4 i + j -> [i, j], axes kept
        np.testing.assert_array_equal(tac.data[:, s, i, j, a], raw[:, s, 4 * i + j, a])
    np.testing.assert_array_equal(tac.timestamps, written["t"]["touch"])
    arm = demo.streams["arm_pose"].data
    np.testing.assert_allclose(arm[:, :3], written["pos"], rtol=1e-6)
    np.testing.assert_allclose(arm[:, 3:], written["xyzw"][:, [3, 0, 1, 2]], atol=1e-6)  # (x,y,z,w) -> (w,x,y,z)
    img = demo.streams["image"]
    np.testing.assert_allclose(img.timestamps, written["t"]["cam"], rtol=0, atol=1e-6)  # ms -> s
    assert img.data.shape == (16, 24, 32, 3)
    np.testing.assert_array_equal(img.data[:, 0, 0, 0], 10 * np.arange(16) + 1)  # red stays red (camera 1)
    assert np.all(img.data[..., 2] == 200) and np.all(img.data[..., 1] == 0)
    assert demo.streams["hand_efforts"].data.shape == (101, 16)
    assert "arm_commanded" not in demo.streams
    assert demo.actions.shape == (11, 23)  # derived on the 10 Hz grid
    np.testing.assert_allclose(demo.action_timestamps, T0 + np.arange(11) / 10.0)


def test_cli_import_then_validate_and_preprocess(tmp_path, capsys):
    for k in (10, 2):
        write_holodex(tmp_path / "task" / f"demonstration_{k}", duration=2.0 if k == 2 else 1.0)
    out = tmp_path / "imported"
    assert main(["data", "import", str(tmp_path / "task"), "--format", "holodex", "--out", str(out), "--json",
                 "--image-size", "16"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert list(res["demos"]) == ["demonstration_2", "demonstration_10"]  # natural order
    assert load_demo(out / "demonstration_2.h5").streams["image"].data.shape[1:] == (16, 16, 3)
    assert main(["data", "validate", str(out)]) == 0
    assert capsys.readouterr().out.strip().endswith("(demo directory): ok")
    assert main(["data", "preprocess", str(out), "--out", str(tmp_path / "al.h5"), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["grid_per_demo"] == {"demonstration_2": 21, "demonstration_10": 11}
    d = load_aligned(tmp_path / "al.h5")[0]
    assert d.tactile_units == "counts" and d.source == "real"
    # the arm has no command stream: its action is the measured pose one step later
    assert "action_arm:arm_pose" in d.indices
    # import refuses to overwrite a non-empty output
    assert main(["data", "import", str(tmp_path / "task"), "--format", "holodex", "--out", str(out)]) == 2
    assert "not empty" in capsys.readouterr().err


def _rewrite(path, key, fn):
    with h5py.File(path, "r") as f:
        data = {k: f[k][()] for k in f}
    data[key] = fn(data[key])
    _h5(path, **data)


def _drop_key(path, key):
    with h5py.File(path, "a") as f:
        del f[key]


def _pickle(path, obj):
    with open(path, "wb") as fh:
        pickle.dump(obj, fh)


class _Evil:
    def __reduce__(self):
        import os

        return (os.system, ("echo pwned",))


BAD_CASES = {
    "missing tactile file": (lambda d: (d / "touch_sensor_values.h5").unlink(), "touch_sensor_values.h5",
                             "missing file"),
    "missing key": (lambda d: _drop_key(d / "allegro_joint_states.h5", "positions"), "allegro_joint_states.h5",
                    "missing dataset 'positions'"),
    "tactile shape": (lambda d: _rewrite(d / "touch_sensor_values.h5", "sensor_values", lambda v: v[:, :, :15]),
                      "touch_sensor_values.h5", "'sensor_values' has shape"),
    "NaN": (lambda d: _rewrite(d / "kinova_cartesian_states.h5", "positions",
                               lambda v: np.where(np.arange(len(v))[:, None] == 7, np.nan, v)),
            "kinova_cartesian_states.h5", "'positions' contains NaN"),
    "inf": (lambda d: _rewrite(d / "allegro_commanded_joint_states.h5", "positions",
                               lambda v: np.where(v > 0.7, np.inf, v)),
            "allegro_commanded_joint_states.h5", "'positions' contains NaN or infinite"),
    "non-monotonic timestamps": (lambda d: _rewrite(d / "allegro_commanded_joint_states.h5", "timestamps",
                                                    lambda v: v[[0, 2, 1, *range(3, len(v))]]),
                                 "allegro_commanded_joint_states.h5", "'timestamps' must be strictly increasing "
                                                                      "(non-monotonic)"),
    "duplicated timestamps": (lambda d: _rewrite(d / "touch_sensor_values.h5", "timestamps",
                                                 lambda v: np.where(np.arange(len(v)) == 5, v[4], v)),
                              "touch_sensor_values.h5", "(duplicated)"),
    "timestamps length": (lambda d: _rewrite(d / "allegro_joint_states.h5", "timestamps", lambda v: v[:-3]),
                          "allegro_joint_states.h5", "'timestamps' has shape (98,), expected (101,)"),
    "mismatched efforts": (lambda d: _rewrite(d / "allegro_joint_states.h5", "efforts", lambda v: v[:-1]),
                           "allegro_joint_states.h5", "'efforts' has 100 samples, expected 101"),
    "truncated h5": (lambda d: (d / "allegro_joint_states.h5").write_bytes(
        (d / "allegro_joint_states.h5").read_bytes()[:3000]), "allegro_joint_states.h5", "truncated or corrupt"),
    "zero quaternion": (lambda d: _rewrite(d / "kinova_cartesian_states.h5", "orientations",
                                           lambda v: np.where(np.arange(len(v))[:, None] == 3, 0.0, v)),
                        "kinova_cartesian_states.h5", "zero-norm quaternion at sample 3"),
    "empty recording": (lambda d: _h5(d / "kinova_cartesian_states.h5", positions=np.zeros((0, 3)),
                                      orientations=np.zeros((0, 4)), timestamps=np.zeros(0)),
                        "kinova_cartesian_states.h5", "empty recording"),
    "corrupt video": (lambda d: (d / "cam_0_rgb_video.avi").write_bytes(b"RIFF\x00\x00\x00\x00AVI garbage" * 50),
                      "cam_0_rgb_video.avi", "not a readable video"),
    "missing video": (lambda d: (d / "cam_0_rgb_video.avi").unlink(), "demonstration_1", "missing camera video"),
    "frame count": (lambda d: _pickle(d / "cam_0_rgb_video.metadata",
                                      {"timestamps": list(_ts(15.0, 1.0) * 1000) + [T0 * 1000 + 2000]}),
                    "cam_0_rgb_video.avi", "video has 16 frames but cam_0_rgb_video.metadata field 'timestamps' "
                                           "has 17"),
    "metadata without timestamps": (lambda d: _pickle(d / "cam_0_rgb_video.metadata", {"fps": 15}),
                                    "cam_0_rgb_video.metadata", "no 'timestamps'"),
    "malicious pickle": (lambda d: _pickle(d / "cam_0_rgb_video.metadata", {"timestamps": _Evil()}),
                         "cam_0_rgb_video.metadata", "refusing to unpickle posix.system"),
    "corrupt pickle": (lambda d: (d / "cam_0_rgb_video.metadata").write_bytes(b"\x80\x04not a pickle"),
                       "cam_0_rgb_video.metadata", "not a readable metadata pickle"),
}


@pytest.mark.parametrize("case", list(BAD_CASES))
def test_bad_recordings_give_clear_errors_and_leave_nothing(tmp_path, case):
    breaker, file_name, message = BAD_CASES[case]
    root = tmp_path / "task"
    write_holodex(root / "demonstration_0")
    write_holodex(root / "demonstration_1")
    breaker(root / "demonstration_1")
    before = sorted(p.name for p in tmp_path.iterdir())
    with pytest.raises(DemoFormatError) as e:
        import_holodex(root, tmp_path / "out")
    text = str(e.value)
    assert file_name in text and message in text, text
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # no output, no temporary directory


def test_validate_lists_every_problem(tmp_path, capsys):
    root = tmp_path / "task"
    write_holodex(root / "demonstration_0")
    write_holodex(root / "demonstration_1")
    (root / "demonstration_0" / "touch_sensor_values.h5").unlink()
    _rewrite(root / "demonstration_1" / "allegro_joint_states.h5", "positions", lambda v: v * np.nan)
    _pickle(root / "demonstration_1" / "cam_0_rgb_video.metadata", {"timestamps": [1.0, 2.0]})
    assert main(["data", "validate", str(root), "--json"]) == 1
    res = json.loads(capsys.readouterr().out)
    assert res["kind"] == "holodex" and not res["ok"]
    text = "\n".join(res["problems"])
    assert "demonstration_0/touch_sensor_values.h5: missing file" in text
    assert "demonstration_1/allegro_joint_states.h5: dataset 'positions' contains NaN" in text
    assert "video has 16 frames" in text
    assert main(["data", "validate", str(tmp_path / "nothing_here")]) == 1
