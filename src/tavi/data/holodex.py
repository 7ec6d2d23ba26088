"""Import real-robot recordings in the Holo-Dex / T-Dex layout into the ``tavi-demo`` format.

One folder per demonstration (``demonstration_<N>/``), holding:

================================== ========================================== =====================================
file                               datasets                                   becomes
================================== ========================================== =====================================
allegro_joint_states.h5            positions (T, 16) rad, efforts (T, 16),    hand_joints, hand_efforts (optional)
                                   timestamps (T,) s
allegro_commanded_joint_states.h5  positions (T, 16) rad, timestamps (T,) s   hand_commanded
kinova_cartesian_states.h5         positions (T, 3) m, orientations (T, 4),   arm_pose (T, 7): position + quaternion
                                   timestamps (T,) s                          (w, x, y, z)
touch_sensor_values.h5             sensor_values (T, 15, 16, 3) counts,       tactile (T, 15, 4, 4, 3), units
                                   timestamps (T,) s                          ``counts``
cam_<i>_rgb_video.avi              640 x 480 video frames                     image (one camera, ``camera=i``)
cam_<i>_rgb_video.metadata         pickle: dict with ``timestamps`` in **ms** image timestamps (s)
================================== ========================================== =====================================

Assumptions, stated because the layout is not documented by its authors:

* **Tactile**: the 15 XELA sensors keep their order (the reference's grouping puts the thumb's 3 sensors first, then
  4 each for index, middle and ring, proximal to tip - the same as ours); the 16 taxels of a sensor are row-major,
  so taxel ``4 * i + j`` becomes ``[i, j]``; the 3 axes (x, y shear, z normal) are kept as recorded. Values stay in
  raw counts (the units attribute says so); :mod:`tavi.data.normalize` scales them.
* **Arm orientation**: the Kinova file's quaternion is taken as (x, y, z, w) (scipy's order) and reordered to our
  (w, x, y, z), then normalised; a quaternion of (near) zero norm is an error.
* **Joint order**: the Allegro driver's order (index, middle, ring, thumb; knuckle to tip) is the paper's order.
* **Video colour**: ffmpeg decodes the AVI to RGB. OpenCV's BGR is an in-memory convention of the recorder; the file
  itself holds correctly coloured video. If a recording was written with swapped channels, pass ``swap_rb``.
* **Timestamps**: all streams share one clock (Unix seconds); the video metadata's milliseconds are divided by 1000.
  Timestamps are kept as recorded (no re-basing).
* Only one camera is imported (``camera``; default the lowest id); the arm's commands are not in the layout, so the
  preprocessing uses the measured arm pose of the next step as the arm action (as the reference does).

``actions`` (10 Hz, for open-loop replay) are derived on the 10 Hz grid by the preprocessing's action rule
(:mod:`tavi.data.preprocess`, rule 3). Every file is checked before anything is written; problems name the file and
the field, and the output directory appears only when all demonstrations imported.
"""

from __future__ import annotations

import io
import itertools
import logging
import os
import pickle
import re
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from ..io import atomic_dir, check_not_input, check_output_dir
from .demo import (
    Demo,
    DemoFormatError,
    DemoWriter,
    Stream,
    finite_problems,
    natural_key,
    timestamp_problems,
)
from .video import iter_video_frames

log = logging.getLogger(__name__)

HAND_FILE = "allegro_joint_states.h5"
HAND_COMMAND_FILE = "allegro_commanded_joint_states.h5"
ARM_FILE = "kinova_cartesian_states.h5"
TACTILE_FILE = "touch_sensor_values.h5"
REQUIRED_FILES = (HAND_FILE, HAND_COMMAND_FILE, ARM_FILE, TACTILE_FILE)
_CAM_RE = re.compile(r"^cam_(\d+)_rgb_video\.avi$")
ROBOT = "allegro-kinova-xela"


