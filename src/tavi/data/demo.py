"""The demonstration format (HDF5, one file per demonstration).

Layout of ``demo.h5`` (format ``tavi-demo``, version 1)::

    /                       attrs: format, format_version, robot, task, source ("sim" | "real"),
                                   control_hz, created (ISO 8601), metadata (JSON: placement, seed, success...)
    /streams/<name>/data         one sample per row
    /streams/<name>/timestamps   (N,) float64 seconds, strictly increasing, shared clock for all streams
                                 attrs of the group: units, description
    /actions/data                (T, 23) float32 commanded targets in the action order of the env
    /actions/timestamps          (T,) float64 seconds: action k is sent at timestamps[k]

Every stream carries its own timestamps, so streams recorded at different rates (a real robot's camera, tactile
sensors and joint encoders) fit the same format. Streams written by the simulator:

================ ======================= ======= =====================================================
name             data                    units   meaning
================ ======================= ======= =====================================================
image            (N, H, W, 3) uint8      rgb     fixed ``front`` camera
tactile          (N, 15, 4, 4, 3) float32 N      taxel forces, pad frames (see :mod:`tavi.robot.tactile`)
hand_joints      (N, 16) float32         rad     measured joint angles, paper order
hand_commanded   (N, 16) float32         rad     latest joint target sent (home pose before the first)
arm_pose         (N, 7) float32          m, quat palm position and unit quaternion (w, x, y, z)
arm_commanded    (N, 7) float32          m, quat latest palm target sent (home pose before the first)
================ ======================= ======= =====================================================

Files are written to a temporary name and renamed, so a failed write never leaves a partial demonstration.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import h5py
import numpy as np

FORMAT_NAME = "tavi-demo"
FORMAT_VERSION = 1
ACTION_DIM = 23

#: Expected per-sample shape (None = any) and dtype kind of each known stream.
STREAM_SPECS: dict[str, tuple[tuple[int | None, ...], str, str]] = {
    "image": ((None, None, 3), "u", "rgb"),
    "tactile": ((15, 4, 4, 3), "f", "N"),
    "hand_joints": ((16,), "f", "rad"),
    "hand_commanded": ((16,), "f", "rad"),
    "arm_pose": ((7,), "f", "m, quaternion wxyz"),
    "arm_commanded": ((7,), "f", "m, quaternion wxyz"),
}
REQUIRED_STREAMS = ("image", "tactile", "hand_joints", "arm_pose")


class DemoFormatError(ValueError):
    """A demonstration file that does not follow the format; the message names the file and the field."""


@dataclass
class Stream:
    data: np.ndarray
    timestamps: np.ndarray
    units: str = ""
    description: str = ""

    @property
    def rate_hz(self) -> float:
        if len(self.timestamps) < 2:
            return float("nan")
        return float((len(self.timestamps) - 1) / (self.timestamps[-1] - self.timestamps[0]))


@dataclass
class Demo:
    """One demonstration: named streams, the commanded actions, and metadata."""

    task: str
    streams: dict[str, Stream]
    actions: np.ndarray
    action_timestamps: np.ndarray
    robot: str = "tavi-sim-allegro"
    source: str = "sim"
    control_hz: float = 10.0
    metadata: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.actions)


def _check_timestamps(path, name: str, ts: np.ndarray, n: int) -> None:
    if ts.ndim != 1 or len(ts) != n:
        raise DemoFormatError(f"{path}: {name}/timestamps has shape {ts.shape}, expected ({n},) to match data")
    if not np.all(np.isfinite(ts)):
        raise DemoFormatError(f"{path}: {name}/timestamps contains NaN or infinite values")
    if n > 1 and not np.all(np.diff(ts) > 0):
        k = int(np.flatnonzero(np.diff(ts) <= 0)[0])
        raise DemoFormatError(
            f"{path}: {name}/timestamps must be strictly increasing; sample {k + 1} ({ts[k + 1]!r}) "
            f"follows {ts[k]!r}"
        )


def _check_stream(path, name: str, s: Stream) -> None:
    d = np.asarray(s.data)
    if len(d) == 0:
        raise DemoFormatError(f"{path}: stream {name!r} is empty")
    _check_timestamps(path, f"streams/{name}", np.asarray(s.timestamps), len(d))
    if name in STREAM_SPECS:
        shape, kind, _ = STREAM_SPECS[name]
        sample = d.shape[1:]
        if len(sample) != len(shape) or any(e is not None and e != a for e, a in zip(shape, sample)):
            want = "(N, " + ", ".join("*" if e is None else str(e) for e in shape) + ")"
            raise DemoFormatError(f"{path}: streams/{name}/data has shape {d.shape}, expected {want}")
        if d.dtype.kind != kind:
            raise DemoFormatError(f"{path}: streams/{name}/data has dtype {d.dtype}, expected kind {kind!r}")
    if d.dtype.kind == "f" and not np.all(np.isfinite(d)):
        raise DemoFormatError(f"{path}: streams/{name}/data contains NaN or infinite values")


def validate(demo: Demo, path: str | os.PathLike = "<demo>") -> None:
    """Raise :class:`DemoFormatError` if the demonstration is malformed."""
    for name in REQUIRED_STREAMS:
        if name not in demo.streams:
            raise DemoFormatError(f"{path}: missing stream {name!r} (required: {', '.join(REQUIRED_STREAMS)})")
    for name, s in demo.streams.items():
        _check_stream(path, name, s)
    a = np.asarray(demo.actions)
    if a.ndim != 2 or a.shape[1] != ACTION_DIM or len(a) == 0:
        raise DemoFormatError(f"{path}: actions/data has shape {a.shape}, expected (T, {ACTION_DIM}) with T > 0")
    if not np.all(np.isfinite(a)):
        raise DemoFormatError(f"{path}: actions/data contains NaN or infinite values")
    _check_timestamps(path, "actions", np.asarray(demo.action_timestamps), len(a))


def save_demo(demo: Demo, path: str | os.PathLike) -> Path:
    """Write ``demo`` to ``path`` atomically (temporary file, then rename)."""
    path = Path(path)
    validate(demo, path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        with h5py.File(tmp, "w") as f:
            f.attrs.update(
                format=FORMAT_NAME,
                format_version=FORMAT_VERSION,
                robot=demo.robot,
                task=demo.task,
                source=demo.source,
                control_hz=float(demo.control_hz),
                created=datetime.now(timezone.utc).isoformat(timespec="seconds"),
                metadata=json.dumps(demo.metadata),
            )
            for name, s in demo.streams.items():
                g = f.create_group(f"streams/{name}")
                compress = {"compression": "gzip", "compression_opts": 4} if s.data.dtype == np.uint8 else {}
                g.create_dataset("data", data=s.data, chunks=True if compress else None, **compress)
                g.create_dataset("timestamps", data=np.asarray(s.timestamps, dtype=np.float64))
                g.attrs["units"] = s.units or STREAM_SPECS.get(name, ((), "", ""))[2]
                g.attrs["description"] = s.description
            g = f.create_group("actions")
            g.create_dataset("data", data=np.asarray(demo.actions, dtype=np.float32))
            g.create_dataset("timestamps", data=np.asarray(demo.action_timestamps, dtype=np.float64))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def load_demo(path: str | os.PathLike) -> Demo:
    """Read and validate a demonstration; malformed files raise :class:`DemoFormatError`."""
    path = Path(path)
    if not path.is_file():
        raise DemoFormatError(f"{path}: no such demonstration file")
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise DemoFormatError(f"{path}: not a readable HDF5 file ({e})") from None
    with f:
        fmt = f.attrs.get("format")
        if fmt != FORMAT_NAME:
            raise DemoFormatError(f"{path}: attribute 'format' is {fmt!r}, expected {FORMAT_NAME!r}")
        version = f.attrs.get("format_version")
        if version != FORMAT_VERSION:
            raise DemoFormatError(
                f"{path}: attribute 'format_version' is {version!r}; this reader knows version {FORMAT_VERSION}"
            )
        try:
            streams = {}
            for name, g in f.get("streams", {}).items():
                streams[name] = Stream(
                    data=g["data"][()],
                    timestamps=g["timestamps"][()],
                    units=str(g.attrs.get("units", "")),
                    description=str(g.attrs.get("description", "")),
                )
            if "actions" not in f:
                raise DemoFormatError(f"{path}: missing group 'actions'")
            actions, action_ts = f["actions/data"][()], f["actions/timestamps"][()]
            metadata = json.loads(f.attrs.get("metadata", "{}"))
        except KeyError as e:
            raise DemoFormatError(f"{path}: missing dataset ({e})") from None
        except (OSError, json.JSONDecodeError) as e:
            raise DemoFormatError(f"{path}: corrupt content ({e})") from None
        demo = Demo(
            task=str(f.attrs.get("task", "")),
            streams=streams,
            actions=actions,
            action_timestamps=action_ts,
            robot=str(f.attrs.get("robot", "")),
            source=str(f.attrs.get("source", "")),
            control_hz=float(f.attrs.get("control_hz", 10.0)),
            metadata=metadata,
        )
    validate(demo, path)
    return demo