# ----------------------------------------------------------------------------------------------- safe pickle
class _SafeUnpickler(pickle.Unpickler):
    """Unpickles plain containers, numbers, strings and numpy arrays only: a metadata file cannot run code."""

    _ALLOWED = {
        ("builtins", n) for n in ("dict", "list", "tuple", "set", "frozenset", "int", "float", "str", "bytes",
                                  "bool", "complex", "bytearray")
    } | {
        ("collections", "OrderedDict"),
        ("numpy", "ndarray"), ("numpy", "dtype"),
        ("numpy.core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "_reconstruct"),
        ("numpy.core.multiarray", "scalar"), ("numpy._core.multiarray", "scalar"),
        ("numpy.core.numeric", "_frombuffer"), ("numpy._core.numeric", "_frombuffer"),
        ("_codecs", "encode"),  # how protocol 2 stores bytes
    }

    def find_class(self, module: str, name: str):
        if (module, name) not in self._ALLOWED:
            raise pickle.UnpicklingError(f"refusing to unpickle {module}.{name}")
        return super().find_class(module, name)


def read_camera_timestamps(path: Path) -> np.ndarray:
    """Timestamps (s) of a Holo-Dex camera metadata pickle (stored in milliseconds)."""
    if not path.is_file():
        raise DemoFormatError(f"{path}: missing camera metadata (a pickle with 'timestamps' in ms)")
    try:
        with open(path, "rb") as fh:
            meta = _SafeUnpickler(io.BytesIO(fh.read())).load()
    except Exception as e:  # any unpickling failure is a corrupt file
        raise DemoFormatError(f"{path}: not a readable metadata pickle ({type(e).__name__}: {e})") from None
    if not isinstance(meta, dict) or "timestamps" not in meta:
        raise DemoFormatError(f"{path}: metadata has no 'timestamps' entry")
    try:
        ts = np.asarray(meta["timestamps"], dtype=np.float64).reshape(-1) / 1000.0
    except (TypeError, ValueError) as e:
        raise DemoFormatError(f"{path}: field 'timestamps' is not a list of numbers ({e})") from None
    return ts


# ----------------------------------------------------------------------------------------------- h5 streams
def _read_h5(path: Path, keys: dict[str, tuple[int, ...] | None], optional: tuple[str, ...] = ()
             ) -> tuple[dict[str, np.ndarray], list[str]]:
    """Read datasets ``keys`` (per-sample shape to check, or None) of a Holo-Dex h5 file; returns (arrays, problems)."""
    if not path.is_file():
        return {}, [f"{path}: missing file (the Holo-Dex layout needs {', '.join(REQUIRED_FILES)})"]
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        return {}, [f"{path}: not a readable HDF5 file, truncated or corrupt ({e})"]
    out, problems = {}, []
    with f:
        for key, sample_shape in keys.items():
            if key not in f:
                if key not in optional:
                    problems.append(f"{path}: missing dataset {key!r}")
                continue
            try:
                arr = f[key][()]
            except (OSError, TypeError, ValueError) as e:
                problems.append(f"{path}: dataset {key!r} cannot be read, corrupt ({e})")
                continue
            if sample_shape is not None and (arr.ndim != 1 + len(sample_shape) or arr.shape[1:] != sample_shape):
                problems.append(f"{path}: dataset {key!r} has shape {arr.shape}, expected "
                                f"(T, {', '.join(map(str, sample_shape))})")
                continue
            if arr.dtype.kind not in "fiu":
                problems.append(f"{path}: dataset {key!r} has dtype {arr.dtype}, expected numbers")
                continue
            out[key] = arr
    if "timestamps" in out:
        ts = out["timestamps"]
        n = next((len(v) for k, v in out.items() if k != "timestamps"), len(ts))
        if ts.ndim != 1:
            problems.append(f"{path}: dataset 'timestamps' has shape {ts.shape}, expected (T,)")
        elif n == 0 or len(ts) == 0:
            problems.append(f"{path}: empty recording (no samples)")
        else:
            ts = ts.astype(np.float64)
            problems += timestamp_problems(f"{path}: dataset 'timestamps'", ts, n)
            for k, v in out.items():
                if k == "timestamps":
                    continue
                if len(v) != n:
                    problems.append(f"{path}: dataset {k!r} has {len(v)} samples, expected {n} like the others")
                else:
                    problems += finite_problems(f"{path}: dataset {k!r}", v.astype(np.float64))
        out["timestamps"] = ts
    return out, problems


@dataclass
class HolodexRecording:
    """The non-video streams of one Holo-Dex demonstration plus where its camera's video is."""

    folder: Path
    streams: dict[str, Stream]
    video: Path
    video_timestamps: np.ndarray
    camera_id: int


def find_cameras(folder: Path) -> dict[int, Path]:
    return {int(m.group(1)): folder / name for name in os.listdir(folder) if (m := _CAM_RE.match(name))}


def _check_recording(folder: Path, camera: int | None) -> tuple[dict, HolodexRecording | None, list[str]]:
    """Read and check one folder; returns (raw arrays, the recording if every check passed, problems).

    The recording's ``video`` is set whenever the camera files were found, even if other files have problems.
    """
    problems: list[str] = []
    hand, p = _read_h5(folder / HAND_FILE, {"positions": (16,), "efforts": (16,), "timestamps": None},
                       optional=("efforts",))
    problems += p
    cmd, p = _read_h5(folder / HAND_COMMAND_FILE, {"positions": (16,), "timestamps": None})
    problems += p
    arm, p = _read_h5(folder / ARM_FILE, {"positions": (3,), "orientations": (4,), "timestamps": None})
    problems += p
    touch, p = _read_h5(folder / TACTILE_FILE, {"sensor_values": (15, 16, 3), "timestamps": None})
    problems += p
    if "orientations" in arm:
        norms = np.linalg.norm(arm["orientations"].astype(np.float64), axis=1)
        bad = np.flatnonzero(~(norms > 1e-6))
        if len(bad):
            problems.append(f"{folder / ARM_FILE}: dataset 'orientations' has a zero-norm quaternion at sample "
                            f"{int(bad[0])} ({len(bad)} in all)")

    cams = find_cameras(folder)
    video, video_ts, cam_id = None, np.empty(0), -1
    if not cams:
        problems.append(f"{folder}: missing camera video (cam_<N>_rgb_video.avi with its .metadata)")
    else:
        cam_id = min(cams) if camera is None else camera
        if cam_id not in cams:
            problems.append(f"{folder}: no video for camera {cam_id} (found cameras {sorted(cams)})")
        else:
            video = cams[cam_id]
            meta = video.with_suffix(".metadata")
            try:
                video_ts = read_camera_timestamps(meta)
                if len(video_ts) == 0:
                    problems.append(f"{meta}: field 'timestamps' is empty (no frames)")
                else:
                    problems += timestamp_problems(f"{meta}: field 'timestamps'", video_ts, len(video_ts))
            except DemoFormatError as e:
                problems += e.problems
            try:  # decode the first frame: an unreadable video is caught before anything is written
                if next(iter_video_frames(video), None) is None:
                    problems.append(f"{video}: video has no frames")
            except ValueError as e:
                problems.append(str(e))
    raw = {"video": video, "video_ts": video_ts, "camera_id": cam_id}
    if problems:
        return raw, None, problems
    q_xyzw = arm["orientations"].astype(np.float64)
    q_wxyz = q_xyzw[:, [3, 0, 1, 2]] / np.linalg.norm(q_xyzw, axis=1, keepdims=True)
    streams = {
        "tactile": Stream(touch["sensor_values"].reshape(-1, 15, 4, 4, 3).astype(np.float32), touch["timestamps"],
                          "counts", "XELA uSkin raw counts: 15 sensors x 4x4 taxels (row-major) x (x, y, z)",
                          _nominal_rate(touch["timestamps"])),
        "hand_joints": Stream(hand["positions"].astype(np.float32), hand["timestamps"], "rad",
                              "Allegro measured joint angles", _nominal_rate(hand["timestamps"])),
        "hand_commanded": Stream(cmd["positions"].astype(np.float32), cmd["timestamps"], "rad",
                                 "Allegro commanded joint angles", _nominal_rate(cmd["timestamps"])),
        "arm_pose": Stream(np.concatenate([arm["positions"], q_wxyz], axis=1).astype(np.float32),
                           arm["timestamps"], "m, quaternion wxyz",
                           "Kinova end-effector pose; quaternion read as (x, y, z, w), stored (w, x, y, z)",
                           _nominal_rate(arm["timestamps"])),
    }
    if "efforts" in hand:
        streams["hand_efforts"] = Stream(hand["efforts"].astype(np.float32), hand["timestamps"], "driver units",
                                         "Allegro joint efforts as reported", _nominal_rate(hand["timestamps"]))
    return raw, HolodexRecording(folder, streams, video, video_ts, cam_id), []


def read_recording(folder: str | os.PathLike, camera: int | None = None) -> HolodexRecording:
    """Read and check the h5 streams and camera timestamps of one demonstration folder (the video is only probed).

    Raises :class:`DemoFormatError` listing every problem found.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise DemoFormatError(f"{folder}: no such demonstration folder")
    _, rec, problems = _check_recording(folder, camera)
    if problems:
        raise DemoFormatError.from_problems(problems)
    return rec


def _nominal_rate(ts: np.ndarray) -> float:
    """The median sample rate of a real stream (Hz), as its nominal rate."""
    if len(ts) < 2:
        return 0.0
    return float(round(1.0 / np.median(np.diff(ts)), 3))


def _prepare_frame(frame: np.ndarray, image_size: int | None, swap_rb: bool) -> np.ndarray:
    if swap_rb:
        frame = frame[..., ::-1]
    if image_size:
        from PIL import Image

        h, w = frame.shape[:2]
        s = min(h, w)
        top, left = (h - s) // 2, (w - s) // 2
        img = Image.fromarray(np.ascontiguousarray(frame[top:top + s, left:left + s]))
        frame = np.asarray(img.resize((image_size, image_size), Image.BILINEAR))
    return np.ascontiguousarray(frame, dtype=np.uint8)


# ----------------------------------------------------------------------------------------------- discovery
def find_demonstrations(path: str | os.PathLike) -> list[Path]:
    """A demonstration folder itself, or its subfolders that look like demonstrations, in natural order."""
    path = Path(path)
    if not path.is_dir():
        raise DemoFormatError(f"{path}: no such directory")
    if (path / HAND_FILE).exists() or find_cameras(path):
        return [path]
    subs = sorted((p for p in path.iterdir() if p.is_dir() and not p.name.startswith(".")),
                  key=lambda p: natural_key(p.name))
    demos = [p for p in subs if p.name.startswith("demonstration") or any((p / f).exists() for f in REQUIRED_FILES)]
    if not demos:
        raise DemoFormatError(f"{path}: no Holo-Dex demonstrations here (expected demonstration_<N>/ folders with "
                              f"{', '.join(REQUIRED_FILES)} and cam_<N>_rgb_video.avi)")
    return demos


def _derived_actions(rec: HolodexRecording, control_hz: float) -> tuple[np.ndarray, np.ndarray]:
    from .preprocess import PreprocessConfig, control_actions

    image_stub = Stream(np.empty((0, 1, 1, 3), np.uint8), rec.video_timestamps)
    demo = Demo(task="", streams={**rec.streams, "image": image_stub}, actions=np.empty((0, 23)),
                action_timestamps=np.empty(0))
    return control_actions(demo, PreprocessConfig(rate_hz=control_hz, drop_still=False), str(rec.folder))


def _write_demo(rec: HolodexRecording, path: Path, task: str, control_hz: float, image_size: int | None,
                swap_rb: bool) -> dict:
    actions, action_ts = _derived_actions(rec, control_hz)
    frames = (_prepare_frame(f, image_size, swap_rb) for f in iter_video_frames(rec.video))
    try:
        first = next(frames, None)
    except ValueError as e:
        raise DemoFormatError(str(e)) from None
    if first is None:
        raise DemoFormatError(f"{rec.video}: video has no frames")
    camera = {"name": f"cam_{rec.camera_id}", "id": rec.camera_id, "source_file": rec.video.name,
              "height": int(first.shape[0]), "width": int(first.shape[1])}
    metadata = {"imported_from": str(rec.folder), "format": "holodex", "image_size": image_size,
                "swap_rb": swap_rb, "actions": "derived on the control grid: hand = latest command before "
                                              "t + 1/rate, arm = measured pose at t + 1/rate"}
    with DemoWriter(path, task=task, robot=ROBOT, source="real", control_hz=control_hz, camera=camera,
                    metadata=metadata) as w:
        for name, s in rec.streams.items():
            w.write_stream(name, s)
        try:
            n = w.write_frames("image", itertools.chain([first], frames), rec.video_timestamps, "rgb",
                               f"camera {rec.camera_id}", _nominal_rate(rec.video_timestamps))
        except DemoFormatError:
            raise
        except ValueError as e:  # a decoding failure part-way through the video
            raise DemoFormatError(str(e)) from None
        if n != len(rec.video_timestamps):
            raise DemoFormatError(f"{rec.video}: video has {n} frames but {rec.video.with_suffix('.metadata').name}"
                                  f" field 'timestamps' has {len(rec.video_timestamps)}")
        w.write_actions(actions, action_ts, "derived on the control grid from hand_commanded and arm_pose")
    return {"frames": n, "actions": len(actions)}


def import_holodex(path: str | os.PathLike, out: str | os.PathLike, *, task: str | None = None,
                   camera: int | None = None, image_size: int | None = None, swap_rb: bool = False,
                   control_hz: float = 10.0, overwrite: bool = False, progress: bool = False) -> dict:
    """Import Holo-Dex demonstrations under ``path`` into ``out/<demonstration>.h5``, all or nothing.

    Args:
        task: task name stored in the files (default: the name of the folder holding the demonstrations).
        camera: camera id to import (default: the lowest id found).
        image_size: if set, centre-crop frames to a square and resize to this side (pixels).
        swap_rb: swap the red and blue channels (for recordings written with swapped channels).
        control_hz: rate of the derived ``actions``.
        overwrite: replace a non-empty ``out`` (never the recordings themselves: ``out`` may not contain them).
        progress: a bar of the demonstrations on stderr.
    """
    from .._progress import progress_bar

    path, out = Path(path), Path(out)
    check_not_input(out, [path], "output directory")
    check_output_dir(out, overwrite)
    folders = find_demonstrations(path)
    if task is None:
        task = (folders[0].parent.name if folders[0] != path else path.parent.name) or "unknown"
    recordings, problems = [], []
    for folder in folders:  # check every demonstration before writing anything
        try:
            recordings.append(read_recording(folder, camera))
        except DemoFormatError as e:
            problems += e.problems
    if problems:
        raise DemoFormatError.from_problems(problems)
    summary = {"out": str(out), "task": task, "demos": {}}
    with atomic_dir(out, overwrite) as tmp:
        for rec in progress_bar(recordings, progress, desc="import", unit="demo"):
            info = _write_demo(rec, tmp / f"{rec.folder.name}.h5", task, control_hz, image_size, swap_rb)
            summary["demos"][rec.folder.name] = {
                **info, **{name: len(s) for name, s in rec.streams.items()},
                "duration_s": round(float(rec.streams["hand_joints"].timestamps[-1]
                                          - rec.streams["hand_joints"].timestamps[0]), 3)}
            log.info("imported %s: %s", rec.folder, info)
    return summary


def holodex_problems(path: str | os.PathLike, camera: int | None = None, decode_video: bool = True) -> list[str]:
    """Every problem that would stop :func:`import_holodex`; ``decode_video`` decodes each video to count its
    frames against its timestamps."""
    try:
        folders = find_demonstrations(path)
    except DemoFormatError as e:
        return e.problems
    out: list[str] = []
    for folder in folders:
        raw, _, problems = _check_recording(folder, camera)
        out += problems
        video, ts = raw["video"], raw["video_ts"]
        if not decode_video or video is None or any(str(video) in p for p in problems):
            continue
        try:
            n = sum(1 for _ in iter_video_frames(video))
        except ValueError as e:
            out.append(str(e))
            continue
        if len(ts) and n != len(ts):
            out.append(f"{video}: video has {n} frames but {video.with_suffix('.metadata').name} field "
                       f"'timestamps' has {len(ts)}")
    return out


def is_holodex(path: str | os.PathLike) -> bool:
    try:
        find_demonstrations(path)
        return True
    except DemoFormatError:
        return False
